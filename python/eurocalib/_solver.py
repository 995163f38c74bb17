"""What the solver API modules (cameras, camera_imu) share: a _core options object set
from keyword arguments, the call into _core, and the result with the trust it states.

A solver's result keeps the binding's dict (`raw`) in SI units (rad, m, s, px); the reports turn
it into degrees and millimetres where people read them. `problems` make a result unusable (the
command exits 1 and marks its files untrusted); `warnings` are findings a user should read that
do not invalidate it (calib/solvers/common.h, Trust).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from eurocalib.errors import InputError, OptionError


def set_options(options, **fields):
    """Set each field (None keeps the default) on a _core options object and check it: an unknown
    name raises TypeError, a value its C++ Check() refuses raises InputError."""
    for k, v in fields.items():
        if v is None:
            continue
        if not hasattr(options, k):
            raise TypeError(f"unknown option {k!r}")
        setattr(options, k, v)
    try:
        options.check()
    except ValueError as e:
        # "CameraImuOptions: knot_spacing_s must be ..." / "AprilGridOptions.min_tag_px must be ..."
        m = re.match(r"\s*\w+Options[:.]\s*(\w+)", str(e))
        raise OptionError(str(e), m.group(1) if m else None) from None
    return options


def call(solve, *args, progress=None) -> dict:
    """Run a _core solver. progress: None or a callable given a dict {stage, stage_index,
    num_stages, iteration, max_iterations, cost} at each stage start and Ceres iteration (an
    exception it raises stops the run and propagates). Malformed input (ValueError) and a problem
    the solver cannot start on (RuntimeError, e.g. no frames overlapping the IMU) raise
    InputError; Ctrl-C raises KeyboardInterrupt (translated once, in _core)."""
    try:
        return solve(*args, progress=progress)
    except ValueError as e:
        raise InputError(str(e)) from None
    except RuntimeError as e:
        raise InputError(f"calibration could not start: {e}") from None


@dataclass
class SolverResult:
    """The binding's result dict and the trust it states."""

    raw: dict

    @property
    def problems(self) -> list:
        return list(self.raw["problems"])

    @property
    def warnings(self) -> list:
        return list(self.raw["warnings"])

    @property
    def usable(self) -> bool:
        return not self.raw["problems"]

    @property
    def status(self) -> str:
        """report.json's status: untrusted (a problem), warning (a warning only) or ok."""
        return "untrusted" if self.problems else ("warning" if self.warnings else "ok")

    @property
    def status_reason(self) -> list:
        return self.problems + self.warnings
