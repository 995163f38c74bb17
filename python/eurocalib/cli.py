"""eurocalib: calibrate and check ASL/EuRoC visual-inertial datasets.

Each command is a module in eurocalib/commands/ exposing NAME, HELP, add_arguments(parser) and
run(args) -> int. Exit status: 0 success, 1 failed check or invalid input, 2 usage error (an
option out of its range included), 130 interrupted.
DATASET arguments accept a folder containing mav0/, the mav0 folder itself, or a ROS bag.
Long stages show their progress on stderr when it is a terminal; --quiet (before or after
COMMAND) silences it.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

from eurocalib import registry
from eurocalib import util as _util
from eurocalib.errors import EurocalibError, UsageError


def build_parser() -> argparse.ArgumentParser:
    return registry.build_parser(__doc__.split("\n\n")[0],
                                 "Run 'eurocalib COMMAND --help' for the options of one command.")


def _terminated(signum, frame):
    raise KeyboardInterrupt  # SIGTERM (a job killed by a scheduler) cleans up like Ctrl-C


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)  # exits 2 on usage errors
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminated) if main_thread else None
    # A process started without a terminal (`cmd &` in a script) inherits SIGINT ignored; a SIGINT
    # sent to its process group still means "stop": Ctrl-C's clean-up and exit 130, not running on.
    previous_int = None
    if main_thread and signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        previous_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    args.quiet = args.quiet_before_command or args.quiet
    was_quiet = _util.set_quiet(args.quiet)
    try:
        return int(args._run(args) or 0)
    except UsageError as e:  # an option out of its range: a usage error, as argparse's own
        print(f"{parser.prog} {args.command}: error: {e}", file=sys.stderr)
        return 2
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
        if previous_int is not None:
            signal.signal(signal.SIGINT, previous_int)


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
