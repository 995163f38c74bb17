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

import json
import os
import signal
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

from eurocalib.batch.engines import _cores, _DaskEngine, _interrupt_steps, _LocalEngine, _stopping, execute_step  # noqa: F401
from eurocalib.batch.hashing import _Hasher, _sha256_file, _tool_fingerprint  # noqa: F401
from eurocalib.batch.plan import (  # noqa: F401
    _STAGING,
    HASHES,
    MANIFEST,
    SUMMARY_CSV,
    SUMMARY_HTML,
    Plan,
    Run,
    Step,
    _assemble,
    _commands,
    _read_json,
    load_plan,
)
from eurocalib.batch.summary import _csv_text, _html_text, summary_table
from eurocalib.errors import InputError
from eurocalib.util import refuse_overlap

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


def _write_if_changed(path: Path, text: str) -> None:
    """Atomic write, skipped when the file already holds these bytes (a rerun changes nothing)."""
    from eurocalib.util import write_atomic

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
        raise InputError("a scheduler address needs engine dask")
    if jobs is not None and jobs < 1:
        raise InputError(f"jobs {jobs} (expected >= 1)")
    out = Path(out).resolve()
    for r in p.runs:
        if r.dataset_path is not None and (out == r.dataset_path or r.dataset_path in out.parents):
            raise InputError(f"{out}: output folder is inside the dataset {r.dataset} of run {r.name} "
                             "(expected a folder elsewhere)")
    _check_output(p, out)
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


def _check_output(p: Plan, out: Path) -> None:
    """OUT may not be, lie in or contain the plan or a run's dataset, and an existing non-empty
    OUT must be an earlier batch's (it holds .lock, and the manifest once a step finished): a
    rerun resumes it, but a batch never writes into a folder of other files."""
    inputs = [r.dataset_path for r in p.runs] + ([Path(p.source)] if p.source != "<plan>" else [])
    refuse_overlap(out, inputs)
    if out.is_dir() and any(out.iterdir()) and not ((out / MANIFEST).is_file() or (out / ".lock").is_file()):
        raise InputError(f"{out}: output folder exists, is not empty and holds no batch output (expected a new "
                         "or empty folder, or the output of an earlier batch to resume)")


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
                         "expected one batch per output folder)") from None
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
        from eurocalib.util import progress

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
        # A step stopped by a signal that did not reach this process (sent to its process group,
        # or to the step alone) still leaves the batch unfinished: 130, never 0.
        interrupted = self.interrupted or any(o.status == "interrupted" for o in runs)
        exit_status = 130 if interrupted else (1 if failed else 0)
        seconds = time.monotonic() - t_start
        ok = sum(o.status in ("ok", "warning") for o in runs)
        self.log(f"batch: {'interrupted; ' if interrupted else ''}{ok} of {len(runs)} runs ok"
                 + (f", failed: {', '.join(f'{o.name} ({o.failed_step})' for o in failed)}" if failed else "")
                 + f"; {self.counts['run']} steps run, {self.counts['skipped']} up to date, {seconds:.1f} s; "
                 f"summary: {self.out / SUMMARY_CSV}, {self.out / SUMMARY_HTML}")
        return BatchResult(self.out, runs, exit_status, self.counts["run"], self.counts["skipped"], seconds)
