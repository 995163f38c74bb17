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

