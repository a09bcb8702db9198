#!/usr/bin/env python3
"""Calibration study: issue 3's acceptance figures, measured end to end through the CLI.

For each of N datasets (seeded):
1. A "true" rig with parameters drawn away from the defaults: k in 120..200
   W/(m K), gains 0.5..1.5 W, g_p 100..400 W/(m^2 K), h 5..20 W/(m^2 K).
2. `twin run`: a 20-minute recording of it at 8.7 Hz on an 80 x 80 grid
   (finer than the fit's 40 x 40), 0.05 K camera noise, FFC every 180 s,
   4 ms frame jitter, its own seed, driven by a PRBS on every channel
   (--excitation: `heat` = 0..4000 counts, the plate's mean rises above
   ambient; `zero` = +/-4000 counts, zero mean).
3. `twin calibrate` on 0..900 s, validated on 900..1200 s (--pixels points|all).
4. `twin calibrate --fit ""` with the true parameters as --init: what the truth
   scores on the same data with the same predictor (the FIT % ceiling).

Reports per parameter family the worst relative error and how often the 95 %
intervals cover the truth, FIT % against the ceiling in and out of the fit
window, and the wall time per calibration.

With --dynamic the truth also has a lumped heat sink and unequal cooling gains,
and the fit also fits `gain_cooling,sink_dynamics` (the issue's last acceptance
clause; the excitation is then +/-4000 so that both gains are driven).

Usage: python3 validation/calibration/study.py [--datasets 20] [--pixels all]
       [--excitation heat] [--twin target/release/twin] [--out results]
Writes validation/calibration/<out>.md and <out>.json; recordings go to a
scratch directory (deleted unless --keep).
"""
import argparse, json, os, random, shutil, subprocess, sys, tempfile, time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
FIT_WINDOW, VALIDATE = "0..900", "900..1200"


def run(cmd):
    t = time.time()
    p = subprocess.run([str(c) for c in cmd], capture_output=True, text=True)
    if p.returncode != 0:
        sys.exit(f"failed ({p.returncode}): {' '.join(map(str, cmd))}\n{p.stderr}")
    return p.stdout + p.stderr, time.time() - t


def draw_truth(rng, dynamic, joule=False):
    t = {
        "conductivity_w_per_m_k": round(rng.uniform(120, 200), 2),
        "loss_w_per_m2_k": round(rng.uniform(5, 20), 3),
        "gain_w": [round(rng.uniform(0.5, 1.5), 4) for _ in range(16)],
        "sink_conductance_w_per_m2_k": [round(rng.uniform(100, 400), 2) for _ in range(16)],
    }
    if dynamic:
        # Cooling weaker than heating by 10..30 %, and an aluminium sink of
        # a few hundred grams on a fan: tau = C / G of 100..300 s.
        t["gain_cooling_w"] = [round(g * rng.uniform(0.7, 0.9), 4) for g in t["gain_w"]]
        g_s = round(rng.uniform(1.0, 3.0), 3)
        t["sink"] = {"capacity_j_per_k": round(g_s * rng.uniform(100, 300), 1),
                     "conductance_to_ambient_w_per_k": g_s}
    if joule:
        # The modules' Joule heat into the sink at full duty (design.md):
        # a few tenths of a watt to a watt per module.
        t["joule_w_at_full_duty"] = round(rng.uniform(0.3, 1.0), 3)
    return t


def rig_toml(t):
    s = (f"[material]\nconductivity_w_per_m_k = {t['conductivity_w_per_m_k']}\n\n"
         f"[losses]\nloss_w_per_m2_k = {t['loss_w_per_m2_k']}\nambient_c = 25.0\n\n"
         f"[patches]\ngain_w = {t['gain_w']}\n"
         f"sink_conductance_w_per_m2_k = {t['sink_conductance_w_per_m2_k']}\n")
    if "gain_cooling_w" in t:
        s += f"gain_cooling_w = {t['gain_cooling_w']}\n"
    if "joule_w_at_full_duty" in t:
        s += f"joule_w_at_full_duty = {t['joule_w_at_full_duty']}\n"
    if "sink" in t:
        s += (f"\n[sink]\nkind = \"lumped\"\ncapacity_j_per_k = {t['sink']['capacity_j_per_k']}\n"
              f"conductance_to_ambient_w_per_k = {t['sink']['conductance_to_ambient_w_per_k']}\n")
    return s + "\n"


def scenario(t, i, excitation, grid, duration_s, method="reduced", dt_s=None, ffc_step_std_k=0.05,
             jitter_s=0.004):
    amp, off = (2000.0, 2000.0) if excitation == "heat" else (4000.0, 0.0)
    solver = f'[solver]\nmethod = "{method}"\n' + (f"dt_s = {dt_s}\n" if dt_s else "")
    return (f'name = "calibration-{i}"\n{rig_toml(t)}'
            f"[grid]\nnx = {grid}\nny = {grid}\n\n"
            f"{solver}\n"
            f"[camera]\nnoise_std_k = 0.05\nffc_interval_s = 180.0\nframe_jitter_s = {jitter_s}\n"
            f"ffc_offset_step_std_k = {ffc_step_std_k}\n\n"
            f"[run]\nduration_s = {duration_s}\nseed = {3000 + i}\n\n"
            f'[[inputs]]\nkind = "prbs"\namplitude_counts = {amp}\noffset_counts = {off}\n'
            f"bit_period_s = 3.0\nt_start_s = 2.0\nseed = {7000 + i}\n")


def families(t):
    """(family, name, true value) of every parameter the report holds."""
    out = [("conductivity", "conductivity_w_per_m_k", None, t["conductivity_w_per_m_k"]),
           ("loss", "loss_w_per_m2_k", None, t["loss_w_per_m2_k"])]
    for p in range(16):
        out.append(("gain", "gain_w", p, t["gain_w"][p]))
        out.append(("sink_conductance", "sink_conductance_w_per_m2_k", p, t["sink_conductance_w_per_m2_k"][p]))
        if "gain_cooling_w" in t:
            out.append(("gain_cooling", "gain_cooling_w", p, t["gain_cooling_w"][p]))
    if "sink" in t:
        out.append(("sink_capacity", "sink_capacity_j_per_k", None, t["sink"]["capacity_j_per_k"]))
        out.append(("sink_to_ambient", "sink_conductance_to_ambient_w_per_k", None,
                    t["sink"]["conductance_to_ambient_w_per_k"]))
    if "joule_w_at_full_duty" in t:
        out.append(("joule", "joule_w_at_full_duty", None, t["joule_w_at_full_duty"]))
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--datasets", type=int, default=20)
    ap.add_argument("--first", type=int, default=0, help="index of the first dataset")
    ap.add_argument("--pixels", default="all", choices=["points", "all"])
    ap.add_argument("--excitation", default=None, choices=["heat", "zero"],
                    help="default: heat, zero with --dynamic")
    ap.add_argument("--dynamic", action="store_true")
    ap.add_argument("--joule", action="store_true",
                    help="with --dynamic: the modules' Joule heat into the sink in the truth, and fitted")
    ap.add_argument("--truth-grid", type=int, default=80)
    ap.add_argument("--truth-method", default="reduced",
                    help="the truth's time scheme (reduced, bdf2, crank_nicolson, ...)")
    ap.add_argument("--truth-dt", type=float, default=None, help="the truth's largest step, s")
    ap.add_argument("--jitter", type=float, default=0.004,
                    help="frame-time jitter of the truth, s (with a full-order truth every jittered "
                         "frame interval is a new step size, hence a new factorization: 6x slower)")
    ap.add_argument("--ffc-step-std", type=float, default=0.05,
                    help="std of the camera's offset step at each FFC, K")
    ap.add_argument("--grid", default="40x40", help="fit grid, or `default` for the CLI's own choice")
    ap.add_argument("--duration", type=float, default=1200.0)
    ap.add_argument("--twin", default=str(ROOT / "target/release/twin"))
    ap.add_argument("--seed", type=int, default=2027)
    ap.add_argument("--out", default="results")
    ap.add_argument("--keep", action="store_true")
    ap.add_argument("--recordings", default=None,
                    help="directory of the truths' recordings: cal-<i>.h5 there is used when it exists "
                         "(written by an earlier run with the same options), else written there and kept")
    ap.add_argument("--skip-plain", action="store_true",
                    help="with --dynamic: skip the comparison fit without gain_cooling and sink_dynamics")
    a = ap.parse_args()
    excitation = a.excitation or ("zero" if a.dynamic else "heat")
    fit = "conductivity,gain,sink_conductance,loss"
    if a.dynamic:
        fit += ",gain_cooling,sink_dynamics"
        if a.joule:
            fit += ",joule"
    work = Path(tempfile.mkdtemp(prefix="calibration-study-"))
    print(f"scratch: {work}", file=sys.stderr)
    rows, datasets = [], []
    for i in range(a.first, a.first + a.datasets):
        rng = random.Random(a.seed * 1000 + i)
        t = draw_truth(rng, a.dynamic, a.dynamic and a.joule)
        sc, rec = work / f"cal-{i}.toml", work / f"cal-{i}.h5"
        text = scenario(t, i, excitation, a.truth_grid, a.duration,
                        a.truth_method, a.truth_dt, a.ffc_step_std, a.jitter)
        sc.write_text(text)
        if a.recordings:
            # A kept recording is reused only if it came from the same scenario.
            keep = Path(a.recordings)
            keep.mkdir(parents=True, exist_ok=True)
            rec = keep / f"cal-{i}.h5"
            kept_sc = keep / f"cal-{i}.toml"
            if not (rec.exists() and kept_sc.exists() and kept_sc.read_text() == text):
                rec.unlink(missing_ok=True)
                _, sim_s = run([a.twin, "run", sc, "-o", rec, "--quiet"])
                kept_sc.write_text(text)
            else:
                sim_s = 0.0
        else:
            _, sim_s = run([a.twin, "run", sc, "-o", rec, "--quiet"])
        truth_params = work / f"truth-{i}.toml"
        truth_params.write_text(rig_toml(t))
        common = ["--window", FIT_WINDOW, "--validate", VALIDATE, "--pixels", a.pixels]
        if a.grid != "default":
            common += ["--grid", a.grid]
        rep_path, fitted = work / f"report-{i}.json", work / f"fitted-{i}.toml"
        _, cal_s = run([a.twin, "calibrate", rec, *common, "--fit", fit,
                        "-o", fitted, "--report", rep_path])
        rep = json.loads(rep_path.read_text())
        ceil_path = work / f"ceiling-{i}.json"
        run([a.twin, "calibrate", rec, *common, "--fit", "", "--init", truth_params,
             "-o", work / f"ceiling-{i}.toml", "--report", ceil_path])
        ceil = json.loads(ceil_path.read_text())
        plain = None
        if a.dynamic and not a.skip_plain:
            # The same recording fitted without the sink node and the cooling gains.
            plain_path = work / f"plain-{i}.json"
            run([a.twin, "calibrate", rec, *common, "-o", work / f"plain-{i}.toml", "--report", plain_path])
            plain = json.loads(plain_path.read_text())
        d = {"dataset": i, "truth": t, "sim_s": round(sim_s, 2), "cli_s": round(cal_s, 2),
             "wall_s": rep["wall_s"], "converged": rep["converged"], "stop_reason": rep["stop_reason"],
             "iterations": rep["iterations"], "noise_std_k": rep["noise_std_k"], "params": [],
             "fit_percent": rep["fit"]["fit_percent"], "ceiling_fit_percent": ceil["fit"]["fit_percent"],
             "validation_fit_percent": rep["validation"]["fit_percent"],
             "ceiling_validation_fit_percent": ceil["validation"]["fit_percent"],
             "rmse_k": rep["fit"]["rmse_k"], "validation_rmse_k": rep["validation"]["rmse_k"],
             "ceiling_rmse_k": ceil["fit"]["rmse_k"], "ceiling_validation_rmse_k": ceil["validation"]["rmse_k"],
             "starts": rep.get("starts", [])}
        if plain is not None:
            d["plain_validation_fit_percent"] = plain["validation"]["fit_percent"]
            d["plain_fit_percent"] = plain["fit"]["fit_percent"]
        for fam, key, p, tv in families(t):
            e = rep["parameters"].get(key) or {}
            e = e if p is None else e[p]
            v, ci = e.get("value"), e.get("ci95")
            err = None if v is None else 100.0 * (v - tv) / tv
            cov = None if ci is None else ci[0] <= tv <= ci[1]
            d["params"].append({"family": fam, "index": p, "truth": tv, "value": v, "ci95": ci,
                                "std": e.get("std"), "grid_error": e.get("grid_error"),
                                "err_pct": err, "covers": cov})
            rows.append((fam, err, cov))
        datasets.append(d)
        worst = {}
        for fam, err, cov in [(q["family"], q["err_pct"], q["covers"]) for q in d["params"]]:
            if err is not None:
                worst[fam] = max(worst.get(fam, 0.0), abs(err))
        dfit = min(x - y for x, y in zip(d["fit_percent"], d["ceiling_fit_percent"]))
        dval = min(x - y for x, y in zip(d["validation_fit_percent"], d["ceiling_validation_fit_percent"]))
        print(f"dataset {i}: {rep['stop_reason']} after {rep['iterations']} it, {rep['wall_s']:.1f} s; "
              + ", ".join(f"{k} {v:.2f} %" for k, v in worst.items())
              + f"; FIT - ceiling >= {dfit:+.2f} (fit), {dval:+.2f} (validation)", file=sys.stderr)
        if not a.keep and not a.recordings:
            rec.unlink()
        # After every dataset, so that a study stopped early keeps what it measured.
        write_results(a, excitation, fit, datasets, quiet=True)
    write_results(a, excitation, fit, datasets)
    if not a.keep:
        shutil.rmtree(work)


def shown_args():
    """The command line without --twin (a local path)."""
    out, skip = [], False
    for x in sys.argv[1:]:
        if skip:
            skip = False
        elif x == "--twin":
            skip = True
        elif not x.startswith("--twin="):
            out.append(x)
    return out


def write_results(a, excitation, fit, datasets, quiet=False):
    fams = []
    for d in datasets:
        for q in d["params"]:
            if q["family"] not in fams:
                fams.append(q["family"])
    summary = {}
    for fam in fams:
        qs = [q for d in datasets for q in d["params"] if q["family"] == fam]
        errs = [abs(q["err_pct"]) for q in qs if q["err_pct"] is not None]
        covs = [q["covers"] for q in qs if q["covers"] is not None]
        summary[fam] = {"n": len(qs), "worst_err_pct": max(errs) if errs else None,
                        "coverage": sum(covs) / len(covs) if covs else None,
                        "unidentified": sum(q["value"] is None for q in qs)}
    def gap(key, ceil):
        return min(min(x - y for x, y in zip(d[key], d[ceil])) for d in datasets)
    walls = sorted(d["wall_s"] for d in datasets)
    fit_stats = {
        "min_fit_percent": min(min(d["fit_percent"]) for d in datasets),
        "min_ceiling_fit_percent": min(min(d["ceiling_fit_percent"]) for d in datasets),
        "worst_fit_minus_ceiling": gap("fit_percent", "ceiling_fit_percent"),
        "min_validation_fit_percent": min(min(d["validation_fit_percent"]) for d in datasets),
        "min_ceiling_validation_fit_percent": min(min(d["ceiling_validation_fit_percent"]) for d in datasets),
        "worst_validation_minus_ceiling": gap("validation_fit_percent", "ceiling_validation_fit_percent"),
        "wall_s_median": walls[len(walls) // 2], "wall_s_max": walls[-1],
        "converged": sum(d["converged"] for d in datasets),
    }
    if a.dynamic and not a.skip_plain:
        fit_stats["plain_worst_fit_minus_ceiling"] = gap("plain_fit_percent", "ceiling_fit_percent")
        fit_stats["plain_worst_validation_minus_ceiling"] = gap("plain_validation_fit_percent",
                                                                "ceiling_validation_fit_percent")
    setup = {"datasets": len(datasets), "pixels": a.pixels, "excitation": excitation, "fit": fit,
             "grid": a.grid, "truth_grid": a.truth_grid, "truth_method": a.truth_method,
             "truth_dt_s": a.truth_dt, "ffc_step_std_k": a.ffc_step_std, "jitter_s": a.jitter,
             "duration_s": a.duration,
             "window_s": FIT_WINDOW, "validate_s": VALIDATE, "seed": a.seed, "dynamic": a.dynamic,
             "machine_cores": os.cpu_count()}
    out = {"setup": setup, "summary": summary, "fit": fit_stats, "datasets": datasets}
    (HERE / f"{a.out}.json").write_text(json.dumps(out, indent=1) + "\n")
    target = {"conductivity": 2.0, "gain": 2.0, "gain_cooling": 2.0, "sink_conductance": 10.0, "loss": 10.0}
    lines = [f"# Calibration study ({a.out})", "",
             f"`python3 validation/calibration/study.py {' '.join(shown_args())}` (release `twin` of this tree)",
             "",
             f"{len(datasets)} recordings: truth on {a.truth_grid} x {a.truth_grid} ({a.truth_method}"
             + (f", steps <= {a.truth_dt} s" if a.truth_dt else "") + "), "
             f"{a.duration:.0f} s at 8.7 Hz, 0.05 K noise, FFC every 180 s (offset steps of std "
             f"{a.ffc_step_std} K), {1000 * a.jitter:.0f} ms jitter, "
             f"PRBS {'0..4000' if excitation == 'heat' else '+/-4000'} counts (3 s bits) on all channels; "
             f"parameters drawn per dataset (k 120..200, gains 0.5..1.5 W, g_p 100..400, h 5..20"
             + (", cooling gains 0.7..0.9 of heating, lumped sink" if a.dynamic else "")
             + (", Joule heat 0.3..1.0 W at full duty" if a.dynamic and a.joule else "") + "). "
             f"Fit `--fit {fit} --pixels {a.pixels} --grid {a.grid} --window {FIT_WINDOW} "
             f"--validate {VALIDATE}`.", "",
             "| parameter | values | worst error | target | 95 % CI coverage |", "|---|---|---|---|---|"]
    for fam, s in summary.items():
        w = "-" if s["worst_err_pct"] is None else f"{s['worst_err_pct']:.2f} %"
        c = "-" if s["coverage"] is None else f"{100 * s['coverage']:.0f} %"
        tg = f"{target[fam]:.0f} %" if fam in target else "-"
        lines.append(f"| {fam} | {s['n']} | {w} | {tg} | {c} |")
    f = fit_stats
    lines += ["", "| FIT % (16 points, all datasets) | fit window | validation window |", "|---|---|---|",
              f"| lowest, calibrated | {f['min_fit_percent']:.2f} | {f['min_validation_fit_percent']:.2f} |",
              f"| lowest, true parameters (ceiling) | {f['min_ceiling_fit_percent']:.2f} | "
              f"{f['min_ceiling_validation_fit_percent']:.2f} |",
              f"| worst calibrated - ceiling, any point | {f['worst_fit_minus_ceiling']:+.3f} | "
              f"{f['worst_validation_minus_ceiling']:+.3f} |"]
    if a.dynamic and not a.skip_plain:
        lines.append(f"| the same, fitted without gain_cooling and sink_dynamics | "
                     f"{f['plain_worst_fit_minus_ceiling']:+.3f} | {f['plain_worst_validation_minus_ceiling']:+.3f} |")
    lines += ["",
              f"Converged: {f['converged']} of {len(datasets)}. Wall time per calibration (the report's "
              f"`wall_s`, {os.cpu_count()} cores shared): median {f['wall_s_median']:.1f} s, "
              f"max {f['wall_s_max']:.1f} s.", ""]
    per = ["", "| dataset | stop | fit RMSE, K | ceiling, K | worst validation FIT - ceiling | start chosen |",
           "|---|---|---|---|---|---|"]
    for d in datasets:
        chosen = next((s["label"] for s in d.get("starts", []) if s.get("chosen")), "-")
        dval = min(x - y for x, y in zip(d["validation_fit_percent"], d["ceiling_validation_fit_percent"]))
        per.append(f"| {d['dataset']} | {d['stop_reason']} | {d['rmse_k']:.4f} | {d['ceiling_rmse_k']:.4f} | "
                   f"{dval:+.3f} | {chosen} |")
    lines += per + [""]
    (HERE / f"{a.out}.md").write_text("\n".join(lines))
    if not quiet:
        print("\n".join(lines))


if __name__ == "__main__":
    main()
