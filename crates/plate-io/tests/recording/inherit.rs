//! A recording open in this process, for writing or for reading, is not
//! inherited by a process it starts: the HDF5 library opens files without
//! `O_CLOEXEC`, and a child holding the descriptor held the file's lock
//! (a later open failed as locked while the child lived).

use crate::common::{frame, sample_meta};
use plate_io::{RecordingReader, RecordingWriter};
use std::path::Path;

/// The files the child process `ls` has open, as its /proc/self/fd links.
fn files_a_child_inherits() -> String {
    let out = std::process::Command::new("ls").args(["-l", "/proc/self/fd/"]).output().unwrap();
    assert!(out.status.success(), "ls failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn inherited(path: &Path) -> bool {
    let name = path.file_name().unwrap().to_str().unwrap();
    files_a_child_inherits().lines().any(|l| l.contains(name))
}

#[cfg(target_os = "linux")]
#[test]
fn a_child_process_inherits_no_open_recording() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("inherit-me-not.h5");
    let mut w = RecordingWriter::create(&path, &sample_meta()).unwrap();
    w.push_frame(0.0, 0, 0, &frame(0)).unwrap();
    w.flush().unwrap();
    assert!(!inherited(&path), "a child inherits the recording being written:\n{}", files_a_child_inherits());
    w.finish().unwrap();
    let r = RecordingReader::open(&path).unwrap();
    assert_eq!(r.n_frames(), 1);
    assert!(!inherited(&path), "a child inherits the recording being read:\n{}", files_a_child_inherits());
}
