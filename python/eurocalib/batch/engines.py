"""One step in its own process, and the engines that run steps: a local pool of threads each
waiting for its step process, or a dask cluster."""

from __future__ import annotations

import hashlib
import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from eurocalib.batch.hashing import _Hasher, _worker_fingerprint
from eurocalib.batch.plan import _STAGING, _STEP_ENV, _read_json
from eurocalib.errors import InputError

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
            raise InputError(f"--engine dask needs the distributed package (Debian: python3-distributed): {e}") from e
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
                             "(expected a running scheduler at that address)") from e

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
