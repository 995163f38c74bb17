"""The stated T_BS uncertainty of calibrate-imu-camera against held-out simulations with local
gravity 9.81 m/s^2 (the solver starts |g| at 9.80655 and estimates it): with white IMU noise the errors are about one
stated std; with time-correlated IMU errors that sensor.yaml does not state (Gauss-Markov, the
white noise's size, 30 ms) the correlation-robust std still covers them, the white-noise std does
not, and auto keeps the calibrated model. Short sequences over a few seeds; the bench
(bench/study_consistency_synth.py) runs the same over more seeds and longer sequences.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SEEDS = (1, 2, 3)
DURATION_S = 15.0


def _bench():
    spec = importlib.util.spec_from_file_location("study_consistency_synth", ROOT / "bench" / "study_consistency_synth.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("correlated,lo,hi", [(False, 0.5, 1.6), (True, 0.0, 2.0)])
def test_stated_std_covers_the_error(tmp_path, correlated, lo, hi):
    s = _bench().sweep(tmp_path, SEEDS, DURATION_S, correlated)
    msg = f"error/std RMS {s['rms']:.2f} (white std: {s['rms_white']:.2f}), models {s['models']}"
    print(msg)
    assert lo <= s["rms"] <= hi, msg
    assert all(m == "calibrated" for m in s["models"]), msg
    if correlated:
        # The white-noise std must be the too-confident one here, or the simulation shows nothing.
        assert s["rms_white"] > 1.3 * s["rms"], msg
