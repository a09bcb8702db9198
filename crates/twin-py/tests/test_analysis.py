"""calibrate, identify, replay, score: reports as dicts, bad input as exceptions."""

import sys
import time
import tomllib

import numpy as np
import pytest

import plate_twin
from conftest import ROOT, SCENARIOS, SMALL, interrupted_child


@pytest.fixture(scope="session")
def prbs_recording(tmp_session):
    """A PRBS run of a plate with k = 150 W/(m K), 300 s."""
    out = tmp_session / "prbs.h5"
    plate_twin.run(
        ROOT / "benches" / "prbs30.toml",
        set={"grid.nx": 20, "grid.ny": 20, "run.duration_s": 300.0, "material.conductivity_w_per_m_k": 150.0},
        output=out,
    )
    return out


def test_calibrate_finds_the_conductivity_and_writes_params(prbs_recording, tmp_path):
    out = tmp_path / "fitted.toml"
    rep = plate_twin.calibrate(prbs_recording, fit="conductivity,gain", grid=(20, 20), window=(0, 250), validate=(250, 300), output=out)
    assert rep["converged"] is True
    k = rep["parameters"]["conductivity_w_per_m_k"]["value"]
    assert k == pytest.approx(150.0, rel=0.03), k
    assert tomllib.loads(out.read_text())["material"]["conductivity_w_per_m_k"] == pytest.approx(k)
    # The fitted file drives a Twin.
    rig = plate_twin.Twin(out, grid=(12, 12))
    assert rig.advance(1.0).shape == (16,)


def test_calibrate_bad_input(prbs_recording):
    with pytest.raises(FileNotFoundError, match="nothing.h5"):
        plate_twin.calibrate("/nonexistent/nothing.h5")
    with pytest.raises(ValueError, match="wobble"):
        plate_twin.calibrate(prbs_recording, fit="conductivity,wobble")
    with pytest.raises(ValueError, match="window"):
        plate_twin.calibrate(prbs_recording, window=(100, 50))
    with pytest.raises(ValueError, match="pixels"):
        plate_twin.calibrate(prbs_recording, pixels="some")


def test_identify_returns_the_report(tmp_session):
    out = tmp_session / "ident.h5"
    # The protocol's first 700 s: channel 0 stepped alone (4 steps), coarse grid.
    plate_twin.run(
        SCENARIOS / "identification.toml",
        set={**SMALL, "run.duration_s": 700.0},
        output=out,
    )
    rep = plate_twin.identify(out)
    assert rep["model"] == "fo" and rep["channels"], rep.keys()
    g00 = rep["channels"][0]
    assert g00["input"] == 0 and g00["output"] == 0, g00
    with pytest.raises(ValueError, match=r"fo, fopdt, fo-delay"):
        plate_twin.identify(out, model="pid")
    with pytest.raises(ValueError, match=r"diag, all"):
        plate_twin.identify(out, channels="some")


def test_replay_and_score(fault_recording):
    alarms = plate_twin.replay(fault_recording, grid=(12, 12))
    assert isinstance(alarms, list)
    assert all({"t", "event", "kind", "channel", "score", "message"} <= set(a) for a in alarms)
    rep = plate_twin.score(alarms, fault_recording)
    n_faults = sum(lab["kind"] != "camera_ffc" for lab in plate_twin.open(fault_recording).labels)
    assert rep["summary"]["faults"] == n_faults
    assert rep["summary"]["detected"] >= 1, rep["summary"]


def test_score_and_replay_bad_input(fault_recording, step_recording):
    with pytest.raises(ValueError, match="alarms"):
        plate_twin.score([{"t": "soon"}], fault_recording)
    with pytest.raises(OSError):
        plate_twin.replay("/nonexistent/r.h5")
    with pytest.raises(ValueError, match="grace"):
        plate_twin.score([], fault_recording, grace=-1.0)
    rep = plate_twin.score([], fault_recording)
    assert rep["summary"]["detected"] == 0
    assert np.isfinite(rep["duration_s"])


def test_ctrl_c_stops_a_calibration(prbs_recording):
    """SIGINT during a long calibration: KeyboardInterrupt within two
    seconds, and the fit stops with it (the process burns next to no CPU
    afterwards; a fit left running in the background would use a core)."""
    code = f"""
import sys, time, plate_twin
print("calibrating", flush=True)
try:
    plate_twin.calibrate({str(prbs_recording)!r}, pixels="all", grid=(40, 40))
    print("finished", flush=True)
    sys.exit(0)
except KeyboardInterrupt:
    t = time.process_time()
    time.sleep(1.0)
    print(f"interrupted cpu_after_s={{time.process_time() - t:.3f}}", flush=True)
    sys.exit(3)
"""
    with interrupted_child(code, "calibrating") as (proc, t_sig):
        line = proc.stdout.readline()
        waited_s = time.perf_counter() - t_sig
        proc.wait(timeout=30)
    assert proc.returncode == 3 and line.startswith("interrupted"), (proc.returncode, line)
    # The line comes 1 s after the interrupt (the child's CPU measurement).
    assert waited_s < 1.0 + 2.0, waited_s
    cpu_after_s = float(line.split("cpu_after_s=")[1])
    assert cpu_after_s < 0.3, f"the fit ran on after the interrupt: {cpu_after_s} s of CPU in 1 s"
