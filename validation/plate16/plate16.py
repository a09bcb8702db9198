"""The plate16 problem read from its one definition, scenarios/plate16.toml.

The reference solution (reference.py here) and the benchmark peers
(benches/peers/common.py) take their parameters from `load()` instead of
repeating them. What the TOML does not state comes from the model's rules,
written once here with the Rust code they follow:
- patch centres: the default 4 x 4 layout, (2c + 1)/8 of the plate's side
  (plate-model rig.rs `default_patch_centres`), rounded to the nanometre so
  that they are the decimal values (0.0375 m, not 0.037500000000000006);
- patch power: counts / 4000 (`PWM_FULL_COUNTS`) times the patch's gain;
- initial temperature: the ambient (the model starts at rest at ambient);
- check times: the scenario's `run.field_times_s`.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "scenarios" / "plate16.toml"
PWM_FULL_COUNTS = 4000.0
N_PATCHES = 16


def load(path: Path = SCENARIO) -> dict:
    """The plate16 parameters, SI units, temperatures in deg C: lx, ly, d,
    k, rho, c, h, t_amb, t_init, patch (side, m), powers (16, W),
    centres_m (4 values per axis), check_times_s, t_end_s."""
    with open(path, "rb") as f:
        s = tomllib.load(f)
    plate, mat, loss, patches = s["plate"], s["material"], s["losses"], s["patches"]
    if loss.get("edge_loss_w_per_m2_k", 0.0) != 0.0 or patches.get("sink_conductance_w_per_m2_k", 0.0) != 0.0:
        raise ValueError(f"{path}: the cosine series needs insulated edges and no patch-sink conductance")
    size = patches["size_m"]
    if size[0] != size[1] or plate["length_x_m"] != plate["length_y_m"]:
        raise ValueError(f"{path}: square patches on a square plate expected, found {size} on "
                         f"{plate['length_x_m']} x {plate['length_y_m']} m")
    counts = [0.0] * N_PATCHES
    for inp in s.get("inputs", []):
        if inp.get("kind") != "constant":
            raise ValueError(f"{path}: inputs: only constant inputs, found kind {inp.get('kind')!r}")
        for ch in inp.get("channels", range(N_PATCHES)):
            counts[ch] += float(inp["counts"])
    gain = float(patches["gain_w"])
    lx, ly = float(plate["length_x_m"]), float(plate["length_y_m"])
    return {
        "lx": lx,
        "ly": ly,
        "d": float(plate["thickness_m"]),
        "k": float(mat["conductivity_w_per_m_k"]),
        "rho": float(mat["density_kg_per_m3"]),
        "c": float(mat["specific_heat_j_per_kg_k"]),
        "h": float(loss["loss_w_per_m2_k"]),
        "t_amb": float(loss["ambient_c"]),
        "t_init": float(loss["ambient_c"]),
        "patch": float(size[0]),
        "powers": [c / PWM_FULL_COUNTS * gain for c in counts],
        "centres_m": tuple(round((2 * i + 1) / 8 * lx, 9) for i in range(4)),
        "check_times_s": tuple(float(t) for t in s["run"]["field_times_s"]),
        "t_end_s": float(s["run"]["duration_s"]),
    }


PLATE16 = load()


@dataclass
class Plate16:
    """plate16's parameters as fields (defaults from the TOML), SI units,
    temperatures in deg C; the reference solution and the peers extend it."""

    lx: float = PLATE16["lx"]
    ly: float = PLATE16["ly"]
    d: float = PLATE16["d"]
    k: float = PLATE16["k"]
    rho: float = PLATE16["rho"]
    c: float = PLATE16["c"]
    h: float = PLATE16["h"]
    t_amb: float = PLATE16["t_amb"]
    t_init: float = PLATE16["t_init"]
    patch: float = PLATE16["patch"]
    powers: list = field(default_factory=lambda: list(PLATE16["powers"]))

    def centres(self) -> np.ndarray:
        """(16, 2) patch centres, patch p = 4*row + col at (x_col, y_row)."""
        c = PLATE16["centres_m"]
        return np.array([(c[p % 4], c[p // 4]) for p in range(N_PATCHES)])
