"""Open a recording and plot it with matplotlib (optional dependency).

    python examples/python/plot_recording.py out/paper-step.h5 [out/figs]

Without a path, runs scenarios/paper-step.toml on a coarse grid first.
Draws the 16 point temperatures and commands over time, and one frame.
"""

import pathlib
import sys

import numpy as np

import plate_twin

try:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
except ImportError:
    sys.exit("this example needs matplotlib: pip install matplotlib")

ROOT = pathlib.Path(__file__).resolve().parents[2]


def main():
    if len(sys.argv) > 1:
        rec = plate_twin.open(sys.argv[1])
    else:
        rec = plate_twin.run(ROOT / "scenarios" / "paper-step.toml", grid=(20, 20), set={"run.duration_s": 300.0})
    out = pathlib.Path(sys.argv[2] if len(sys.argv) > 2 else "out/python-plot")
    out.mkdir(parents=True, exist_ok=True)
    print(rec)

    fig, (ax_t, ax_u) = plt.subplots(2, 1, sharex=True, figsize=(9, 6))
    ax_t.plot(rec.time, rec.points, lw=0.6)
    ax_t.set_ylabel("point temperature, deg C")
    ax_u.step(rec.command_time, rec.commands / 40.0, where="post", lw=0.6)
    ax_u.set_ylabel("command, % duty")
    ax_u.set_xlabel("time, s")
    for lab in rec.labels:
        if lab["t_start"] < rec.time[-1]:  # a label past the last frame is not drawn
            ax_t.axvspan(lab["t_start"], min(lab["t_end"], rec.time[-1]), color="0.9")
    fig.tight_layout()
    fig.savefig(out / "points.png", dpi=110)

    k = len(rec.time) // 2
    frame = rec.frames[k]  # reads this one frame
    fig, ax = plt.subplots(figsize=(6, 4.5))
    im = ax.imshow(frame, cmap="inferno")
    xy = np.array(rec.attrs["camera"]["points_px"])
    ax.plot(xy[:, 0], xy[:, 1], "c+")
    ax.set_title(f"frame {k}, t = {rec.time[k]:.1f} s")
    fig.colorbar(im, label="deg C")
    fig.savefig(out / "frame.png", dpi=110)
    print(f"-> {out / 'points.png'}, {out / 'frame.png'}")


if __name__ == "__main__":
    main()
