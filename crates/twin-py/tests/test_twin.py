"""plate_twin.Twin: commands, time, camera, faults, errors, and the
Python PI loop against the shipped paper-step scenario."""

import pathlib
import sys

import numpy as np
import pytest

import plate_twin
from conftest import ROOT, SCENARIOS

sys.path.insert(0, str(ROOT / "examples" / "python"))
import pi_step  # noqa: E402


def small_twin(**kw):
    return plate_twin.Twin(grid=(12, 12), seed=1, **kw)


def test_advance_returns_16_points_and_moves_time():
    rig = small_twin()
    assert rig.time == 0.0 and rig.frame is not None and rig.points.shape == (16,)
    y = rig.advance(2.0)
    assert y.shape == (16,) and rig.time == pytest.approx(2.0)
    assert 16 <= rig.frames_taken <= 19  # 8.7 Hz, t = 0 included
    assert rig.frame.shape == (60, 80) and rig.frame.dtype == np.float32
    assert rig.frame_time <= rig.time < rig.next_frame_time
    # At rest the plate sits at ambient (25 deg C) within the camera noise.
    assert np.all(np.abs(y - 25.0) < 0.5)


def test_heating_one_channel_heats_its_point_most():
    rig = small_twin()
    rig.set(5, 4000)
    rig.advance(30.0)
    rise = rig.true_points - 25.0
    assert rise[5] > 0.5 and rise[5] == rise.max()
    assert rig.commands[5] == 4000 and rig.commands[4] == 0


def test_commands_out_of_range_are_valueerrors_naming_the_channel():
    rig = small_twin()
    with pytest.raises(ValueError, match=r"channel 3: found 4001"):
        rig.command([0, 0, 0, 4001] + [0] * 12)
    with pytest.raises(ValueError, match="found 15 values"):
        rig.command([0] * 15)
    with pytest.raises(ValueError, match=r"channel 16: allowed: 0\.\.15"):
        rig.set(16, 100)
    with pytest.raises(ValueError, match=r"channel 2: found -5000"):
        rig.set(2, -5000)
    with pytest.raises(ValueError, match="advance"):
        rig.advance(-1.0)


def test_an_open_peltier_does_not_heat():
    healthy, broken = small_twin(), small_twin()
    broken.inject("peltier_open", 5)
    for rig in (healthy, broken):
        rig.set(5, 4000)
        rig.advance(20.0)
    assert healthy.true_points[5] - 25.0 > 0.4
    assert abs(broken.true_points[5] - 25.0) < 0.1
    assert broken.labels[0]["kind"] == "peltier_open" and broken.labels[0]["channel"] == 5


def test_unknown_fault_kind_lists_the_allowed_ones():
    with pytest.raises(ValueError, match="peltier_open"):
        small_twin().inject("melted", 3)


def test_context_manager_stops_and_closes():
    with small_twin() as rig:
        rig.command([1000] * 16)
        rig.advance(1.0)
    assert np.all(rig.commands == 0)
    with pytest.raises(ValueError, match="closed"):
        rig.advance(1.0)


def test_reduced_and_full_models_agree():
    full, reduced = small_twin(), small_twin(model="reduced")
    for rig in (full, reduced):
        rig.command([3000] * 8 + [-2000] * 8)
        rig.advance(20.0)
    np.testing.assert_allclose(reduced.true_points, full.true_points, atol=0.05)


def test_bad_model_and_missing_params_file():
    with pytest.raises(ValueError, match="reduced"):
        plate_twin.Twin(model="fast")
    with pytest.raises(FileNotFoundError, match="fitted.toml"):
        plate_twin.Twin("/nonexistent/fitted.toml")


def test_help_tells_a_student_what_to_do():
    doc = plate_twin.Twin.__doc__
    for word in ("command", "advance", "points", "inject", "reduced", "with"):
        assert word in doc, word


def test_python_pi_reaches_the_scenarios_temperatures():
    """The Python PI around Twin against paper-step.toml's own PI: same rig,
    gains, setpoint and seed; after 300 s (coarse grid for speed) every
    point's mean over the last 60 s agrees within the camera noise."""
    t, y, _ = pi_step.closed_loop(300.0, set={"grid.nx": 16, "grid.ny": 16})
    rec = plate_twin.run(SCENARIOS / "paper-step.toml", set={"grid.nx": 16, "grid.ny": 16, "run.duration_s": 300.0})
    mine = y[t >= 240.0].mean(axis=0)
    ref = rec.points[rec.time >= 240.0].mean(axis=0)
    assert np.all(np.abs(ref - 38.0) < 0.3), ref  # the step reached ambient + 13 K
    noise = 0.05  # camera.noise_std_k of the scenario
    np.testing.assert_allclose(mine, ref, atol=noise)


@pytest.mark.parametrize("model", ["full", "reduced"])
def test_reading_frames_or_not_gives_the_same_points(model):
    # The twin synthesizes only the points each frame and builds the image
    # when .frame is read; the noise of every pixel is drawn either way.
    sc = {"camera": {"ffc_interval_s": 5.0, "ffc_first_s": 2.0}, "grid": {"nx": 12, "ny": 12}}
    reader, skipper = (plate_twin.Twin(scenario=sc, seed=7, model=model) for _ in range(2))
    for rig in (reader, skipper):
        rig.command([3000] * 16)
    for k in range(120):
        a = reader.advance(1 / 8.7)
        frame = reader.frame
        b = skipper.advance(1 / 8.7)
        assert np.array_equal(a, b), f"frame {k}: {a} != {b}"
        assert frame.shape == (60, 80) and np.isfinite(frame).all()
        assert all((frame == np.float32(v)).any() for v in a), f"frame {k}: the points are not in the image"
    # The image built after 120 unread frames is the one read every frame.
    assert np.array_equal(reader.frame, skipper.frame)
