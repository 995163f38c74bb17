"""The table of CLI commands, read by both the CLI (`eurocalib.cli`) and `eurocalib.batch`.

SYNOPSIS

    >>> from eurocalib import registry
    >>> [c.name for c in registry.commands()][:3]
    ['validate', 'import-bag', 'export-bag']
    >>> registry.command("detect").parser().prog
    'eurocalib detect'

A command is a module of the `eurocalib.commands` package exposing NAME, HELP, ORDER,
add_arguments(parser) and run(args) -> int, its docstring being the --help description. The
table finds them by package name, as plugins (pkgutil), so that the library, batch included,
reads the commands' grammar without importing the command layer: the dependency points from
the commands to the library, never back.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import pkgutil
from collections.abc import Callable
from dataclasses import dataclass

from eurocalib._version import __version__

COMMANDS_PACKAGE = "eurocalib.commands"
QUIET_HELP = "no progress display (shown on stderr only when it is a terminal)"


@dataclass(frozen=True)
class Command:
    name: str                  # as typed after `eurocalib`
    help: str                  # one line, for the command list
    order: int                 # position in the command list
    description: str           # the --help text (the module docstring)
    add_arguments: Callable    # (argparse.ArgumentParser) -> None
    run: Callable              # (argparse.Namespace) -> int exit status

    def configure(self, p: argparse.ArgumentParser) -> argparse.ArgumentParser:
        """Add this command's arguments (and the shared --quiet) to p."""
        self.add_arguments(p)
        # after COMMAND too (a command's own --quiet, validate's, also silences progress)
        if "--quiet" not in p._option_string_actions:
            p.add_argument("-q", "--quiet", action="store_true", help=QUIET_HELP)
        p.set_defaults(_run=self.run)
        return p

    def parser(self) -> argparse.ArgumentParser:
        """This command's own parser, as `eurocalib NAME` parses its arguments."""
        return self.configure(argparse.ArgumentParser(
            prog=f"eurocalib {self.name}", description=self.description,
            formatter_class=argparse.RawDescriptionHelpFormatter))


@functools.lru_cache(maxsize=1)
def _table() -> tuple:
    package = importlib.import_module(COMMANDS_PACKAGE)
    out = []
    for info in sorted(pkgutil.iter_modules(package.__path__), key=lambda i: i.name):
        if info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"{COMMANDS_PACKAGE}.{info.name}")
        out.append(Command(mod.NAME, mod.HELP, getattr(mod, "ORDER", 100), (mod.__doc__ or mod.HELP).strip(),
                           mod.add_arguments, mod.run))
    return tuple(sorted(out, key=lambda c: c.order))


def commands() -> list[Command]:
    """Every command, in the order of the command list."""
    return list(_table())


def command(name: str) -> Command:
    """The command called name (KeyError when there is none)."""
    for c in _table():
        if c.name == name:
            return c
    raise KeyError(name)


def build_parser(description: str, epilog: str = "") -> argparse.ArgumentParser:
    """The whole CLI: a -q/--quiet before COMMAND, then one subparser per command."""
    parser = argparse.ArgumentParser(prog="eurocalib", description=description, epilog=epilog)
    parser.add_argument("-q", "--quiet", action="store_true", dest="quiet_before_command", help=QUIET_HELP)
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for c in _table():
        c.configure(sub.add_parser(c.name, help=c.help, description=c.description,
                                   formatter_class=argparse.RawDescriptionHelpFormatter))
    return parser
