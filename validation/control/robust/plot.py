#!/usr/bin/env python3
"""Figure and table of the robustness sweep (validation/control/robust).

    python3 validation/control/robust/plot.py validation/control/robust/summary.csv
    python3 validation/control/robust/plot.py validation/control/robust/mpc/summary.csv mpc-band-early

Reads the sweep's summary (one row per plant, the paper PI's and the other
controller's columns side by side; the other is `lqi` unless named as the
second argument), prints the counts the README quotes and writes robust.png
beside the CSV: per plant, the controller's largest max - min over all
cells in the transient against the PI's (left), the ratio's histogram
(middle), and each controller's largest point error over the steady window
(right). Needs matplotlib (Debian: python3-matplotlib).
"""
import csv
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def main(path, lq="lqi"):
    rows = list(csv.DictReader(open(path)))
    ok = [r for r in rows if r["status"] == "ok"]
    pi = "paper-pi"
    name = "LQI" if lq == "lqi" else lq
    f = lambda r, c: float(r[c])  # noqa: E731
    lumped = [r["sink.capacity_j_per_k"] != "" for r in ok]
    mm_pi = [f(r, f"{pi}_maxmin_transient_k") for r in ok]
    mm_lq = [f(r, f"{lq}_maxmin_transient_k") for r in ok]
    ratio = [b / a for a, b in zip(mm_pi, mm_lq)]
    n = len(ok)
    print(f"plants: {len(rows)} ({n} ok, {sum(lumped)} with a lumped sink)")
    for c in (pi, lq):
        st = sum(r[f"{c}_stable"] == "true" for r in ok)
        pk = max(f(r, f"{c}_peak_steady_error_k") for r in ok)
        print(f"{c}: stable on {st}/{n}; largest steady-window point error {pk:.4f} K; "
              f"largest |command| {max(int(r[f'{c}_max_command']) for r in ok)}")
    better = sum(x < 1.0 for x in ratio)
    half = sum(x <= 0.5 for x in ratio)
    s = sorted(ratio)
    print(f"{name} max-min transient below the PI's on {better}/{n}, at most half on {half}/{n}; "
          f"ratio min {s[0]:.3f} median {s[n // 2]:.3f} max {s[-1]:.3f}")
    itae_r = [f(r, f"{lq}_itae") / f(r, f"{pi}_itae") for r in ok]
    goal = sum(m <= 0.5 and i <= 1.1 for m, i in zip(ratio, itae_r))
    print(f"the issue's uniformity goal (max-min at most half the PI's at an ITAE at most +10 %): "
          f"{goal}/{n}; ITAE above +10 % on {sum(i > 1.1 for i in itae_r)}/{n}")
    itae = sorted(itae_r)
    after = sorted(f(r, f"{lq}_itae_after_rise") / f(r, f"{pi}_itae_after_rise") for r in ok)
    print(f"ITAE ratio {name}/PI: median {itae[n // 2]:.3f} max {itae[-1]:.3f}; "
          f"after the rise: median {after[n // 2]:.3f} max {after[-1]:.3f}")
    for lab, sel in (("constant sink", False), ("lumped sink", True)):
        rs = sorted(x for x, l in zip(ratio, lumped) if l == sel)
        if rs:
            print(f"  {lab}: {len(rs)} plants, max-min ratio median {rs[len(rs) // 2]:.3f}")

    fig, ax = plt.subplots(1, 3, figsize=(15, 4.6))
    for sel, mk, lab in ((False, "o", "constant sink"), (True, "^", "lumped (warming) sink")):
        xs = [a for a, l in zip(mm_pi, lumped) if l == sel]
        ys = [b for b, l in zip(mm_lq, lumped) if l == sel]
        ax[0].scatter(xs, ys, marker=mk, s=22, label=lab, alpha=0.8)
    hi = max(mm_pi + mm_lq) * 1.05
    ax[0].plot([0, hi], [0, hi], "k-", lw=0.8, label="equal")
    ax[0].plot([0, hi], [0, hi / 2], "k--", lw=0.8, label="half (the issue's goal)")
    ax[0].set(xlim=(0, hi), ylim=(0, hi), xlabel="paper PI: max - min transient, K",
              ylabel=f"{name}: max - min transient, K", title=f"{n} plants, +-20 % parameters")
    ax[0].legend(fontsize=8)
    ax[1].hist(ratio, bins=25, color="tab:blue", edgecolor="k")
    ax[1].axvline(1.0, color="k", lw=0.8)
    ax[1].axvline(0.5, color="k", ls="--", lw=0.8)
    ax[1].set(xlabel=f"{name} / PI max - min in the transient", ylabel="plants",
              title=f"below 1 on {better}/{n}, at most 0.5 on {half}/{n}")
    for c, col in ((pi, "tab:orange"), (lq, "tab:green")):
        ax[2].hist([f(r, f"{c}_peak_steady_error_k") for r in ok], bins=25, alpha=0.7, color=col,
                   edgecolor="k", label=c)
    ax[2].set(xlabel="largest |setpoint - point| over the steady window, K", ylabel="plants",
              title="steady window (last 300 s)")
    ax[2].legend(fontsize=8)
    fig.tight_layout()
    out = Path(path).with_name("robust.png" if lq == "lqi" else f"robust-{lq}.png")
    fig.savefig(out, dpi=110)
    print(out)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "summary.csv", *sys.argv[2:3])
