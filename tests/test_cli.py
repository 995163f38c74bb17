"""The one CLI: every command has --help, usage errors exit 2, errors never show a traceback."""

from __future__ import annotations

from eurocalib.cli import _command_modules, build_parser
from conftest import run_cli


def test_every_command_has_help_with_its_options():
    mods = _command_modules()
    assert "validate" in [m.NAME for m in mods]
    for m in mods:
        proc = run_cli(m.NAME, "--help", check=0)
        assert proc.stdout.startswith("usage: eurocalib " + m.NAME), proc.stdout[:200]
        assert len(proc.stdout) > 200, f"{m.NAME} --help says too little"


def test_top_level_help_lists_the_commands():
    proc = run_cli("--help", check=0)
    for m in _command_modules():
        assert m.NAME in proc.stdout


def test_usage_errors_exit_2():
    assert run_cli().returncode == 2
    assert run_cli("validate", "--no-such-flag", "x").returncode == 2


def test_outputs_option_is_o_everywhere():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for name, p in sub.choices.items():
        opts = {o for a in p._actions for o in a.option_strings}
        if "--output" in opts:
            assert "-o" in opts, f"{name}: --output without -o"
