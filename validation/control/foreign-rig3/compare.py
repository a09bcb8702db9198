"""Rig 3's recorded closed loop against the twin's run of it.

Bins the 16 points and the 16 commands of both recordings into 2 s means
(17 frames each, so the camera's 0.05 K noise falls to ~0.012 K per side)
and prints, per window, the largest and RMS differences; with --plot, a
figure of both.

    .venv/bin/python validation/control/foreign-rig3/compare.py \
        ../shared/samples/foreign-rig3-faults.h5 out/rig3-pi.h5 --until 500 --plot pi-recorded.png
"""

import argparse

import numpy as np
import plate_twin

BIN_S = 2.0


def binned(t, y, edges):
    """Means of the rows of y in each [edges[i], edges[i+1]); NaN where empty."""
    idx = np.digitize(t, edges) - 1
    out = np.full((len(edges) - 1, y.shape[1]), np.nan)
    for i in range(len(edges) - 1):
        rows = y[idx == i]
        if len(rows):
            out[i] = rows.mean(axis=0)
    return out


def fit_pi(rec, until_s, setpoint_c=38.0, step_s=60.0):
    """Least squares of the commands on the error and its integral, per
    channel, over the frames after the step with the command off its limits."""
    t, e = rec.time, setpoint_c - rec.points
    dt = np.diff(t, prepend=t[0])
    after = t >= step_s
    integral = np.cumsum(np.where(after[:, None], e, 0.0) * dt[:, None], axis=0)
    u = np.array([np.interp(t, rec.command_time, rec.commands[:, c].astype(float)) for c in range(16)]).T
    print(f"PI fit to the commands, {step_s:.0f}..{until_s:.0f} s, setpoint {setpoint_c} deg C (counts per K, per K s)")
    for c in range(16):
        m = after & (t < until_s) & (np.abs(u[:, c]) < 3990) & (u[:, c] > 10)
        a = np.c_[e[m, c], integral[m, c]]
        (kp, ki), *_ = np.linalg.lstsq(a, u[m, c], rcond=None)
        rms = np.sqrt(np.mean((a @ [kp, ki] - u[m, c]) ** 2))
        print(f"  ch {c:2}: Kp {kp:7.2f}  Ki {ki:6.3f}  residual {rms:5.1f} counts rms over {m.sum()} frames")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("recorded")
    ap.add_argument("twin")
    ap.add_argument("--until", type=float, default=500.0, help="end of the compared span, s")
    ap.add_argument("--plot", help="write a figure here")
    ap.add_argument("--fit-pi", action="store_true", help="fit u = Kp e + Ki integral(e) (counts) to the first file's commands")
    a = ap.parse_args()
    rec, tw = plate_twin.open(a.recorded), plate_twin.open(a.twin)
    if a.fit_pi:
        fit_pi(rec, a.until)
    edges = np.arange(0.0, a.until + 1e-9, BIN_S)
    centres = 0.5 * (edges[1:] + edges[:-1])
    pts = [binned(r.time, r.points, edges) for r in (rec, tw)]
    cmd = [binned(r.command_time, r.commands.astype(float), edges) for r in (rec, tw)]
    windows = [(0, 60, "rest"), (60, 150, "rise (0-90 s after the step)"), (150, 333, "after the rise, to the 2nd FFC"),
               (333, a.until, "after the +0.581 K FFC")]
    print(f"{a.recorded} vs {a.twin}, {BIN_S:.0f} s means")
    print(f"{'window, s':>14} {'':32} {'points: max |d| K':>18} {'rms K':>7} {'commands: max |d|':>18} {'rms':>6}")
    for lo, hi, name in windows:
        m = (centres >= lo) & (centres < hi)
        dp = pts[0][m] - pts[1][m]
        dc = cmd[0][m] - cmd[1][m]
        print(f"{lo:6.0f}..{hi:<6.0f} {name:32} {np.nanmax(np.abs(dp)):18.3f} {np.sqrt(np.nanmean(dp**2)):7.3f}"
              f" {np.nanmax(np.abs(dc)):18.0f} {np.sqrt(np.nanmean(dc**2)):6.0f}")
    if a.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
        for ch, c in ((0, "C0"), (5, "C1"), (10, "C2"), (15, "C3")):
            ax[0].plot(centres, pts[0][:, ch], c, lw=1, label=f"p{ch} recorded")
            ax[0].plot(centres, pts[1][:, ch], c + "--", lw=1, label=f"p{ch} twin")
            ax[1].plot(centres, pts[0][:, ch] - pts[1][:, ch], c, lw=1, label=f"p{ch}")
            ax[2].plot(centres, cmd[0][:, ch], c, lw=1)
            ax[2].plot(centres, cmd[1][:, ch], c + "--", lw=1)
        ax[0].set_ylabel("point, deg C")
        ax[0].legend(ncol=4, fontsize=7)
        ax[1].set_ylabel("recorded - twin, K")
        ax[1].legend(ncol=4, fontsize=7)
        ax[2].set_ylabel("command, counts (twin dashed)")
        ax[2].set_xlabel("time, s")
        fig.suptitle("Rig 3, the PI that ran (paper gains in counts): the independent simulator's recording vs the twin (2 s means)")
        fig.tight_layout()
        fig.savefig(a.plot, dpi=110)


if __name__ == "__main__":
    main()
