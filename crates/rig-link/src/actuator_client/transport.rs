//! How to reach the actuator board (TCP or a serial device) and opening it:
//! a reader, a writer and, on TCP, a socket to shut down.

use super::writer::WRITE_DEADLINE;
use crate::tcp::connect;
use std::io::{self, Read, Write};
use std::net::TcpStream;
use std::time::Duration;

/// Serial speed of the rig's actuator board (8N1).
pub const SERIAL_BAUD: u32 = 115_200;

/// How to reach the actuator board.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Transport {
    /// TCP, `host:port` (the emulator, or a serial-to-TCP bridge).
    Tcp(String),
    /// A serial device, 8N1 without flow control.
    Serial {
        /// Device path, e.g. `/dev/ttyACM0`.
        path: String,
        /// Baud rate; the rig uses [`SERIAL_BAUD`].
        baud: u32,
    },
}

/// Reads a transport from a command-line string: `serial:<path>` or a path starting
/// with `/dev/` is a serial device at 115200 baud; `tcp:<host:port>` or anything else is TCP.
pub fn parse_transport(s: &str) -> Transport {
    let s = s.trim();
    if let Some(path) = s.strip_prefix("serial:") {
        Transport::Serial { path: path.to_string(), baud: SERIAL_BAUD }
    } else if s.starts_with("/dev/") {
        Transport::Serial { path: s.to_string(), baud: SERIAL_BAUD }
    } else {
        Transport::Tcp(s.strip_prefix("tcp:").unwrap_or(s).to_string())
    }
}

impl std::fmt::Display for Transport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Transport::Tcp(a) => write!(f, "tcp:{a}"),
            Transport::Serial { path, baud } => write!(f, "serial:{path}@{baud}"),
        }
    }
}

/// Reads wake this often to look at the stop flag, the writer and the silence.
const READ_POLL: Duration = Duration::from_millis(100);
/// Serial writes give up after this long (the writer then reports the link lost).
#[cfg(feature = "serial")]
const SERIAL_WRITE_POLL: Duration = Duration::from_millis(100);

/// An open link: its two directions and, on TCP, the socket.
pub(super) struct Opened {
    pub(super) reader: Box<dyn Read + Send>,
    pub(super) writer: Box<dyn Write + Send>,
    /// TCP only: a handle to shut the socket down and unblock the reader.
    pub(super) socket: Option<TcpStream>,
}

/// Opens `t` (a TCP connect within `connect_timeout`, or the serial device).
pub(super) fn open(t: &Transport, connect_timeout: Duration) -> io::Result<Opened> {
    match t {
        Transport::Tcp(addr) => {
            let s = connect(addr, connect_timeout)?;
            s.set_write_timeout(Some(WRITE_DEADLINE))?;
            s.set_read_timeout(Some(READ_POLL))?;
            let _ = s.set_nodelay(true);
            let writer = Box::new(s.try_clone()?);
            let socket = Some(s.try_clone()?);
            Ok(Opened { reader: Box::new(s), writer, socket })
        }
        #[cfg(feature = "serial")]
        Transport::Serial { path, baud } => {
            let port = serialport::new(path, *baud)
                .data_bits(serialport::DataBits::Eight)
                .parity(serialport::Parity::None)
                .stop_bits(serialport::StopBits::One)
                .flow_control(serialport::FlowControl::None)
                .timeout(SERIAL_WRITE_POLL.min(READ_POLL))
                .open()
                .map_err(io::Error::from)?;
            let writer = port.try_clone().map_err(io::Error::from)?;
            Ok(Opened { reader: Box::new(port), writer: Box::new(writer), socket: None })
        }
        #[cfg(not(feature = "serial"))]
        Transport::Serial { .. } => {
            Err(io::Error::new(io::ErrorKind::Unsupported, "rig-link was built without the `serial` feature"))
        }
    }
}
