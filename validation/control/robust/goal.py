#!/usr/bin/env python3
"""The uniformity goal per plant, for controllers swept alone on the
robustness plants: each plant's transient max - min over all cells and its
ITAE, both as ratios to the paper PI's on the same plant (the goal: at
most 0.5 and at most 1.1, the shaded box), one panel per summary.

    python3 goal.py OUT.png [--pi PI_SUMMARY] SUMMARY:NAME[:TITLE] ...

NAME is the controller's column prefix in SUMMARY; the PI's columns come
from mpc/summary.csv (the same seeds: the same plants and noise) unless
--pi names another summary (one that ran the PI beside the controller).
Plants with a warming (lumped) sink are drawn as triangles. Needs
matplotlib (PyPI or Debian's python3-matplotlib).
"""
import csv
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

here = Path(__file__).resolve().parent
args = sys.argv[1:]
out = Path(args.pop(0))
pi_path = here / "mpc" / "summary.csv"
if "--pi" in args:
    i = args.index("--pi")
    pi_path = Path(args[i + 1])
    del args[i : i + 2]
ref = {r["seed"]: r for r in csv.DictReader(open(pi_path))}

fig, axes = plt.subplots(1, len(args), figsize=(4.2 * len(args), 4.4), sharey=True, squeeze=False)
for ax, spec in zip(axes[0], args):
    path, name, *title = spec.split(":")
    pts = []
    for r in csv.DictReader(open(path)):
        if r.get(f"{name}_itae", "") == "":
            continue
        p = ref[r["seed"]]
        s = float(r[f"{name}_maxmin_transient_k"]) / float(p["paper-pi_maxmin_transient_k"])
        i = float(r[f"{name}_itae"]) / float(p["paper-pi_itae"])
        pts.append((s, i, r["sink.capacity_j_per_k"] != ""))
    met = sum(s <= 0.5 and i <= 1.1 for s, i, _ in pts)
    ax.add_patch(plt.Rectangle((0, 0), 0.5, 1.1, color="#d8ecd8", zorder=0))
    for lumped, marker, label in ((False, "o", "constant sink"), (True, "^", "warming sink")):
        xs = [s for s, _, l in pts if l == lumped]
        ys = [i for _, i, l in pts if l == lumped]
        ax.scatter(xs, ys, s=16, marker=marker, label=label, alpha=0.8)
    ax.set_title(f"{title[0] if title else name}\ngoal met on {met} of {len(pts)}", fontsize=10)
    ax.set_xlabel("max - min in the transient / paper PI's")
    ax.set_xlim(0.2, 0.7)
    ax.set_ylim(0.5, 1.6)
    ax.grid(alpha=0.3)
axes[0][0].set_ylabel("ITAE / paper PI's")
axes[0][0].legend(loc="upper left", fontsize=8)
fig.tight_layout()
fig.savefig(out, dpi=110)
print(out)
