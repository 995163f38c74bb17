"""eurocalib: calibrate and check ASL/EuRoC visual-inertial datasets.

Each command is a module in eurocalib/commands/ exposing NAME, HELP, add_arguments(parser) and
run(args) -> int. Exit status: 0 success, 1 failed check or invalid input, 2 usage error.
DATASET arguments accept a folder containing mav0/, the mav0 folder itself, or a ROS bag.
Long stages show their progress on stderr when it is a terminal; --quiet (before or after
COMMAND) silences it.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import signal
import sys
import threading

from eurocalib import _util
from eurocalib import commands as _commands_pkg
from eurocalib.errors import EurocalibError


def _command_modules():
    mods = []
    for info in sorted(pkgutil.iter_modules(_commands_pkg.__path__), key=lambda i: i.name):
        if info.name.startswith("_"):
            continue
        mods.append(importlib.import_module(f"eurocalib.commands.{info.name}"))
    return sorted(mods, key=lambda m: getattr(m, "ORDER", 100))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="eurocalib",
        description=__doc__.split("\n\n")[0],
        epilog="Run 'eurocalib COMMAND --help' for the options of one command.",
    )
    quiet_help = "no progress display (shown on stderr only when it is a terminal)"
    parser.add_argument("-q", "--quiet", action="store_true", dest="quiet_before_command", help=quiet_help)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for mod in _command_modules():
        p = sub.add_parser(
            mod.NAME,
            help=mod.HELP,
            description=(mod.__doc__ or mod.HELP).strip(),
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        mod.add_arguments(p)
        # after COMMAND too (a command's own --quiet, validate's, also silences progress)
        if "--quiet" not in p._option_string_actions:
            p.add_argument("-q", "--quiet", action="store_true", help=quiet_help)
        p.set_defaults(_run=mod.run)
    return parser


def _terminated(signum, frame):
    raise KeyboardInterrupt  # SIGTERM (a job killed by a scheduler) cleans up like Ctrl-C


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)  # exits 2 on usage errors
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminated) if main_thread else None
    args.quiet = args.quiet_before_command or args.quiet
    was_quiet = _util.set_quiet(args.quiet)
    try:
        return int(args._run(args) or 0)
    except EurocalibError as e:
        print(f"eurocalib {args.command}: error: {e}", file=sys.stderr)
        return 1
    except OSError as e:  # unreadable or unwritable path, full disk: the file and the reason, no traceback
        print(f"eurocalib {args.command}: error: {os_error_text(e)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"eurocalib {args.command}: interrupted", file=sys.stderr)
        return 130
    finally:
        _util.set_quiet(was_quiet)
        if main_thread:
            signal.signal(signal.SIGTERM, previous)


def os_error_text(e: OSError) -> str:
    """'path: reason' for an OSError (both paths for a failed rename)."""
    reason = e.strerror or str(e)
    if e.filename is not None and e.filename2 is not None:
        return f"{e.filename} -> {e.filename2}: {reason}"
    if e.filename is not None:
        return f"{e.filename}: {reason}"
    return reason


if __name__ == "__main__":
    sys.exit(main())
