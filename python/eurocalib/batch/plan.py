"""A batch plan (data_specs/batch_plan.md): reading and checking it, the layout of OUT, and a
step's argv, assembled from the command's own parser (eurocalib.registry)."""

from __future__ import annotations

import io
import json
from dataclasses import dataclass, field
from pathlib import Path

from eurocalib import registry
from eurocalib.errors import InputError

MANIFEST = "manifest.json"
HASHES = "hashes.json"
SUMMARY_CSV = "summary.csv"
SUMMARY_HTML = "summary.html"
_STAGING = ".partial"  # OUT/<run>/.partial/<nn>-<command>/: a step's output while it runs
# The step environment is set the same way for both engines (the values a dask worker sets
# anyway), so that numpy's BLAS and OpenMP run single-threaded in every step: several steps
# share the machine, and the results must not depend on where a step ran.
_STEP_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
             "PYTHONUNBUFFERED": "1"}


# ---------------------------------------------------------------------------------------------
# The plan

@dataclass
class Step:
    index: int            # 1-based, as in the folder name
    command: str
    args: list            # as written in the plan (strings)
    line: int             # line of the step in the plan (0 without a file)

    @property
    def folder(self) -> str:
        return f"{self.index:02d}-{self.command}"


@dataclass
class Run:
    name: str
    dataset: str | None   # as written
    dataset_path: Path | None  # resolved against the plan's folder
    line: int
    dataset_line: int
    steps: list = field(default_factory=list)


@dataclass
class Plan:
    source: str           # the plan file, or "<plan>" for a dict
    base: Path            # relative paths resolve here; the step processes run here
    runs: list


@dataclass
class _CommandInfo:
    positionals: list     # dest names of the positional arguments
    options: set          # every option string
    parser: object

    @property
    def takes_dataset(self) -> bool:  # DATASET, or import-bag's BAG: the run's dataset is either
        return bool(self.positionals) and self.positionals[0] in ("dataset", "bag")

    @property
    def takes_candidate(self) -> bool:
        return bool(self.positionals) and self.positionals[0] == "candidate"


class _UsageError(Exception):
    pass


def _commands() -> dict:
    """Every CLI command: its positional arguments and options, read from its own parser."""
    out = {}
    for c in registry.commands():
        p = c.parser()
        out[c.name] = _CommandInfo([a.dest for a in p._actions if not a.option_strings],
                                   {o for a in p._actions for o in a.option_strings}, p)
    return out


def _check_usage(info: _CommandInfo, argv: list) -> str | None:
    """The command's own argparse message for argv, or None when argv parses."""
    import contextlib

    def error(message):
        raise _UsageError(message)

    p = info.parser
    p.error = error  # argparse reports through self.error; keep it from exiting
    try:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            p.parse_args(argv)
    except _UsageError as e:
        return str(e)
    except SystemExit:  # --help in a step
        return "the arguments ask for help or exit"
    return None


def load_plan(plan) -> Plan:
    """Read and check a plan (a path or a dict). Raises InputError listing every problem as
    `plan.yaml:line: what is wrong (expected ...)`."""
    import jsonschema

    from eurocalib.io.validation import Issue
    from eurocalib.io.yamlio import load_yaml_with_lines
    from eurocalib.util import SPECS_DIR

    if isinstance(plan, dict):
        source, base, data = "<plan>", Path.cwd(), plan

        def line_of(_path):
            return 0
    else:
        source, base = str(plan), Path(plan).resolve().parent
        data, line_of = load_yaml_with_lines(plan)  # YamlError names the file and the line
    issues = []

    def bad(where, message, expected="see data_specs/batch_plan.md"):
        issues.append(Issue("error", source, line_of(where), message, expected))

    schema = json.loads((SPECS_DIR / "schemas" / "batch_plan.schema.json").read_text())
    for err in sorted(jsonschema.Draft7Validator(schema).iter_errors(data),
                      key=lambda e: list(map(str, e.absolute_path))):
        bad(list(err.absolute_path), f"{'.'.join(map(str, err.absolute_path)) or 'plan'}: {err.message}")
    if issues:
        raise InputError("\n".join(map(str, issues)))

    commands = _commands()
    usable = sorted(n for n, c in commands.items() if "--output" in c.options and n != "batch")
    runs, names = [], {}
    for i, r in enumerate(data["runs"]):
        where = ["runs", i]
        if r["name"] in names:
            bad(where + ["name"], f"runs[{i}].name: {r['name']!r} is also the name of runs[{names[r['name']]}]",
                "a unique name per run")
        names.setdefault(r["name"], i)
        ds = r.get("dataset")
        run = Run(r["name"], ds, (base / ds).resolve() if ds is not None else None,
                  line_of(where), line_of(where + ["dataset"]))
        raw = [(s, None) if isinstance(s, str) else next(iter(s.items())) for s in r["steps"]]
        folders = {j + 1: f"{j + 1:02d}-{command}" for j, (command, _) in enumerate(raw)}
        for j, (command, args) in enumerate(raw):
            swhere = where + ["steps", j]
            args = [str(a) for a in (args or [])]
            step = Step(j + 1, command, args, line_of(swhere))
            label = f"runs[{i}].steps[{j}] {command}"
            info = commands.get(command)
            if info is None or command not in usable:
                why = "unknown command" if info is None else "cannot be a batch step (it writes no -o/--output folder)"
                bad(swhere, f"{label}: {why}", "one of " + ", ".join(usable))
                continue
            if any(a in ("-o", "--output") or a.startswith("--output=") for a in args):
                bad(swhere, f"{label}: -o/--output is given", "no output folder: batch gives each step its own")
                continue
            n_issues = len(issues)
            for a in args:
                for ref in _step_refs(a):
                    if not 1 <= ref < step.index:
                        bad(swhere, f"{label}: {{step:{ref:02d}}} does not name an earlier step of the run",
                            f"a step number from 1 to {step.index - 1}" if step.index > 1 else "no {step:NN} in a first step")
                if "{previous}" in a and step.index == 1:
                    bad(swhere, f"{label}: {{previous}} in the first step", "{previous} only after a first step")
            if (info.takes_dataset or (info.takes_candidate and step.index == 1)) and ds is None:
                bad(swhere, f"{label}: the command needs a dataset and runs[{i}] has none", "a dataset: key in the run")
            if len(issues) > n_issues:
                continue
            probe = _assemble(info, step, "DATASET", "OUTPUT", "PREVIOUS", folders)
            message = _check_usage(info, probe[1:])
            if message:
                bad(swhere, f"{label}: {message}", f"the arguments of `eurocalib {command}` (see its --help)")
            run.steps.append(step)
        runs.append(run)
    if issues:
        raise InputError("\n".join(map(str, issues)))
    return Plan(source, base, runs)


def _step_refs(arg: str) -> list:
    import re

    return [int(m) for m in re.findall(r"\{step:(\d+)\}", arg)]


def _assemble(info: _CommandInfo, step: Step, dataset, output, previous, folders: dict) -> list:
    """The argv of a step after `eurocalib`: [command, (dataset | candidate), *args, -o output].
    folders: step number -> output folder of that step of the run (for {step:NN})."""
    import re

    def expand(a: str) -> str:
        a = a.replace("{previous}", str(previous))
        return re.sub(r"\{step:(\d+)\}", lambda m: str(folders[int(m.group(1))]), a)

    argv = [step.command]
    if info.takes_dataset:
        argv.append(str(dataset))
    elif info.takes_candidate:
        argv.append(str(previous if step.index > 1 else dataset))
    argv += [expand(a) for a in step.args]
    if "--threads" in info.options and not any(a == "--threads" or a.startswith("--threads=") for a in step.args):
        # Explicit solver threads: Ceres' threaded cost sums can differ by rounding with the
        # count, and the results must not depend on the machine a step ran on.
        argv += ["--threads", "1"]
    argv += ["-o", str(output)]
    return argv


def _read_json(path: Path, default):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return default
