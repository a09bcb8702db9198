#!/usr/bin/env python3
"""Shadow-mode study: the issue's numbers, measured end to end through the CLI.

1. A "true" rig with parameters drawn away from the defaults (seeded).
2. A fault-free 20-minute PRBS recording of it -> `twin calibrate` -> fitted.toml.
3. N fault recordings (PI at ambient + 5..12 K, FFC every 180 s, 0.05 K noise,
   3 faults each cycling through every kind, random channels, magnitudes no
   smaller than the issue's: gain down to 50 % or less, bias >= 1 K), each
   replayed with `twin live --replay --params fitted.toml` and scored with
   `twin score`.
4. H fault-free hours (setpoint changes, FFC every ~180 s) replayed the same
   way: false alarms.

Usage: python3 validation/shadow/study.py [--datasets 20] [--hours 10] [--twin target/release/twin]
       [--truth-grid 32] [--truth-method crank_nicolson] [--truth-dt 0.25]
       [--ffc-step-std 0] [--name results]
Writes validation/shadow/<name>.md and <name>.json; recordings go to a
scratch directory (deleted unless --keep).

The truth's grid and time scheme are options so that the truth can share
neither with the detector's 24 x 24 shadow model (issue 10: a grid at least
3x finer, another scheme, e.g. `--truth-grid 72 --truth-method bdf2
--truth-dt 0.05`), and the camera's FFC offset steps can be drawn as a
Lepton's are (`--ffc-step-std 0.4`: steps up to about +-0.8 K).
"""
import argparse, json, math, os, random, shutil, subprocess, sys, tempfile, time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
KINDS = ["peltier_degraded", "peltier_open", "peltier_stuck", "peltier_reversed",
         "supply_interruption", "camera_bias", "camera_dropout", "disturbance"]


def run(cmd, **kw):
    t = time.time()
    p = subprocess.run(cmd, capture_output=True, text=True, **kw)
    if p.returncode != 0:
        sys.exit(f"failed ({p.returncode}): {' '.join(map(str, cmd))}\n{p.stderr}")
    return p.stdout, time.time() - t


def rig_toml(rng):
    gains = [round(rng.uniform(0.7, 1.3), 3) for _ in range(16)]
    gp = [round(rng.uniform(150, 300), 1) for _ in range(16)]
    return (f"[material]\nconductivity_w_per_m_k = {rng.uniform(140, 190):.1f}\n\n"
            f"[losses]\nloss_w_per_m2_k = {rng.uniform(8, 15):.2f}\nambient_c = 25.0\n\n"
            f"[patches]\ngain_w = {gains}\nsink_conductance_w_per_m2_k = {gp}\n\n")


def common(a):
    """The truth's grid, time scheme and camera (every recording's)."""
    return (f"[grid]\nnx = {a.truth_grid}\nny = {a.truth_grid}\n\n"
            f'[solver]\nmethod = "{a.truth_method}"\ndt_s = {a.truth_dt}\n\n'
            f"[camera]\nnoise_std_k = 0.05\nffc_interval_s = 180.0\n"
            f"ffc_offset_step_std_k = {a.ffc_step_std}\n")


def calibration_scenario(rig, a):
    return (f'name = "shadow-cal"\n{rig}{common(a)}\n[run]\nduration_s = 1200.0\n\n'
            '[[inputs]]\nkind = "prbs"\namplitude_counts = 3000.0\nbit_period_s = 2.0\nseed = 11\n')


def fault(kind, rng, t0, dur):
    ch = rng.randrange(16)
    mag = {"peltier_degraded": round(rng.uniform(0.1, 0.5), 2),
           "peltier_stuck": rng.choice([-1, 1]) * rng.randrange(2000, 4001, 250),
           "camera_bias": round(rng.choice([-1, 1]) * rng.uniform(1.0, 2.0), 2),
           "disturbance": round(rng.uniform(40, 100), 0)}.get(kind)
    if kind in ("supply_interruption", "camera_bias", "camera_dropout"):
        ch = -1
    if kind == "camera_dropout":
        dur = rng.uniform(10, 30)
    s = f'[[faults]]\nkind = "{kind}"\nchannel = {ch}\nt_start_s = {t0:.1f}\nt_end_s = {t0 + dur:.1f}\n'
    if mag is not None:
        s += f"magnitude = {mag}\n"
    return s


def fault_scenario(rig, rng, i, a):
    offset = round(rng.uniform(5, 12), 1)
    body = (f'name = "shadow-faults-{i}"\n{rig}{common(a)}\n[run]\nduration_s = 1500.0\nseed = {1000 + i}\n\n'
            f"[controller]\nsetpoints = [{{ t_s = 0.0, offset_k = {offset} }}]\n\n")
    t = 300.0
    for j in range(3):
        kind = KINDS[(3 * i + j) % len(KINDS)]
        dur = rng.uniform(60, 200)
        body += fault(kind, rng, t + rng.uniform(0, 60), dur) + "\n"
        t += 400.0
    return body


def clean_scenario(rig, rng, h, a):
    sp = ", ".join(f"{{ t_s = {t:.0f}, offset_k = {rng.uniform(3, 12):.1f} }}" for t in range(0, 3600, 900))
    return (f'name = "shadow-clean-{h}"\n{rig}{common(a)}\n[run]\nduration_s = 3600.0\nseed = {5000 + h}\n\n'
            f"[controller]\nsetpoints = [{sp}]\n")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--datasets", type=int, default=20)
    ap.add_argument("--hours", type=int, default=10)
    ap.add_argument("--twin", default=str(ROOT / "target/release/twin"))
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--keep", action="store_true")
    ap.add_argument("--out", default=str(HERE), help="the directory results go to")
    ap.add_argument("--name", default="results", help="file name of the results (.md, .json)")
    ap.add_argument("--truth-grid", type=int, default=32)
    ap.add_argument("--truth-method", default="crank_nicolson")
    ap.add_argument("--truth-dt", type=float, default=0.25, help="the truth's time step, s")
    ap.add_argument("--ffc-step-std", type=float, default=0.0,
                    help="std of the camera's offset step at each FFC, K")
    a = ap.parse_args()
    rng = random.Random(a.seed)
    twin = a.twin
    work = Path(tempfile.mkdtemp(prefix="shadow-study-"))
    print(f"scratch: {work}", file=sys.stderr)
    rig = rig_toml(rng)
    (work / "truth-rig.toml").write_text(rig)

    # 2. calibration on a separate fault-free recording
    (work / "cal.toml").write_text(calibration_scenario(rig, a))
    run([twin, "run", work / "cal.toml", "-o", work / "cal.h5", "--quiet"])
    out, cal_s = run([twin, "calibrate", work / "cal.h5", "-o", work / "fitted.toml", "--report", work / "cal.json"])
    cal = json.loads((work / "cal.json").read_text())

    # 3. fault datasets
    rows, replay_s, fa_in_faults = [], [], []
    for i in range(a.datasets):
        sc = work / f"faults-{i}.toml"
        sc.write_text(fault_scenario(rig, rng, i, a))
        rec = work / f"faults-{i}.h5"
        run([twin, "run", sc, "-o", rec, "--quiet"])
        alarms = work / f"alarms-{i}.jsonl"
        _, dt = run([twin, "live", "--replay", rec, "--speed", "max", "--params", work / "fitted.toml",
                     "--alarms", alarms])
        replay_s.append(dt)
        js = work / f"score-{i}.json"
        run([twin, "score", alarms, rec, "--json", js])
        rep = json.loads(js.read_text())
        for f in rep["faults"]:
            f["dataset"] = i
            rows.append(f)
        rows_fa = rep["summary"]["false_alarms"]
        fa_times = set(rep["summary"]["false_alarm_times"])
        for l in alarms.read_text().splitlines():
            if l.strip():
                x = json.loads(l)
                if x["event"] == "raise" and x["t"] in fa_times:
                    fa_in_faults.append(f"dataset {i}: t={x['t']:.1f} {x['kind']} ch {x['channel']}: {x['message']}")
        print(f"dataset {i}: {rep['summary']['detected']}/{rep['summary']['faults']} detected, "
              f"{rep['summary']['isolated']} isolated, {rows_fa} false", file=sys.stderr)
        if not a.keep:
            rec.unlink()
        rows[-1]["false_alarms_in_dataset"] = rows_fa

    # 4. fault-free hours
    false_alarms, fa_msgs = 0, []
    for h in range(a.hours):
        sc = work / f"clean-{h}.toml"
        sc.write_text(clean_scenario(rig, rng, h, a))
        rec = work / f"clean-{h}.h5"
        run([twin, "run", sc, "-o", rec, "--quiet"])
        alarms = work / f"clean-alarms-{h}.jsonl"
        _, dt = run([twin, "live", "--replay", rec, "--speed", "max", "--params", work / "fitted.toml",
                     "--alarms", alarms])
        replay_s.append(dt)
        raises = [json.loads(l) for l in alarms.read_text().splitlines() if l.strip()]
        raises = [r for r in raises if r["event"] == "raise"]
        false_alarms += len(raises)
        fa_msgs += [f"hour {h}: t={r['t']:.1f} {r['kind']} ch {r['channel']}: {r['message']}" for r in raises]
        print(f"clean hour {h}: {len(raises)} raises", file=sys.stderr)
        if not a.keep:
            rec.unlink()

    det = [r for r in rows if r["detected"]]
    delays = sorted(r["delay_s"] for r in det)
    med = delays[len(delays) // 2] if len(delays) % 2 else 0.5 * (delays[len(delays) // 2 - 1] + delays[len(delays) // 2])
    fa_in_fault_sets = sum(r.get("false_alarms_in_dataset", 0) for r in rows)
    summary = {
        "faults": len(rows), "detected": len(det), "isolated": sum(r["isolated"] for r in rows),
        "isolated_fraction": sum(r["isolated"] for r in rows) / len(rows),
        "median_delay_s": med, "max_delay_s": max(delays),
        "false_alarms_in_fault_datasets": fa_in_fault_sets,
        "fault_free_hours": a.hours, "false_alarms_fault_free": false_alarms,
        "calibration_wall_s": cal_s, "replay_wall_s_max": max(replay_s),
        "calibrated": {k: cal["parameters"][k]["value"] if isinstance(cal["parameters"][k], dict) else None
                       for k in ("conductivity_w_per_m_k", "loss_w_per_m2_k")},
    }
    (Path(a.out) / f"{a.name}.json").write_text(json.dumps({"summary": summary, "faults": rows,
                                                    "false_alarms": fa_msgs,
                                                    "false_alarms_in_fault_datasets": fa_in_faults}, indent=1))
    by_kind = {}
    for r in rows:
        k = by_kind.setdefault(r["kind"], [0, 0, 0])
        k[0] += 1; k[1] += r["detected"]; k[2] += r["isolated"]
    lines = ["# Shadow-mode study: results", "",
             f"Command: `python3 validation/shadow/study.py --datasets {a.datasets} --hours {a.hours}"
             f" --truth-grid {a.truth_grid} --truth-method {a.truth_method} --truth-dt {a.truth_dt}"
             f" --ffc-step-std {a.ffc_step_std} --name {a.name}` (seed {a.seed}).", "",
             f"Truth: {a.truth_grid} x {a.truth_grid} cells, {a.truth_method} at dt {a.truth_dt} s; FFC offset steps of std "
             f"{a.ffc_step_std} K; the detector's shadow model: 24 x 24, reduced.", "",
             "| measure | value | target |", "|---|---|---|",
             f"| faults detected | {len(det)} / {len(rows)} | all |",
             f"| kind and channel right | {summary['isolated']} / {len(rows)} ({100 * summary['isolated_fraction']:.0f} %) | >= 90 % |",
             f"| median detection delay | {med:.1f} s | < 20 s |",
             f"| worst detection delay | {max(delays):.1f} s | < 60 s |",
             f"| false alarms, {a.hours} fault-free hours (FFC every 180 s, setpoint changes) | {false_alarms} | <= 1 |",
             f"| false alarms inside the fault datasets | {fa_in_fault_sets} | |",
             f"| slowest replay at --speed max | {max(replay_s):.1f} s (for a 1-hour recording or less) | < 10 s per hour |",
             f"| calibration of the fault-free recording | {cal_s:.1f} s | |", "",
             "| kind | faults | detected | isolated |", "|---|---|---|---|"]
    lines += [f"| {k} | {v[0]} | {v[1]} | {v[2]} |" for k, v in sorted(by_kind.items())]
    lines += ["", "Faults not isolated:", ""]
    lines += [f"- dataset {r['dataset']}: {r['kind']} ch {r['channel']} mag {r['magnitude']} -> "
              f"{r['matched_kind']} ch {r['matched_channel']} (delay {r['delay_s']})" for r in rows if not r["isolated"]] or ["- none"]
    lines += ["", "False alarms in the fault datasets:", ""] + ([f"- {m}" for m in fa_in_faults] or ["- none"])
    lines += ["", "False alarms in the fault-free hours:", ""] + ([f"- {m}" for m in fa_msgs] or ["- none"])
    (Path(a.out) / f"{a.name}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    if not a.keep:
        shutil.rmtree(work)


if __name__ == "__main__":
    main()
