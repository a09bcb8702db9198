"""Calibrate the twin against a recording and read the report.

A PRBS run of a plate whose conductivity is 150 W/(m K) (the default
twin assumes another value) stands in for a rig's recording; the fit
recovers k and the module gains with uncertainties, writes a parameter
file, and a Twin built from it predicts the held-out window.

    python examples/python/calibrate.py [out/dir]
"""

import json
import pathlib
import sys

import plate_twin

ROOT = pathlib.Path(__file__).resolve().parents[2]


def main():
    out = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "out/python-calibrate")
    out.mkdir(parents=True, exist_ok=True)
    rec = plate_twin.run(
        ROOT / "benches" / "prbs30.toml",
        set={"grid.nx": 24, "grid.ny": 24, "run.duration_s": 400.0, "material.conductivity_w_per_m_k": 150.0},
        output=out / "cal.h5",
    )
    print(rec)
    rep = plate_twin.calibrate(
        rec.path, fit="conductivity,gain", grid=(24, 24), window=(0, 300), validate=(300, 400), output=out / "fitted.toml"
    )
    k = rep["parameters"]["conductivity_w_per_m_k"]
    print(
        f"{'converged' if rep['converged'] else 'NOT converged'} after {rep['iterations']} iterations "
        f"in {rep['wall_s']:.1f} s: k = {k['value']:.2f} +/- {k['std']:.2f} W/(m K) (true 150)"
    )
    gains = [g["value"] for g in rep["parameters"]["gain_w"]]
    print("module gains, W:", " ".join(f"{g:.3f}" for g in gains))
    print(f"fit RMSE {rep['fit']['rmse_k']:.4f} K; validation RMSE {rep['validation']['rmse_k']:.4f} K")
    for w in rep.get("warnings", []):
        print("warning:", w)
    (out / "calibration.json").write_text(json.dumps(rep, indent=2))
    rig = plate_twin.Twin(out / "fitted.toml", grid=(24, 24), model="reduced")
    rig.command([2000] * 16)
    print("fitted twin, 60 s at 2000 counts:", rig.advance(60.0).round(2))
    print(f"-> {out / 'fitted.toml'}, {out / 'calibration.json'}")


if __name__ == "__main__":
    main()
