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

use common::{frame, pixel, sample_meta};
use plate_io::{RecordingError, RecordingReader, RecordingWriter};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;

/// One mount at a time (and no child inheriting another test's file).
static SERIAL: Mutex<()> = Mutex::new(());

/// A tmpfs of a given size, unmounted on drop.
struct Tmpfs {
    dir: tempfile::TempDir,
}

impl Tmpfs {
    /// Mounts a tmpfs of `size` (e.g. "2m"), or says why not and gives None.
    fn mount(size: &str) -> Option<Tmpfs> {
        let uid = Command::new("id")
            .arg("-u")
            .output()
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string());
        if uid.as_deref().ok() != Some("0") {
            eprintln!("skipped: mounting a tmpfs needs root (uid {uid:?})");
            return None;
        }
        let dir = tempfile::tempdir().unwrap();
        let status = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(dir.path())
            .status()
            .unwrap();
        assert!(status.success(), "mount -t tmpfs failed as root: {status}");
        Some(Tmpfs { dir })
    }

    fn path(&self) -> &Path {
        self.dir.path()
    }

    /// Bytes free on the tmpfs.
    fn free(&self) -> u64 {
        let s = nix::sys::statvfs::statvfs(self.path()).unwrap();
        s.blocks_available() as u64 * s.fragment_size() as u64
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(self.dir.path()).status();
    }
}

fn command_row(i: usize) -> [i16; 16] {
    std::array::from_fn(|ch| if ch == i % 16 { 4000 } else { 0 })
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
        let res = w.push_frame(k as f64 / 9.0, k as u32, (k % 16) as u16, &frame(k)).and_then(|()| {
            if k % 9 == 0 { w.push_command(k as f64 / 9.0, &command_row(k / 9)) } else { Ok(()) }
        });
        let res = res.and_then(|()| if (k + 1) % flush_every == 0 { w.flush() } else { Ok(()) });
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
    let n = rec.n_frames();
    let frames = rec.read_frames(0..n).unwrap();
    for k in 0..n {
        assert_eq!(rec.frame_ids()[k], k as u32);
        assert_eq!(rec.frame_times()[k], k as f64 / 9.0);
        assert_eq!(rec.frame_flags()[k], (k % 16) as u16);
        for (r, c) in [(0, 0), (33, 47), (59, 79)] {
            assert_eq!(frames[[k, r, c]], pixel(k, r, c), "frame {k} ({r}, {c})");
        }
    }
    let (t, rows) = rec.commands();
    for (i, row) in rows.iter().enumerate() {
        assert_eq!(*row, command_row(i));
        assert_eq!(t[i], (9 * i) as f64 / 9.0);
    }
    (n, rows.len())
}

#[test]
fn a_full_tmpfs_stops_the_writer_with_a_readable_file() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let Some(fs) = Tmpfs::mount("3m") else { return };
    let path: PathBuf = fs.path().join("session.h5");
    let mut w = RecordingWriter::create(&path, &sample_meta()).unwrap();
    let (err, pushed, flushed) = write_until_error(&mut w, 0, 27, 10_000);
    let free_after = fs.free();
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
    let mut w = RecordingWriter::create(&path, &sample_meta()).unwrap();
    let flushed = 90;
    for k in 0..flushed {
        w.push_frame(k as f64 / 9.0, k as u32, (k % 16) as u16, &frame(k)).unwrap();
        if k % 9 == 0 {
            w.push_command(k as f64 / 9.0, &command_row(k / 9)).unwrap();
        }
    }
    w.flush().unwrap();
    // Another process takes every byte left.
    let mut filler = std::fs::File::create(fs.path().join("filler")).unwrap();
    let block = vec![0u8; 4096];
    while filler.write_all(&block).is_ok() {}
    drop(filler);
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
    let mut w = RecordingWriter::create(&path, &sample_meta()).unwrap();
    let flushed = 90;
    for k in 0..flushed {
        w.push_frame(k as f64 / 9.0, k as u32, (k % 16) as u16, &frame(k)).unwrap();
        if k % 9 == 0 {
            w.push_command(k as f64 / 9.0, &command_row(k / 9)).unwrap();
        }
    }
    w.flush().unwrap();
    // Renamed away, the writer's path shows no file system to measure: the
    // free-space guard is blind, and the disk fills under the library.
    let moved = fs.path().join("moved.h5");
    std::fs::rename(&path, &moved).unwrap();
    let mut filler = std::fs::File::create(fs.path().join("filler")).unwrap();
    let block = vec![0u8; 4096];
    while filler.write_all(&block).is_ok() {}
    drop(filler);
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
