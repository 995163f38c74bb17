"""eurocalib: calibrate and check ASL/EuRoC visual-inertial datasets.

Each command is a module in eurocalib/commands/ exposing NAME, HELP, add_arguments(parser) and
run(args) -> int. Exit status: 0 success, 1 failed check or invalid input, 2 usage error (an
option out of its range included), 130 interrupted.
DATASET arguments accept a folder containing mav0/, the mav0 folder itself, or a ROS bag.
Long stages show their progress on stderr when it is a terminal; --quiet (before or after
COMMAND) silences it.
"""

from __future__ import annotations

import sys

from eurocalib import registry
from eurocalib.commands import _runner


def build_parser():
    return registry.build_parser(__doc__.split("\n\n")[0],
                                 "Run 'eurocalib COMMAND --help' for the options of one command.")


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)  # exits 2 on usage errors
    args.quiet = args.quiet_before_command or args.quiet
    return _runner.invoke(args, parser.prog)


if __name__ == "__main__":
    sys.exit(main())
