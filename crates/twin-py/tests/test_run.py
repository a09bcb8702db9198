"""plate_twin.run: scenarios from files and dicts, overrides, errors, and
the same recording as the CLI's `twin run`."""

import os
import subprocess
import sys
import time

import numpy as np
import pytest

import plate_twin
from conftest import SCENARIOS, SMALL, interrupted_child, twin_cli


def test_run_writes_output_and_returns_it(tmp_path):
    out = tmp_path / "sub" / "r.h5"
    rec = plate_twin.run(SCENARIOS / "paper-step.toml", set={**SMALL, "run.duration_s": 20.0}, output=out)
    assert out.is_file() and rec.path == str(out)
    assert rec.time[-1] == pytest.approx(20.0, abs=0.2)
    assert plate_twin.open(out).points.shape == rec.points.shape


def test_run_without_output_keeps_a_temporary_file():
    rec = plate_twin.run(SCENARIOS / "paper-step.toml", set={**SMALL, "run.duration_s": 5.0})
    path = str(rec.path)
    assert os.path.isfile(path) and len(rec.time) > 40
    del rec
    assert not os.path.exists(path)


def test_grid_and_seed_arguments(tmp_path):
    a = plate_twin.run(SCENARIOS / "paper-step.toml", grid=(10, 8), seed=7, set={"run.duration_s": 5.0})
    b = plate_twin.run(SCENARIOS / "paper-step.toml", grid=(10, 8), seed=8, set={"run.duration_s": 5.0})
    assert a.field.shape[1:] == (8, 10)
    assert a.attrs["params"]["run.seed"] == 7
    assert not np.array_equal(a.points, b.points), "another seed, other camera noise"


def test_a_dict_scenario_runs_like_its_toml():
    sc = {
        "name": "dict-step",
        "grid": {"nx": 10, "ny": 10},
        "run": {"duration_s": 10.0, "seed": 3},
        "inputs": [{"kind": "constant", "t_start_s": 1.0, "channels": [5], "counts": 3000}],
    }
    try:
        rec = plate_twin.run(sc)
    except ValueError as e:
        pytest.fail(f"dict scenario refused: {e}")
    assert rec.attrs["params"]["scenario.name"] == "dict-step"
    assert rec.commands[-1, 5] == 3000 and rec.commands[-1, 4] == 0


def test_missing_scenario_file_is_a_filenotfounderror():
    with pytest.raises(FileNotFoundError, match="nope.toml"):
        plate_twin.run("/nonexistent/nope.toml")


def test_a_wrong_key_in_set_is_a_valueerror_naming_it():
    with pytest.raises(ValueError, match="grid.nxx"):
        plate_twin.run(SCENARIOS / "paper-step.toml", set={"grid.nxx": 60})


def test_a_bad_value_in_set_names_the_key_and_what_is_allowed():
    with pytest.raises(ValueError, match=r"grid\.nx.*allowed"):
        plate_twin.run(SCENARIOS / "paper-step.toml", set={"grid.nx": 0})


def test_not_a_scenario_is_a_valueerror():
    with pytest.raises(ValueError, match="expected a path"):
        plate_twin.run(42)


def test_the_recording_equals_the_clis(tmp_path):
    """`twin run` and plate_twin.run on the same scenario and seed write the same data."""
    env = {**os.environ, "SOURCE_DATE_EPOCH": "1700000000"}
    cli_out = tmp_path / "cli.h5"
    sets = {**SMALL, "run.duration_s": 60.0}
    args = [str(twin_cli()), "run", str(SCENARIOS / "faults.toml"), "-o", str(cli_out), "--seed", "11", "--quiet"]
    for k, v in sets.items():
        args += ["--set", f"{k}={v}"]
    subprocess.run(args, check=True, env=env, capture_output=True)
    os.environ["SOURCE_DATE_EPOCH"] = "1700000000"
    try:
        py = plate_twin.run(SCENARIOS / "faults.toml", set=sets, seed=11, output=tmp_path / "py.h5")
    finally:
        del os.environ["SOURCE_DATE_EPOCH"]
    cli = plate_twin.open(cli_out)
    np.testing.assert_array_equal(py.time, cli.time)
    np.testing.assert_array_equal(py.frame_id, cli.frame_id)
    np.testing.assert_array_equal(py.flags, cli.flags)
    np.testing.assert_array_equal(np.asarray(py.frames), np.asarray(cli.frames))
    np.testing.assert_array_equal(py.command_time, cli.command_time)
    np.testing.assert_array_equal(py.commands, cli.commands)
    np.testing.assert_array_equal(py.field_time, cli.field_time)
    np.testing.assert_array_equal(py.field, cli.field)
    np.testing.assert_equal(py.labels, cli.labels)  # NaN magnitudes compare equal
    np.testing.assert_equal(py.attrs, cli.attrs)


def test_ctrl_c_stops_a_run_and_keeps_the_recording(tmp_path):
    """SIGINT during a long run: KeyboardInterrupt within a second, and the
    recording holds what was simulated (closed cleanly, readable)."""
    out = tmp_path / "long.h5"
    code = f"""
import sys, time, plate_twin
print("running", flush=True)
try:
    plate_twin.run({str(SCENARIOS / 'paper-step.toml')!r}, set={{"run.duration_s": 1e6}}, output={str(out)!r})
except KeyboardInterrupt:
    print("interrupted", flush=True)
    sys.exit(3)
"""
    with interrupted_child(code, "running") as (proc, t_sig):
        stdout, _ = proc.communicate(timeout=30)
    assert proc.returncode == 3 and "interrupted" in stdout, (proc.returncode, stdout)
    assert time.perf_counter() - t_sig < 5.0
    rec = plate_twin.open(out)
    assert len(rec.time) > 10 and rec.time[-1] < 1e6
