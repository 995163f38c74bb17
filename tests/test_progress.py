"""Progress on a terminal: a calibrate-imu-camera run whose stderr is a pseudo-terminal shows the
solver's stage names and Ceres iterations while it runs; with stderr a pipe, or with the global
--quiet, it shows none. The run: 6 s of `synth --scenario imu_april` corners (no images), one camera.
"""

from __future__ import annotations

import os
import re
import select
import subprocess
import sys
import time

import pytest

STAGES = ["target poses (PnP)", "time offset and rotation", "spline initialisation", "trajectory solve",
          "full solve", "covariance"]


@pytest.fixture(scope="module")
def imucam_args(tmp_path_factory):
    from eurocalib import synthetic

    tmp = tmp_path_factory.mktemp("progress")
    seq = tmp / "seq"
    synthetic.generate(seq, "imu_april", seed=11, duration=6.0, images=False)
    synthetic.noisy_detections(seq, tmp / "det", ["cam0"], sigma_px=0.3, seed=11)
    return tmp, ["calibrate-imu-camera", str(seq), "--target", str(seq / "target.yaml"), "--detections",
                 str(tmp / "det"), "--intrinsics-from", str(seq / "truth"), "--cameras", "cam0", "--no-plots",
                 "--force"]


def _env():
    env = dict(os.environ)
    env.pop("EUROCALIB_PROGRESS", None)
    return env


def _run_on_pty(argv):
    """Run the CLI with stderr on a pseudo-terminal; returns (exit status, [(seconds since start,
    text read, whether the process was still running)])."""
    import pty

    master, slave = pty.openpty()
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "eurocalib.cli", *argv], stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=slave, env=_env())
    os.close(slave)
    chunks = []
    try:
        while True:
            ready, _, _ = select.select([master], [], [], 120)
            if not ready:
                raise AssertionError("no output from the run for 120 s")
            try:
                data = os.read(master, 65536)
            except OSError:  # EIO: the child closed the terminal
                break
            if not data:
                break
            chunks.append((time.monotonic() - t0, data.decode(errors="replace"), proc.poll() is None))
    finally:
        os.close(master)
        proc.stdout.read()
        proc.wait(timeout=120)
    return proc.returncode, chunks


def test_a_terminal_shows_stages_and_iterations_as_they_come(imucam_args):
    tmp, argv = imucam_args
    status, chunks = _run_on_pty([*argv, "-o", str(tmp / "tty")])
    assert status == 0, "".join(c for _, c, _ in chunks)[-2000:]
    text = "".join(c for _, c, _ in chunks)
    for k, stage in enumerate(STAGES):
        # the total is 6, or 8 under --imu-model auto (the second solve's stages, run when the score test rejects)
        assert re.search(rf"calibrate-imu-camera: stage {k + 1}/(6|8) {re.escape(stage)}", text), text[-2000:]
        assert f"calibrate-imu-camera: {stage} done in " in text, text[-2000:]
    # each solve's first iteration is drawn at once, later ones at most every 50 ms
    solving = [re.search(rf"{s} solve, iteration \d+ of at most \d+, cost", text) for s in ("trajectory", "full")]
    assert all(solving), text[-2000:]
    # as they come: the first stages and the solver iterations were on the terminal while the
    # run was still going, in the order they ran
    live = "".join(c for _, c, running in chunks if running)
    assert re.search(r"stage 1/(6|8) target poses \(PnP\)", live) and "trajectory solve, iteration " in live, live[-2000:]
    assert live.index("trajectory solve, iteration ") < live.index("full solve, iteration ")


@pytest.mark.parametrize("how", ["pipe", "quiet"])
def test_no_progress_without_a_terminal_or_with_quiet(imucam_args, how):
    tmp, argv = imucam_args
    if how == "pipe":
        proc = subprocess.run([sys.executable, "-m", "eurocalib.cli", *argv, "-o", str(tmp / how)],
                              capture_output=True, text=True, env=_env(), timeout=300)
        status, err = proc.returncode, proc.stderr
    else:  # the global option, before the command, on a terminal
        status, chunks = _run_on_pty(["--quiet", *argv, "-o", str(tmp / how)])
        err = "".join(c for _, c, _ in chunks)
    assert status == 0, err[-2000:]
    assert "stage 1/" not in err and "iteration" not in err and " done in " not in err, err[-2000:]
    assert (tmp / how / "report.json").is_file()


def test_stage_progress_is_silent_when_disabled_and_draws_when_forced(monkeypatch, capsys):
    """The helper itself: EUROCALIB_PROGRESS=1 forces it on a non-terminal, set_quiet wins over it."""
    from eurocalib import util as _util

    def feed(show):
        with show:
            show({"stage": "solve", "stage_index": 0, "num_stages": 1, "iteration": -1, "max_iterations": 0,
                  "cost": 0.0})
            for i in range(3):
                show({"stage": "solve", "stage_index": 0, "num_stages": 1, "iteration": i, "max_iterations": 9,
                      "cost": 10.0 - i})

    monkeypatch.setenv("EUROCALIB_PROGRESS", "1")
    feed(_util.StageProgress("x", min_interval=0.0))
    err = capsys.readouterr().err
    assert "x: stage 1/1 solve, iteration 2 of at most 9, cost 8" in err and "x: solve done in " in err
    assert "2 iterations" in err
    previous = _util.set_quiet(True)
    try:
        feed(_util.StageProgress("x"))
    finally:
        _util.set_quiet(previous)
    assert capsys.readouterr().err == ""
