"""Scripted runs over many datasets: `eurocalib batch PLAN.yaml -o OUT` and its Python API.

SYNOPSIS

    >>> from eurocalib import batch
    >>> result = batch.run("plan.yaml", "out", engine="local", jobs=2)   # doctest: +SKIP
    >>> result.exit_status, [(r.name, r.status) for r in result.runs]     # doctest: +SKIP
    (1, [('rig-a', 'ok'), ('rig-b', 'failed')])

A plan (data_specs/batch_plan.md) lists runs; a run is a dataset and a chain of steps; a step is
an eurocalib command with its own flags. Batch supplies what connects them: the dataset (for
commands that take one), the output folder OUT/<run>/<nn>-<command>/, and for `compare` the
previous step's output as the candidate. Key figures of every run, read from each step's
report.json, go to OUT/summary.csv and OUT/summary.html (data_specs/batch_summary.md).

Arguments of :func:`run`:

    plan       path of PLAN.yaml, or the plan as a dict (relative paths then resolve against
               the current folder instead of the plan's)
    out        output folder
    engine     "local" (a pool of `jobs` step processes) or "dask" (distributed: the cluster at
               `scheduler`, or a LocalCluster of `jobs` single-threaded worker processes that
               is started and stopped here)
    jobs       steps at once (default: the cores this process may use)
    scheduler  dask scheduler address (engine="dask" only)
    force      recompute every step, whatever the manifest says
    log        called with each progress line (default: print to stdout)

Returns a BatchResult: `runs` (RunOutcome: name, status, failed_step, message, ...),
`exit_status` (0 all runs ok, 1 a run failed, 130 interrupted), `steps_run`, `steps_skipped`.
Raises InputError for a bad plan (every problem as `plan.yaml:line: what (expected ...)`).

Execution: each step is its own process (`python -c` running `eurocalib.cli.main(argv)`), so a
crash, a leak or an interrupt of one step cannot take the batch or another step with it, and the
step's stdout and stderr land in OUT/<run>/<nn>-<command>.log. The step writes into a staging
folder that is renamed into place when the process has ended; the manifest (OUT/manifest.json,
written atomically after every step by this process alone) records a step as finished only then.
A step is skipped when the manifest has it finished with the same key: the SHA-256 of the
command, its arguments, the content hashes of every input (the dataset, every argument naming an
existing file or folder, the previous step's output) and of the eurocalib install itself; its
recorded outputs must also still be there, unchanged. File hashes are cached in OUT/hashes.json
keyed on (path, size, mtime_ns), so a rerun only stats the files.
"""

from __future__ import annotations

import csv
import functools
import hashlib
import html
import io
import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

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
    import argparse

    from eurocalib import cli

    out = {}
    for action in cli.build_parser()._actions:
        if not isinstance(action, argparse._SubParsersAction):
            continue
        for name, p in action.choices.items():
            out[name] = _CommandInfo([a.dest for a in p._actions if not a.option_strings],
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

    from eurocalib._util import SPECS_DIR
    from eurocalib.validation import Issue
    from eurocalib.yamlio import load_yaml_with_lines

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


# ---------------------------------------------------------------------------------------------
# Content hashes

def _sha256_file(path: str) -> str:
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


class _Hasher:
    """SHA-256 of files and folders with a cache keyed on (path, size, mtime_ns).

    A folder's hash is the SHA-256 of its sorted `relative-path NUL file-hash LF` lines (every
    file below it, symbolic links followed), so renaming a file inside it changes the hash."""

    def __init__(self, cache: dict):
        self.cache = cache        # abs path -> [size, mtime_ns, sha256]
        self.used = {}            # entries read or made here (returned to the coordinator)

    def file(self, path: str, st=None) -> str:
        st = st or os.stat(path)
        for known in (self.used, self.cache):
            hit = known.get(path)
            if hit is not None and hit[0] == st.st_size and hit[1] == st.st_mtime_ns:
                digest = hit[2]
                break
        else:
            digest = _sha256_file(path)
        self.used[path] = [st.st_size, st.st_mtime_ns, digest]
        return digest

    def files_below(self, root: str) -> dict:
        """{relative path: [size, mtime_ns, sha256]} of every file below the folder root."""
        out, seen = {}, set()
        for dirpath, dirnames, filenames in os.walk(root, followlinks=True):
            real = os.path.realpath(dirpath)
            if real in seen:  # a link back up the tree
                dirnames[:] = []
                continue
            seen.add(real)
            dirnames.sort()
            for name in filenames:
                p = os.path.join(dirpath, name)
                try:
                    st = os.stat(p)
                except FileNotFoundError:  # a dangling link
                    continue
                digest = self.file(p, st)
                out[os.path.relpath(p, root)] = [st.st_size, st.st_mtime_ns, digest]
        return out

    def path(self, path: str) -> str:
        if os.path.isdir(path):
            h = hashlib.sha256()
            for rel, entry in sorted(self.files_below(path).items()):
                h.update(f"{rel}\0{entry[2]}\n".encode())
            return "dir:" + h.hexdigest()
        return self.file(path)


def _package_files() -> list:
    """The files whose content defines what a step computes: the eurocalib package (Python and
    the compiled core) and data_specs (the schemas `validate` applies)."""
    from eurocalib._util import SPECS_DIR

    pkg = Path(__file__).resolve().parent
    files = {p for p in pkg.rglob("*") if p.suffix in (".py", ".so") and "__pycache__" not in p.parts and p.is_file()}
    files |= {p for p in SPECS_DIR.rglob("*") if p.is_file()}
    return [(p, Path(os.path.relpath(p, pkg.parent))) for p in sorted(files)]


def _tool_fingerprint(hasher: _Hasher) -> str:
    import platform

    h = hashlib.sha256(f"python {platform.python_version()}\n".encode())
    for p, rel in _package_files():
        h.update(f"{rel.as_posix()}\0{hasher.file(str(p))}\n".encode())
    return h.hexdigest()


@functools.lru_cache(maxsize=1)
def _worker_fingerprint() -> str:
    return _tool_fingerprint(_Hasher({}))


# ---------------------------------------------------------------------------------------------
# One step, where it runs (a thread of this process or a dask worker). Plain data in and out.

# Started by a pool thread that waits for it: with PR_SET_PDEATHSIG the step dies with that
# thread's process (a killed batch or dask worker) instead of running on unattended.
# Equivalent to `python -m eurocalib.cli ARGS` otherwise (argv[0] reads "eurocalib").
_BOOTSTRAP = """\
import os, signal, sys
try:
    import ctypes
    ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG
except Exception:
    pass
if os.getppid() != int(sys.argv[1]):
    sys.exit(143)
signal.signal(signal.SIGINT, signal.default_int_handler)  # Ctrl-C stops a step even under a dask worker
sys.argv = ["eurocalib"] + sys.argv[2:]
from eurocalib.cli import main
sys.exit(main(sys.argv[1:]))
"""

_running = {}            # pid -> Popen of the steps this process started
_running_lock = threading.Lock()
_stopping = threading.Event()  # set on an interrupt: no new step process starts


def _interrupt_steps(sig=signal.SIGINT) -> None:
    with _running_lock:  # the same lock that starts them: none can start unsignalled
        _stopping.set()
        for p in _running.values():
            try:
                p.send_signal(sig)
            except ProcessLookupError:
                pass


def _rmtree(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


def _rmdir_if_empty(path: Path) -> None:
    try:
        path.rmdir()
    except OSError:  # not empty (another step of the run is staged there) or gone
        pass


def _failure_message(log: Path, staging: Path, final: Path) -> str:
    """Why a step exited non-zero: the command's own error line (`eurocalib X: error: ...`), else
    the status and reasons of its report.json (compare's exceeded tolerances), else its last line."""
    try:
        lines = [l.strip() for l in log.read_text(errors="replace").splitlines()[1:] if l.strip()]
    except OSError:
        lines = []
    pick = next((l for l in reversed(lines) if l.startswith("eurocalib ")), "")
    if not pick:
        report = _read_json(final / "report.json", None)
        reasons = report.get("status_reason") if isinstance(report, dict) else None
        if reasons:
            pick = f"{report.get('status')}: " + "; ".join(map(str, reasons if isinstance(reasons, list) else [reasons]))
    if not pick and lines:
        pick = lines[-1]
    return pick.replace(str(staging), str(final))[:500]


def _outputs_unchanged(hasher: _Hasher, final: Path, recorded: dict) -> bool:
    for rel, (size, mtime_ns, digest) in recorded.items():
        p = final / rel
        try:
            st = os.stat(p)
        except OSError:
            return False
        # the recorded entry doubles as a cache entry for this file
        hasher.cache.setdefault(str(p), [size, mtime_ns, digest])
        if hasher.file(str(p), st) != digest:
            return False
    return True


def execute_step(task: dict) -> dict:
    """Hash the inputs of one step, skip it when the manifest has it finished with the same key,
    else run it in its own process and land its output. Never raises: a failure is a result."""
    t0 = time.monotonic()
    hasher = _Hasher(task["cache"])
    final, staging, log = Path(task["final"]), Path(task["staging"]), Path(task["log"])
    result = {"status": "failed", "exit_status": None, "message": "", "seconds": 0.0, "key": None,
              "inputs": {}, "outputs": {}, "cache": hasher.used, "ran": False}
    try:
        if task["check_tool"] and _worker_fingerprint() != task["fingerprint"]:
            result["message"] = (f"the eurocalib install on this worker ({os.uname().nodename}, {sys.executable}) "
                                 "differs from the one that started the batch (expected the same install on every worker)")
            return result
        ds = task["dataset"]
        if ds is not None and not os.path.exists(ds):
            result["message"] = f"dataset {ds} does not exist ({task['where']}; expected a dataset folder or a bag)"
            return result
        cwd = task["cwd"]
        inputs = {}
        if ds is not None:
            inputs["dataset"] = hasher.path(ds)
        # Every argument naming an existing file or folder is an input (also --opt=PATH).
        for i, (a, label) in enumerate(zip(task["argv"][1:], task["key_argv"][1:])):
            if a.startswith("--") and "=" in a:
                a, label = a.split("=", 1)[1], label.split("=", 1)[1]
            if a and a not in (ds, task["staging"]) and os.path.exists(os.path.join(cwd, a)):
                inputs[f"{i + 1}:{label}"] = hasher.path(os.path.join(cwd, a))
        result["inputs"] = inputs
        key_doc = {"argv": task["key_argv"], "inputs": inputs, "tool": task["fingerprint"], "env": _STEP_ENV}
        key = hashlib.sha256(json.dumps(key_doc, sort_keys=True).encode()).hexdigest()
        result["key"] = key
        prev = task["previous"]
        if (not task["force"] and prev and prev.get("key") == key
                and _outputs_unchanged(hasher, final, prev.get("outputs", {}))):
            result.update(status="skipped", exit_status=0, outputs=prev["outputs"], seconds=prev.get("seconds", 0.0))
            return result

        _rmtree(staging)
        staging.parent.mkdir(parents=True, exist_ok=True)
        log_tmp = log.with_name(log.name + _STAGING)
        env = {k: v for k, v in os.environ.items() if k != "EUROCALIB_PROGRESS"} | _STEP_ENV
        result["ran"] = True
        with open(log_tmp, "wb") as lf:
            lf.write(("$ eurocalib " + shlex.join(task["argv"]) + "\n").encode())
            lf.flush()
            with _running_lock:
                if _stopping.is_set():
                    proc = None
                else:
                    proc = subprocess.Popen([sys.executable, "-c", _BOOTSTRAP, str(os.getpid()), *task["argv"]],
                                            cwd=cwd, env=env, stdin=subprocess.DEVNULL, stdout=lf,
                                            stderr=subprocess.STDOUT)
                    _running[proc.pid] = proc
            try:
                code = proc.wait() if proc is not None else 130
            finally:
                if proc is not None:
                    with _running_lock:
                        _running.pop(proc.pid, None)
        result["exit_status"] = code
        result["seconds"] = round(time.monotonic() - t0, 2)
        os.replace(log_tmp, log)
        if code in (130, -signal.SIGINT) or (code != 0 and _stopping.is_set()):
            _rmtree(staging)  # unfinished: the folder in place (and its manifest entry) stay
            _rmdir_if_empty(staging.parent)
            result.update(status="interrupted", message="interrupted")
            return result
        # The old folder no longer matches the step: it goes. The new one lands when the command
        # ended by itself (0, or 1 with its outputs marked untrusted), never half-written by a crash.
        trash = final.with_name(f".{final.name}.old")
        _rmtree(trash)
        if final.exists():
            os.replace(final, trash)
        if code in (0, 1) and staging.exists():
            os.replace(staging, final)
        _rmtree(staging)
        _rmdir_if_empty(staging.parent)
        _rmtree(trash)
        if code != 0:
            if code < 0:
                try:
                    result["message"] = f"crashed: {signal.Signals(-code).name}"
                except ValueError:
                    result["message"] = f"crashed: signal {-code}"
            else:
                result["message"] = _failure_message(log, staging, final) or f"exit status {code}"
            return result
        if not final.is_dir():
            result["message"] = "the command exited 0 but wrote no output folder"
            return result
        result["outputs"] = hasher.files_below(str(final))
        result["status"] = "finished"
        return result
    except Exception as e:  # noqa: BLE001 - a step's failure must not stop the others
        result["message"] = f"batch could not run the step: {type(e).__name__}: {e}"
        return result
    finally:
        if not result["seconds"]:
            result["seconds"] = round(time.monotonic() - t0, 2) if result["ran"] else 0.0


# ---------------------------------------------------------------------------------------------
# Engines: submit a task, see which are done, stop.

class _LocalEngine:
    """`jobs` steps at once. The steps are processes; the pool threads only hash and wait."""

    check_tool = False
    grace_s = 20.0  # after an interrupt, how long the running steps get to stop

    def __init__(self, jobs: int):
        from concurrent.futures import ThreadPoolExecutor

        self.slots = jobs
        self.pool = ThreadPoolExecutor(max_workers=jobs, thread_name_prefix="batch")
        self.description = f"local, {jobs} job{'s' if jobs > 1 else ''}"

    def submit(self, task):
        return self.pool.submit(execute_step, task)

    def done(self, futures):
        return [f for f in futures if f.done()]

    def result(self, f):
        return f.result()

    def interrupt(self):
        _interrupt_steps()

    def cancel(self, futures):
        for f in futures:
            f.cancel()

    def close(self):
        self.pool.shutdown(wait=True, cancel_futures=True)


class _DaskEngine:
    """Steps as dask tasks on the cluster at `scheduler`, or on a LocalCluster of `jobs`
    single-threaded worker processes (no dashboard) that lives as long as the batch."""

    check_tool = True
    grace_s = 0.0  # a running task cannot be stopped; closing a local cluster ends its steps

    def __init__(self, jobs: int | None, scheduler: str | None):
        try:
            import distributed
        except ImportError as e:  # pragma: no cover - Debian's python3-distributed is in APT_PACKAGES
            raise InputError(f"--engine dask needs the distributed package (Debian: python3-distributed): {e}")
        import logging

        self.cluster = None
        try:
            if scheduler:
                self.client = distributed.Client(scheduler, timeout="30s")
                threads = sum(self.client.nthreads().values())
                self.slots = jobs or max(1, threads)
                self.description = f"dask at {scheduler}, {threads} worker threads"
            else:
                jobs = jobs or _cores()
                # The workers start with SIGINT ignored: a Ctrl-C in the terminal reaches them too,
                # and distributed would print a traceback per worker. Their steps restore it, and
                # this process stops the cluster itself.
                main = threading.current_thread() is threading.main_thread()
                previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
                try:
                    self.cluster = distributed.LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True,
                                                            dashboard_address=None, silence_logs=logging.ERROR)
                finally:
                    if main:
                        signal.signal(signal.SIGINT, previous)
                self.client = distributed.Client(self.cluster)
                self.slots = jobs
                self.description = f"dask local cluster, {jobs} worker{'s' if jobs > 1 else ''}"
        except OSError as e:
            self.close()
            raise InputError(f"dask scheduler {scheduler or '(local cluster)'}: {e} "
                             "(expected a running scheduler at that address)")

    def submit(self, task):
        return self.client.submit(execute_step, task, pure=False)

    def done(self, futures):
        return [f for f in futures if f.done()]

    def result(self, f):
        return f.result()

    def interrupt(self):
        pass

    def cancel(self, futures):
        self.client.cancel(futures)

    def close(self):
        for obj in (getattr(self, "client", None), self.cluster):
            if obj is not None:
                try:
                    obj.close()
                except Exception:  # noqa: BLE001 - closing after a failure
                    pass


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


# ---------------------------------------------------------------------------------------------
# The coordinator

@dataclass
class StepOutcome:
    folder: str
    command: str
    status: str           # finished | skipped | failed | interrupted | not run
    message: str = ""
    seconds: float = 0.0  # compute time when the step was (last) computed
    exit_status: int | None = None
    ran: bool = False     # its folder holds what this step computed (a step that failed before running does not)


@dataclass
class RunOutcome:
    name: str
    dataset: str | None
    status: str = "not run"   # ok | warning | failed | interrupted | not run
    failed_step: str = ""
    message: str = ""
    steps: list = field(default_factory=list)


@dataclass
class BatchResult:
    out: Path
    runs: list
    exit_status: int
    steps_run: int
    steps_skipped: int
    seconds: float


def _read_json(path: Path, default):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return default


def _write_if_changed(path: Path, text: str) -> None:
    """Atomic write, skipped when the file already holds these bytes (a rerun changes nothing)."""
    from eurocalib._util import write_atomic

    try:
        if path.read_text() == text:
            return
    except (OSError, UnicodeDecodeError):
        pass
    write_atomic(path, text)


def _cache_subset(cache: dict, keys: list, roots: list) -> dict:
    """The entries of cache at or below any of roots; keys = sorted(cache) (a prefix is a range)."""
    import bisect

    out = {}
    for root in {os.path.normpath(r) for r in roots}:
        if root in cache:
            out[root] = cache[root]
        i = bisect.bisect_left(keys, root + "/")
        while i < len(keys) and keys[i].startswith(root + "/"):
            out[keys[i]] = cache[keys[i]]
            i += 1
    return out


def run(plan, out, engine: str = "local", jobs: int | None = None, scheduler: str | None = None,
        force: bool = False, log=None) -> BatchResult:
    """Run every step of the plan that is not up to date; see the module docstring."""
    t_start = time.monotonic()
    _stopping.clear()
    log = log or _print_line
    p = plan if isinstance(plan, Plan) else load_plan(plan)
    if engine not in ("local", "dask"):
        raise InputError(f"engine {engine!r} (expected local or dask)")
    if scheduler and engine != "dask":
        raise InputError("a scheduler address needs engine dask (--engine dask)")
    if jobs is not None and jobs < 1:
        raise InputError(f"--jobs {jobs} (expected >= 1)")
    out = Path(out).resolve()
    for r in p.runs:
        if r.dataset_path is not None and (out == r.dataset_path or r.dataset_path in out.parents):
            raise InputError(f"{out}: output folder is inside the dataset {r.dataset} of run {r.name} "
                             "(expected a folder elsewhere)")
    out.mkdir(parents=True, exist_ok=True)
    lock = _lock(out)
    previous_sigterm = None
    if threading.current_thread() is threading.main_thread():
        # `kill PID` stops a batch as Ctrl-C does: steps stopped, manifest and summary written
        previous_sigterm = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        return _run_locked(p, out, engine, jobs, scheduler, force, log, t_start)
    finally:
        if previous_sigterm is not None:
            signal.signal(signal.SIGTERM, previous_sigterm)
        lock.close()


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def _lock(out: Path):
    """Hold OUT/.lock (flock) for the whole call: two batches on one OUT would run the same
    steps into the same folders. The file stays, empty, so a rerun changes no byte of OUT."""
    import fcntl

    f = open(out / ".lock", "a")
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.close()
        raise InputError(f"{out}: another eurocalib batch is running on this folder (it holds {out / '.lock'}; "
                         "expected one batch per output folder)")
    return f


def _print_line(line: str) -> None:
    """The default log: a line on stdout, above the progress bar when one is shown."""
    from tqdm import tqdm

    with tqdm.external_write_mode(file=sys.stdout):
        print(line, flush=True)


def _run_locked(p: Plan, out: Path, engine, jobs, scheduler, force, log, t_start) -> BatchResult:
    b = _Batch(p, out, force, log)
    eng = _LocalEngine(jobs or _cores()) if engine == "local" else _DaskEngine(jobs, scheduler)
    log(f"batch: {len(p.runs)} runs, {sum(len(r.steps) for r in p.runs)} steps, {eng.description} -> {out}")
    try:
        try:
            b.schedule(eng)
        except KeyboardInterrupt:
            b.stop(eng)
    finally:
        b.bar.close()
        eng.close()
    return b.conclude(t_start)


def _failed_result(e: Exception) -> dict:
    """A step's result when its engine could not return one (e.g. a dask worker that died)."""
    return {"status": "failed", "exit_status": None, "message": f"{type(e).__name__}: {e}", "seconds": 0.0,
            "key": None, "inputs": {}, "outputs": {}, "cache": {}, "ran": False}


def _write_json_sorted(path: Path, obj) -> None:
    _write_if_changed(path, json.dumps(obj, indent=1, sort_keys=True) + "\n")


class _Batch:
    """One batch call's state: the manifest of finished steps, the content-hash cache, each run's
    outcome, and the queue of steps. A run's steps go one after another (step k+1 starts when k
    finished); runs go in parallel up to the engine's slots."""

    def __init__(self, p: Plan, out: Path, force: bool, log):
        self.p, self.out, self.force, self.log = p, out, force, log
        manifest = _read_json(out / MANIFEST, {})
        self.steps_done = (dict(manifest.get("steps", {}))
                           if manifest.get("format") == "eurocalib-batch-manifest" else {})
        hashes_doc = _read_json(out / HASHES, {})
        self.cache = dict(hashes_doc.get("files", {})) if hashes_doc.get("format") == "eurocalib-batch-hashes" else {}
        tool_hasher = _Hasher(self.cache)
        self.fingerprint = _tool_fingerprint(tool_hasher)
        self.used = dict(tool_hasher.used)
        self.commands = _commands()
        self.outcomes = {r.name: RunOutcome(r.name, r.dataset) for r in p.runs}
        self.pending = deque((r, 0) for r in p.runs if r.steps)
        self.inflight = {}
        self.counts = {"run": 0, "skipped": 0}
        self.interrupted = False
        self._keys_n, self._keys = -1, []
        from eurocalib._util import progress

        # steps done (finished, up to date, failed) of all planned, on a terminal, with an ETA
        self.bar = progress(total=sum(len(r.steps) for r in p.runs), desc="batch", unit="step")

    def save_manifest(self) -> None:
        _write_json_sorted(self.out / MANIFEST, {"format": "eurocalib-batch-manifest", "version": 1,
                                                 "steps": self.steps_done})

    def _sorted_keys(self) -> list:  # the cache only grows during a call: re-sort when its size changed
        if self._keys_n != len(self.cache):
            self._keys_n, self._keys = len(self.cache), sorted(self.cache)
        return self._keys

    def task_for(self, r: Run, k: int, eng) -> dict:
        step = r.steps[k]
        run_dir = self.out / r.name
        final = run_dir / step.folder
        # staged under the final name: a command that names files after its output folder
        # (export-bag --ros2 names its .mcap so) writes the names they keep
        staging = run_dir / _STAGING / step.folder
        previous = run_dir / r.steps[k - 1].folder if k > 0 else None
        info = self.commands[step.command]
        argv = _assemble(info, step, r.dataset_path, staging, previous,
                         {s.index: run_dir / s.folder for s in r.steps})
        key_argv = [a.replace(str(staging), "{OUTPUT}").replace(str(self.out), "{OUT}") for a in argv]
        roots = [os.path.join(self.p.base, a.split("=", 1)[-1]) for a in argv[1:]]
        if r.dataset_path is not None:
            roots.append(str(r.dataset_path))
        return {"run": r.name, "step": step.folder, "argv": argv, "key_argv": key_argv,
                "dataset": str(r.dataset_path) if info.takes_dataset else None,
                "where": f"{self.p.source}:{r.dataset_line or r.line}" if r.line else self.p.source,
                "cwd": str(self.p.base), "final": str(final), "staging": str(staging),
                "log": str(run_dir / f"{step.folder}.log"),
                "previous": None if self.force else self.steps_done.get(f"{r.name}/{step.folder}"),
                "cache": _cache_subset(self.cache, self._sorted_keys(), roots + [str(final)]), "force": self.force,
                "fingerprint": self.fingerprint, "check_tool": eng.check_tool}

    def _record(self, name: str, step, res: dict) -> None:
        """Count and log a step's result; a finished one goes into the manifest."""
        status = res["status"]
        if status == "skipped":
            self.counts["skipped"] += 1
            self.log(f"{name}: skipped (up to date)")
        elif status == "finished":
            self.counts["run"] += 1
            self.steps_done[name] = {"command": step.command, "argv": res.get("argv_text"), "key": res["key"],
                                     "inputs": res["inputs"], "outputs": res["outputs"], "seconds": res["seconds"]}
            for rel, entry in res["outputs"].items():
                self.cache[str(self.out / name / rel)] = entry
                self.used[str(self.out / name / rel)] = entry
            self.save_manifest()
            self.log(f"{name}: finished in {res['seconds']:.1f} s")
        else:
            if res.get("ran"):
                self.counts["run"] += 1
            if status == "failed" and res.get("ran") and self.steps_done.pop(name, None) is not None:
                self.save_manifest()  # its output replaced the recorded one
            verb = "interrupted" if status == "interrupted" else "FAILED"
            self.log(f"{name}: {verb}" + (f" after {res['seconds']:.1f} s" if res.get("ran") else "")
                     + (f": {res['message']}" if res["message"] and status != "interrupted" else ""))

    def finish(self, r: Run, k: int, res: dict) -> bool:
        """Take step K of run R's result; True when the run goes on."""
        step = r.steps[k]
        o = self.outcomes[r.name]
        self.cache.update(res["cache"])
        self.used.update(res["cache"])
        name = f"{r.name}/{step.folder}"
        status = res["status"]
        self._record(name, step, res)
        seconds = self.steps_done[name]["seconds"] if status in ("skipped", "finished") else res["seconds"]
        o.steps.append(StepOutcome(step.folder, step.command, status if status != "skipped" else "finished",
                                   res["message"], seconds, res["exit_status"],
                                   status in ("skipped", "finished") or bool(res.get("ran"))))
        self.bar.update(1)
        if status in ("failed", "interrupted"):
            o.status, o.failed_step, o.message = status, step.folder, res["message"]
            return False
        return True

    def _collect(self, f, eng) -> tuple:
        r, k, task = self.inflight.pop(f)
        try:
            res = eng.result(f)
        except Exception as e:  # noqa: BLE001 - e.g. a dask worker that died
            res = _failed_result(e)
        res["argv_text"] = task["key_argv"]
        return r, k, res

    def schedule(self, eng) -> None:
        """Run every pending step on ENG until none is left."""
        while self.pending or self.inflight:
            while self.pending and len(self.inflight) < eng.slots:
                r, k = self.pending.popleft()
                task = self.task_for(r, k, eng)
                self.log(f"{r.name}/{r.steps[k].folder}: start")
                self.inflight[eng.submit(task)] = (r, k, task)
            done = eng.done(list(self.inflight))
            if not done:
                time.sleep(0.05)
                continue
            for f in done:
                r, k, res = self._collect(f, eng)
                if self.finish(r, k, res) and k + 1 < len(r.steps):
                    self.pending.appendleft((r, k + 1))

    def stop(self, eng) -> None:
        """After Ctrl-C or SIGTERM: start nothing more, give running steps the engine's grace
        period to end (and record what they finished), then kill and cancel the rest."""
        self.interrupted = True
        _stopping.set()  # no step starts now; a step that ends other than 0 was interrupted
        self.log("batch: interrupted; stopping the running steps")
        t_int = time.monotonic()
        signalled = False
        while self.inflight and time.monotonic() < t_int + eng.grace_s:
            if not signalled and time.monotonic() > t_int + 2:
                # a Ctrl-C in the terminal has reached the steps already; a signal sent
                # to this process alone has not
                eng.interrupt()
                signalled = True
            for f in eng.done(list(self.inflight)):
                r, k, task = self.inflight.pop(f)
                try:
                    res = eng.result(f)
                except Exception:  # noqa: BLE001 - a step lost while stopping is recorded as interrupted below
                    continue
                res["argv_text"] = task["key_argv"]
                self.finish(r, k, res)
            time.sleep(0.05)
        if self.inflight:
            _interrupt_steps(signal.SIGKILL)
            eng.cancel(list(self.inflight))
        for r, k, _ in self.inflight.values():
            self.outcomes[r.name].status = "interrupted"
            self.outcomes[r.name].failed_step = r.steps[k].folder

    def conclude(self, t_start: float) -> BatchResult:
        """Close each run's outcome, write the manifest, the hashes and the summaries."""
        for r in self.p.runs:
            o = self.outcomes[r.name]
            started = bool(o.steps)
            done_folders = {s.folder for s in o.steps}
            for s in r.steps:
                if s.folder not in done_folders:
                    o.steps.append(StepOutcome(s.folder, s.command, "not run"))
            if o.status == "not run" and all(s.status == "finished" for s in o.steps):
                o.status = "ok"
            elif o.status == "not run" and started:  # stopped between two steps by an interrupt
                o.status = "interrupted"
        self.save_manifest()
        _write_json_sorted(self.out / HASHES, {"format": "eurocalib-batch-hashes", "version": 1, "files": self.used})
        rows, columns = summary_table(self.p, self.out, self.outcomes)
        _write_if_changed(self.out / SUMMARY_CSV, _csv_text(rows, columns))
        _write_if_changed(self.out / SUMMARY_HTML, _html_text(self.p, rows, columns))
        runs = [self.outcomes[r.name] for r in self.p.runs]
        failed = [o for o in runs if o.status == "failed"]
        exit_status = 130 if self.interrupted else (1 if failed else 0)
        seconds = time.monotonic() - t_start
        ok = sum(o.status in ("ok", "warning") for o in runs)
        self.log(f"batch: {'interrupted; ' if self.interrupted else ''}{ok} of {len(runs)} runs ok"
                 + (f", failed: {', '.join(f'{o.name} ({o.failed_step})' for o in failed)}" if failed else "")
                 + f"; {self.counts['run']} steps run, {self.counts['skipped']} up to date, {seconds:.1f} s; "
                 f"summary: {self.out / SUMMARY_CSV}, {self.out / SUMMARY_HTML}")
        return BatchResult(self.out, runs, exit_status, self.counts["run"], self.counts["skipped"], seconds)


# ---------------------------------------------------------------------------------------------
# The summary: a row per run, key figures from each step's report.json

def _get(d, *keys):
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


def _scaled(v, s):
    return None if v is None else v * s


def _figures(command: str, r: dict) -> list:
    """(name, value) pairs for the summary from one report.json (data_specs/batch_summary.md)."""
    f = []
    if command == "calibrate-imu-camera":
        f.append(("status", r.get("status")))
        for c in r.get("cameras") or []:
            n = c.get("name")
            f += [(f"{n}.reprojection_rms_px", c.get("reprojection_rms_px")),
                  (f"{n}.time_offset_ms", _scaled(c.get("time_offset_s"), 1e3)),
                  (f"{n}.time_offset_std_ms", _scaled(c.get("time_offset_std_s"), 1e3)),
                  (f"{n}.T_BS_change_deg", _get(c, "difference_to_input_T_BS", "rotation_deg")),
                  (f"{n}.T_BS_change_mm", _get(c, "difference_to_input_T_BS", "translation_mm"))]
        f += [("gyro_residual_rms_sigma", _get(r, "imu", "gyro_residual_rms_sigma")),
              ("accel_residual_rms_sigma", _get(r, "imu", "accel_residual_rms_sigma"))]
    elif command == "calibrate-cameras":
        f.append(("status", r.get("status")))
        for n, c in sorted((r.get("cameras") or {}).items()):
            f += [(f"{n}.reprojection_rms_px", c.get("reprojection_rms_px")), (f"{n}.coverage", c.get("coverage"))]
    elif command == "align-groundtruth":
        off = r.get("time_offset") or {}
        f += [("status", r.get("status")), ("sensor", r.get("sensor")),
              ("time_offset_ms", _scaled(off.get("offset_s"), 1e3)),
              ("time_offset_std_ms", _scaled(off.get("offset_std_s"), 1e3)),
              ("drift_ppm", off.get("drift_ppm")),
              ("tracker_position_sigma_mm", _get(r, "residuals", "tracker", "position_sigma_mm")),
              ("T_BS_change_deg", _get(r, "reference", "shipped_T_BS", "rotation_difference_deg")),
              ("T_BS_change_mm", _get(r, "reference", "shipped_T_BS", "translation_difference_mm")),
              ("groundtruth_position_rmse_mm", _get(r, "reference", "shipped_groundtruth", "position_rmse_mm")),
              ("groundtruth_rotation_rmse_deg", _get(r, "reference", "shipped_groundtruth", "rotation_rmse_deg"))]
    elif command == "compare":
        f.append(("verdict", r.get("status")))
        for n, c in sorted((r.get("cameras") or {}).items()):
            f.append((f"{n}.projection_diff_p95_px", _get(c, "projection_diff_px", "intrinsics_only", "p95")))
        for n, s in sorted((r.get("sensors") or {}).items()):
            f += [(f"{n}.rotation_deg", s.get("rotation_deg")),
                  (f"{n}.translation_mm", _get(s, "translation_mm", "total")),
                  (f"{n}.time_offset_diff_ms", _get(s, "time_offset_ms", "difference"))]
    elif command == "detect":
        for n, c in sorted((r.get("cameras") or {}).items()):
            f += [(f"{n}.frames_with_target", c.get("frames_with_target")), (f"{n}.corners", c.get("corners_total"))]
    elif command == "validate":
        f += [("valid", r.get("valid")), ("num_errors", r.get("num_errors")), ("num_warnings", r.get("num_warnings"))]
    elif "status" in r:
        f.append(("status", r.get("status")))
    return f


FIXED_COLUMNS = ["name", "status", "dataset", "steps_finished", "steps_total", "failed_step", "message",
                 "seconds", "log"]


def summary_table(p: Plan, out: Path, outcomes: dict):
    """(rows, columns): rows are dicts; columns the fixed ones then every figure column in the
    order first met (plan order)."""
    columns = list(FIXED_COLUMNS)
    rows = []
    for r in p.runs:
        o = outcomes[r.name]
        row = {"name": r.name, "status": o.status, "dataset": r.dataset or "",
               "steps_finished": sum(s.status == "finished" for s in o.steps), "steps_total": len(r.steps),
               "failed_step": o.failed_step, "message": o.message,
               "seconds": round(sum(s.seconds for s in o.steps if s.status == "finished"), 1),
               "log": ""}
        if o.failed_step and (out / r.name / f"{o.failed_step}.log").is_file():
            row["log"] = f"{r.name}/{o.failed_step}.log"
        seen = {}
        warned = False
        for s in o.steps:
            if s.status not in ("finished", "failed") or not s.ran:  # no figures of an older output
                continue
            seen[s.command] = seen.get(s.command, 0) + 1
            prefix = s.command if seen[s.command] == 1 else f"{s.command}#{seen[s.command]}"
            folder = out / r.name / s.folder
            report = _read_json(folder / "report.json", None)
            link = next((f"{r.name}/{s.folder}/{n}" for n in ("report.html", "report.json") if (folder / n).is_file()), "")
            items = [("report", link)] + (_figures(s.command, report) if isinstance(report, dict) else [])
            for k, v in items:
                col = f"{prefix}.{k}"
                if col not in columns:
                    columns.append(col)
                row[col] = v
            warned |= isinstance(report, dict) and report.get("status") == "warning"
        if o.status == "ok" and warned:
            row["status"] = o.status = "warning"
        rows.append(row)
    return rows, columns


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def _csv_text(rows, columns) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for row in rows:
        w.writerow([_cell(row.get(c)) for c in columns])
    return buf.getvalue()


def _html_text(p: Plan, rows, columns) -> str:
    """The summary page: the runs (status, failure, links to every report), then one table per
    step command with its figures, a row per run that has the step. No scripts, no date: the same
    results give the same bytes."""
    from eurocalib import __version__
    from eurocalib.report import _CSS, _STATUS_CLASS

    e = html.escape

    def td(v, cls=""):
        text = _cell(v)
        if not cls and isinstance(v, str):
            cls = "txt"
        return f'<td class="{cls}">{e(text)}</td>' if cls else f"<td>{e(text)}</td>"

    def status_td(v):
        return td(v, "txt " + _STATUS_CLASS.get(_cell(v).lower(), "neutral") if v else "txt")

    def link(href, label):
        return f'<a href="{e(href)}">{e(label)}</a>'

    def table(head, body_rows):
        return ('<div style="overflow-x:auto"><table><thead><tr>' + "".join(f"<th>{e(h)}</th>" for h in head)
                + "</tr></thead><tbody>" + "".join("<tr>" + "".join(r) + "</tr>" for r in body_rows)
                + "</tbody></table></div>")

    report_cols = [c for c in columns if c.endswith(".report")]
    runs = []
    for row in rows:
        failed = row["failed_step"]
        failed_cell = (f'<td class="txt">{link(row["log"], failed)}</td>' if row["log"] else td(failed))
        links = " &middot; ".join(link(row[c], c[:-len(".report")]) for c in report_cols if row.get(c))
        runs.append([td(row["name"]), status_td(row["status"]), td(row["dataset"]),
                     td(f'{row["steps_finished"]}/{row["steps_total"]}'), failed_cell, td(row["message"]),
                     td(row["seconds"]), f'<td class="txt">{links}</td>'])
    parts = [table(["run", "status", "dataset", "steps", "failed step", "message", "seconds", "reports"], runs)]
    groups = {}
    for c in columns[len(FIXED_COLUMNS):]:
        prefix, figure = c.split(".", 1)
        if figure != "report":
            groups.setdefault(prefix, []).append(c)
    for prefix, cols in groups.items():
        body = [[td(row["name"])] + [status_td(row.get(c)) if c.rsplit(".", 1)[-1] in ("status", "verdict")
                                     else td(row.get(c)) for c in cols]
                for row in rows if any(row.get(c) is not None for c in cols)]
        parts.append(f"<h2>{e(prefix)}</h2>" + table(["run"] + [c.split(".", 1)[1] for c in cols], body))
    n_bad = sum(r["status"] in ("failed", "interrupted") for r in rows)
    banner_cls, banner = ("bad", f"{n_bad} of {len(rows)} runs failed or were interrupted") if n_bad else \
        ("ok", f"all {len(rows)} runs ok")
    return "\n".join([
        "<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
        "<meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; style-src 'unsafe-inline'\">",
        f"<title>batch: {e(p.source)}</title><style>{_CSS}</style></head><body><main>",
        f"<h1>batch: {e(p.source)}</h1>",
        f'<div class="sub">eurocalib {e(__version__)} &middot; a row per run; the figures are defined in '
        "data_specs/batch_summary.md; the same table as summary.csv</div>",
        f'<div class="banner {banner_cls}">{e(banner)}</div>',
        *parts, "</main></body></html>"]) + "\n"
