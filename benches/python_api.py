"""Speed of the Python package against the CLI doing the same work.

    bash scripts/python-venv.sh && .venv/bin/python benches/python_api.py [--twin target/release/twin]

1. Twin.advance(1/8.7) with the reduced model, 30 min at camera rate
   (15,660 calls from Python), against `twin run` of the same rig with
   solver.method = "reduced" for 30 min (every frame synthesized and
   written): per-frame cost of each. Target: under 50 us per call.
2. open(path).points on a 30-minute recording (paper-step, 15,660 frames),
   against `twin info` on the same file (opens and validates it, reads
   the first and last frames' points). Target: under 0.5 s.

Best of 3 repetitions each; wall clock. Timings never gate CI.
"""

import argparse
import os
import pathlib
import subprocess
import tempfile
import time

import numpy as np

import plate_twin

ROOT = pathlib.Path(__file__).resolve().parents[1]
FRAME_S = 1 / 8.7
STEPS = int(round(1800 / FRAME_S))


def best(f, reps=3):
    out = []
    for _ in range(reps):
        t0 = time.perf_counter()
        f()
        out.append(time.perf_counter() - t0)
    return min(out)


def advance_loop():
    rig = plate_twin.Twin(model="reduced", seed=1)
    rig.command([2000] * 16)
    adv = rig.advance
    t0 = time.perf_counter()
    for _ in range(STEPS):
        adv(FRAME_S)
    return time.perf_counter() - t0, rig.frames_taken


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--twin", default=str(ROOT / "target" / "release" / "twin"))
    a = ap.parse_args()
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="plate-twin-bench-"))
    print(f"load average before: {os.getloadavg()[0]:.2f}")

    loops = [advance_loop() for _ in range(3)]
    py_s, frames = min(loops)
    sc = tmp / "reduced.toml"
    sc.write_text(
        'name = "reduced-1800"\n[solver]\nmethod = "reduced"\n[run]\nduration_s = 1800.0\n'
        '[[inputs]]\nkind = "constant"\ncounts = 2000\n'
    )
    cli_s = best(lambda: subprocess.run([a.twin, "run", str(sc), "-o", str(tmp / "r.h5"), "--quiet"], check=True, capture_output=True))
    print(f"1. Twin.advance(1/8.7), reduced, {STEPS} calls ({frames} frames): {py_s:.3f} s = {py_s / STEPS * 1e6:.1f} us/call")
    print(f"   twin run, reduced, 1800 s written to HDF5: {cli_s:.3f} s = {cli_s / STEPS * 1e6:.1f} us/frame (process included)")
    print(f"   ratio Python / CLI per frame: {py_s / cli_s:.2f}")

    rec_path = tmp / "paper-step.h5"
    subprocess.run([a.twin, "run", str(ROOT / "scenarios" / "paper-step.toml"), "-o", str(rec_path), "--quiet"], check=True, capture_output=True)
    n = len(plate_twin.open(rec_path).time)
    pts_s = best(lambda: plate_twin.open(rec_path).points)
    info_s = best(lambda: subprocess.run([a.twin, "info", str(rec_path)], check=True, capture_output=True))
    pts = plate_twin.open(rec_path).points
    assert pts.shape == (n, 16) and np.isfinite(pts).all()
    print(f"2. open(path).points, {n} frames ({rec_path.stat().st_size / 1e6:.0f} MB): {pts_s:.3f} s")
    print(f"   twin info on the same file (open + validate, 2 frames' points): {info_s:.3f} s")
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
