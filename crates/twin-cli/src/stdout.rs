//! Standard output that tolerates a closed pipe: with `twin run ... | head`
//! the reader goes away early, and `println!` would panic on the broken
//! pipe. Here the first broken-pipe error mutes standard output and the
//! command carries on, so that the files it writes (what matters) are
//! finished and closed.

use std::io::{ErrorKind, Write};
use std::sync::atomic::{AtomicBool, Ordering};

/// Set when standard output's reader has gone.
static CLOSED: AtomicBool = AtomicBool::new(false);

/// Writes to standard output unless its reader has gone; other write
/// errors are reported once on standard error and mute it too.
pub fn write(args: std::fmt::Arguments<'_>) {
    if CLOSED.load(Ordering::Relaxed) {
        return;
    }
    let mut out = std::io::stdout().lock();
    if let Err(e) = out.write_fmt(args).and_then(|()| out.flush()) {
        CLOSED.store(true, Ordering::Relaxed);
        if e.kind() != ErrorKind::BrokenPipe {
            eprintln!("warning: standard output: {e}; nothing more is printed there");
        }
    }
}

/// `print!` through [`write`].
macro_rules! out {
    ($($arg:tt)*) => { $crate::stdout::write(format_args!($($arg)*)) };
}

/// `println!` through [`write`].
macro_rules! outln {
    () => { $crate::stdout::write(format_args!("\n")) };
    ($($arg:tt)*) => { $crate::stdout::write(format_args!("{}\n", format_args!($($arg)*))) };
}
