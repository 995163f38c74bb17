"""The promises every command keeps through the one runner (eurocalib/commands/_runner.py), checked
for every command of the registry from what it declares (its SPEC: inputs, output, ranges), so
that a new command gets these cases without a line here: a non-empty output folder refused
without --force, an output folder that is, lies inside or contains an input refused, a missing
input refused naming its option before any work, an option out of its range a usage error (exit 2)
naming the option. The inputs are placeholders that any real work would reject: an answer that
names the refused output or input shows that it came before the work. Then the cases that need
a real run: a full disk (import-bag, export-bag, imu-noise) and a signal to the process group."""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import run_cli

from eurocalib import cli, registry
from eurocalib.commands import _runner


def _specs():
    out = []
    for c in registry.commands():
        out.append(pytest.param(c, importlib.import_module(c.run.__module__).SPEC, id=c.name))
    return out


def run(capfd, *args) -> tuple[int, str]:
    """eurocalib ARGS in this process: (exit status, stderr); a traceback fails the test."""
    code = cli.main([str(a) for a in args])
    err = capfd.readouterr().err
    assert "Traceback" not in err, err
    return code, err


def placeholders(folder: Path, spec) -> dict:
    """An existing path for every input the command declares: a folder holding an empty mav0/."""
    paths = {}
    for attr in spec.inputs:
        p = folder / attr
        (p / "mav0").mkdir(parents=True)
        paths[attr] = p
    return paths


def argv(command, spec, inputs: dict, output, **options) -> list:
    """The command line of COMMAND with INPUTS (attribute -> path), OUTPUT at its place, a choice
    or a placeholder for any other required argument, and OPTIONS (option -> value)."""
    positionals, flags = [], []
    for a in command.parser()._actions:
        if isinstance(a, argparse._HelpAction) or a.dest == "quiet":
            continue
        value = inputs.get(a.dest, output if a.dest == spec.output else None)
        if value is None and a.required:
            value = a.choices[0] if a.choices else "x"
        if value is None:
            continue
        if a.option_strings:
            flags += [a.option_strings[-1], value]
        else:
            positionals.append(value)
    for opt, v in options.items():
        flags += [opt, v]
    return [command.name, *positionals, *flags]


def test_every_command_goes_through_the_runner():
    for c in registry.commands():
        mod = importlib.import_module(c.run.__module__)
        assert isinstance(getattr(mod, "SPEC", None), _runner.Spec), f"{c.name}: no SPEC (commands/_runner.py)"
        names = {a.dest for a in c.parser()._actions}
        for attr in [*mod.SPEC.inputs, *([mod.SPEC.output] if mod.SPEC.output else []),
                     *(r.attr for r in mod.SPEC.ranges)]:
            assert attr in names, f"{c.name}: SPEC names {attr}, which is not one of its arguments"


@pytest.mark.parametrize("command,spec", _specs())
def test_a_non_empty_output_is_replaced_only_with_force(command, spec, tmp_path, capfd):
    if spec.output is None or spec.stages == "resumable":
        pytest.skip(f"{command.name} resumes into an earlier output of its own (test_command_promises)")
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("an earlier file")
    code, err = run(capfd, *argv(command, spec, placeholders(tmp_path / "in", spec), out))
    assert code == 1 and f"{out}: output folder exists and is not empty (use --force" in err, err
    assert [p.name for p in out.iterdir()] == ["keep.txt"]


@pytest.mark.parametrize("command,spec", _specs())
def test_an_output_that_is_in_or_around_an_input_is_refused(command, spec, tmp_path, capfd):
    if spec.output is None:
        pytest.skip(f"{command.name} writes no output")
    inputs = placeholders(tmp_path / "in", spec)
    if not inputs:  # a command that reads nothing: its output may not lie inside a dataset
        (tmp_path / "ds" / "mav0").mkdir(parents=True)
        for out in (tmp_path / "ds" / "new", tmp_path / "ds" / "mav0" / "new"):
            code, err = run(capfd, *argv(command, spec, {}, out))
            assert code == 1 and "lies inside the dataset" in err and not out.exists(), err
        return
    for attr, inp in inputs.items():
        for out, why in ((inp, "is the input"), (inp / "mav0" / "out", "is inside the input"),
                         (tmp_path / "in", "contains the input")):
            before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
            code, err = run(capfd, *argv(command, spec, inputs, out))
            assert code == 1 and why in err, f"{attr}: {err}"
            assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before, f"{attr}: a file appeared"


@pytest.mark.parametrize("command,spec", _specs())
def test_a_missing_input_is_refused_naming_its_option(command, spec, tmp_path, capfd):
    if not spec.inputs:
        pytest.skip(f"{command.name} reads no input")
    inputs = placeholders(tmp_path / "in", spec)
    for attr, shown in spec.inputs.items():
        missing = tmp_path / "no_such" / attr
        code, err = run(capfd, *argv(command, spec, {**inputs, attr: missing}, tmp_path / "out"))
        assert code == 1 and f"{shown} {missing}: no such file or folder" in err, err
        assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("command,spec", _specs())
def test_an_option_out_of_its_range_is_a_usage_error_naming_it(command, spec, tmp_path, capfd):
    if not spec.ranges:
        pytest.skip(f"{command.name} declares no option range")
    kinds = {a.dest: a.type or str for a in command.parser()._actions}
    inputs = placeholders(tmp_path / "in", spec)
    for r in spec.ranges:
        value = r.outside(kinds[r.attr])
        code, err = run(capfd, *argv(command, spec, inputs, tmp_path / "out", **{r.option: value}))
        assert code == 2 and f"eurocalib {command.name}: error: {r.option} {value}" in err, err
        assert not (tmp_path / "out").exists()


def test_ranges_refuse_nan_and_keep_none():
    r = _runner.Range("--knot", lo=0, lo_open=True, hi=1)
    assert r.holds(None) and r.holds(1.0) and r.holds(1e-9)
    assert not r.holds(float("nan")) and not r.holds(0.0) and not r.holds(1.5)
    assert r.outside(float) == 0.0 and _runner.Range("--n", hi=3).outside(int) == 4


# ---------------------------------------------------------------------------------------------
# A full disk: the error names the file (or the output it went to), exit 1, nothing left at OUT.


@pytest.fixture
def full_disk(small_disk):
    """An 8 kB tmpfs: room for a few small files, not for a report, a bag or images."""
    return small_disk(8)


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """A 1 s rendered imu_april sequence, its ROS 1 bag, and 10 minutes of a static IMU."""
    from eurocalib import synthetic

    root = tmp_path_factory.mktemp("runner")
    synthetic.generate(root / "seq", "imu_april", seed=11, duration=1.0, supersampling=1)
    run_cli("export-bag", root / "seq", "-o", root / "seq.bag", check=0)
    synthetic.generate(root / "static", "imu_static", seed=11, duration=600.0)
    return root


@pytest.mark.parametrize("command", ["import-bag", "export-bag", "imu-noise"])
def test_a_full_disk_names_the_file_and_leaves_nothing(command, small, full_disk):
    out = full_disk / ("out.bag" if command == "export-bag" else "out")
    source = {"import-bag": small / "seq.bag", "export-bag": small / "seq", "imu-noise": small / "static"}[command]
    p = run_cli(command, source, "-o", out, *(["--no-plots"] if command == "imu-noise" else []))
    assert p.returncode == 1, p.stdout + p.stderr
    assert "No space left on device" in p.stderr and str(out) in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert not out.exists() and not [q.name for q in full_disk.iterdir()], "a partial output was left"


# ---------------------------------------------------------------------------------------------
# A signal to the process group of a command started without a terminal: exit 130, nothing left.


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP], ids=lambda s: s.name)
def test_a_signal_to_the_process_group_exits_130_and_leaves_nothing(sig, tmp_path):
    out = tmp_path / "s"
    proc = subprocess.Popen([sys.executable, "-m", "eurocalib.cli", "synth", str(out), "--scenario", "cam_april",
                             "--duration", "20", "--threads", "1"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL, text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    deadline = time.monotonic() + 120
    while not any(tmp_path.glob(".s.staging-*/mav0/cam0/data/*.png")) and time.monotonic() < deadline \
            and proc.poll() is None:
        time.sleep(0.05)
    os.killpg(proc.pid, sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "interrupted" in err and "Traceback" not in err, err
    assert not list(tmp_path.iterdir()), "the staging folder or a partial output was left"
