"""Shared pieces of the plate16 benchmark peers: parameters, grid, patch overlap,
bilinear probes, CLI and the JSON line they print.

Problem (plate16): rho c d dT/dt = div(k d grad T) + sum_p (chi_p/A_p) P_p
- h (T - T_amb) on a 100 x 100 x 3 mm plate, insulated edges, 16 patches
15 x 15 mm centred at 12.5/37.5/62.5/87.5 mm (p = 4*row + col at (x_col, y_row)),
P = +0.5 W (p < 8), -0.3 W (p >= 8), T_amb = T_init = 25 C.

Layout: cell (i, j) (i along x, j along y) has flat index j*nx + i, centred at
((i+0.5) dx, (j+0.5) dy); a field is held as an (ny, nx) array.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

# The problem's one definition is scenarios/plate16.toml, read by
# validation/plate16/plate16.py.
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "validation" / "plate16"))
import plate16  # noqa: E402

PLATE16 = plate16.PLATE16
CHECK_TIMES_S = PLATE16["check_times_s"]


class Params(plate16.Plate16):
    """plate16's parameters (plate16.py), as the peers take them."""


def overlap_1d(a0, a1, b0, b1):
    return np.clip(np.minimum(a1, b1) - np.maximum(a0, b0), 0.0, None)


def source_density(p: Params, nx: int, ny: int) -> np.ndarray:
    """Cell-averaged heating q (W/m^2), shape (ny, nx): each cell gets
    P_p * overlap(cell, patch) / (A_p * A_cell), so patch p injects exactly P_p."""
    ex, ey = np.linspace(0, p.lx, nx + 1), np.linspace(0, p.ly, ny + 1)
    q = np.zeros((ny, nx))
    half = 0.5 * p.patch
    for (xc, yc), pw in zip(p.centres(), p.powers):
        ox = overlap_1d(ex[:-1], ex[1:], xc - half, xc + half)
        oy = overlap_1d(ey[:-1], ey[1:], yc - half, yc + half)
        q += pw / p.patch**2 * np.outer(oy, ox) / ((p.lx / nx) * (p.ly / ny))
    return q


def bilinear_weights(p: Params, nx: int, ny: int, pts: np.ndarray) -> np.ndarray:
    """(len(pts), nx*ny) dense weights: bilinear interpolation between cell centres
    (clamped to the outermost centres), applied to the flat index j*nx + i."""
    dx, dy = p.lx / nx, p.ly / ny
    w = np.zeros((len(pts), nx * ny))
    for r, (x, y) in enumerate(pts):
        fx = np.clip(x / dx - 0.5, 0, nx - 1)
        fy = np.clip(y / dy - 0.5, 0, ny - 1)
        i0, j0 = min(int(fx), nx - 2), min(int(fy), ny - 2)
        tx, ty = fx - i0, fy - j0
        for di, wx in ((0, 1 - tx), (1, tx)):
            for dj, wy in ((0, 1 - ty), (1, ty)):
                w[r, (j0 + dj) * nx + i0 + di] += wx * wy
    return w


def parser(desc: str) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=desc)
    ap.add_argument("--nx", type=int, default=80)
    ap.add_argument("--ny", type=int, default=80)
    ap.add_argument("--dt", type=float, default=None, help="time step, s")
    ap.add_argument("--t-end", type=float, default=PLATE16["t_end_s"])
    ap.add_argument("--output-every", type=float, default=1.0,
                    help="record the 16 patch-centre values every this many seconds")
    ap.add_argument("--h", type=float, default=PLATE16["h"])
    ap.add_argument("--k", type=float, default=PLATE16["k"])
    ap.add_argument("--powers", type=str, default=None, help="16 comma-separated powers, W")
    ap.add_argument("--reference", type=str, default=None,
                    help="reference.json (validation/plate16) to compare the check times against")
    ap.add_argument("--series-csv", type=str, default=None, help="write t_s,p0..p15 here")
    return ap


def params_from(args) -> Params:
    p = Params(h=args.h, k=args.k)
    if args.powers:
        p.powers = [float(v) for v in args.powers.split(",")]
        assert len(p.powers) == 16
    return p


def report(args, result: dict, times, series) -> None:
    """Print the one JSON line; add check-time values and the reference diff."""
    times, series = np.asarray(times), np.asarray(series)
    checks, actual = {}, {}
    for tc in CHECK_TIMES_S:
        if tc <= args.t_end + 1e-9 and len(times):
            i = int(np.argmin(np.abs(times - tc)))  # the nearest recorded step
            checks[f"{tc:g}"] = series[i].tolist()
            actual[f"{tc:g}"] = float(times[i])
    result["patch_centres_C"] = checks
    result["patch_centres_t_s"] = actual  # differs from the key if dt does not divide it
    if args.reference:
        with open(args.reference) as f:
            ref = json.load(f)["patch_centres_C"]
        diffs = [np.max(np.abs(np.array(v) - np.array(ref[t]))) for t, v in checks.items() if t in ref]
        result["max_abs_diff_vs_reference_K"] = float(max(diffs)) if diffs else None
    if args.series_csv:
        np.savetxt(args.series_csv, np.column_stack([times, series]), delimiter=",", fmt="%.7f",
                   header="t_s," + ",".join(f"p{i}" for i in range(16)), comments="")
    print(json.dumps(result))
