"""Shared pytest fixtures: the real data beside the project, and running the CLI."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SHARED_DATA = Path(os.environ.get("EUROCALIB_SHARED_DATA", ROOT.parent / "shared" / "data"))


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """../shared/data, or skip naming the missing path."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real data not found at {SHARED_DATA} (set EUROCALIB_SHARED_DATA)")
    return SHARED_DATA


V2_03 = "euroc/V2_03_difficult"


def trimmed_v2_03(shared_data, dst, seconds):
    """The first `seconds` of V2_03 (IMU, raw Vicon, shipped ground truth) written with our io."""
    import shutil

    from eurocalib import _core

    src = shared_data / V2_03 / "mav0"
    for name, kind in (("imu0", "imu"), ("vicon0", "pose"), ("state_groundtruth_estimate0", "groundtruth")):
        d = dst / "mav0" / name
        d.mkdir(parents=True)
        shutil.copy(src / name / "sensor.yaml", d / "sensor.yaml")
        t = _core.read_timed_table(str(src / name / "data.csv"), kind)
        if name == "imu0":
            t_end = t["t_ns"][0] + int(seconds * 1e9)
        keep = t["t_ns"] <= t_end
        _core.write_timed_table(str(d / "data.csv"), kind, t["t_ns"][keep], t["values"][keep])
    return dst


@pytest.fixture(scope="session")
def v2_03_40s(shared_data, tmp_path_factory) -> Path:
    """The first 40 s of V2_03 (align-groundtruth's and verify's real-data tests share it)."""
    return trimmed_v2_03(shared_data, tmp_path_factory.mktemp("v203"), 40.0)


def run_cli(*args, check=None, timeout=900, env=None):
    """Run `python -m eurocalib.cli ARGS` in a subprocess; returns CompletedProcess.

    check: expected exit status (asserted with the output in the message) or None.
    """
    proc = subprocess.run(
        [sys.executable, "-m", "eurocalib.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, **(env or {})},
    )
    if check is not None:
        assert proc.returncode == check, (
            f"exit {proc.returncode} != {check}\nstdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
        )
    return proc


@pytest.fixture
def cli():
    return run_cli


@pytest.fixture
def small_disk(tmp_path):
    """small_disk(kb): a tmpfs of that size (root only) for full-disk cases; skips where it cannot
    be mounted. Unmounted after the test."""
    mounted = []

    def make(kb: int):
        mnt = tmp_path / f"disk{len(mounted)}"
        mnt.mkdir()
        if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={kb}k", "tmpfs", str(mnt)],
                                               capture_output=True).returncode:
            pytest.skip("cannot mount a small tmpfs here (needs root)")
        mounted.append(mnt)
        return mnt

    yield make
    for mnt in mounted:
        subprocess.run(["umount", str(mnt)], check=True)


@pytest.fixture
def python_sigint():
    """Python's own SIGINT handler (KeyboardInterrupt) for a test that interrupts itself: a run
    started in the background of a non-interactive shell, as CI may start it, inherits SIGINT
    ignored, and Python then installs no handler, so such a signal would never arrive."""
    import signal

    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)

