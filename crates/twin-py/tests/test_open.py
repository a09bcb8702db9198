"""plate_twin.open and Recording: arrays, lazy frames, bad files."""

import subprocess
import sys

import numpy as np
import pytest

import plate_twin


def test_arrays_have_the_documented_shapes(step_recording):
    rec = plate_twin.open(step_recording)
    n = len(rec.time)
    assert n == len(rec) and n > 8.7 * 119  # 8.7 Hz for 120 s
    h, w = rec.frames.shape[1:]
    assert (h, w) == (rec.attrs["camera"]["height"], rec.attrs["camera"]["width"])
    assert rec.frames.shape[0] == n and rec.frames.dtype == np.float32
    assert rec.points.shape == (n, 16)
    assert rec.commands.shape == (len(rec.command_time), 16) and rec.commands.dtype == np.int16
    assert np.all(np.abs(rec.commands) <= 4000)
    assert rec.field.shape == (len(rec.field_time), 12, 12)
    assert rec.attrs["source"] == "twin" and rec.attrs["params"]["grid.nx"] == 12
    assert np.all(np.diff(rec.time) > 0)


def test_points_are_the_frames_at_the_measurement_pixels(step_recording):
    rec = plate_twin.open(step_recording)
    frames = rec.frames[100:110]
    for j, (x, y) in enumerate(rec.attrs["camera"]["points_px"]):
        col, row = int(np.floor(x)), int(np.floor(y))
        np.testing.assert_allclose(rec.points[100:110, j], frames[:, row, col], atol=1e-4)


def test_frame_slices_match_the_whole_array(step_recording):
    rec = plate_twin.open(step_recording)
    whole = np.asarray(rec.frames)
    assert whole.shape == rec.frames.shape
    np.testing.assert_array_equal(rec.frames[10:20], whole[10:20])
    np.testing.assert_array_equal(rec.frames[5], whole[5])
    np.testing.assert_array_equal(rec.frames[-1], whole[-1])
    np.testing.assert_array_equal(rec.frames[3:50:7], whole[3:50:7])
    np.testing.assert_array_equal(rec.frames[50:3:-5], whole[50:3:-5])
    np.testing.assert_array_equal(rec.frames[2:4, 10, 20:30], whole[2:4, 10, 20:30])
    assert rec.frames[7:7].shape == (0,) + whole.shape[1:]
    # deg C, not counts or kelvin: the scene sits near the 25 deg C ambient.
    assert abs(float(whole[0, 0, 0]) - 25.0) < 15.0
    with pytest.raises(IndexError, match="outside"):
        rec.frames[len(whole)]


def test_a_slice_reads_only_its_frames(step_recording):
    # A fresh interpreter: its peak memory after reading 10 frames must stay
    # far below what the whole file (N x H x W float32) would take.
    code = f"""
import resource, plate_twin
rec = plate_twin.open({str(step_recording)!r})
n, h, w = rec.frames.shape
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
part = rec.frames[500:510]
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(n * h * w * 4 // 1024, peak - base, part.shape[0])
"""
    whole_kib, grew_kib, got = map(int, subprocess.check_output([sys.executable, "-c", code]).split())
    assert got == 10
    assert grew_kib < whole_kib / 10, (grew_kib, whole_kib)


def test_labels_are_dicts_as_in_the_spec(fault_recording):
    labels = plate_twin.open(fault_recording).labels
    assert labels, "faults.toml has faults"
    assert set(labels[0]) == {"kind", "channel", "t_start", "t_end", "magnitude"}
    kinds = {lab["kind"] for lab in labels}
    assert "peltier_open" in kinds or "peltier_degraded" in kinds, kinds


def test_missing_file_is_an_oserror():
    with pytest.raises(OSError, match="no-such.h5"):
        plate_twin.open("/nonexistent/no-such.h5")


def test_not_a_recording_is_a_valueerror(tmp_path):
    p = tmp_path / "x.h5"
    p.write_bytes(b"not hdf5 at all" * 100)
    with pytest.raises(ValueError, match="x.h5"):
        plate_twin.open(p)


def test_to_xarray_or_a_clear_import_error(step_recording):
    rec = plate_twin.open(step_recording)
    try:
        import xarray  # noqa: F401
    except ImportError:
        with pytest.raises(ImportError, match="pip install xarray"):
            rec.to_xarray()
        return
    ds = rec.to_xarray()
    assert ds["points"].shape == rec.points.shape
    np.testing.assert_array_equal(ds["time"].values, rec.time)

