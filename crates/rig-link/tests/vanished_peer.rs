//! A tap whose peer vanishes: the rig's host powered off or its cable pulled,
//! so no FIN and no RST ever come. The tap speaks only when the commands
//! change, so its silence says nothing; the kernel's keepalive probes
//! (src/tcp.rs) must find the dead peer and the client declare the link lost.
//!
//! The peer lives in a network namespace joined to this one by a veth pair;
//! taking the host end down makes it vanish without a word. Needs root and
//! `ip` (iproute2), as CI has; elsewhere the test says why it does not run.

#![allow(clippy::unwrap_used)]

use rig_link::actuator_client::{LinkOptions, RigEvent, TapClient};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// A namespace with a veth pair, removed (with its processes' links) on drop.
struct Netns {
    name: String,
    host_if: String,
    peer: Option<Child>,
}

fn ip(args: &[&str]) -> bool {
    Command::new("ip").args(args).status().is_ok_and(|s| s.success())
}

impl Netns {
    fn new(tag: u32) -> Option<Netns> {
        let name = format!("twtap{tag}");
        let host_if = format!("twh{tag}");
        let peer_if = format!("twp{tag}");
        let ns = Netns { name: name.clone(), host_if: host_if.clone(), peer: None };
        let ok = ip(&["netns", "add", &name])
            && ip(&["link", "add", &host_if, "type", "veth", "peer", "name", &peer_if])
            && ip(&["link", "set", &peer_if, "netns", &name])
            && ip(&["addr", "add", "10.213.7.1/30", "dev", &host_if])
            && ip(&["link", "set", &host_if, "up"])
            && ip(&["netns", "exec", &name, "ip", "addr", "add", "10.213.7.2/30", "dev", &peer_if])
            && ip(&["netns", "exec", &name, "ip", "link", "set", &peer_if, "up"]);
        ok.then_some(ns)
    }
}

impl Drop for Netns {
    fn drop(&mut self) {
        if let Some(mut p) = self.peer.take() {
            let _ = p.kill();
            let _ = p.wait();
        }
        let _ = Command::new("ip").args(["link", "del", &self.host_if]).stderr(Stdio::null()).status();
        let _ = Command::new("ip").args(["netns", "del", &self.name]).status();
    }
}

/// A tap inside the namespace: greets each client, then stays silent.
const PEER: &str = r#"
import socket, time
s = socket.socket()
s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
s.bind(("10.213.7.2", 5997))
s.listen(4)
held = []
while True:
    c, _ = s.accept()
    c.sendall(b"HELLO vanishing-tap 16\n")
    held.append(c)
"#;

#[test]
fn a_tap_whose_peer_vanishes_is_declared_lost_by_the_keepalive_probes() {
    let root = Command::new("id").arg("-u").output().is_ok_and(|o| o.stdout == b"0\n");
    if !root || !ip(&["netns", "list"]) {
        eprintln!("skipped: needs root and iproute2 for a network namespace");
        return;
    }
    let mut ns = Netns::new(std::process::id() % 10_000).expect("a veth pair into a new network namespace");
    ns.peer =
        Some(Command::new("ip").args(["netns", "exec", &ns.name, "python3", "-c", PEER]).spawn().unwrap());
    let opts = LinkOptions {
        connect_timeout: Duration::from_secs(1),
        backoff_min: Duration::from_millis(50),
        backoff_max: Duration::from_millis(200),
        silence_timeout: None,
        probe_after: None,
    };
    let tap = TapClient::spawn_with("10.213.7.2:5997".to_string(), opts);
    let wait = |what: &str, limit: Duration, pred: &dyn Fn(&RigEvent) -> bool| {
        let deadline = Instant::now() + limit;
        while Instant::now() < deadline {
            if let Some(ev) = tap.recv_timeout(Duration::from_millis(20))
                && pred(&ev)
            {
                return ev;
            }
        }
        panic!("no {what} within {limit:?}");
    };
    // The peer's python may take a moment to listen: the client retries.
    wait("HELLO", Duration::from_secs(10), &|e| {
        matches!(e, RigEvent::Line { line: rig_link::actuator_wire::RigLine::Hello { .. }, .. })
    });
    assert!(tap.is_connected());
    // The peer vanishes: its packets (and our probes) go nowhere.
    assert!(ip(&["link", "set", &ns.host_if, "down"]));
    let cut = Instant::now();
    let ev = wait("Lost", Duration::from_secs(15), &|e| matches!(e, RigEvent::Lost { .. }));
    let after = cut.elapsed();
    let RigEvent::Lost { reason } = &ev else { unreachable!() };
    assert!(reason.contains("stopped answering TCP probes"), "the reason says why: {reason}");
    // Idle 2 s, then 3 probes 1 s apart: lost after ~5 s, not at once.
    assert!(after >= Duration::from_secs(2), "lost after {after:?}, before any probe: {ev:?}");
    assert!(after <= Duration::from_secs(9), "lost after {after:?}");
    eprintln!("vanished tap peer declared lost after {after:?}: {ev:?}");
}
