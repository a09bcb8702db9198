"""py-pde peer: the plate16 problem as a pde.PDE on a CartesianGrid.

    dT/dt = alpha laplace(T) + s - beta (T - T_amb),
    alpha = k/(rho c), beta = h/(rho c d), s = q/(rho c d),

q the cell-averaged patch heating from exact cell overlaps (common.py), zero
normal derivative on all edges (insulated). py-pde's Laplacian on a Cartesian
grid with a Neumann ghost cell is the same 5-point cell-centred stencil as the
FV scheme, so this peer differs from scipy_cn only in time stepping.

Solver choice: py-pde's implicit and Crank-Nicolson solvers use fixed-point
iteration, which converges only for dt * lambda_max below ~1-2, i.e. no larger
step than explicit Euler (both raise ConvergenceError at dt = 0.02 s on 80x80); so the best choice here is EulerSolver (numba backend)
at a fixed step 0.9 * 2/lambda_max (0.9 x the stability limit, ~5 ms at 80 x 80),
shrunk so that --output-every is a whole number of steps. We drive py-pde's
own stepper (solver.make_stepper, what pde.solve's Controller calls) between
output times; setup_s includes the numba compilation (a warm-up step on a
copy), loop_s only the stepping to t_end plus recording.

Usage: python benches/peers/pypde_peer.py --nx 80 --ny 80 --t-end 600
       [--dt 0.005] [--reference validation/plate16/reference.json]
"""

from __future__ import annotations

import math
import time

import numpy as np
import pde

from common import CHECK_TIMES_S, bilinear_weights, params_from, parser, report, source_density


def main() -> None:
    args = parser(__doc__.split("\n")[0]).parse_args()
    p = params_from(args)
    nx, ny = args.nx, args.ny
    alpha = p.k / (p.rho * p.c)
    beta = p.h / (p.rho * p.c * p.d)

    t0 = time.perf_counter()
    grid = pde.CartesianGrid([[0, p.lx], [0, p.ly]], [nx, ny])  # data axis 0 = x
    src = pde.ScalarField(grid, source_density(p, nx, ny).T / (p.rho * p.c * p.d))
    eq = pde.PDE({"T": f"{alpha!r} * laplace(T) + s - {beta!r} * (T - {p.t_amb!r})"},
                 bc={"derivative": 0}, consts={"s": src})
    state = pde.ScalarField(grid, p.t_init)
    lam_max = alpha * (4 / (p.lx / nx) ** 2 + 4 / (p.ly / ny) ** 2) + beta
    dt = args.dt or 0.9 * 2 / lam_max
    base = args.output_every if abs(60 / args.output_every - round(60 / args.output_every)) < 1e-9 else 60.0
    dt = base / math.ceil(base / dt - 1e-9)
    solver = pde.EulerSolver(eq, backend="numba")
    stepper = solver.make_stepper(state, dt)
    stepper(state.copy(), 0.0, dt)  # numba compilation happens here
    W = bilinear_weights(p, nx, ny, p.centres())
    n_steps = int(round(args.t_end / dt))
    targets = np.concatenate([np.arange(0.0, args.t_end + 1e-9, args.output_every), CHECK_TIMES_S])
    stops = np.unique(np.clip(np.round(targets / dt).astype(int), 0, n_steps))
    setup_s = time.perf_counter() - t0

    times, series = [], []
    n_done = 0
    t1 = time.perf_counter()
    for n in stops:
        if n > n_done:
            stepper(state, n_done * dt, n * dt)  # exactly n - n_done Euler steps
            n_done = n
        times.append(n * dt)
        series.append(W @ state.data.T.ravel())
    loop_s = time.perf_counter() - t1

    result = {"peer": "pypde", "solver": "EulerSolver(numba)", "py_pde": pde.__version__,
              "nx": nx, "ny": ny, "dt": dt, "t_end": n_done * dt, "setup_s": setup_s,
              "loop_s": loop_s, "n_steps": int(solver.info["steps"]) - 1, "n_outputs": len(times),
              "mean_C": float(state.data.mean())}
    report(args, result, times, series)


if __name__ == "__main__":
    main()
