#!/usr/bin/env python3
"""A lower bound on the -5 K setpoint change's IAE that no controller can beat.

The plate is a linear heat equation whose inputs act monotonically: more
cooling on any module never warms any point (a cooperative system: the
comparison principle). So while a point is above its new setpoint, its
temperature under any admissible commands is at least its temperature with
every module at full cooling (-4000 counts) from the change on, and

    IAE >= mean over points of  int_{t0}^{t_cross,p} (T_p(t) - T_sp) dt

with T_p the full-cooling trajectory and t_cross,p its first crossing of
the setpoint. The bound is computed on the twin itself (`plate_twin.Twin`,
the scenario's own grid and time scheme), from the paper PI's state at the
change: the PI's recorded commands before t0 are replayed open loop (the
plate does not depend on the camera's noise given the commands), then all
16 modules go to full cooling. Points are the noise-free ones that
`twin control compare` judges (`Twin.true_points`).

    twin run validation/control/setpoint-change.toml -o out/setpoint-change-pi.h5
    .venv/bin/python validation/control/cooling-bound/bound.py out/setpoint-change-pi.h5
"""
import sys
import numpy as np
import plate_twin

SCENARIO = "validation/control/setpoint-change.toml"
T0_S = 900.0
AMBIENT_C = 25.0  # the scenario's [losses] ambient_c
OFFSET_K = 8.0  # the setpoint after the change, K above ambient
DT_S = 0.05


def main(pi_recording: str) -> None:
    rec = plate_twin.open(pi_recording)
    ct, cmd = rec.command_time, rec.commands
    setpoint_c = AMBIENT_C + OFFSET_K
    with plate_twin.Twin(scenario=SCENARIO) as tw:
        # The PI's commands before the change, open loop.
        for k in range(len(ct)):
            if ct[k] >= T0_S:
                break
            tw.command(cmd[k].astype(float))
            t_next = min(ct[k + 1] if k + 1 < len(ct) else T0_S, T0_S)
            if t_next > tw.time:
                tw.advance(t_next - tw.time)
        if tw.time < T0_S:
            tw.advance(T0_S - tw.time)
        start = tw.true_points
        tw.command(np.full(16, -4000.0))
        area = np.zeros(16)
        crossed = np.full(16, np.nan)
        e_prev = start - setpoint_c
        t = T0_S
        while np.isnan(crossed).any() and t < T0_S + 600.0:
            tw.advance(DT_S)
            t += DT_S
            e = tw.true_points - setpoint_c
            for p in range(16):
                if np.isnan(crossed[p]):
                    if e[p] <= 0.0:
                        # The last step's trapezoid up to the crossing.
                        f = e_prev[p] / (e_prev[p] - e[p])
                        area[p] += 0.5 * e_prev[p] * f * DT_S
                        crossed[p] = t - DT_S + f * DT_S - T0_S
                    else:
                        area[p] += 0.5 * (e_prev[p] + e[p]) * DT_S
            e_prev = e
    print(f"points at the change: {start.min():.3f} .. {start.max():.3f} deg C (setpoint before: {AMBIENT_C + 13.0:.1f})")
    print(f"full cooling reaches the new setpoint after {np.nanmin(crossed):.1f} .. {np.nanmax(crossed):.1f} s")
    print(f"IAE lower bound, mean over the 16 points: {area.mean():.1f} K s (per point {area.min():.1f} .. {area.max():.1f})")


if __name__ == "__main__":
    main(sys.argv[1])
