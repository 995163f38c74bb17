"""Small helpers shared by the commands: paths, staged outputs, atomic writes, untrusted marks,
progress, JSON reports, a bounded parallel map."""

from __future__ import annotations

import contextlib
import errno
import importlib.resources
import json
import os
import shutil
import signal
import sys
import tempfile
import threading
from collections import deque
from pathlib import Path

from eurocalib.errors import InputError, UntrustedResult

# data_specs/ ships inside the package (a link to the repository's folder, copied by the build);
# installs are plain directories, so the resource is a real path.
SPECS_DIR = Path(str(importlib.resources.files("eurocalib") / "data_specs"))


def resolve_mav0(path: str | os.PathLike) -> Path:
    """Return the mav0 folder of DATASET (a folder containing mav0/, or mav0 itself)."""
    p = Path(path)
    if not p.is_dir():
        raise InputError(f"{p}: not a folder (expected a dataset folder containing mav0/)")
    if (p / "mav0").is_dir():
        return p / "mav0"
    if p.name == "mav0" or any((c / "sensor.yaml").is_file() for c in p.iterdir() if c.is_dir()):
        return p
    raise InputError(f"{p}: no mav0/ folder (expected a dataset folder containing mav0/, or mav0 itself)")


def refuse_overlap(output: str | os.PathLike, inputs, what: str = "output folder") -> Path:
    """The resolved OUTPUT; InputError when it is, lies inside or contains one of INPUTS (files or
    folders; None entries are skipped): a command never writes into, or replaces, its inputs."""
    out = Path(output).resolve()
    for inp in inputs:
        if inp is None:
            continue
        src = Path(inp).resolve()
        if out == src:
            why = "is the input"
        elif src in out.parents:
            why = "is inside the input"
        elif out in src.parents:
            why = "contains the input"
        else:
            continue
        elsewhere = "a folder" if what.endswith("folder") else "a path"
        raise InputError(f"{output}: {what} {why} {inp} (expected {elsewhere} elsewhere: inputs are never modified)")
    return out


def check_output_outside(output: str | os.PathLike, *inputs: str | os.PathLike) -> Path:
    """Refuse an output folder inside, equal to or containing an input, then create it."""
    out = refuse_overlap(output, inputs)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InputError(f"{output}: cannot create the output folder ({e.strerror})") from None
    return out


def check_output(output: str | os.PathLike, *, force: bool = False, inputs=(), new_path: bool = False) -> Path:
    """The resolved OUTPUT, or InputError when staged_output would refuse it: OUTPUT is, lies
    inside or contains an input; it is (or contains) the current folder; it exists non-empty
    without `force` (new_path: it exists at all without `force`); it is a file where a folder is
    expected. Nothing is created: for an API that stages its output itself, so that its command
    refuses a bad OUTPUT before any work."""
    out = refuse_overlap(output, inputs, "output" if new_path else "output folder")
    if out.is_dir() and not out.is_symlink():
        if out == Path.cwd().resolve() or out in Path.cwd().resolve().parents:
            raise InputError(f"{output}: output folder is or contains the current folder (expected a folder elsewhere)")
        try:
            non_empty = any(out.iterdir())
        except OSError as e:
            raise InputError(f"{output}: cannot read the output folder ({e.strerror})") from None
        if non_empty and not force:
            raise InputError(f"{output}: output folder exists and is not empty (use --force to replace it)")
    elif out.exists() or out.is_symlink():
        if not new_path:
            raise InputError(f"{output}: exists and is not a folder (expected a new output folder)")
        if not force:
            raise InputError(f"{output}: exists (use --force to replace it)")
    return out


@contextlib.contextmanager
def staged_output(output: str | os.PathLike, *, force: bool = False, inputs=(), new_path: bool = False):
    """Write a command's output whole or not at all.

        with staged_output(args.output, force=args.force, inputs=[args.dataset]) as stage:
            write_everything_into(stage)                    # stage: an empty folder
        with staged_output("out.bag", new_path=True) as path:
            write_a_bag(path)                               # path: does not exist yet

    The output is a folder (the default: `stage` is an empty folder that becomes OUTPUT) or, with
    new_path, whatever the caller creates at the yielded path, which does not exist yet: a file
    (export-bag's OUT.bag) or a folder that a writer insists on making itself (a ROS 2 bag).

    Before anything is computed: OUTPUT must not be, lie inside or contain an input; an existing
    OUTPUT is refused unless `force` (an empty folder is fine); the parent must be writable (a
    staging folder is made there, beside OUTPUT, so the final rename stays on one filesystem). On
    success the new output replaces OUTPUT as a whole (an atomic exchange where the filesystem has
    one), so OUTPUT holds either the earlier results or the new ones, never a mix. On any error,
    Ctrl-C or SIGTERM (the CLI raises KeyboardInterrupt for it) the staging folder is removed and
    an earlier OUTPUT is left untouched. A result that raises UntrustedResult still lands, with
    its calibration files marked (mark_untrusted). Messages that name files in the staging folder
    are rewritten to name them under OUTPUT.
    """
    out = check_output(output, force=force, inputs=inputs, new_path=new_path)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.staging-", dir=out.parent))
    except OSError as e:
        what = "output" if new_path else "output folder"
        raise InputError(f"{output}: cannot write the {what} in {out.parent} ({e.strerror})") from None
    payload = stage / out.name if new_path else stage
    try:
        yield payload
    except UntrustedResult as e:
        rename_in_error(e, payload, output)
        _land(stage, payload, out, untrusted=[str(e)])
        raise
    except BaseException as e:
        _remove_tree(stage)
        rename_in_error(e, payload, output)
        raise
    if not (payload.exists() or payload.is_symlink()):
        _remove_tree(stage)
        raise RuntimeError(f"staged_output: nothing was written at {payload}")
    _land(stage, payload, out)


def _land(stage: Path, payload: Path, out: Path, untrusted=None) -> None:
    try:
        if untrusted and payload.is_dir():
            mark_untrusted(payload, untrusted)
        _commit(payload, out, made_by_mkdtemp=payload == stage)
    finally:
        _remove_tree(stage)  # gone already when it was the payload; else empty or holding the old OUT


def add_force_argument(parser) -> None:
    """--force, for every command that writes an output folder."""
    parser.add_argument("--force", action="store_true",
                        help="replace an existing non-empty output folder (as a whole, once the run succeeds)")


def rename_in_error(e: BaseException, stage, output) -> None:
    """Name OUTPUT instead of STAGE (a staging or temporary path) in an error's message."""
    old, new = str(stage), str(output)
    if isinstance(e, OSError):
        for attr in ("filename", "filename2"):
            v = getattr(e, attr, None)
            if isinstance(v, str) and old in v:
                setattr(e, attr, v.replace(old, new))
    elif e.args and isinstance(e.args[0], str) and old in e.args[0]:
        e.args = (e.args[0].replace(old, new),) + e.args[1:]


def _remove_tree(path: Path) -> None:
    with _sigint_deferred():
        shutil.rmtree(path, ignore_errors=True)


@contextlib.contextmanager
def _sigint_deferred():
    """Hold a Ctrl-C back until the block ends, so a rename/cleanup pair is never cut in half."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    hit = []
    previous = signal.signal(signal.SIGINT, lambda *a: hit.append(True))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if hit:
            raise KeyboardInterrupt


def _commit(new: Path, out: Path, made_by_mkdtemp: bool) -> None:
    """Put NEW (a file or folder) in place of OUT (which may exist: it is replaced whole) and
    remove the old one."""
    with _sigint_deferred():
        if made_by_mkdtemp:  # mkdtemp makes it 0700; outputs get what mkdir would give
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(new, 0o777 & ~umask)
        if not (out.exists() or out.is_symlink()):
            os.rename(new, out)
            return
        if _exchange(new, out):
            _remove_path(new)  # now the earlier OUT
            return
        aside = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
        os.rename(out, aside / "old")
        try:
            os.rename(new, out)
        except BaseException:
            os.rename(aside / "old", out)
            raise
        shutil.rmtree(aside, ignore_errors=True)


def _remove_path(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux renameat2 RENAME_EXCHANGE); False where unsupported."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    fn = getattr(libc, "renameat2", None)
    if fn is None:
        return False
    at_fdcwd, rename_exchange = -100, 2
    if fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def amend_comment(sensor, stale: str, note: str | None = None) -> None:
    """Drop the parts of a SensorYaml's comment that mention STALE (a parenthesis holding it, a
    ';'-separated clause holding it) and add NOTE: the comment then describes the values written."""
    import re

    text = re.sub(rf"\s*\([^()]*{re.escape(stale)}[^()]*\)", "", sensor.comment or "", flags=re.I)
    clauses = [c.strip() for c in text.split(";") if c.strip() and stale.lower() not in c.lower()]
    sensor.comment = "; ".join(clauses + ([note] if note else []))


def mark_T_BS_estimated(sensor, note: str) -> None:
    """For the SensorYaml of a sensor whose T_BS a command estimated: drop import-bag's
    `T_BS_placeholder` key and the comment's words about a placeholder (they described the input's
    T_BS, not this one), and add NOTE to the comment."""
    sensor.extra = [(k, v) for k, v in sensor.extra if k != "T_BS_placeholder"]
    amend_comment(sensor, "placeholder", note)


UNTRUSTED_PREFIX = "UNTRUSTED RESULT"


def untrusted_note(reasons) -> str:
    """One line saying that a calibration cannot be trusted and why, for the files it writes."""
    text = "; ".join(str(r).strip() for r in reasons if str(r).strip()) or "see report.json"
    return f"{UNTRUSTED_PREFIX} (eurocalib): {text}. Check report.json before using these values."


def mark_untrusted(folder: str | os.PathLike, reasons) -> list[Path]:
    """Put untrusted_note(REASONS) into the calibration files under FOLDER: the `comment:` of every
    mav0/<sensor>/sensor.yaml and a leading comment line of every camchain*.yaml. Files already
    marked are left alone. Returns the files changed."""
    from eurocalib import _core

    folder = Path(folder)
    note = untrusted_note(reasons)
    changed = []
    for path in sorted(folder.glob("mav0/*/sensor.yaml")):
        s = _core.read_sensor_yaml(str(path))
        if s.comment.startswith(UNTRUSTED_PREFIX):
            continue
        s.comment = note + (f" Previous comment: {s.comment}" if s.comment else "")
        _core.write_sensor_yaml(str(path), s)
        changed.append(path)
    for path in sorted(folder.glob("camchain*.yaml")):
        text = path.read_text()
        # The note goes after a "%YAML" / "---" header: OpenCV's reader wants the directive first.
        lines = text.splitlines(keepends=True)
        n_header = 0
        if lines and lines[0].startswith("%YAML"):
            n_header = 2 if len(lines) > 1 and lines[1].rstrip() == "---" else 1
        if "".join(lines[n_header:]).startswith(f"# {UNTRUSTED_PREFIX}"):
            continue
        write_atomic(path, "".join(lines[:n_header]) + f"# {note}\n" + "".join(lines[n_header:]))
        changed.append(path)
    return changed


def write_atomic(path: str | os.PathLike, data: str | bytes) -> None:
    """Write a file atomically: temp file in the same folder, fsync, rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    mode = "wb" if isinstance(data, bytes) else "w"
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, mode) as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        # mkstemp makes the file 0600; outputs get the usual 0666 & ~umask, like open() would.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException as e:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(e, OSError) and e.filename is None:
            e.filename = str(path)  # a full disk names the file it could not write
        raise


@contextlib.contextmanager
def naming_os_errors(path: str | os.PathLike):
    """An OSError raised in the block without a file name (a write to a file already open, as
    on a full disk: "No space left on device" and nothing else) names PATH, the file written."""
    try:
        yield
    except OSError as e:
        if e.filename is None:
            e.filename = str(path)
        raise


def write_json(path: str | os.PathLike, obj) -> None:
    write_atomic(path, json.dumps(obj, indent=2, sort_keys=False, default=_json_default) + "\n")


def _json_default(o):
    try:
        import numpy as np

        if isinstance(o, np.ndarray):
            return o.tolist()
        if isinstance(o, np.generic):
            return o.item()
    except ImportError:  # pragma: no cover
        pass
    raise TypeError(f"not JSON serialisable: {type(o)}")


def preload_matplotlib() -> threading.Thread:
    """Import matplotlib's pyplot (Agg) on a background thread and return it: the import takes
    most of a second of Python, which a command can overlap with a C++ solve that has released
    the GIL. A later `import matplotlib.pyplot` waits for this one (the import lock); joining is
    optional (forked_map joins it before it forks)."""
    def load():
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot  # noqa: F401

    t = threading.Thread(target=load, name="preload-matplotlib", daemon=True)
    t.start()
    _preloads.append(t)
    return t


_preloads: list = []  # preload_matplotlib()'s threads


def save_figure(fig, path: str | os.PathLike) -> None:
    """Save a matplotlib figure as PNG atomically and close it. A figure with a layout engine
    (constrained_layout) already fits its contents: the tight bounding box, which draws the figure
    once more to measure it, is for the others."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches=None if fig.get_layout_engine() is not None else "tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    write_atomic(path, buf.getvalue())


_quiet = False


def set_quiet(quiet: bool) -> bool:
    """Silence (True) or allow (False) every progress display of this process (the CLI's global
    --quiet); returns the previous setting."""
    global _quiet
    previous, _quiet = _quiet, bool(quiet)
    return previous


def progress_enabled() -> bool:
    """Whether progress is shown: stderr is a terminal and --quiet was not given. EUROCALIB_PROGRESS=1
    forces it (=0 silences it) whatever stderr is; --quiet wins over both."""
    if _quiet:
        return False
    forced = os.environ.get("EUROCALIB_PROGRESS")
    if forced in ("0", "1"):
        return forced == "1"
    return sys.stderr.isatty()


def progress(iterable=None, total=None, desc="", unit="it"):
    """A tqdm progress bar on stderr (with an ETA when `total` is known); disabled unless
    progress_enabled()."""
    from tqdm import tqdm

    return tqdm(iterable, total=total, desc=desc, unit=unit, disable=not progress_enabled(), file=sys.stderr)


class StageProgress:
    """Shows a solver's progress on stderr: the progress callable _solver.call and the solvers'
    bindings take (a dict {stage, stage_index, num_stages, iteration, max_iterations, cost}).

        with StageProgress("calibrate-imu-camera") as show:
            result = camera_imu.calibrate(problem, progress=show)

    A live line names the running stage, its place in the plan and the Ceres iteration (of at most
    max_iterations) with its cost; each finished stage leaves a line with its wall time and
    iteration count. Stages are of very different lengths and Ceres stops when it converges, so no
    ETA is claimed here (progress() shows one where the total is known: frames, messages). Does
    nothing unless progress_enabled(); the result never depends on it. Iteration updates are
    drawn at most every `min_interval` seconds; a new stage and its first iteration are drawn at
    once (a stage of iterations shorter than the interval still shows that it iterates).
    """

    def __init__(self, what: str, min_interval: float = 0.05):
        self.what, self.min_interval = what, min_interval
        self.enabled = progress_enabled()
        self._bar = None
        self._stage = None
        self._t_stage = self._t_drawn = 0.0
        self._iterations = 0
        self._iteration_drawn = False

    def __call__(self, p: dict) -> None:
        if not self.enabled:
            return
        import time

        now = time.monotonic()
        new_stage = p["stage"] != self._stage
        if new_stage:
            self._stage_done(now)
            self._stage, self._t_stage, self._iterations = p["stage"], now, 0
            self._iteration_drawn = False
        self._iterations = max(self._iterations, p["iteration"])
        first_iteration = p["iteration"] >= 0 and not self._iteration_drawn
        if not new_stage and not first_iteration and now - self._t_drawn < self.min_interval:
            return
        self._iteration_drawn |= p["iteration"] >= 0
        n = p.get("num_stages") or 0
        place = f"stage {p['stage_index'] + 1}/{n}" if n else f"stage {p['stage_index'] + 1}"
        text = f"{self.what}: {place} {p['stage']}"
        if p["iteration"] >= 0:
            text += f", iteration {p['iteration']} of at most {p['max_iterations']}, cost {p['cost']:.6g}"
        if self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(total=None, desc=text, file=sys.stderr, bar_format="{desc} [{elapsed}]", leave=False)
        else:
            self._bar.set_description_str(text)
        self._t_drawn = now

    def _stage_done(self, now: float) -> None:
        if self._stage is None:
            return
        its = f", {self._iterations} iterations" if self._iterations else ""
        self._bar.write(f"{self.what}: {self._stage} done in {now - self._t_stage:.1f} s{its}", file=sys.stderr)

    def close(self, finished: bool = True) -> None:
        """End the display; finished: the last stage completed (its line is written)."""
        if self._bar is None:
            return
        import time

        if finished:
            self._stage_done(time.monotonic())
        self._bar.close()
        self._bar = None

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self.close(finished=exc_type is None)
        return False


def ordered_map(fn, items, jobs: int = 0, depth: int | None = None):
    """Yield fn(item) for every item, in input order, computed on `jobs` threads (0: all cores).

    At most `depth` (default 2 * jobs) items are in flight, so memory stays flat however long
    `items` is (it is consumed lazily, in the caller's thread). fn gains from threads when it
    releases the GIL (OpenCV, the C++ core). An exception of fn is raised at its item's turn;
    items not yet started are then cancelled.
    """
    from concurrent.futures import ThreadPoolExecutor

    jobs = int(jobs) if jobs and jobs > 0 else (os.cpu_count() or 1)
    if jobs == 1:
        yield from map(fn, items)
        return
    depth = max(1, depth or 2 * jobs)
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        pending: deque = deque()
        try:
            for item in items:
                pending.append(pool.submit(fn, item))
                if len(pending) >= depth:
                    yield pending.popleft().result()
            while pending:
                yield pending.popleft().result()
        finally:
            for f in pending:
                f.cancel()



def forked_map(fn, items, jobs: int = 0) -> list:
    """[fn(item) for item in items] on `jobs` processes (0: all cores): item i on worker i % jobs,
    worker 0 being this process, the others forked from it (they see every object fn closes over;
    their results come back pickled). Matplotlib and the Python parts of the fits hold the GIL,
    so threads would not overlap them; processes do. The first exception in item order is
    raised here (a forked worker's as it was raised, or as a RuntimeError with its traceback
    when it does not pickle), after every worker has ended; one worker (or no os.fork) runs the
    items in order here."""
    import pickle

    items = list(items)
    jobs = int(jobs) if jobs and jobs > 0 else (os.cpu_count() or 1)
    jobs = min(jobs, len(items))
    if jobs <= 1 or not hasattr(os, "fork"):
        return [fn(x) for x in items]

    def share(w):  # (index, ok, result or exception) of worker w's items, stopping at an error
        out = []
        for i in range(w, len(items), jobs):
            try:
                out.append((i, True, fn(items[i])))
            except Exception as e:  # noqa: BLE001 - handed to the caller, in item order
                out.append((i, False, e))
                break
        return out

    # A child forked while a thread imports would hold that import's lock with no thread to free it.
    while _preloads:
        _preloads.pop().join()
    sys.stdout.flush()
    sys.stderr.flush()
    children = []
    for w in range(1, jobs):
        r, wfd = os.pipe()
        pid = os.fork()
        if pid == 0:  # the child: its share down the pipe, then out without the parent's exit handlers
            os.close(r)
            code = 0
            try:
                done = share(w)
                try:
                    data = pickle.dumps(done)
                except Exception:  # noqa: BLE001 - an exception that does not pickle
                    import traceback

                    done = [(i, ok, v if ok else RuntimeError("".join(traceback.format_exception(v))))
                            for i, ok, v in done]
                    data = pickle.dumps(done)
                with os.fdopen(wfd, "wb") as f:
                    f.write(data)
            except BaseException:  # noqa: BLE001 - reported to the parent by the exit status
                code = 1
            finally:
                os._exit(code)
        os.close(wfd)
        children.append((pid, r))
    results: list = [None] * len(items)
    errors = {}

    def take(done):
        for i, ok, v in done:
            if ok:
                results[i] = v
            else:
                errors[i] = v

    try:
        take(share(0))
    finally:
        for pid, r in children:
            with os.fdopen(r, "rb") as f:
                data = f.read()
            code = os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1])
            if code != 0 or not data:
                errors.setdefault(len(items), RuntimeError(f"a forked worker failed (exit status {code})"))
                continue
            take(pickle.loads(data))
    if errors:
        raise errors[min(errors)]
    return results
