#!/usr/bin/env python3
"""Soak of the live runner: a long simulated session at high speed with
random faults, link cuts and camera stalls, checking the invariants of the
README's "Reliability of the live runner".

    twin emulate SCENARIO --speed S   (the rig: truth, faults, watchdog)
        camera :A  <- proxy (cuts, stalls) <- twin live --camera
        actuators :B <- proxy (cuts)       <- twin live --actuators (active mode, the paper's PI)

Invariants checked at the end, each printed with its figure:
- `twin live` ends by itself, exit 0, no panic: `--until-rig-gone 10` ends it
  10 wall seconds after the emulator (the rig's session) is gone, whatever
  the camera clock reached (frames lost to cuts and stalls put it behind);
- the session recording opens (`twin info`) and its exit STOP is recorded:
  `/twin/exit_stop` has its row, and either the rig confirmed (`confirmed`
  1, the last /actuators row all zeros) or it could not be reached
  (`confirmed` 0, `watchdog_zeroed_by_s` = `last_line_s` + 2 s: the rig's
  watchdog zeroed the modules; /actuators keeps what the rig reported);
- memory bounded: RSS of `twin live` sampled every second; its growth over
  the second half of the session is reported;
- no frame lost without being counted: the frame ids missing from the
  recording equal the runner's own counts (dropped + superseded).

The alarms are also scored against the emulator's labels (`twin score
--session`), and each false alarm is put with the link event (a cut, a
stall) that came before it: reported, not an invariant.

Needs numpy and h5py in the Python that runs it (`bash
scripts/python-venv.sh && .venv/bin/pip install h5py`, then
`.venv/bin/python validation/soak/soak.py ...`).

Usage: python3 validation/soak/soak.py [--hours 24] [--speed 40] [--seed 1]
       [--twin target/release/twin] [--out results]
Writes validation/soak/<out>.json and <out>.md.
"""
import argparse, asyncio, json, os, random, re, subprocess, sys, tempfile, time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent


def scenario(hours, rng):
    """The paper's closed loop with setpoint changes, FFCs and random faults."""
    dur = hours * 3600.0
    pi = (ROOT / "validation/paper/paper-pi.toml").read_text()
    pi = re.sub(r"setpoints = .*\n", "", pi)
    sp = ", ".join(f"{{ t_s = {t:.0f}, offset_k = {rng.choice([8.0, 10.0, 13.0])} }}"
                   for t in [10.0] + [k * 1800.0 for k in range(1, int(hours * 2))])
    faults = []
    kinds = ["peltier_degraded", "peltier_open", "peltier_stuck", "camera_bias", "disturbance"]
    t = 900.0
    while t < dur - 900.0:
        kind = rng.choice(kinds)
        ch = -1 if kind == "camera_bias" else rng.randrange(16)
        mag = {"peltier_degraded": 0.5, "peltier_open": "nan", "peltier_stuck": 2000.0,
               "camera_bias": 0.8, "disturbance": 20.0}[kind]
        length = rng.uniform(120.0, 600.0)
        faults.append(f'[[faults]]\nkind = "{kind}"\nchannel = {ch}\nt_start_s = {t:.1f}\n'
                      f"t_end_s = {t + length:.1f}\nmagnitude = {mag}\n")
        t += length + rng.uniform(600.0, 2400.0)
    # Crank-Nicolson: a disturbance changes the operator, which the reduced method refuses.
    return (f'name = "soak"\n[grid]\nnx = 24\nny = 24\n[solver]\nmethod = "crank_nicolson"\ndt_s = 0.5\n'
            f"[camera]\nnoise_std_k = 0.05\nffc_interval_s = 180.0\nffc_offset_step_std_k = 0.3\n"
            f"[run]\nduration_s = {dur}\nseed = {rng.randrange(1 << 30)}\n"
            f"{pi}\nsetpoints = [{sp}]\n"
            + "\n".join(faults)), len(faults)


class Proxy:
    """A TCP relay that cuts its connections and stalls its upstream at random."""

    def __init__(self, name, upstream, rng, cut_every_s, stall_every_s):
        self.name, self.upstream, self.rng = name, upstream, rng
        self.cut_every_s, self.stall_every_s = cut_every_s, stall_every_s
        self.cuts = self.stalls = self.connections = 0
        self.live = set()
        self.stalled_until = 0.0
        # (wall time, "cut" | "stall", stall length s): for telling the
        # alarms they cause (a camera dropout is real) from false ones.
        self.events = []

    async def handle(self, cr, cw):
        self.connections += 1
        try:
            ur, uw = await asyncio.open_connection(*self.upstream)
        except OSError:
            cw.close()
            return
        pair = (cw, uw)
        self.live.add(pair)

        async def pipe(r, w, stall):
            try:
                while True:
                    if stall:
                        while time.monotonic() < self.stalled_until:
                            await asyncio.sleep(0.02)
                    data = await r.read(65536)
                    if not data:
                        break
                    w.write(data)
                    await w.drain()
            except (OSError, asyncio.CancelledError):
                pass
            finally:
                for x in pair:
                    x.close()

        await asyncio.gather(pipe(ur, cw, True), pipe(cr, uw, False))
        self.live.discard(pair)

    async def chaos(self, stop):
        while not stop.is_set():
            await asyncio.sleep(self.rng.expovariate(1.0 / min(self.cut_every_s, self.stall_every_s)))
            if self.rng.random() < self.cut_every_s / (self.cut_every_s + self.stall_every_s):
                # A stall (the camera host paused, Wi-Fi): 0.3..2.5 s, then a burst.
                self.stalls += 1
                length = self.rng.uniform(0.3, 2.5)
                self.stalled_until = time.monotonic() + length
                self.events.append((time.monotonic(), "stall", length))
            elif self.live:
                self.cuts += 1
                self.events.append((time.monotonic(), "cut", 0.0))
                for pair in list(self.live):
                    for x in pair:
                        x.close()


def free_port():
    import socket
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


def rss_kib(pid):
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None


async def soak(a):
    try:
        import h5py, numpy  # noqa: F401 (read at the end: fail before the hours, not after)
    except ImportError as e:
        sys.exit(f"soak.py needs numpy and h5py ({e}): bash scripts/python-venv.sh && .venv/bin/pip install h5py, "
                 "then run it with .venv/bin/python")
    rng = random.Random(a.seed)
    work = Path(tempfile.mkdtemp(prefix="soak-"))
    sc_text, n_faults = scenario(a.hours, rng)
    sc = work / "soak.toml"
    sc.write_text(sc_text)
    ports = {k: free_port() for k in ["cam", "act", "tap", "pcam", "pact"]}
    emu = subprocess.Popen([a.twin, "emulate", sc, "--speed", str(a.speed),
                            "--camera-listen", f"127.0.0.1:{ports['cam']}",
                            "--actuator-listen", f"127.0.0.1:{ports['act']}",
                            "--tap-listen", f"127.0.0.1:{ports['tap']}",
                            # The truth (labels, frame ids) the session's alarms are scored against.
                            "--record", work / "truth.h5"],
                           stdout=subprocess.DEVNULL, stderr=open(work / "emulate.log", "w"))
    await asyncio.sleep(1.0)
    if emu.poll() is not None:
        sys.exit(f"twin emulate ended at once ({emu.returncode}):\n{(work / 'emulate.log').read_text()}")
    # Cuts and stalls at wall-clock rates: about one cut per simulated 20 min
    # on each link and one camera stall per simulated 10 min.
    cam = Proxy("camera", ("127.0.0.1", ports["cam"]), rng, 1200.0 / a.speed, 600.0 / a.speed)
    act = Proxy("actuators", ("127.0.0.1", ports["act"]), rng, 1200.0 / a.speed, 1e9)
    servers = [await asyncio.start_server(p.handle, "127.0.0.1", ports[k])
               for p, k in [(cam, "pcam"), (act, "pact")]]
    stop = asyncio.Event()
    chaos = [asyncio.create_task(p.chaos(stop)) for p in (cam, act)]
    rec, alarms = work / "session.h5", work / "alarms.jsonl"
    t0 = time.monotonic()
    live = await asyncio.create_subprocess_exec(
        a.twin, "live", "--camera", f"127.0.0.1:{ports['pcam']}", "--actuators", f"127.0.0.1:{ports['pact']}",
        "--scenario", sc, "--record", rec, "--alarms", alarms, "--status-every", "5",
        # The session ends when the rig is gone (no frame, no line for 10 wall
        # seconds): the camera clock is not assumed to keep up with the emulator's.
        "--until-rig-gone", "10", "--camera-timeout-s", "30",
        stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.PIPE)
    rss = []
    stderr_lines = []

    async def read_err():
        async for line in live.stderr:
            stderr_lines.append(line.decode(errors="replace").rstrip())

    reader = asyncio.create_task(read_err())
    emu_done_at = None
    interrupted = False
    while live.returncode is None:
        try:
            await asyncio.wait_for(live.wait(), timeout=1.0)
        except asyncio.TimeoutError:
            r = rss_kib(live.pid)
            if r:
                rss.append((time.monotonic() - t0, r))
            if emu_done_at is None and emu.poll() is not None:
                emu_done_at = time.monotonic()
            # The rig is gone and the session did not end by itself (it should
            # 10 s after): the operator's Ctrl-C, and the check fails.
            if emu_done_at and time.monotonic() - emu_done_at > 60.0 and not interrupted:
                interrupted = True
                live.send_signal(2)
    await reader
    stop.set()
    for c in chaos:
        c.cancel()
    for s in servers:
        s.close()
    emu.terminate()
    emu.wait()
    wall_s = time.monotonic() - t0
    info = subprocess.run([a.twin, "info", rec], capture_output=True, text=True)
    checks = {"exit_code": live.returncode, "interrupted": interrupted,
              "panicked": any("panicked" in l for l in stderr_lines),
              "recording_opens": info.returncode == 0}
    import h5py
    with h5py.File(rec, "r") as f:
        ids = f["camera/frame_id"][:]
        cmds = f["actuators/command"][:]
        frames = len(ids)
        gaps = int(sum(max(0, int(b) - int(a) - 1) for a, b in zip(ids[:-1], ids[1:])))
        checks["last_actuators_row_zero"] = bool(len(cmds) and not cmds[-1].any())
        t_last_frame = float(f["camera/time"][-1]) if frames else None
        es = f.get("twin/exit_stop")
        if es is not None and len(es["time"]) == 1:
            e = {k: float(es[k][0].item()) for k in ["time", "confirmed", "stops_sent", "last_line_s",
                                                        "watchdog_zeroed_by_s"]}
            checks["exit_stop"] = e
            if e["confirmed"] == 1.0:
                checks["exit_stop_recorded"] = checks["last_actuators_row_zero"]
            else:
                checks["exit_stop_recorded"] = abs(e["watchdog_zeroed_by_s"] - e["last_line_s"] - 2.0) < 1e-9
        else:
            checks["exit_stop"] = None
            checks["exit_stop_recorded"] = False
    checks["ended_by_rig_gone"] = any("the rig is gone" in l for l in stderr_lines)
    last = next((l for l in reversed(stderr_lines) if " frames " in l and "dropped" in l), "")
    m = re.search(r"frames (\d+).*dropped (\d+)\s+superseded (\d+)\s+reconnects (\d+)", last)
    counters = dict(zip(["frames", "dropped", "superseded", "reconnects"], map(int, m.groups()))) if m else {}
    half = [r for t, r in rss if t >= wall_s / 2]
    score = score_alarms(a.twin, alarms, work / "truth.h5", rec, work / "score.json")
    if "summary" in score:
        score["false_by_cause"] = false_alarms_by_cause(score["summary"], work / "truth.h5", rec, t0, a.speed,
                                                        {"camera": cam.events, "actuators": act.events})
    out = {"setup": {"hours": a.hours, "speed": a.speed, "seed": a.seed, "faults": n_faults},
           "wall_s": round(wall_s, 1), "checks": checks,
           "frames_recorded": frames, "frame_id_gaps": gaps, "counters": counters,
           "session_end_camera_s": t_last_frame, "emulated_s": a.hours * 3600.0,
           "camera_cuts": cam.cuts, "camera_stalls": cam.stalls, "actuator_cuts": act.cuts,
           "rss_max_mib": round(max(r for _, r in rss) / 1024, 1) if rss else None,
           "rss_growth_second_half_mib": round((half[-1] - half[0]) / 1024, 1) if len(half) > 1 else None,
           "score": score, "last_status": last, "stderr_tail": stderr_lines[-15:]}
    ok = (checks["exit_code"] == 0 and not interrupted and not checks["panicked"] and checks["recording_opens"]
          and checks["ended_by_rig_gone"] and checks["exit_stop_recorded"]
          and counters.get("dropped", -1) + counters.get("superseded", -1) == gaps)
    out["ok"] = ok
    (HERE / f"{a.out}.json").write_text(json.dumps(out, indent=1) + "\n")
    md = [f"# Soak ({a.out})", "",
          f"`python3 validation/soak/soak.py --hours {a.hours} --speed {a.speed} --seed {a.seed} --out {a.out}`", "",
          f"{a.hours} simulated hours in {wall_s / 60:.1f} min of wall time (emulator at speed {a.speed}), "
          f"the paper's PI driving the emulated rig through two relays, {n_faults} faults.", "",
          "| figure | value |", "|---|---|",
          f"| exit code, ended by itself, panics | {checks['exit_code']}, {'no (Ctrl-C)' if interrupted else 'yes'}, "
          f"{'yes' if checks['panicked'] else 'none'} |",
          f"| ended by `--until-rig-gone`, session camera clock at the end / emulated | {checks['ended_by_rig_gone']}, "
          f"{t_last_frame} s / {a.hours * 3600.0:.0f} s |",
          f"| recording opens, last /actuators row zero | {checks['recording_opens']}, {checks['last_actuators_row_zero']} |",
          f"| exit STOP recorded (/twin/exit_stop), its row | {checks['exit_stop_recorded']}, {checks['exit_stop']} |",
          f"| camera cuts, camera stalls, actuator cuts | {cam.cuts}, {cam.stalls}, {act.cuts} |",
          f"| reconnects counted by the runner | {counters.get('reconnects')} |",
          f"| frames recorded, frame-id gaps, counted dropped, superseded | {frames}, {gaps}, {counters.get('dropped')}, {counters.get('superseded')} |",
          f"| RSS max, growth over the second half | {out['rss_max_mib']} MiB, {out['rss_growth_second_half_mib']} MiB |",
          "", f"All invariants hold: {'yes' if ok else 'NO'}.", "",
          *score_lines(score)]
    (HERE / f"{a.out}.md").write_text("\n".join(md))
    print("\n".join(md))
    if not a.keep:
        import shutil
        shutil.rmtree(work)
    return 0 if ok else 1


def score_alarms(twin, alarms, truth, session, json_path):
    """The session's alarms against the emulator's labels (`twin score
    --session`: each alarm moved onto the emulator's clock through the
    session's last frame before it, found by frame_id, since the session's
    clock re-bases at cuts). Not an invariant: reported beside them."""
    if not (Path(alarms).exists() and Path(truth).exists()):
        return {"error": "no alarms file or no truth recording"}
    r = subprocess.run([twin, "score", alarms, truth, "--session", session, "--json", json_path],
                       capture_output=True, text=True)
    if r.returncode != 0:
        return {"error": r.stderr.strip()[-500:]}
    report = json.loads(Path(json_path).read_text())
    kinds = {}
    for line in Path(alarms).read_text().splitlines():
        x = json.loads(line)
        if x.get("event") == "raise":
            kinds[x["kind"]] = kinds.get(x["kind"], 0) + 1
    return {"summary": report["summary"], "raises_by_kind": kinds, "moved": r.stdout.splitlines()[0]}


def false_alarms_by_cause(summary, truth, session, t0, speed, events):
    """Each false alarm (on the truth's clock) put with the link event that
    came at most 120 s before it (or during it): a proxy's cut or stall
    of the camera, a cut of the actuator link (the rig's watchdog then
    zeroes the modules: real, but not labelled). The events' wall times are
    moved onto the session's clock through its frames' receive times (the
    runner's clock starts within a few wall ms of t0) and onto the truth's
    through frame_id, as `twin score --session` moves the alarms."""
    import h5py
    import numpy as np
    after_s = 120.0
    with h5py.File(session, "r") as f:
        recv, t_twin = f["twin/receive_time_s"][:].ravel(), f["twin/time"][:]
        s_ids, s_t = f["camera/frame_id"][:], f["camera/time"][:]
    with h5py.File(truth, "r") as f:
        truth_t = dict(zip(f["camera/frame_id"][:].tolist(), f["camera/time"][:].tolist()))
    shift = [(t, truth_t[i] - t) for i, t in zip(s_ids.tolist(), s_t.tolist()) if i in truth_t]
    shift_t = np.array([x[0] for x in shift])
    shift_d = np.array([x[1] for x in shift])

    def on_truth(wall):
        ts = float(np.interp(wall - t0, recv, t_twin))
        k = max(0, int(np.searchsorted(shift_t, ts, side="right")) - 1)
        return ts + float(shift_d[k])

    spans = [(link, kind, on_truth(w), on_truth(w) + length * speed)
             for link, evs in events.items() for w, kind, length in evs]
    out = {}
    for t, (kind, ch) in zip(summary["false_alarm_times"], summary["false_alarm_kinds"]):
        cause = next((f"after a {link} {ev}" for link, ev, a, b in sorted(spans, key=lambda x: -x[2])
                      if a - 5.0 <= t <= b + after_s), "unexplained")
        out.setdefault(cause, {}).setdefault(kind, []).append(round(t, 1))
    return {"window_s": after_s, "causes": out}


def fmt_s(v):
    return "-" if v is None else f"{v:.1f} s"


def fmt_rate(v):
    return "-" if v is None else f"{v:.2f}"


def score_lines(score):
    if "summary" not in score:
        return [f"Alarms not scored: {score.get('error')}", ""]
    m = score["summary"]
    kinds = ", ".join(f"{k} {n}" for k, n in sorted(score["raises_by_kind"].items()))
    return ["Alarms against the emulator's labels (`twin score ALARMS TRUTH --session SESSION`; "
            "not an invariant):", "",
            "| figure | value |", "|---|---|",
            f"| faults, detected, isolated | {m['faults']}, {m['detected']}, {m['isolated']} |",
            f"| delay median, max | {fmt_s(m['median_delay_s'])}, {fmt_s(m['max_delay_s'])} |",
            f"| false alarms, per hour, during an FFC | {m['false_alarms']}, {fmt_rate(m['false_alarms_per_hour'])}, "
            f"{m['false_alarms_during_ffc']} |",
            f"| raises by kind | {kinds} |",
            f"| clock | {score['moved']} |", ""] + cause_lines(score.get("false_by_cause"))


def cause_lines(by_cause):
    if not by_cause:
        return []
    rows = [f"False alarms by what came before them (a link event at most {by_cause['window_s']:.0f} s before "
            "the raise, or during it; on the emulator's clock):", "", "| cause | raises by kind |", "|---|---|"]
    for cause, kinds in sorted(by_cause["causes"].items()):
        rows.append(f"| {cause} | " + ", ".join(f"{k} {len(v)}" for k, v in sorted(kinds.items())) + " |")
    return rows + [""]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--hours", type=float, default=24.0)
    ap.add_argument("--speed", type=float, default=40.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--twin", default=str(ROOT / "target/release/twin"))
    ap.add_argument("--out", default="results")
    ap.add_argument("--keep", action="store_true")
    sys.exit(asyncio.run(soak(ap.parse_args())))


if __name__ == "__main__":
    main()
