//! Room left for a recording, and sealing a file after a failed write.
//!
//! A full disk must not cost the rows already on it. HDF5 keeps metadata
//! (the superblock's end-of-file address, the dataset extents, the chunk
//! index) in memory and writes it when the file is flushed or closed; a
//! flush on a full disk writes the superblock (at offset 0, space already
//! allocated) but not the blocks past the end it points to, and the file
//! no longer opens ("truncated file"). Hence two rules:
//!
//! 1. Before every write the writer checks the room left ([`room`]: free
//!    space on the file system for unprivileged users, and the process's
//!    file-size limit RLIMIT_FSIZE) against what the write, the data not
//!    yet flushed and closing need, plus [`CLOSE_RESERVE_BYTES`]; when it
//!    does not fit, the writer closes the file cleanly while it still can.
//! 2. After an HDF5 error (space taken by another process meanwhile, an
//!    I/O error) the file is never flushed again: [`seal`] puts a
//!    read-only descriptor of the same file under the library's one, so
//!    nothing the library still holds reaches the disk, and the file stays
//!    as of its last flush.

use std::path::Path;

/// Room kept for closing a file, bytes, beyond what the writer counts it
/// still owes the disk (space the library allocated but has not written,
/// rows it may still hold in its chunk caches): the superblock, object
/// headers and heaps a flush rewrites or grows. In `tests/full_disk.rs`
/// (3 MiB tmpfs) the close after the guard tripped used no space beyond
/// that count; the reserve is a margin for larger files and other
/// producers' groups, not a measured need.
pub(crate) const CLOSE_RESERVE_BYTES: u64 = 256 << 10;

/// What limits the room of a file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Limit {
    /// Free space on the file system.
    FreeSpace,
    /// The process's file-size limit (RLIMIT_FSIZE, `ulimit -f`), bytes.
    FileSizeLimit(u64),
}

impl std::fmt::Display for Limit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Limit::FreeSpace => write!(f, "free on its file system"),
            Limit::FileSizeLimit(b) => {
                write!(f, "below the process's file-size limit (RLIMIT_FSIZE, ulimit -f) of {b} bytes")
            }
        }
    }
}

/// Bytes the file at `path` can still grow by, and what limits them:
/// the smaller of the file system's free space for unprivileged users
/// and the file-size limit minus `end_bytes` (the file's end address as
/// the library sees it, at least its size on disk). `None` when neither
/// can be known (no free-space figure and no file-size limit).
pub(crate) fn room(path: &Path, end_bytes: u64) -> Option<(u64, Limit)> {
    let free =
        nix::sys::statvfs::statvfs(path).ok().map(|s| s.blocks_available().saturating_mul(s.fragment_size()));
    let fsize = match nix::sys::resource::getrlimit(nix::sys::resource::Resource::RLIMIT_FSIZE) {
        Ok((soft, _)) if soft != nix::sys::resource::RLIM_INFINITY => Some(soft),
        _ => None,
    };
    let by_limit = fsize.map(|l| (l.saturating_sub(end_bytes), Limit::FileSizeLimit(l)));
    match (free.map(|f| (f, Limit::FreeSpace)), by_limit) {
        (Some(a), Some(b)) => Some(if b.0 < a.0 { b } else { a }),
        (a, b) => a.or(b),
    }
}

/// The identity of a file (device, inode), which survives renames.
pub(crate) type FileId = (u64, u64);

/// The identity of the file at `path`.
#[cfg(unix)]
pub(crate) fn file_id(path: &Path) -> std::io::Result<FileId> {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata(path).map(|m| (m.dev(), m.ino()))
}

/// Without Unix file identities nothing can be sealed.
#[cfg(not(unix))]
pub(crate) fn file_id(_path: &Path) -> std::io::Result<FileId> {
    Err(std::io::Error::new(std::io::ErrorKind::Unsupported, "no file identity on this platform"))
}

/// The descriptors of this process open on the file `id` (the HDF5
/// library's), found through `/proc/self/fd` by identity, so a rename or
/// unlink meanwhile does not matter.
#[cfg(target_os = "linux")]
fn descriptors_on(id: FileId) -> std::io::Result<Vec<i32>> {
    use std::os::unix::fs::MetadataExt;
    let mut fds = Vec::new();
    for entry in std::fs::read_dir("/proc/self/fd")? {
        let entry = entry?;
        let Some(fd) = entry.file_name().to_str().and_then(|s| s.parse::<i32>().ok()) else { continue };
        // The descriptor's file (following the /proc link), by identity.
        if std::fs::metadata(entry.path()).is_ok_and(|m| (m.dev(), m.ino()) == id) {
            fds.push(fd);
        }
    }
    Ok(fds)
}

/// Replaces every descriptor of this process open on the file `id` by a
/// read-only descriptor of the same file, so that no later write, flush or
/// close of the library reaches the disk. Call it under the library's lock
/// (no other thread opens or closes an HDF5 file meanwhile). Returns how
/// many descriptors were sealed.
#[cfg(target_os = "linux")]
pub(crate) fn seal(id: FileId) -> std::io::Result<usize> {
    use std::os::fd::AsRawFd;
    let fds = descriptors_on(id)?;
    let Some(first) = fds.first() else { return Ok(0) };
    // Opening the /proc link reopens the very file, whatever its name now.
    let ro = std::fs::File::open(format!("/proc/self/fd/{first}"))?;
    for &fd in &fds {
        // dup3, not dup2: the replacement stays close-on-exec.
        nix::unistd::dup3(ro.as_raw_fd(), fd, nix::fcntl::OFlag::O_CLOEXEC).map_err(std::io::Error::from)?;
    }
    Ok(fds.len())
}

/// Marks every descriptor of this process open on the file at `path`
/// close-on-exec. The HDF5 library opens files without `O_CLOEXEC`, so a
/// process started while a recording is open (`twin score` from a script,
/// a shell) inherited the descriptor and with it the file's lock: a later
/// open of the file failed as locked while the child lived. Best effort
/// (the file works either way); a child started in the instant between
/// the library's open and this call still inherits it.
#[cfg(target_os = "linux")]
pub(crate) fn close_on_exec(path: &Path) -> std::io::Result<usize> {
    use nix::fcntl::{F_GETFD, F_SETFD, FdFlag, fcntl};
    let fds = descriptors_on(file_id(path)?)?;
    for &fd in &fds {
        let flags = fcntl(fd, F_GETFD).map_err(std::io::Error::from)?;
        let flags = FdFlag::from_bits_truncate(flags) | FdFlag::FD_CLOEXEC;
        fcntl(fd, F_SETFD(flags)).map_err(std::io::Error::from)?;
    }
    Ok(fds.len())
}

/// Without `/proc/self/fd` the descriptors cannot be found.
#[cfg(not(target_os = "linux"))]
pub(crate) fn close_on_exec(_path: &Path) -> std::io::Result<usize> {
    Err(std::io::Error::new(std::io::ErrorKind::Unsupported, "needs Linux's /proc/self/fd"))
}

/// Without `/proc/self/fd` the descriptors cannot be found.
#[cfg(not(target_os = "linux"))]
pub(crate) fn seal(_id: FileId) -> std::io::Result<usize> {
    Err(std::io::Error::new(std::io::ErrorKind::Unsupported, "sealing needs Linux's /proc/self/fd"))
}
