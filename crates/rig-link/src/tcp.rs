//! Opening the TCP links (camera stream, actuator link, tap), with the
//! kernel's liveness probes on.
//!
//! A link whose peer vanished (a rig powered off, a cable pulled, a NAT
//! entry dropped) stays half open: nothing arrives, and nothing says so.
//! The camera and actuator clients notice silence themselves (read
//! timeouts, PING), but the tap only speaks when the commands change, so
//! silence is normal there. TCP keepalive probes a quiet connection and
//! fails its reads once the peer stops answering; TCP_USER_TIMEOUT does the
//! same for data the peer never acknowledges (a peer gone while we write,
//! which keepalive does not probe).

use std::io;
use std::net::{TcpStream, ToSocketAddrs};
use std::time::Duration;

/// Quiet time before the first keepalive probe.
pub const KEEPALIVE_IDLE: Duration = Duration::from_secs(2);
/// Time between unanswered probes.
pub const KEEPALIVE_INTERVAL: Duration = Duration::from_secs(1);
/// Unanswered probes after which the kernel declares the peer gone: a dead
/// peer is found within 2 + 3 x 1 = 5 s of silence.
pub const KEEPALIVE_PROBES: u32 = 3;
/// Sent data unacknowledged for this long closes the connection.
pub const USER_TIMEOUT: Duration = Duration::from_secs(5);

/// Connects to `addr` (each resolved address in turn, within `timeout`
/// each) and turns the liveness probes on.
pub(crate) fn connect(addr: &str, timeout: Duration) -> io::Result<TcpStream> {
    let mut last = io::Error::new(io::ErrorKind::NotFound, "address resolved to nothing");
    for a in addr.to_socket_addrs()? {
        match TcpStream::connect_timeout(&a, timeout) {
            Ok(s) => {
                probe_liveness(&s)?;
                return Ok(s);
            }
            Err(e) => last = e,
        }
    }
    Err(last)
}

fn probe_liveness(s: &TcpStream) -> io::Result<()> {
    let sock = socket2::SockRef::from(s);
    let ka = socket2::TcpKeepalive::new()
        .with_time(KEEPALIVE_IDLE)
        .with_interval(KEEPALIVE_INTERVAL)
        .with_retries(KEEPALIVE_PROBES);
    sock.set_tcp_keepalive(&ka)?;
    #[cfg(target_os = "linux")]
    sock.set_tcp_user_timeout(Some(USER_TIMEOUT))?;
    Ok(())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use std::net::TcpListener;

    /// What the kernel holds for a connected link: the probes as set.
    #[test]
    fn links_are_opened_with_keepalive_and_a_user_timeout() {
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        let s = connect(&l.local_addr().unwrap().to_string(), Duration::from_secs(1)).unwrap();
        let sock = socket2::SockRef::from(&s);
        assert!(sock.keepalive().unwrap());
        assert_eq!(sock.tcp_keepalive_time().unwrap(), KEEPALIVE_IDLE);
        assert_eq!(sock.tcp_keepalive_interval().unwrap(), KEEPALIVE_INTERVAL);
        assert_eq!(sock.tcp_keepalive_retries().unwrap(), KEEPALIVE_PROBES);
        #[cfg(target_os = "linux")]
        assert_eq!(sock.tcp_user_timeout().unwrap(), Some(USER_TIMEOUT));
    }

    #[test]
    fn an_address_with_no_listener_is_an_error() {
        let l = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = l.local_addr().unwrap().to_string();
        drop(l);
        assert!(connect(&addr, Duration::from_secs(1)).is_err());
    }
}
