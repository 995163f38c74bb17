"""The one bridge between a long C++ call and Python (PythonHooks, python/bindings/numpy_util.h):
a progress callable that raises stops the streaming cores (rendering, the static IMU, detection)
as it stops the solvers, and Python sees that exception (KeyboardInterrupt for Ctrl-C), not an
"interrupted" from C++, a crash or a result of a run cut short."""

from __future__ import annotations

import pytest


class Stop(Exception):
    pass


def _raise_after(n: int, exc):
    calls = []

    def progress(done, total):
        calls.append(done)
        if len(calls) >= n:
            raise exc

    return progress, calls


@pytest.mark.parametrize("exc", [KeyboardInterrupt, Stop], ids=["ctrl-c", "callable-error"])
def test_rendering_stops_with_the_callables_exception(exc, tmp_path):
    from eurocalib import synthetic

    progress, calls = _raise_after(2, exc)
    with pytest.raises(exc):
        synthetic.generate(tmp_path / "s", "cam_april", seed=1, duration=3.0, supersampling=1, threads=1,
                           progress=progress)
    assert len(calls) == 2, "the callable was called again after it raised"


def test_the_static_imu_stops_with_the_callables_exception(tmp_path):
    from eurocalib import _core

    progress, calls = _raise_after(1, Stop)
    with pytest.raises(Stop):
        o = _core.ImuStaticOptions()
        o.output, o.duration_s = str(tmp_path / "static"), 3600.0
        _core.imu_static_generate(o, progress)
    assert len(calls) == 1
    assert not (tmp_path / "static" / "mav0" / "imu0" / "data.csv").exists(), "the partial CSV was kept"


def test_detection_stops_with_the_callables_exception(tmp_path):
    from eurocalib import detection, synthetic

    seq = tmp_path / "seq"
    synthetic.generate(seq, "cam_april", seed=2, duration=0.6, supersampling=1, cameras=1)
    target = detection.read_target(seq / "target.yaml")
    progress, calls = _raise_after(2, KeyboardInterrupt)
    with pytest.raises(KeyboardInterrupt):
        detection.detect_camera(seq / "mav0" / "cam0", target, options=detection.make_options(jobs=1),
                                progress=progress)
    assert len(calls) == 2
