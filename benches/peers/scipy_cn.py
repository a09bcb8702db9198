"""scipy peer: cell-centred finite volumes + Crank-Nicolson, splu factored once.

Same scheme as the Rust solver (plate16 problem, see common.py):
  C dT/dt = -K T + b,   C = rho c d A_cell (per cell, W s/K),
  K: 5-point stencil, face conductance k_f d (face length / centre distance),
     k_f the harmonic mean of the two cells' k (uniform here), no flux through
     the plate edges (insulated), plus h A_cell on the diagonal;
  b = q A_cell + h A_cell T_amb, q the patch power spread by exact cell-overlap
     fractions (each patch injects exactly P_p on any grid).
CN: (C/dt + K/2) T^{n+1} = (C/dt - K/2) T^n + b, the left matrix LU-factored
once with scipy.sparse.linalg.splu. The 16 patch-centre values (bilinear
between cell centres) are recorded at the steps nearest to multiples of
--output-every and to 60/300/600 s (default dt 0.1 s). Prints one JSON line; loop_s times only the step
loop including the recording, setup_s the assembly and factorization.

Usage: python benches/peers/scipy_cn.py --nx 80 --ny 80 --dt 0.1 --t-end 600
       --output-every 1 [--reference validation/plate16/reference.json]
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from common import CHECK_TIMES_S, bilinear_weights, params_from, parser, report, source_density


def assemble(p, nx: int, ny: int, kfield: np.ndarray):
    """Return (K, cap, b): conductance matrix (W/K), cell capacity (J/K), source (W)."""
    dx, dy = p.lx / nx, p.ly / ny
    area = dx * dy
    idx = np.arange(nx * ny).reshape(ny, nx)
    harm = lambda a, b: 2 * a * b / (a + b)
    gx = harm(kfield[:, :-1], kfield[:, 1:]) * p.d * dy / dx  # faces between i and i+1
    gy = harm(kfield[:-1, :], kfield[1:, :]) * p.d * dx / dy  # faces between j and j+1
    rows = np.concatenate([idx[:, :-1].ravel(), idx[:-1, :].ravel()])
    cols = np.concatenate([idx[:, 1:].ravel(), idx[1:, :].ravel()])
    g = np.concatenate([gx.ravel(), gy.ravel()])
    off = sp.coo_matrix((-g, (rows, cols)), shape=(nx * ny,) * 2)
    off = off + off.T
    diag = -np.asarray(off.sum(axis=1)).ravel() + p.h * area
    K = (off + sp.diags(diag)).tocsc()
    cap = p.rho * p.c * p.d * area
    b = (source_density(p, nx, ny) * area).ravel() + p.h * area * p.t_amb
    return K, cap, b


def main() -> None:
    args = parser(__doc__.split("\n")[0]).parse_args()
    dt = args.dt or 0.1
    p = params_from(args)
    nx, ny = args.nx, args.ny

    t0 = time.perf_counter()
    K, cap, b = assemble(p, nx, ny, np.full((ny, nx), p.k))
    eye = sp.identity(nx * ny, format="csc")
    lu = splu((cap / dt * eye + 0.5 * K).tocsc())
    B = (cap / dt * eye - 0.5 * K).tocsr()
    W = sp.csr_matrix(bilinear_weights(p, nx, ny, p.centres()))
    n_steps = int(round(args.t_end / dt))
    targets = np.concatenate([np.arange(0.0, args.t_end + 1e-9, args.output_every), CHECK_TIMES_S])
    record = np.zeros(n_steps + 1, bool)
    record[np.clip(np.round(targets / dt).astype(int), 0, n_steps)] = True
    T = np.full(nx * ny, p.t_init)
    setup_s = time.perf_counter() - t0

    times, series = [], []
    t1 = time.perf_counter()
    if record[0]:
        times.append(0.0)
        series.append(W @ T)
    for n in range(1, n_steps + 1):
        T = lu.solve(B @ T + b)
        if record[n]:
            times.append(n * dt)
            series.append(W @ T)
    loop_s = time.perf_counter() - t1

    result = {"peer": "scipy_cn", "nx": nx, "ny": ny, "dt": dt, "t_end": n_steps * dt,
              "setup_s": setup_s, "loop_s": loop_s, "n_steps": n_steps, "n_outputs": len(times),
              "mean_C": float(T.mean())}
    report(args, result, times, series)


if __name__ == "__main__":
    main()
