"""Fourier-series reference for the plate16 problem (independent of any FV code).

Physics (thickness-averaged plate, insulated edges, no patch-to-sink path):

    rho c d dT/dt = div(k d grad T) + sum_p (chi_p / A_p) P_p - h (T - T_amb)

on [0,Lx] x [0,Ly], T(0) = T_init, constant powers P_p from t = 0. With
u = T - T_amb, alpha = k/(rho c), beta = h/(rho c d) and zero-flux edges, u
expands in the Neumann eigenfunctions phi_mn = cos(m pi x/Lx) cos(n pi y/Ly):

    da_mn/dt = -lambda_mn a_mn + F_mn,
    lambda_mn = alpha ((m pi/Lx)^2 + (n pi/Ly)^2) + beta,
    F_mn = eps_m eps_n / (Lx Ly rho c d) * sum_p (P_p/A_p) Sx_p(m) Sy_p(n),

eps_0 = 1, eps_m = 2, Sx_p(m) = int_{x0}^{x1} cos(m pi x/Lx) dx =
Lx/(m pi) (sin(m pi x1/Lx) - sin(m pi x0/Lx)) (x1 - x0 for m = 0). Each ODE is
solved exactly: a_mn(t) = F_mn/lambda_mn (1 - exp(-lambda_mn t)) plus
(T_init - T_amb) exp(-beta t) in the mean mode. The plate mean is a_00 exactly.
Cell averages use the averaged cosine (sin differences / width) in place of
cos(m pi x/Lx), so no quadrature anywhere.

Numerics: A_mn = F_mn/lambda_mn is an M x M matrix (M modes per axis, default
800). A value at points (cx, cy) is cx^T A cy; the transient uses
exp(-lambda t) = exp(-beta t) Ex_m(t) Ey_n(t) (separable), and for t > 0 drops
modes with alpha k^2 t > 60 (weight < 1e-26, far below rounding); t = 0 returns
T_init exactly.

Truncation error (measured on every run unless `--no-check`, stored in the JSON): the 16
patch-centre values at t = 60/300/600 s for M = 400, 800, 1600 modes per axis.
Default problem: max|T_400 - T_800| = 2.7e-7 K, max|T_800 - T_1600| = 3.4e-8 K,
and (one-off) max|T_1600 - T_3200| = 4.2e-9 K: the error falls as 1/M^3, so the
M = 800 values are within ~4e-8 K of the converged series, far below 1e-4 K
(the same at all three times: the slowly converging part is the steady sum;
the whole 5218-frame series differs by <= 3.4e-8 K between M = 800 and 1600,
the 80x80 cell averages by <= 4.0e-8 K). The point series converges slowly
only near patch edges; the centres are 7.5 mm from any edge.

Limits: uniform k, no patch-to-sink conductance g_p (it would couple modes),
constant powers.

Usage (numpy from the peers' venv, benches/peers/setup.sh):
       .venv/bin/python validation/plate16/reference.py --out validation/plate16/reference.json
       [--h 15 --k 167 --powers 0.5,...(16) --M 800 --no-check]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

import plate16

# The problem's one definition is scenarios/plate16.toml (see plate16.py).
PLATE16 = plate16.PLATE16
DEFAULT_POWERS = list(PLATE16["powers"])


class Problem(plate16.Plate16):
    """plate16 parameters, SI units, temperatures in deg C."""

    def mean_closed_form(self, t):
        """Plate mean: T_amb + (T0-T_amb) e^{-bt} + sum P/(h A) (1 - e^{-bt})."""
        b = self.h / (self.rho * self.c * self.d)
        t = np.asarray(t, float)
        q = sum(self.powers) / (self.h * self.lx * self.ly)
        return self.t_amb + (self.t_init - self.t_amb) * np.exp(-b * t) + q * (1 - np.exp(-b * t))


def cos_avg(m: np.ndarray, a: np.ndarray, b: np.ndarray, length: float) -> np.ndarray:
    """Average of cos(m pi x/L) over [a, b] (shape (len(a), len(m))); a == b gives the point value."""
    kx = np.pi * m[None, :] / length
    a, b = np.asarray(a, float)[:, None], np.asarray(b, float)[:, None]
    w = b - a
    with np.errstate(invalid="ignore", divide="ignore"):
        avg = (np.sin(kx * b) - np.sin(kx * a)) / (kx * w)
    point = np.cos(kx * a) * np.ones_like(w)
    return np.where((w > 0) & (kx > 0), avg, np.where(kx > 0, point, 1.0))


class FourierSolution:
    """Mode amplitudes of the plate16 problem, truncated at M modes per axis."""

    def __init__(self, prob: Problem, modes: int = 800):
        self.prob, self.M = prob, modes
        p = prob
        self.alpha = p.k / (p.rho * p.c)
        self.beta = p.h / (p.rho * p.c * p.d)
        m = np.arange(modes)
        self.m = m
        self.kx2 = (np.pi * m / p.lx) ** 2
        self.ky2 = (np.pi * m / p.ly) ** 2
        cen = p.centres()
        half = 0.5 * p.patch
        # Integrals of the cosines over each patch (width * average): (16, M).
        sx = cos_avg(m, cen[:, 0] - half, cen[:, 0] + half, p.lx) * p.patch
        sy = cos_avg(m, cen[:, 1] - half, cen[:, 1] + half, p.ly) * p.patch
        q = np.asarray(p.powers, float) / (p.patch * p.patch)  # W/m^2 on each patch
        eps = np.where(m == 0, 1.0, 2.0)
        f = (sx * q[:, None]).T @ sy  # sum_p q_p Sx_p(m) Sy_p(n)
        f *= np.outer(eps, eps) / (p.lx * p.ly * p.rho * p.c * p.d)
        lam = self.alpha * (self.kx2[:, None] + self.ky2[None, :]) + self.beta
        self.A = f / lam  # steady-state amplitudes, K

    def _eval(self, cx: np.ndarray, cy: np.ndarray, t, pairwise: bool) -> np.ndarray:
        """Temperature for basis rows cx (Px, M), cy (Py, M) at times t.

        pairwise: points (cx[i], cy[i]) -> (len(t), P); else a grid -> (len(t), Py, Px).
        """
        p, t = self.prob, np.atleast_1d(np.asarray(t, float))
        if pairwise:
            steady = np.einsum("pm,mn,pn->p", cx, self.A, cy)
        else:
            steady = cy @ self.A.T @ cx.T  # (Py, Px)
        out = np.empty((len(t),) + steady.shape)
        for i, ti in enumerate(t):
            if ti <= 0.0:
                out[i] = p.t_init
                continue
            keep_x = self.alpha * self.kx2 * ti <= 60.0
            keep_y = self.alpha * self.ky2 * ti <= 60.0
            ex = np.exp(-self.alpha * self.kx2[keep_x] * ti)
            ey = np.exp(-self.alpha * self.ky2[keep_y] * ti)
            a = self.A[np.ix_(keep_x, keep_y)]
            vx, vy = cx[:, keep_x] * ex, cy[:, keep_y] * ey
            if pairwise:
                trans = np.einsum("pm,mn,pn->p", vx, a, vy)
            else:
                trans = vy @ a.T @ vx.T
            decay = np.exp(-self.beta * ti)
            out[i] = p.t_amb + steady - decay * trans + (p.t_init - p.t_amb) * decay
        return out

    def points(self, x, y, t) -> np.ndarray:
        """T at points (x[i], y[i]) and times t: shape (len(t), len(x))."""
        x, y = np.atleast_1d(x), np.atleast_1d(y)
        return self._eval(cos_avg(self.m, x, x, self.prob.lx), cos_avg(self.m, y, y, self.prob.ly), t, True)

    def cell_average(self, x0, x1, y0, y1, t) -> np.ndarray:
        """Average of T over rectangles [x0,x1] x [y0,y1] (arrays): shape (len(t), n)."""
        cx = cos_avg(self.m, x0, x1, self.prob.lx)
        cy = cos_avg(self.m, y0, y1, self.prob.ly)
        return self._eval(cx, cy, t, True)

    def field(self, nx: int, ny: int, t) -> np.ndarray:
        """Cell averages on a uniform nx x ny grid: shape (len(t), ny, nx), [j, i] = cell j*nx+i."""
        ex, ey = np.linspace(0, self.prob.lx, nx + 1), np.linspace(0, self.prob.ly, ny + 1)
        cx, cy = cos_avg(self.m, ex[:-1], ex[1:], self.prob.lx), cos_avg(self.m, ey[:-1], ey[1:], self.prob.ly)
        return self._eval(cx, cy, t, False)

    def mean(self, t) -> np.ndarray:
        """Plate mean from the (0,0) mode."""
        t = np.asarray(t, float)
        p, dec = self.prob, np.exp(-self.beta * t)
        return p.t_amb + self.A[0, 0] * (1 - dec) + (p.t_init - p.t_amb) * dec


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path(__file__).with_name("reference.json"))
    ap.add_argument("--M", type=int, default=800, help="modes per axis")
    ap.add_argument("--h", type=float, default=PLATE16["h"], help="loss to ambient, W/(m^2 K)")
    ap.add_argument("--k", type=float, default=PLATE16["k"], help="conductivity, W/(m K)")
    ap.add_argument("--powers", type=str, default=None, help="16 comma-separated powers, W")
    ap.add_argument("--t-init", type=float, default=PLATE16["t_init"])
    ap.add_argument("--times", type=str, default=",".join(f"{t:g}" for t in PLATE16["check_times_s"]))
    ap.add_argument("--frame-dt", type=float, default=0.115)
    ap.add_argument("--frames", type=int, default=5218, help="camera times k*frame-dt, k < frames")
    ap.add_argument("--grid", type=int, default=80, help="n x n cell-average field")
    ap.add_argument("--no-check", dest="check", action="store_false",
                    help="skip the truncation check (M/2 vs M vs 2M at the patch centres)")
    args = ap.parse_args()

    powers = [float(v) for v in args.powers.split(",")] if args.powers else list(DEFAULT_POWERS)
    assert len(powers) == 16, "need 16 powers"
    prob = Problem(h=args.h, k=args.k, powers=powers, t_init=args.t_init)
    times = [float(v) for v in args.times.split(",")]
    cen = prob.centres()

    t0 = time.perf_counter()
    sol = FourierSolution(prob, args.M)
    at_times = sol.points(cen[:, 0], cen[:, 1], times)
    mean = sol.mean(times)
    mean_err = float(np.max(np.abs(mean - prob.mean_closed_form(times))))

    tk = np.arange(args.frames) * args.frame_dt
    series = sol.points(cen[:, 0], cen[:, 1], tk)
    fld = sol.field(args.grid, args.grid, times)
    field_mean_err = float(np.max(np.abs(fld.mean(axis=(1, 2)) - mean)))
    stem = args.out.with_suffix("")
    csv_path = stem.parent / (stem.name + "_points.csv")
    fld_path = stem.parent / f"{stem.name}_field_{args.grid}x{args.grid}.csv"
    header = "t_s," + ",".join(f"p{i}" for i in range(16))
    np.savetxt(csv_path, np.column_stack([tk, series]), fmt=["%.3f"] + ["%.7f"] * 16,
               delimiter=",", header=header, comments="")
    n = args.grid
    jj, ii = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    rows = [np.column_stack([np.full(n * n, t), ii.ravel(), jj.ravel(), fld[q].ravel()])
            for q, t in enumerate(times)]
    np.savetxt(fld_path, np.vstack(rows), fmt=["%g", "%d", "%d", "%.7f"], delimiter=",",
               header="t_s,i,j,T_C", comments="")
    elapsed = time.perf_counter() - t0

    out = {
        "problem": "plate16",
        "method": "cosine-mode series, exact in time",
        "params": asdict(prob),
        "modes_per_axis": args.M,
        "times_s": times,
        "patch_centres_C": {f"{t:g}": at_times[i].tolist() for i, t in enumerate(times)},
        "mean_C": {f"{t:g}": float(mean[i]) for i, t in enumerate(times)},
        "mean_vs_closed_form_max_abs_K": mean_err,
        "field_mean_vs_mode00_max_abs_K": field_mean_err,
        "points_csv": csv_path.name,
        "field_csv": fld_path.name,
        "field_layout": "rows t_s,i,j,T_C; cell (i,j) = [i dx,(i+1) dx] x [j dy,(j+1) dy], index j*nx+i",
    }
    if args.check:
        vals = {m: FourierSolution(prob, m).points(cen[:, 0], cen[:, 1], times)
                for m in (args.M // 2, args.M, 2 * args.M)}
        out["truncation_check"] = {
            f"max_abs_M{args.M // 2}_vs_M{args.M}_K": float(np.max(np.abs(vals[args.M // 2] - vals[args.M]))),
            f"max_abs_M{args.M}_vs_M{2 * args.M}_K": float(np.max(np.abs(vals[args.M] - vals[2 * args.M]))),
        }
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    keys = ["patch_centres_C", "mean_C", "mean_vs_closed_form_max_abs_K", "field_mean_vs_mode00_max_abs_K"]
    summary = {k: out[k] for k in keys + (["truncation_check"] if args.check else [])}
    print(json.dumps(summary | {"compute_s": round(elapsed, 2)}))


if __name__ == "__main__":
    main()
