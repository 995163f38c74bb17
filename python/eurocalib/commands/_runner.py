"""The one way a command runs: its inputs and outputs declared once (a Spec), the checks every
command owes its user made here, in this order, before any long work:

  1. option ranges (Range) and the command's own usage checks: UsageError, exit 2, naming the
     option as typed;
  2. every input path given exists: InputError naming the option (or the positional's name) and
     the path, within moments of the start, not after a detection pass;
  3. the output: not an input, not inside or around one, empty or replaced only with --force
     (util.check_output); then staged (util.staged_output), so that it appears whole when the
     work returns and not at all on an error, Ctrl-C or a signal;
  4. the recording opened (a dataset folder or a bag), the work called with the staged output.

invoke() turns what the work raises into the exit status of the README (0 ok, 1 failed check or
invalid input or I/O failure naming the path, 2 usage error, 130 interrupted whatever delivered the
signal: Ctrl-C, SIGINT to the process group, SIGTERM, SIGHUP).

    SPEC = Spec(inputs={"dataset": "DATASET", "target": "--target"}, source="dataset",
                ranges=(Range("--jobs", lo=0, expected="0 for all cores, or a positive number"),))

    def run(args) -> int:
        return _runner.run(args, SPEC, _work)      # _work(args, out, src) -> exit status
"""

from __future__ import annotations

import contextlib
import errno
import math
import signal
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path


@dataclass(frozen=True)
class Range:
    """An option's numeric range, lo <= value <= hi (strict where open); None (the option not
    given: the C++ default) is always in range, NaN never."""

    option: str                # as typed, "--threads"; the attribute is its name with "_"
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    expected: str = ""         # shown after the value: "(expected >= 1)"

    @property
    def attr(self) -> str:
        return self.option.lstrip("-").replace("-", "_")

    def holds(self, v) -> bool:
        if v is None:
            return True
        if isinstance(v, float) and math.isnan(v):
            return False
        if self.lo is not None and not (v > self.lo if self.lo_open else v >= self.lo):
            return False
        return self.hi is None or (v < self.hi if self.hi_open else v <= self.hi)

    def outside(self, kind=float):
        """A value of type kind this range refuses (for the tests: one per side it bounds)."""
        if self.lo is not None:
            return kind(self.lo) if self.lo_open else kind(self.lo) - 1
        return kind(self.hi) if self.hi_open else kind(self.hi) + 1

    def check(self, args) -> None:
        from eurocalib.errors import UsageError

        v = getattr(args, self.attr)
        if not self.holds(v):
            raise UsageError(f"{self.option} {v} (expected {self.expected or self._bounds()})")

    def _bounds(self) -> str:
        lo = None if self.lo is None else f"{'>' if self.lo_open else '>='} {self.lo:g}"
        hi = None if self.hi is None else f"{'<' if self.hi_open else '<='} {self.hi:g}"
        return " and ".join(x for x in (lo, hi) if x)


@dataclass(frozen=True)
class Spec:
    """What a command reads and writes, by the attribute argparse gives each argument."""

    inputs: dict = field(default_factory=dict)   # attribute -> name shown ("DATASET", "--target")
    output: str | None = "output"                # attribute of the output path (None: none)
    new_path: bool = False                       # the output is a new path the work creates (a file,
                                                 # or a folder a writer makes itself), not a folder
    # runner: the runner stages it; api: the API stages it, the runner refuses a bad one before
    # the work; resumable: the API keeps an earlier output it recognises (the runner refuses
    # only an output that is, lies in or contains an input)
    stages: str = "runner"
    source: str | None = None                    # attribute opened as a recording (dataset or bag)
    ranges: tuple = ()                           # Range, checked first
    check: Callable | None = None                # (args) -> None, further usage checks (UsageError)
    outside_datasets: bool = False               # the output may not lie inside any dataset

    def input_paths(self, args) -> list:
        return [getattr(args, a) for a in self.inputs if getattr(args, a, None) is not None]


def run(args, spec: Spec, work: Callable, then: Callable | None = None) -> int:
    """work(args, out, src) with spec's checks made first and its output staged: out is the
    staged output folder or path (None without one, or when the API stages it: then it is the
    work's to pass on), src the opened recording (None without spec.source). Its return value is
    the exit status, or with `then`, what then(args, value) is given once the output has landed
    (a summary printed after the files are in place; an UntrustedResult raised there leaves the
    written files as the work wrote them)."""
    from eurocalib import util

    for r in spec.ranges:
        r.check(args)
    if spec.check is not None:
        spec.check(args)
    _check_inputs_exist(args, spec)
    output = getattr(args, spec.output) if spec.output else None
    force = getattr(args, "force", False)
    inputs = spec.input_paths(args)
    if output is not None and spec.outside_datasets:
        _refuse_inside_dataset(output)
    with contextlib.ExitStack() as stack:
        out = None
        if output is None:
            pass
        elif spec.stages == "runner":
            out = stack.enter_context(util.staged_output(output, force=force, inputs=inputs, new_path=spec.new_path))
        elif spec.stages == "api":
            util.check_output(output, force=force, inputs=inputs, new_path=spec.new_path)
        else:
            util.refuse_overlap(output, inputs)
        src = None
        if spec.source is not None:
            from eurocalib.io.sources import open_from_args

            src = stack.enter_context(open_from_args(args, spec.source))
        try:
            value = work(args, out, src)
        except Exception as e:
            _name_the_option(e, args, spec)
            if isinstance(e, OSError) and e.filename is None and e.errno in _WRITE_ERRNOS and output is not None:
                e.filename = str(output)  # a write the work did not name: at least the output it went to
            raise
    return int((then(args, value) if then is not None else value) or 0)


_WRITE_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)


def _check_inputs_exist(args, spec: Spec) -> None:
    from eurocalib.errors import InputError

    for attr, shown in spec.inputs.items():
        value = getattr(args, attr, None)
        if value is not None and not (Path(value).exists() or Path(value).is_symlink()):
            raise InputError(f"{shown} {value}: no such file or folder")


def _refuse_inside_dataset(output) -> None:
    """A folder written inside a dataset (a mav0 folder, or a folder holding one) would become
    part of that dataset, which is never modified."""
    from eurocalib.errors import InputError

    for folder in Path(output).resolve().parents:
        if folder.name == "mav0" or (folder / "mav0").is_dir():
            root = folder.parent if folder.name == "mav0" else folder
            raise InputError(f"{output}: output folder lies inside the dataset {root} (expected a folder elsewhere: "
                             "a dataset is never modified)")


def _name_the_option(e: BaseException, args, spec: Spec) -> None:
    """An InputError about a file under an input given by an option (--intrinsics-from DIR:
    DIR/mav0/cam0/sensor.yaml:3: ...) says which option brought that file, unless it does."""
    from eurocalib.errors import InputError, UsageError

    if not isinstance(e, InputError) or isinstance(e, UsageError) or not e.args or not isinstance(e.args[0], str):
        return
    text = e.args[0]
    for attr, shown in spec.inputs.items():
        value = getattr(args, attr, None)
        if value is None or not shown.startswith("-") or shown in text:
            continue
        given = str(value).rstrip("/")
        if text.startswith(given) or text.startswith(str(Path(value).resolve())):
            e.args = (f"{shown} {value}: {text}",) + e.args[1:]
            return


# ---------------------------------------------------------------------------------------------
# The exit status


def _interrupt(signum, frame):
    raise KeyboardInterrupt  # SIGTERM (a scheduler), SIGHUP (a closed terminal): Ctrl-C's clean-up


def invoke(args, prog: str) -> int:
    """args._run(args) (a command's run) as the exit status: 0 ok, 1 EurocalibError or OSError
    (the path and the reason, no traceback), 2 UsageError, 130 interrupted."""
    from eurocalib import util
    from eurocalib.errors import EurocalibError, UsageError

    main_thread = threading.current_thread() is threading.main_thread()
    previous = {}
    if main_thread:
        for s in (signal.SIGTERM, signal.SIGHUP):
            previous[s] = signal.signal(s, _interrupt)
        # A process started without a terminal (`cmd &` in a script) inherits SIGINT ignored; a
        # SIGINT sent to its process group still means "stop": clean up and exit 130.
        if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
            previous[signal.SIGINT] = signal.signal(signal.SIGINT, signal.default_int_handler)
    was_quiet = util.set_quiet(args.quiet)
    try:
        return int(args._run(args) or 0)
    except UsageError as e:  # an option out of its range: a usage error, as argparse's own
        print(f"{prog} {args.command}: error: {e}", file=sys.stderr)
        return 2
    except EurocalibError as e:
        print(f"eurocalib {args.command}: error: {e}", file=sys.stderr)
        return 1
    except OSError as e:  # unreadable or unwritable path, full disk: the file and the reason
        print(f"eurocalib {args.command}: error: {os_error_text(e)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"eurocalib {args.command}: interrupted", file=sys.stderr)
        return 130
    finally:
        util.set_quiet(was_quiet)
        for s, handler in previous.items():
            signal.signal(s, handler)


def os_error_text(e: OSError) -> str:
    """'path: reason' for an OSError (both paths for a failed rename)."""
    reason = e.strerror or str(e)
    if e.filename is not None and e.filename2 is not None:
        return f"{e.filename} -> {e.filename2}: {reason}"
    if e.filename is not None:
        return f"{e.filename}: {reason}"
    return reason
