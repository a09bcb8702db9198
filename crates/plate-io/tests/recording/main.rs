//! Tests of the HDF5 recording format (spec/recording.md): one test binary,
//! so that the HDF5 library is linked once (the kill -9 test is in
//! `crash.rs`, see there why).

#![allow(clippy::unwrap_used)]

mod common;
mod errors;
mod foreign;
mod inherit;
mod other_types;
mod roundtrip;
