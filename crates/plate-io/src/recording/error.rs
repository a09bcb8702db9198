//! The error type of the recording reader and writer.

use std::path::{Path, PathBuf};

use plate_model::UnknownFaultKind;

/// Everything that can go wrong reading or writing a recording. Every message
/// is one sentence naming the file, the group, dataset or attribute, what was
/// found and what is allowed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RecordingError {
    /// The file could not be opened or read at the operating-system level.
    #[error("cannot read `{}`: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The file exists but carries no HDF5 signature.
    #[error(
        "`{}` is not an HDF5 file (no HDF5 signature at offset 0, 512, 1024, ...); a recording must be an HDF5 file as in spec/recording.md",
        path.display()
    )]
    NotHdf5 {
        /// The file.
        path: PathBuf,
    },
    /// The file starts like an HDF5 file but the library cannot open it.
    #[error(
        "`{}` is a truncated or corrupt HDF5 file (size {size} bytes); the HDF5 library says: {detail}",
        path.display()
    )]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// Size of the file in bytes.
        size: u64,
        /// The library's innermost error message.
        detail: String,
    },
    /// Another process holds the file's HDF5 lock: a writer still has it
    /// open, or a process inherited a writer's file descriptor (this crate
    /// marks its descriptors close-on-exec; other programs may not).
    #[error(
        "`{}` is locked by another process that has it open (a writer still running, or a child process that inherited its descriptor); the HDF5 library says: {detail}",
        path.display()
    )]
    Locked {
        /// The file.
        path: PathBuf,
        /// The library's message.
        detail: String,
    },
    /// The root attribute `format` is not `plate-twin-recording`.
    #[error(
        "`{}`: root attribute `format` is {found:?}; allowed: \"plate-twin-recording\" (this is not a plate-twin recording)",
        path.display()
    )]
    WrongFormat {
        /// The file.
        path: PathBuf,
        /// The value found.
        found: String,
    },
    /// The root attribute `format_version` is newer than this reader.
    #[error(
        "`{}`: root attribute `format_version` is {found}; this reader supports version 1 only and refuses newer versions (use a newer plate-twin)",
        path.display()
    )]
    UnsupportedVersion {
        /// The file.
        path: PathBuf,
        /// The version found.
        found: i64,
    },
    /// A required group, dataset or attribute is absent.
    #[error("`{}`: missing {object}, which spec/recording.md requires", path.display())]
    Missing {
        /// The file.
        path: PathBuf,
        /// What is missing, e.g. "dataset /camera/frames".
        object: String,
    },
    /// A value, shape or type is not what the spec allows.
    #[error("`{}`: {object}: found {found}; allowed: {allowed}", path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The object, e.g. "dataset /actuators/command row 3 column 5".
        object: String,
        /// What was found.
        found: String,
        /// What the spec allows.
        allowed: String,
    },
    /// A `/labels/kind` entry names no known event kind.
    #[error("`{}`: dataset /labels/kind[{index}]: {source}", path.display())]
    UnknownLabelKind {
        /// The file.
        path: PathBuf,
        /// Index of the label.
        index: usize,
        /// The parse error, holding the string found.
        source: UnknownFaultKind,
    },
    /// The caller asked for something the recording cannot do (a frame of
    /// the wrong size, a command out of range, a range past the end, ...).
    #[error("`{}`: {what}", path.display())]
    Usage {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        what: String,
    },
    /// The file system (or the process's file-size limit) left too little
    /// room for the next write: the writer stopped and closed the file,
    /// which stays readable and holds the rows named in `kept`.
    #[error(
        "`{}`: recording stopped while {context}: {available_bytes} bytes left {limit}, and the write with the closing of the file needs {needed_bytes}; {kept}",
        path.display()
    )]
    DiskFull {
        /// The file.
        path: PathBuf,
        /// What was being written, e.g. "writing frames from 1280 to /camera".
        context: String,
        /// Bytes the file could still grow by.
        available_bytes: u64,
        /// What limits them, e.g. "free on its file system".
        limit: String,
        /// Bytes the write, the unflushed data and the close reserve need.
        needed_bytes: u64,
        /// What the file holds now, e.g. "the file was closed with 1280 frames and 12 command rows".
        kept: String,
    },
    /// The writer stopped after an earlier error (reported then) and
    /// writes nothing more.
    #[error("`{}`: the recording was stopped by an earlier error and takes no more rows: {first}", path.display())]
    Stopped {
        /// The file.
        path: PathBuf,
        /// The first error's message.
        first: String,
    },
    /// The HDF5 library failed while reading or writing.
    #[error("`{}`: HDF5 error while {context} (truncated or corrupt file, or full disk?): {source}", path.display())]
    Hdf5 {
        /// The file.
        path: PathBuf,
        /// What was being done, e.g. "reading /camera/frames[10..20]".
        context: String,
        /// The library's error.
        source: hdf5::Error,
    },
}

impl RecordingError {
    /// The file the error is about.
    pub fn path(&self) -> &Path {
        match self {
            RecordingError::Io { path, .. }
            | RecordingError::NotHdf5 { path }
            | RecordingError::Corrupt { path, .. }
            | RecordingError::Locked { path, .. }
            | RecordingError::WrongFormat { path, .. }
            | RecordingError::UnsupportedVersion { path, .. }
            | RecordingError::Missing { path, .. }
            | RecordingError::Invalid { path, .. }
            | RecordingError::UnknownLabelKind { path, .. }
            | RecordingError::Usage { path, .. }
            | RecordingError::DiskFull { path, .. }
            | RecordingError::Stopped { path, .. }
            | RecordingError::Hdf5 { path, .. } => path,
        }
    }
}

/// A violated rule of the spec, before it is tied to a file.
#[derive(Debug, Clone)]
pub(crate) struct Violation {
    pub object: String,
    pub found: String,
    pub allowed: String,
}

impl Violation {
    pub fn new(object: impl Into<String>, found: impl Into<String>, allowed: impl Into<String>) -> Self {
        Violation { object: object.into(), found: found.into(), allowed: allowed.into() }
    }

    pub fn at(self, path: &Path) -> RecordingError {
        RecordingError::Invalid {
            path: path.to_owned(),
            object: self.object,
            found: self.found,
            allowed: self.allowed,
        }
    }
}
