//! `twin live --replay ... --dashboard` in a real browser (Debian's
//! chromium, headless): the page lists the alarms the replay raised (the
//! same as its alarm lines), the three heat maps are drawn (pixels read
//! back from the canvases in the browser), the frame count in `#status`
//! grows; `/api/status` and `/api/alarms` over plain HTTP; a viewer whose
//! socket never reads does not hold the replay back.
//!
//! Without chromium the test is skipped, except when `CI` or
//! `TWIN_REQUIRE_BROWSER` is set (scripts/test.sh sets it): then it fails.

#![allow(clippy::unwrap_used)]

use plate_fdi::{Alarm, parse_alarm_lines};
use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::root;

fn chromium() -> Option<PathBuf> {
    let p = std::env::var_os("CHROMIUM").map(PathBuf::from).unwrap_or_else(|| "/usr/bin/chromium".into());
    p.exists().then_some(p)
}

/// The page's DOM after `budget_ms` of (virtual) time in headless chromium.
fn dump_dom(chrome: &Path, url: &str, budget_ms: u32, profile: &Path) -> String {
    let out = Command::new(chrome)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--window-size=1600,1000",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg(format!("--virtual-time-budget={budget_ms}"))
        .arg("--dump-dom")
        .arg(url)
        .stderr(Stdio::null())
        .output()
        .unwrap();
    assert!(out.status.success(), "chromium failed: {:?}", out.status);
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// One HTTP/1.1 GET; (status code, body).
fn get(addr: &str, path: &str) -> std::io::Result<(u16, String)> {
    let mut s = TcpStream::connect(addr)?;
    s.set_read_timeout(Some(Duration::from_secs(5)))?;
    write!(s, "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n")?;
    let mut buf = Vec::new();
    s.read_to_end(&mut buf)?;
    let text = String::from_utf8_lossy(&buf).into_owned();
    let code = text.split(' ').nth(1).and_then(|c| c.parse().ok()).unwrap_or(0);
    let body = text.split_once("\r\n\r\n").map(|(_, b)| b.to_string()).unwrap_or_default();
    Ok((code, body))
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// The text of `<... id="ID" ...>` up to its closing tag (no nesting of the same tag assumed).
fn element<'a>(dom: &'a str, id: &str, tag: &str) -> &'a str {
    let start = dom.find(&format!("id=\"{id}\"")).unwrap_or_else(|| panic!("no #{id} in the page"));
    let end = dom[start..].find(&format!("</{tag}>")).map_or(dom.len(), |e| start + e);
    &dom[start..end]
}

/// The page once its status line counts frames (a loaded machine may need
/// more than one budget): the frame count shown.
fn frames_shown(chrome: &Path, url: &str, dir: &Path, name: &str) -> u64 {
    let mut dom = String::new();
    for (attempt, budget_ms) in [2000, 4000, 8000, 16000].into_iter().enumerate() {
        dom = dump_dom(chrome, url, budget_ms, &dir.join(format!("{name}-{attempt}")));
        if element(&dom, "status", "div").contains("frames ") {
            break;
        }
    }
    frames_in_status(&dom)
}

/// Frames the server has counted, and whether the session ended (`/api/status`).
fn frames_counted(addr: &str) -> (u64, bool) {
    let (_, body) = get(addr, "/api/status").unwrap();
    let v: serde_json::Value = serde_json::from_str(&body).unwrap();
    (v["frames"].as_u64().unwrap_or(0), v["ended"] == true)
}

fn frames_in_status(dom: &str) -> u64 {
    let s = element(dom, "status", "div");
    let i = s.find("frames ").unwrap_or_else(|| panic!("no frame count in #status: {s}"));
    s[i + 7..].chars().take_while(char::is_ascii_digit).collect::<String>().parse().unwrap()
}

/// Whether canvas `id` has been drawn (the page sets `data-colours` on it).
fn drawn(dom: &str, id: &str) -> bool {
    let start = dom.find(&format!("id=\"{id}\"")).unwrap_or(0);
    let tag_start = dom[..start].rfind('<').unwrap_or(0);
    let tag_end = dom[start..].find('>').map_or(dom.len(), |e| start + e);
    dom[tag_start..tag_end].contains("data-colours=")
}

/// Budgets, ms, of the successive loads of an ended page: a loaded machine
/// may deliver the history, or draw the canvases, after chromium's
/// virtual-time budget.
const FINAL_BUDGETS_MS: [u32; 4] = [3000, 6000, 12000, 24000];

/// `data-colours` of canvas `id`: distinct colours the page read back from it.
fn canvas_colours(dom: &str, id: &str) -> u32 {
    let start = dom.find(&format!("id=\"{id}\"")).unwrap();
    let tag_start = dom[..start].rfind('<').unwrap();
    let tag = &dom[tag_start..tag_start + dom[tag_start..].find('>').unwrap()];
    let v = tag.split("data-colours=\"").nth(1).unwrap_or_else(|| panic!("#{id} never drawn: {tag}"));
    v[..v.find('"').unwrap()].parse().unwrap()
}

/// One browser test at a time: two headless chromiums at once on a loaded
/// 2-core machine missed their virtual-time budgets (no frame count yet).
static BROWSER: std::sync::Mutex<()> = std::sync::Mutex::new(());

struct Kill(Child);
impl Drop for Kill {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn the_page_shows_the_replay_alarms_maps_and_frames_in_chromium() {
    let _one = BROWSER.lock().unwrap_or_else(|e| e.into_inner());
    let Some(chrome) = chromium() else {
        let required = std::env::var_os("CI").is_some() || std::env::var_os("TWIN_REQUIRE_BROWSER").is_some();
        assert!(
            !required,
            "chromium is not installed (scripts/setup-browser.sh installs it): the browser test cannot run"
        );
        eprintln!("skipped: no chromium (set CHROMIUM or install Debian's chromium)");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let sc = dir.path().join("s.toml");
    std::fs::write(&sc, common::faulty_pi_scenario("dashboard-test")).unwrap();
    let rec = dir.path().join("s.h5");
    let twin = PathBuf::from(env!("CARGO_BIN_EXE_twin"));
    let ok =
        Command::new(&twin).current_dir(root()).args(["run", "-q"]).arg(&sc).arg("-o").arg(&rec).status();
    assert!(ok.unwrap().success());

    let addr = format!("127.0.0.1:{}", free_port());
    let alarms_path = dir.path().join("alarms.jsonl");
    let stderr_path = dir.path().join("stderr.txt");
    let started = Instant::now();
    let child = Command::new(&twin)
        .args(["live", "--grid", "12x12", "--speed", "20", "--dashboard-linger-s", "120", "--replay"])
        .arg(&rec)
        .arg("--alarms")
        .arg(&alarms_path)
        .args(["--dashboard", &addr])
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&stderr_path).unwrap())
        .spawn()
        .unwrap();
    let _guard = Kill(child);
    let stderr = || std::fs::read_to_string(&stderr_path).unwrap_or_default();
    while get(&addr, "/api/status").is_err() {
        assert!(started.elapsed() < Duration::from_secs(20), "the dashboard never answered: {}", stderr());
        std::thread::sleep(Duration::from_millis(50));
    }

    // A viewer that upgrades and then never reads a byte.
    let mut stalled = TcpStream::connect(&addr).unwrap();
    write!(
        stalled,
        "GET /ws HTTP/1.1\r\nHost: {addr}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n"
    )
    .unwrap();

    let url = format!("http://{addr}/");
    // The count grows while the replay runs (read through the API: browser
    // loads can take longer than the replay on a loaded machine), and the
    // page shows it.
    let (n1, ended) = frames_counted(&addr);
    std::thread::sleep(Duration::from_millis(500));
    let (n2, _) = frames_counted(&addr);
    assert!(ended || n2 > n1, "the frame count did not grow while the replay ran: {n1} then {n2}");
    assert!(frames_shown(&chrome, &url, dir.path(), "p1") > 0, "the page shows no frame");

    // Wait for the end of the replay (the page stays up after it).
    while !stderr().contains("the page stays up") {
        assert!(started.elapsed() < Duration::from_secs(90), "the replay did not end: {}", stderr());
        std::thread::sleep(Duration::from_millis(100));
    }
    // 240 s at 20x is 12 s: a stalled viewer must not have held it back.
    let wall = started.elapsed();
    assert!(wall < Duration::from_secs(30), "replay took {wall:?} with a stalled viewer: {}", stderr());

    let alarms: Vec<Alarm> = parse_alarm_lines(&std::fs::read_to_string(&alarms_path).unwrap()).unwrap();
    assert!(alarms.iter().any(|a| a.kind.as_str() == "peltier_open" && a.channel == 10), "{alarms:?}");
    assert!(alarms.iter().any(|a| a.kind.as_str() == "camera_dropout"), "{alarms:?}");

    let (code, body) = get(&addr, "/api/alarms").unwrap();
    assert_eq!(code, 200);
    let api_alarms: Vec<Alarm> = serde_json::from_str(&body).unwrap();
    assert_eq!(api_alarms, alarms, "/api/alarms differs from the alarm lines");
    let (code, body) = get(&addr, "/api/status").unwrap();
    assert_eq!(code, 200);
    let status: serde_json::Value = serde_json::from_str(&body).unwrap();
    let n_frames = plate_io::RecordingReader::open(&rec).unwrap().n_frames() as u64;
    assert_eq!(status["frames"], n_frames, "{status}");
    assert_eq!(status["mode"], "replay");
    assert_eq!(status["ended"], true);
    assert!(status["viewers"].as_u64().unwrap() >= 1, "the stalled viewer is still connected: {status}");
    assert_eq!(status["active_alarms"].as_array().unwrap().len(), 0, "every alarm cleared: {status}");

    // The session has ended: the page's final state. A loaded machine may
    // deliver the history after chromium's virtual-time budget: load again,
    // with a longer budget, before judging.
    let mut last = String::new();
    for (attempt, budget_ms) in FINAL_BUDGETS_MS.into_iter().enumerate() {
        last = dump_dom(&chrome, &url, budget_ms, &dir.path().join(format!("p3-{attempt}")));
        let listed = element(&last, "alarms", "ol").matches("<li").count();
        if listed == alarms.len()
            && frames_in_status(&last) == n_frames
            && ["camera", "twin", "residual"].into_iter().all(|id| drawn(&last, id))
        {
            break;
        }
    }
    let log = element(&last, "alarms", "ol");
    let entries: Vec<&str> = log.split("<li").skip(1).collect();
    assert_eq!(
        entries.len(),
        alarms.len(),
        "page lists {} alarms, the replay raised {}: {log}",
        entries.len(),
        alarms.len()
    );
    // Newest first, each with its time, event, kind and channel.
    for (entry, a) in entries.iter().zip(alarms.iter().rev()) {
        for part in [
            format!("t {:.1} s", a.t),
            format!("{:?}", a.event).to_lowercase(),
            a.kind.as_str().to_string(),
            format!("channel {}", a.channel),
        ] {
            assert!(entry.contains(&part), "alarm entry {entry:?} lacks {part:?} ({a:?})");
        }
    }
    assert_eq!(frames_in_status(&last), n_frames);
    for id in ["camera", "twin", "residual"] {
        let n = canvas_colours(&last, id);
        assert!(n > 20, "#{id} shows {n} colours: blank");
    }
    let _ = stalled.flush();
}

/// `twin emulate --internal-control --dashboard`: the emulated rig's own
/// view. Its page lists the rig's faults as they start and end (a
/// scheduled `peltier_open`, a `camera_ffc` seen in the frames' flags, and
/// a `peltier_degraded` injected over the actuator link during the run),
/// draws the camera, its noise-free truth and their difference, counts the
/// frames, and says it is the emulator's view (no detector).
#[test]
fn the_emulated_rigs_page_shows_its_truth_and_its_faults_in_chromium() {
    use std::io::BufRead;
    let _one = BROWSER.lock().unwrap_or_else(|e| e.into_inner());
    let Some(chrome) = chromium() else {
        let required = std::env::var_os("CI").is_some() || std::env::var_os("TWIN_REQUIRE_BROWSER").is_some();
        assert!(!required, "chromium is not installed (scripts/setup-browser.sh installs it)");
        eprintln!("skipped: no chromium (set CHROMIUM or install Debian's chromium)");
        return;
    };
    use plate_test_kit::{PI_AT_8K, fault_toml, small_plate_toml};
    let dir = tempfile::tempdir().unwrap();
    let sc = dir.path().join("s.toml");
    let faults = fault_toml("peltier_open", 10, 30.0, 60.0) + &fault_toml("camera_ffc", -1, 45.0, 46.0);
    std::fs::write(&sc, small_plate_toml("emulate-page", 12, 120.0, &format!("{PI_AT_8K}{faults}"))).unwrap();
    let addr = format!("127.0.0.1:{}", free_port());
    // 120 s at 10x: 12 s of wall time for the page to be read while the rig runs.
    let args = ["--speed", "10", "--internal-control", "--dashboard-linger-s", "120", "--dashboard", &addr];
    let emu = common::emulate(&sc, &args);
    let _guard = Kill(emu.child);
    let started = Instant::now();
    while get(&addr, "/api/status").is_err() {
        assert!(started.elapsed() < Duration::from_secs(20), "the emulator's page never answered");
        std::thread::sleep(Duration::from_millis(50));
    }
    // A fault injected over the link while the rig runs.
    let link = TcpStream::connect(&emu.actuator).unwrap();
    link.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let mut reader = std::io::BufReader::new(link.try_clone().unwrap());
    let mut hello = String::new();
    reader.read_line(&mut hello).unwrap();
    assert!(hello.starts_with("HELLO"), "{hello:?}");
    (&link).write_all(b"FAULT 1 peltier_degraded 3 0.5 10\n").unwrap();
    let mut reply = String::new();
    reader.read_line(&mut reply).unwrap();
    assert_eq!(reply.trim(), "OK 1");

    // The count grows while the rig runs: read twice through the API (two
    // browser dumps took longer than the whole run under a loaded CI).
    let (n1, ended) = frames_counted(&addr);
    std::thread::sleep(Duration::from_millis(500));
    let (n2, _) = frames_counted(&addr);
    assert!(ended || n2 > n1, "the frame count did not grow while the rig ran: {n1} then {n2}");
    let url = format!("http://{addr}/");
    assert!(frames_shown(&chrome, &url, dir.path(), "p1") > 0, "the page shows no frame");

    // 120 s at 10x: 12 s of wall time, then the page stays up.
    let status = loop {
        let (code, body) = get(&addr, "/api/status").unwrap();
        assert_eq!(code, 200);
        let status: serde_json::Value = serde_json::from_str(&body).unwrap();
        if status["ended"] == true {
            break status;
        }
        assert!(started.elapsed() < Duration::from_secs(60), "the emulation did not end: {status}");
        std::thread::sleep(Duration::from_millis(100));
    };
    assert_eq!(status["mode"], "emulate");
    assert_eq!(status["phase"], "emulating");
    assert_eq!(status["active_alarms"].as_array().unwrap().len(), 0, "every fault ended: {status}");
    let n_frames = status["frames"].as_u64().unwrap();
    // 8.7 Hz for 120 s; the FFC's frozen frames are frames too.
    assert!((1040..=1046).contains(&n_frames), "{n_frames} frames: {status}");

    let (code, body) = get(&addr, "/api/alarms").unwrap();
    assert_eq!(code, 200);
    let alarms: Vec<Alarm> = serde_json::from_str(&body).unwrap();
    let has = |kind: &str, ch: i32, event: &str| {
        alarms.iter().any(|a| {
            a.kind.as_str() == kind && a.channel == ch && format!("{:?}", a.event).to_lowercase() == event
        })
    };
    for (kind, ch) in [("peltier_open", 10), ("camera_ffc", -1), ("peltier_degraded", 3)] {
        assert!(
            has(kind, ch, "raise") && has(kind, ch, "clear"),
            "{kind}/{ch} not raised and cleared: {alarms:?}"
        );
    }
    let open = alarms.iter().find(|a| a.kind.as_str() == "peltier_open").unwrap();
    assert_eq!(open.t, 30.0, "a scheduled fault is shown at its own start: {open:?}");
    assert_eq!(alarms.len(), 6, "{alarms:?}");

    let mut last = String::new();
    for (attempt, budget_ms) in FINAL_BUDGETS_MS.into_iter().enumerate() {
        last = dump_dom(&chrome, &url, budget_ms, &dir.path().join(format!("p3-{attempt}")));
        if element(&last, "alarms", "ol").matches("<li").count() == alarms.len()
            && frames_in_status(&last) == n_frames
            && ["camera", "twin", "residual"].into_iter().all(|id| drawn(&last, id))
        {
            break;
        }
    }
    let log = element(&last, "alarms", "ol");
    let entries: Vec<&str> = log.split("<li").skip(1).collect();
    assert_eq!(entries.len(), alarms.len(), "{log}");
    for (entry, a) in entries.iter().zip(alarms.iter().rev()) {
        for part in [a.kind.as_str().to_string(), format!("channel {}", a.channel)] {
            assert!(entry.contains(&part), "entry {entry:?} lacks {part:?}");
        }
    }
    assert_eq!(frames_in_status(&last), n_frames);
    assert!(last.contains("truth (noise-free)"), "the twin's canvas is not labelled as the truth");
    for id in ["camera", "twin", "residual"] {
        let n = canvas_colours(&last, id);
        assert!(n > 20, "#{id} shows {n} colours: blank");
    }
}
