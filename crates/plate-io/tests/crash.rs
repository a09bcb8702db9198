//! Streaming and crashes: a writer process killed with SIGKILL (kill -9)
//! leaves a file that opens and holds every row pushed before its last
//! `flush()`.
//!
//! The test re-runs this test binary as the writer (filtered to the same
//! test, with `PLATE_IO_CRASH_CHILD` naming the file and the mode), reads
//! its progress lines from stdout and kills it at chosen points.
//!
//! It is a test binary of its own: the children it spawns and kills are
//! copies of this binary, which should not run the other tests' threads.

#![allow(clippy::unwrap_used)]

#[path = "recording/common.rs"]
#[allow(dead_code)]
mod common;
#[allow(dead_code)]
mod pattern;

use common::{frame, sample_meta};
use pattern::{assert_rows_pushed, command_row};
use plate_io::{RecordingReader, RecordingWriter};
use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const CHILD_ENV: &str = "PLATE_IO_CRASH_CHILD";
const MODE_ENV: &str = "PLATE_IO_CRASH_MODE";
const TEST_NAME: &str = "streaming_kill9_keeps_everything_flushed";
/// The child gives up by itself after this long, should the parent vanish.
const CHILD_LIFETIME: Duration = Duration::from_secs(30);

/// The writer process: pushes frames, a command every 9 frames, flushes
/// every 9 frames and reports `FLUSHED <frames> <commands>` after each
/// flush. Mode `unflushed` pushes 100 frames, never flushes, reports
/// `PUSHED 100` and waits to be killed.
fn child(path: &Path, mode: &str) {
    let mut out = std::io::stdout();
    let mut w = RecordingWriter::create(path, &sample_meta()).unwrap();
    let start = Instant::now();
    let mut commands = 0;
    for k in 0.. {
        w.push_frame(k as f64 / 9.0, k as u32, (k % 16) as u16, &frame(k)).unwrap();
        if k % 9 == 0 {
            w.push_command(k as f64 / 9.0, &command_row(commands)).unwrap();
            commands += 1;
        }
        if mode == "unflushed" {
            if k + 1 == 100 {
                writeln!(out, "PUSHED {}", k + 1).unwrap();
                out.flush().unwrap();
                std::thread::sleep(CHILD_LIFETIME);
                return;
            }
            continue;
        }
        if (k + 1) % 9 == 0 {
            w.flush().unwrap();
            writeln!(out, "FLUSHED {} {commands}", k + 1).unwrap();
            out.flush().unwrap();
        }
        if mode == "paced" {
            std::thread::sleep(Duration::from_millis(2));
        }
        if start.elapsed() > CHILD_LIFETIME {
            return;
        }
    }
}

/// Runs the child in `mode`, kills it with SIGKILL after the `after`-th
/// progress line (then `delay`), and returns the last progress numbers.
fn run_and_kill(path: &Path, mode: &str, after: usize, delay: Duration) -> (usize, usize) {
    let mut proc = Command::new(std::env::current_exe().unwrap())
        .args([TEST_NAME, "--exact", "--nocapture", "--test-threads=1"])
        .env(CHILD_ENV, path)
        .env(MODE_ENV, mode)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let stdout = proc.stdout.take().unwrap();
    let mut seen = 0;
    let mut last = (0, 0);
    for line in BufReader::new(stdout).lines() {
        let line = line.unwrap();
        // libtest prints "test <name> ... " before the test's own output,
        // on the same line as the first progress line.
        let Some(at) = line.find("FLUSHED ").or_else(|| line.find("PUSHED ")) else { continue };
        let mut it = line[at..].split_whitespace();
        match it.next() {
            Some("FLUSHED" | "PUSHED") => {
                let frames = it.next().unwrap().parse().unwrap();
                let commands = it.next().map_or(0, |c| c.parse().unwrap());
                last = (frames, commands);
                seen += 1;
                if seen == after {
                    break;
                }
            }
            _ => continue,
        }
    }
    assert_eq!(seen, after, "the child stopped early");
    if mode == "unflushed" {
        // While the writer runs, HDF5's file lock keeps readers out, with a
        // message that says so (not "corrupt").
        let e = RecordingReader::open(path).unwrap_err();
        assert!(matches!(e, plate_io::RecordingError::Locked { .. }), "{e:?}");
        assert!(e.to_string().contains("is locked by another process"), "{e}");
    }
    std::thread::sleep(delay);
    proc.kill().unwrap(); // SIGKILL on Unix
    let status = proc.wait().unwrap();
    assert!(!status.success(), "the child was killed, not finished: {status:?}");
    last
}

/// Opens the killed writer's file and checks every row it holds.
fn check_file(path: &Path, flushed_frames: usize, flushed_commands: usize) -> (usize, usize) {
    let rec =
        RecordingReader::open(path).unwrap_or_else(|e| panic!("the file of a killed writer must open: {e}"));
    let n = rec.n_frames();
    assert!(n >= flushed_frames, "{n} frames on disk, {flushed_frames} flushed");
    let m = rec.commands().1.len();
    assert!(m >= flushed_commands, "{m} commands on disk, {flushed_commands} flushed");
    // Every row on disk, flushed or not, is the one pushed.
    assert_rows_pushed(&rec)
}

#[test]
fn streaming_kill9_keeps_everything_flushed() {
    if let Some(path) = std::env::var_os(CHILD_ENV) {
        let mode = std::env::var(MODE_ENV).unwrap_or_default();
        child(Path::new(&path), &mode);
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    // (mode, kill after the k-th progress line, then wait)
    let trials = [
        ("fast", 3, Duration::ZERO),
        ("fast", 200, Duration::from_millis(3)),
        ("paced", 5, Duration::from_millis(7)),
        ("paced", 12, Duration::ZERO),
    ];
    for (i, (mode, after, delay)) in trials.into_iter().enumerate() {
        let path = dir.path().join(format!("killed-{i}.h5"));
        let (frames, commands) = run_and_kill(&path, mode, after, delay);
        let (n, m) = check_file(&path, frames, commands);
        eprintln!(
            "kill -9 ({mode}, after flush {after} + {delay:?}): {frames} frames flushed, {n} on disk; {commands} commands flushed, {m} on disk"
        );
    }
    // Never flushed after create: the file still opens; it holds what the
    // batch writes happened to leave (at least the empty datasets).
    let path = dir.path().join("unflushed.h5");
    let (pushed, _) = run_and_kill(&path, "unflushed", 1, Duration::ZERO);
    let (n, m) = check_file(&path, 0, 0);
    eprintln!("kill -9 without any flush: {pushed} frames pushed, {n} on disk, {m} commands on disk");
}
