"""The one CLI: every command has --help, usage errors exit 2, errors never show a traceback."""

from __future__ import annotations

from conftest import run_cli

from eurocalib import registry
from eurocalib.cli import build_parser


def test_every_command_has_help_with_its_options():
    cmds = registry.commands()
    assert "validate" in [c.name for c in cmds]
    for c in cmds:
        proc = run_cli(c.name, "--help", check=0)
        assert proc.stdout.startswith("usage: eurocalib " + c.name), proc.stdout[:200]
        assert len(proc.stdout) > 200, f"{c.name} --help says too little"


def test_top_level_help_lists_the_commands():
    proc = run_cli("--help", check=0)
    for c in registry.commands():
        assert c.name in proc.stdout


def test_version_is_the_one_the_package_declares():
    """eurocalib --version prints the version pyproject.toml installs (they cannot drift apart)."""
    import tomllib
    from pathlib import Path

    declared = tomllib.loads((Path(__file__).resolve().parent.parent / "python" / "pyproject.toml").read_text())
    proc = run_cli("--version", check=0)
    assert proc.stdout.strip() == f"eurocalib {declared['project']['version']}", proc.stdout


def test_help_shows_the_cpp_default_of_each_option_that_keeps_it():
    """An option whose default lives in a C++ Options struct parses to None (the API keeps the
    struct's default) and its --help states the default of the bound class's default instance."""
    from eurocalib import _core

    seen = 0
    for c in registry.commands():
        parser = c.parser()
        text = " ".join(parser.format_help().split())
        for a in parser._actions:
            d = getattr(a, "cpp_default", None)
            if d is None:
                continue
            seen += 1
            value = getattr(getattr(_core, d.options)(), d.field)
            assert a.default is None and d.value() == value, (c.name, a.dest)
            shown = f"{value:g}" if isinstance(value, float) else str(value)
            if d.show is not None:  # a composite (e.g. MM,DEG): the field's value leads it
                shown = d.show(d.instance())
                assert shown.startswith(f"{value * 1e3:g}," if isinstance(value, float) else str(value))
            assert f"default {shown}" in text, (c.name, a.dest, shown)
    assert seen >= 5, "no option reads its default from C++"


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


def test_a_plain_install_validates_without_the_checkout(shared_data, tmp_path):
    """`pip install python` (not editable) into a fresh venv: the package carries data_specs and
    the extension, so `eurocalib validate` works from anywhere with the checkout out of reach."""
    import os
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    # build from a copy (pip builds in-tree and would leave build/ in python/); the copy keeps the
    # layout python/ + data_specs/ that the package's data_specs link points into
    src = tmp_path / "src"
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info", "build")
    shutil.copytree(root / "python", src / "python", symlinks=True, ignore=ignore)
    shutil.copytree(root / "data_specs", src / "data_specs", ignore=ignore)
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(venv)], check=True)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    pip = subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "-q", "--no-build-isolation",
                          "--no-deps", str(src / "python")], capture_output=True, text=True, env=env)
    assert pip.returncode == 0, pip.stderr
    shutil.rmtree(src)  # nothing may still point into the sources

    def installed(*args, check):
        p = subprocess.run([str(venv / "bin" / args[0]), *map(str, args[1:])], capture_output=True, text=True,
                           env=env, cwd=tmp_path)
        assert p.returncode == check, p.stdout + p.stderr
        return p

    where = installed("python", "-c", "import eurocalib, eurocalib.util as u; print(eurocalib.__file__); "
                                      "print(u.SPECS_DIR)", check=0).stdout.split()
    assert all(Path(w).resolve().is_relative_to(venv.resolve()) for w in where), where
    shipped = sorted(p.relative_to(root / "data_specs") for p in (root / "data_specs").rglob("*") if p.is_file())
    assert sorted(p.relative_to(where[1]) for p in Path(where[1]).rglob("*") if p.is_file()) == shipped, \
        "every file of data_specs/ is installed (a new kind of file needs a pattern in pyproject.toml)"
    ds = shared_data / "euroc" / "V1_01_easy_excerpt"
    assert "valid (0 errors" in installed("eurocalib", "validate", ds, check=0).stdout
    bad = tmp_path / "bad"
    shutil.copytree(ds, bad)
    p = bad / "mav0" / "cam0" / "sensor.yaml"
    p.write_text(p.read_text().replace("sensor_type: camera", "sensor_type: kamera"))
    assert "sensor.yaml:" in installed("eurocalib", "validate", bad, check=1).stdout
