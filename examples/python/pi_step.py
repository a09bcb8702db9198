"""The PHELP paper's closed-loop step, with the PI controller written in Python.

scenarios/paper-step.toml runs the paper's decentralized PI inside the twin
(plate_model's PiController). Here the same controller is ~20 lines of
Python around plate_twin.Twin: one PI per Peltier on the camera point
above it, output in % duty (counts / 40) clamped to +/-100 %, with
conditional-integration anti-windup, updated at every camera frame. The
gains and setpoint (ambient + 13 K from t = 10 s) are read from the
scenario file, so both loops run the same experiment.

    python examples/python/pi_step.py                 # 1800 s, as the scenario
    python examples/python/pi_step.py --compare       # and the scenario run, side by side
"""

import argparse
import pathlib
import time
import tomllib

import numpy as np

import plate_twin

SCENARIO = pathlib.Path(__file__).resolve().parents[2] / "scenarios" / "paper-step.toml"


class PI:
    """One PI per channel, as the paper's (and the twin's) controller."""

    def __init__(self, kp, ki, limit_percent=100.0):
        self.kp, self.ki = np.asarray(kp, float), np.asarray(ki, float)
        self.limit = limit_percent
        self.integral = np.zeros(16)
        self.last_t = None

    def update(self, t, setpoint, measured):
        """Counts for the 16 Peltiers; setpoint None: hold the integral only."""
        dt = 0.0 if self.last_t is None else max(t - self.last_t, 0.0)
        self.last_t = t
        if setpoint is None:
            return np.clip(self.integral, -self.limit, self.limit) * 40.0
        e = setpoint - measured
        trial = self.integral + self.ki * e * dt
        unsat = self.kp * e + trial
        winding = ((unsat > self.limit) & (e > 0)) | ((unsat < -self.limit) & (e < 0))
        self.integral = np.where(winding, self.integral, trial)
        return np.clip(self.kp * e + self.integral, -self.limit, self.limit) * 40.0


def closed_loop(duration_s=None, set=None, seed=None, model="full"):
    """Runs the paper's step with the Python PI; returns (times, points, commands)."""
    cfg = tomllib.loads(SCENARIO.read_text())
    ctl = cfg["controller"]
    ambient = cfg["losses"]["ambient_c"]
    (sp,) = ctl["setpoints"]
    duration_s = duration_s or cfg["run"]["duration_s"]
    pi = PI(ctl["kp_percent_per_k"], ctl["ki_percent_per_k_s"], ctl["limit_percent"])
    scenario = str(SCENARIO)
    if set:
        # Overrides go through a scenario dict: the file's content plus them.
        scenario = cfg
        for key, value in set.items():
            *path, leaf = key.split(".")
            node = scenario
            for part in path:
                node = node.setdefault(part, {})
            node[leaf] = value
    times, points, commands = [], [], []
    with plate_twin.Twin(scenario=scenario, seed=seed, model=model) as rig:
        y = rig.points  # the t = 0 frame
        while rig.time < duration_s:
            t = rig.time
            target = ambient + sp["offset_k"] if t >= sp["t_s"] else None
            u = pi.update(t, target, y)
            rig.command(np.round(u))
            times.append(t)
            points.append(y)
            commands.append(rig.commands)
            # Land on the next frame, where the scenario's PI acts too.
            y = rig.advance(min(rig.next_frame_time, duration_s) - t)
    return np.array(times), np.array(points), np.array(commands)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, help="seconds (default: the scenario's 1800)")
    ap.add_argument("--model", default="full", choices=["full", "reduced"])
    ap.add_argument("--compare", action="store_true", help="also run the scenario's own PI")
    a = ap.parse_args()
    t0 = time.perf_counter()
    t, y, u = closed_loop(a.duration, model=a.model)
    wall = time.perf_counter() - t0
    last = t >= t[-1] - 60.0
    print(f"Python PI: {t[-1]:.0f} s simulated in {wall:.1f} s wall ({len(t)} frames)")
    print("  mean of the last 60 s per point, deg C:", np.round(y[last].mean(axis=0), 2))
    if a.compare:
        over = {"run.duration_s": float(t[-1])} if a.duration else None
        rec = plate_twin.run(SCENARIO, set=over)
        keep = rec.time >= rec.time[-1] - 60.0
        ref = rec.points[keep].mean(axis=0)
        print("scenario PI: mean of the last 60 s per point, deg C:", np.round(ref, 2))
        print(f"  largest difference: {np.abs(y[last].mean(axis=0) - ref).max():.3f} K")


if __name__ == "__main__":
    main()
