"""eurocalib batch without solvers: plan errors with their lines, what makes a step rerun (content,
not mtime; arguments; --force; a damaged output), the hash cache, and resuming after an
interrupt. The steps are `validate` runs on a 10 s synthetic vicon_room sequence (a second each)."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import run_cli


@pytest.fixture(scope="module")
def seq(tmp_path_factory) -> Path:
    from eurocalib import synthetic

    d = tmp_path_factory.mktemp("batch_seq") / "vicon"
    synthetic.generate(d, "vicon_room", seed=1, duration=10.0, images=False)
    return d


def _errors(tmp_path, text: str) -> list:
    from eurocalib import batch
    from eurocalib.errors import InputError

    plan = tmp_path / "plan.yaml"
    plan.write_text(text)
    with pytest.raises(InputError) as e:
        batch.load_plan(plan)
    lines = str(e.value).splitlines()
    assert all(l.startswith(f"{plan}:") for l in lines), lines
    return lines


def test_schema_errors_name_the_line(tmp_path):
    lines = _errors(tmp_path, """\
runs:
  - name: a
    datset: /x
    steps:
      - validate: [--quiet, yes]
  - name: b/c
    steps: []
""")
    text = "\n".join(lines)
    assert ":2: runs.0: Additional properties are not allowed ('datset' was unexpected)" in text, text
    assert ":5: runs.0.steps.0.validate.1: True is not of type 'string', 'number'" in text, text
    assert ":6: runs.1.name: 'b/c' does not match" in text, text
    assert ":7: runs.1.steps: [] is too short" in text, text


def test_command_errors_name_the_line(tmp_path):
    lines = _errors(tmp_path, """\
runs:
  - name: a
    dataset: somewhere
    steps:
      - calibrate-imu-camra: [--target, t.yaml]
      - calibrate-imu-camera: [--target, t.yaml, --imu-modle, x]
      - validate: [-o, x]
      - synth: [--scenario, imu_april]
      - compare: ["{step:09}"]
  - name: a
    steps:
      - detect: [--target, t.yaml]
""")
    text = "\n".join(lines)
    assert ":5: runs[0].steps[0] calibrate-imu-camra: unknown command (expected one of align-groundtruth," in text
    assert ":6: runs[0].steps[1] calibrate-imu-camera: unrecognized arguments: --imu-modle x" in text, text
    assert ":7: runs[0].steps[2] validate: -o/--output is given" in text, text
    assert ":8: runs[0].steps[3] synth: cannot be a batch step" in text, text
    assert ":9: runs[0].steps[4] compare: {step:09} does not name an earlier step" in text, text
    assert ":10: runs[1].name: 'a' is also the name of runs[0]" in text, text
    assert ":12: runs[1].steps[0] detect: the command needs a dataset and runs[1] has none" in text, text
    assert len(lines) == 7, text


def test_bad_plan_exits_1_before_running_anything(tmp_path):
    plan = tmp_path / "plan.yaml"
    plan.write_text("runs:\n  - name: a\n    steps: [frobnicate]\n")
    proc = run_cli("batch", plan, "-o", tmp_path / "out", check=1)
    assert f"{plan}:3: runs[0].steps[0] frobnicate: unknown command" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "out").exists()
    proc = run_cli("batch", tmp_path / "none.yaml", "-o", tmp_path / "out", check=1)
    assert f"PLAN.yaml {tmp_path / 'none.yaml'}: no such file or folder" in proc.stderr, proc.stderr


def _plan(seq: Path, extra_quiet=False) -> dict:
    return {"runs": [{"name": "one", "dataset": str(seq), "steps": ["validate"]},
                     {"name": "two", "dataset": str(seq), "steps": [{"validate": ["--quiet"] if extra_quiet else []}]}]}


def _statuses(lines: list) -> dict:
    return {l.split(": ")[0]: l.split(": ")[1] for l in lines if ": " in l and not l.startswith("batch")
            and not l.endswith(": start")}


def test_what_makes_a_step_rerun(seq, tmp_path):
    from eurocalib import batch

    out = tmp_path / "out"
    lines = []
    r = batch.run(_plan(seq), out, jobs=2, log=lines.append)
    assert r.exit_status == 0 and r.steps_run == 2 and [o.status for o in r.runs] == ["ok", "ok"], lines
    report = json.loads((out / "two" / "01-validate" / "report.json").read_text())
    assert report["valid"] is True

    def again(**kw):
        lines.clear()
        res = batch.run(kw.pop("plan", _plan(seq)), out, jobs=2, log=lines.append, **kw)
        return res, _statuses(lines)

    # A new mtime on unchanged content: nothing reruns (the hash, not the mtime, decides).
    imu = seq / "mav0" / "imu0" / "data.csv"
    st = imu.stat()
    os.utime(imu, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    res, s = again()
    assert res.steps_run == 0 and res.steps_skipped == 2, s
    # Changed arguments: only that step.
    res, s = again(plan=_plan(seq, extra_quiet=True))
    assert s["one/01-validate"] == "skipped (up to date)" and s["two/01-validate"].startswith("finished"), s
    # Changed content of the dataset (same size): every step on it.
    rows = imu.read_text().split("\n")
    rows[1] = re.sub(r"(\d)(\D*)$", lambda m: str((int(m.group(1)) + 1) % 10) + m.group(2), rows[1])
    imu.write_text("\n".join(rows))
    res, s = again()
    assert res.steps_run == 2, s
    # A damaged output: that step.
    (out / "two" / "01-validate" / "report.json").write_text("{}")
    res, s = again()
    assert [k for k, v in s.items() if v.startswith("finished")] == ["two/01-validate"], s
    assert json.loads((out / "two" / "01-validate" / "report.json").read_text())["valid"] is True
    # --force: all.
    res, s = again(force=True)
    assert res.steps_run == 2 and res.steps_skipped == 0, s


def test_hash_cache_reads_no_unchanged_file(tmp_path, monkeypatch):
    from eurocalib import batch

    d = tmp_path / "d"
    (d / "sub").mkdir(parents=True)
    (d / "a.bin").write_bytes(os.urandom(3 << 20))
    (d / "sub" / "b.txt").write_text("b")
    h1 = batch._Hasher({})
    first = h1.path(str(d))
    reads = []
    real = batch.hashing._sha256_file
    monkeypatch.setattr(batch.hashing, "_sha256_file", lambda p: reads.append(p) or real(p))
    h2 = batch._Hasher(dict(h1.used))
    assert h2.path(str(d)) == first and reads == []
    (d / "sub" / "b.txt").rename(d / "sub" / "c.txt")  # same bytes, another name: another folder hash
    assert batch._Hasher(dict(h1.used)).path(str(d)) != first
    import hashlib

    assert h1.used[str(d / "a.bin")][2] == hashlib.sha256((d / "a.bin").read_bytes()).hexdigest()


def _start_batch_after_its_first_step(plan, out, **popen):
    """`eurocalib batch PLAN -o OUT --jobs 1` started (Popen keywords popen) and returned once its
    manifest lists a finished step, or once it has ended (at most 300 s)."""
    proc = subprocess.Popen([sys.executable, "-m", "eurocalib.cli", "batch", str(plan), "-o", str(out), "--jobs", "1"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **popen)
    manifest = out / "manifest.json"
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None:
        if manifest.is_file() and json.loads(manifest.read_text())["steps"]:
            break
        time.sleep(0.05)
    return proc


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupted_batch_resumes_where_it_stopped(seq, tmp_path, sig):
    plan = tmp_path / "plan.yaml"
    steps = "\n".join("      - validate" for _ in range(4))
    plan.write_text(f"runs:\n  - name: r\n    dataset: {seq}\n    steps:\n{steps}\n")
    out = tmp_path / "out"
    proc = _start_batch_after_its_first_step(plan, out)
    manifest = out / "manifest.json"
    proc.send_signal(sig)  # this process only: batch stops its steps itself
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stdout + stderr
    done = sorted(json.loads(manifest.read_text())["steps"])
    assert 1 <= len(done) < 4, stdout
    assert "r/" in stdout and "interrupted" in stdout and "Traceback" not in stderr, stdout + stderr
    assert not (out / "r" / ".partial").exists(), "a staging folder was left"
    row = (out / "summary.csv").read_text().splitlines()[1].split(",")
    assert row[:2] == ["r", "interrupted"]
    proc2 = run_cli("batch", plan, "-o", out, "--jobs", "1", check=0)
    for step in done:
        assert f"{step}: skipped (up to date)" in proc2.stdout, proc2.stdout
    assert proc2.stdout.count("finished in") == 4 - len(done), proc2.stdout
    assert sorted(json.loads(manifest.read_text())["steps"]) == [f"r/{i:02d}-validate" for i in range(1, 5)]


def test_a_failing_step_fails_its_run_alone_and_runs_again_next_time(seq, tmp_path):
    from eurocalib import batch

    broken = tmp_path / "broken"
    shutil.copytree(seq, broken)
    (broken / "mav0" / "imu0" / "sensor.yaml").write_text("sensor_type: imu\nrate_hz: [200]\n")
    plan = {"runs": [{"name": "bad", "dataset": str(broken), "steps": ["validate", "validate"]},
                     {"name": "good", "dataset": str(seq), "steps": ["validate"]}]}
    out = tmp_path / "out"
    for call in range(2):
        lines = []
        r = batch.run(plan, out, jobs=2, log=lines.append)
        assert r.exit_status == 1
        bad, good = r.runs
        assert good.status == "ok" and bad.status == "failed" and bad.failed_step == "01-validate", lines
        assert "INVALID" in bad.message and [s.status for s in bad.steps] == ["failed", "not run"], bad
        assert any(l.startswith("bad/01-validate: FAILED after") for l in lines), lines
        # the failed step's output landed (to be read) but is not recorded: it runs again
        assert (out / "bad" / "01-validate" / "report.json").is_file()
        assert "bad/01-validate" not in json.loads((out / "manifest.json").read_text())["steps"]
        assert r.steps_run == (2 if call == 0 else 1) and r.steps_skipped == call
    row = (out / "summary.csv").read_text().splitlines()[1]
    assert row.startswith("bad,failed,") and "bad/01-validate.log" in row, row


def test_a_worker_with_another_install_fails_its_steps(seq, tmp_path):
    from eurocalib import batch

    task = {"cache": {}, "final": str(tmp_path / "f"), "staging": str(tmp_path / ".f.partial"),
            "log": str(tmp_path / "f.log"), "check_tool": True, "fingerprint": "not-this-install"}
    res = batch.execute_step(task)
    assert res["status"] == "failed" and "differs from the one that started the batch" in res["message"], res
    assert not res["ran"] and not (tmp_path / "f").exists()


@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # tornado's, inside distributed 2022.12
def test_dask_engine_on_an_existing_cluster(seq, tmp_path):
    distributed = pytest.importorskip("distributed")
    import logging

    from eurocalib import batch

    plan = {"runs": [{"name": n, "dataset": str(seq), "steps": ["validate"]} for n in ("a", "b")]}
    batch.run(plan, tmp_path / "local", jobs=2, log=lambda l: None)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=True, dashboard_address=None,
                                  silence_logs=logging.ERROR) as cluster:
        lines = []
        r = batch.run(plan, tmp_path / "dask", engine="dask", scheduler=cluster.scheduler_address, log=lines.append)
    assert r.exit_status == 0 and r.steps_run == 2, lines
    assert f"dask at {cluster.scheduler_address}, 2 worker threads" in lines[0], lines[0]
    for n in ("a", "b"):
        rel = Path(n) / "01-validate" / "report.json"
        assert (tmp_path / "dask" / rel).read_bytes() == (tmp_path / "local" / rel).read_bytes()


def test_one_batch_per_output_folder(seq, tmp_path):
    import fcntl

    from eurocalib import batch
    from eurocalib.errors import InputError

    out = tmp_path / "out"
    out.mkdir()
    with open(out / ".lock", "a") as held:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(InputError, match="another eurocalib batch is running on this folder"):
            batch.run({"runs": [{"name": "a", "dataset": str(seq), "steps": ["validate"]}]}, out, log=lambda l: None)
    assert not (out / "a").exists()


def test_what_batch_supplies_to_each_step(tmp_path):
    from eurocalib import batch

    plan = tmp_path / "plan.yaml"
    plan.write_text("""\
runs:
  - name: r
    dataset: data/seq
    steps:
      - detect: [--target, t.yaml]
      - calibrate-imu-camera: [--target, t.yaml, --detections, "{step:01}"]
      - align-groundtruth: [--sensor, vicon0]
      - imu-noise: [--threads, 2]
      - compare: [ref, --detections, "{previous}/x"]
""")
    p = batch.load_plan(plan)
    commands = batch._commands()
    r = p.runs[0]
    folders = {s.index: Path("OUT/r") / s.folder for s in r.steps}
    argv = [batch._assemble(commands[s.command], s, r.dataset_path, Path("STAGE"),
                            folders.get(s.index - 1), folders) for s in r.steps]
    ds = str(tmp_path / "data" / "seq")
    assert p.base == tmp_path and r.dataset_path == tmp_path / "data" / "seq"
    assert argv[0] == ["detect", ds, "--target", "t.yaml", "-o", "STAGE"]
    assert argv[1] == ["calibrate-imu-camera", ds, "--target", "t.yaml", "--detections", "OUT/r/01-detect",
                       "--threads", "1", "-o", "STAGE"]
    assert argv[2] == ["align-groundtruth", ds, "--sensor", "vicon0", "-o", "STAGE"]  # a command without --threads
    assert argv[3] == ["imu-noise", ds, "--threads", "2", "-o", "STAGE"]  # the step's own count
    assert argv[4] == ["compare", "OUT/r/04-imu-noise", "ref", "--detections", "OUT/r/04-imu-noise/x", "-o", "STAGE"]


def test_compare_over_its_tolerances_fails_the_run_with_its_verdict(seq, tmp_path):
    import shutil

    import numpy as np

    from eurocalib import _core, batch
    from eurocalib.geometry import rotvec_to_rot

    # the candidate: the truth with vicon0's T_BS turned by 0.01 deg (a placeholder T_BS, as the
    # synth dataset's own, is not compared)
    cand = tmp_path / "cand"
    shutil.copytree(seq / "truth", cand)
    y = cand / "mav0" / "vicon0" / "sensor.yaml"
    s = _core.read_sensor_yaml(str(y))
    T = np.array(s.T_BS)
    T[:3, :3] = rotvec_to_rot(np.radians([0.01, 0.0, 0.0])) @ T[:3, :3]
    s.T_BS = T
    _core.write_sensor_yaml(str(y), s)
    (tmp_path / "tol.yaml").write_text("rotation_deg: 0.001\n")
    plan = tmp_path / "plan.yaml"
    plan.write_text(f"runs:\n  - name: c\n    dataset: {cand}\n    steps:\n"
                    "      - compare: [" + str(seq / "truth") + ", --tolerances, tol.yaml]\n")
    r = batch.run(plan, tmp_path / "out", log=lambda l: None)
    o = r.runs[0]
    assert r.exit_status == 1 and o.status == "failed" and o.failed_step == "01-compare"
    # the candidate is the run's dataset, the reference the truth
    assert o.message.startswith("exceeded: vicon0 rotation_deg = ") and "> 0.001" in o.message, o.message
    import csv

    with open(tmp_path / "out" / "summary.csv", newline="") as f:
        header, row = list(csv.reader(f))
    summary = dict(zip(header, row))
    assert summary["compare.verdict"] == "differ" and summary["compare.tolerances"] == "exceeded", summary


def test_sigint_to_the_process_group_of_a_batch_without_a_terminal_exits_130(seq, tmp_path):
    """`eurocalib batch ... &` from a script: SIGINT arrives ignored, and a SIGINT to the whole
    process group (what a job scheduler or `kill -INT -PGID` sends) reaches the batch and every
    step at once. The batch stops and says so with 130, never 0."""
    plan = tmp_path / "plan.yaml"
    steps = "\n".join("      - validate" for _ in range(6))
    plan.write_text(f"runs:\n  - name: r\n    dataset: {seq}\n    steps:\n{steps}\n")
    out = tmp_path / "out"
    proc = _start_batch_after_its_first_step(plan, out, stdin=subprocess.DEVNULL, start_new_session=True,
                                             preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    manifest = out / "manifest.json"
    os.killpg(proc.pid, signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stdout + stderr
    assert "interrupted" in stdout and "Traceback" not in stderr, stdout + stderr
    assert len(json.loads(manifest.read_text())["steps"]) < 6
