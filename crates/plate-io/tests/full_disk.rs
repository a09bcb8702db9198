//! A full disk: a recording written onto a small tmpfs until it is full
//! stops with an error naming the file and leaves a file that opens and
//! holds only rows pushed, every dataset of a group the same length.
//!
//! Mounting a tmpfs needs root (CI runs as root); as another user each test
//! prints why it is skipped. A test binary of its own: it runs `mount`, and
//! children inherit open HDF5 files (see `crash.rs`).

#![allow(clippy::unwrap_used)]

#[path = "recording/common.rs"]
#[allow(dead_code)]
mod common;
mod pattern;

use common::{frame, sample_meta};
use pattern::{assert_rows_pushed, push_row};
use plate_io::{RecordingError, RecordingReader, RecordingWriter};
use plate_test_kit::Tmpfs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// One mount at a time (and no child inheriting another test's file).
static SERIAL: Mutex<()> = Mutex::new(());

/// Bytes free on the file system of `dir`.
fn free(dir: &Path) -> u64 {
    let s = nix::sys::statvfs::statvfs(dir).unwrap();
    s.blocks_available() as u64 * s.fragment_size() as u64
}

/// Pushes frames (a command every 9, a flush every `flush_every`) until
/// an error; returns it, the frames pushed and the frames flushed.
fn write_until_error(
    w: &mut RecordingWriter,
    start: usize,
    flush_every: usize,
    limit: usize,
) -> (RecordingError, usize, usize) {
    let mut flushed = start;
    for k in start..limit {
        let res = push_row(w, k).and_then(|()| if (k + 1) % flush_every == 0 { w.flush() } else { Ok(()) });
        match res {
            Ok(()) if (k + 1) % flush_every == 0 => flushed = k + 1,
            Ok(()) => {}
            Err(e) => return (e, k + 1, flushed),
        }
    }
    panic!("{limit} frames fitted; the disk was meant to fill");
}

/// Opens the file and checks that every row is a row pushed; returns
/// (frames, command rows).
fn check_rows(path: &Path) -> (usize, usize) {
    let rec =
        RecordingReader::open(path).unwrap_or_else(|e| panic!("the file on a full disk must open: {e}"));
    assert_rows_pushed(&rec)
}

/// A recording at `path` holding `frames` frames (and their commands),
/// flushed.
fn flushed_writer(path: &Path, frames: usize) -> RecordingWriter {
    let mut w = RecordingWriter::create(path, &sample_meta()).unwrap();
    for k in 0..frames {
        push_row(&mut w, k).unwrap();
    }
    w.flush().unwrap();
    w
}

/// Another process takes every byte left on the file system of `dir`.
fn fill(dir: &Path) {
    let mut filler = std::fs::File::create(dir.join("filler")).unwrap();
    let block = vec![0u8; 4096];
    while filler.write_all(&block).is_ok() {}
}

#[test]
fn a_full_tmpfs_stops_the_writer_with_a_readable_file() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let Some(fs) = Tmpfs::mount("3m") else { return };
    let path: PathBuf = fs.path().join("session.h5");
    let mut w = RecordingWriter::create(&path, &sample_meta()).unwrap();
    let (err, pushed, flushed) = write_until_error(&mut w, 0, 27, 10_000);
    let free_after = free(fs.path());
    let msg = err.to_string();
    let RecordingError::DiskFull { available_bytes, needed_bytes, .. } = &err else {
        panic!("expected DiskFull, got {err:?}")
    };
    assert!(msg.contains(&path.display().to_string()), "{msg}");
    assert!(msg.contains("free on its file system") && msg.contains("closed with"), "{msg}");
    // The writer is stopped: later calls repeat the first error, finish too.
    let again = w.push_frame(1e6, 0, 0, &frame(0)).unwrap_err();
    assert!(matches!(again, RecordingError::Stopped { .. }) && again.to_string().contains(&msg), "{again}");
    assert!(matches!(w.finish(), Err(RecordingError::Stopped { .. })));
    let (n, m) = check_rows(&path);
    // A clean close keeps every row written, so at least what was flushed.
    assert!(n >= flushed && n < pushed, "{n} frames on file, {flushed} flushed, {pushed} pushed");
    assert!(m >= flushed / 9, "{m} command rows, {flushed} frames flushed");
    eprintln!(
        "tmpfs 3m: {pushed} frames pushed, {flushed} flushed, {n} and {m} command rows on file; \
         {available_bytes} bytes were left, {needed_bytes} needed; the close used {} bytes, {free_after} stay free",
        available_bytes - free_after
    );
    eprintln!("{msg}");
}

#[test]
fn a_disk_filled_by_another_process_leaves_the_last_flush() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let Some(fs) = Tmpfs::mount("4m") else { return };
    let path = fs.path().join("session.h5");
    let flushed = 90;
    let mut w = flushed_writer(&path, flushed);
    // Another process takes every byte left.
    fill(fs.path());
    let (err, _, _) = write_until_error(&mut w, flushed, 1_000_000, 10_000);
    let msg = err.to_string();
    assert!(matches!(err, RecordingError::DiskFull { .. }), "{err:?}");
    assert!(
        msg.contains("no room to close it cleanly: the file was sealed as of its last flush (90 frames"),
        "{msg}"
    );
    drop(w);
    // Room again (the operator deletes something): the file is as flushed.
    std::fs::remove_file(fs.path().join("filler")).unwrap();
    let (n, m) = check_rows(&path);
    assert_eq!((n, m), (flushed, flushed / 9));
    eprintln!("{msg}");
}

#[test]
fn an_hdf5_write_error_seals_the_file_as_of_its_last_flush() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let Some(fs) = Tmpfs::mount("4m") else { return };
    let path = fs.path().join("session.h5");
    let flushed = 90;
    let mut w = flushed_writer(&path, flushed);
    // Renamed away, the writer's path shows no file system to measure: the
    // free-space guard is blind, and the disk fills under the library.
    let moved = fs.path().join("moved.h5");
    std::fs::rename(&path, &moved).unwrap();
    fill(fs.path());
    let (err, _, _) = write_until_error(&mut w, flushed, 1_000_000, 10_000);
    let msg = err.to_string();
    assert!(matches!(err, RecordingError::Hdf5 { .. }), "{err:?}");
    assert!(msg.contains("the file was sealed as of its last flush (90 frames, 10 command rows)"), "{msg}");
    // Dropping the writer closes the library's file: nothing reaches the disk.
    drop(w);
    std::fs::remove_file(fs.path().join("filler")).unwrap();
    assert_eq!(check_rows(&moved), (flushed, flushed / 9));
    eprintln!("{msg}");
}
