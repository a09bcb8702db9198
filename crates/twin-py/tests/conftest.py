"""Shared fixtures: small recordings made once per session by plate_twin.run."""

import contextlib
import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest

import plate_twin

ROOT = pathlib.Path(__file__).resolve().parents[3]
SCENARIOS = ROOT / "scenarios"

# Coarse grid, short runs: the physics is the crates' (tested in Rust);
# here the wiring is under test, and the CI cost stays small.
SMALL = {"grid.nx": 12, "grid.ny": 12}


def python_child(code: str) -> subprocess.Popen:
    """`python -c code` with stdout piped and Ctrl-C at its default: a
    process started in the background of a non-interactive shell (a CI
    runner's `cmd &`) ignores SIGINT, its children inherit that, and
    Python then installs no KeyboardInterrupt handler at all."""
    return subprocess.Popen(
        [sys.executable, "-c", code],
        stdout=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )


@contextlib.contextmanager
def interrupted_child(code: str, ready: str):
    """Ctrl-C in the middle of a long call: runs `code` in a `python_child`,
    waits for its `ready` line, then 1.5 s more (the call under way:
    imports can take seconds on a busy machine), sends SIGINT and yields
    (the child, the signal's `time.perf_counter()`). Kills the child on the
    way out: one that ignored the signal must not outlive the test."""
    proc = python_child(code)
    try:
        assert proc.stdout.readline().strip() == ready
        time.sleep(1.5)
        t_sig = time.perf_counter()
        proc.send_signal(signal.SIGINT)
        yield proc, t_sig
    finally:
        proc.kill()


def twin_cli() -> pathlib.Path:
    """The `twin` binary cargo built (PLATE_TWIN_CLI overrides)."""
    env = os.environ.get("PLATE_TWIN_CLI")
    candidates = [pathlib.Path(env)] if env else [ROOT / "target" / p / "twin" for p in ("debug", "release")]
    found = [c for c in candidates if c.is_file()]
    if not found:
        pytest.fail(f"no twin binary at {[str(c) for c in candidates]}: run `cargo build -p twin-cli` first")
    return max(found, key=lambda p: p.stat().st_mtime)


@pytest.fixture(scope="session")
def tmp_session(tmp_path_factory):
    return tmp_path_factory.mktemp("plate-twin")


@pytest.fixture(scope="session")
def step_recording(tmp_session):
    """paper-step, 120 s on 12 x 12: a closed-loop step with a field."""
    out = tmp_session / "step.h5"
    plate_twin.run(SCENARIOS / "paper-step.toml", set={**SMALL, "run.duration_s": 120.0}, output=out)
    return out


@pytest.fixture(scope="session")
def fault_recording(tmp_session):
    """faults.toml on 12 x 12: labels for replay and score."""
    out = tmp_session / "faults.h5"
    plate_twin.run(SCENARIOS / "faults.toml", set=SMALL, output=out)
    return out
