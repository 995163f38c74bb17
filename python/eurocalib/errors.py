"""Exceptions the CLI turns into exit statuses (0 ok, 1 failed check / invalid input, 2 usage)."""


class EurocalibError(Exception):
    """Base class: a problem the user can act on; the CLI prints it and exits 1."""


class InputError(EurocalibError):
    """Malformed or missing input. The message names the file, the line and what was expected."""


class UntrustedResult(EurocalibError):
    """A solve finished but its result cannot be trusted (degeneracy, too few views, ...)."""


class UsageError(EurocalibError):
    """A command-line option out of its range or at odds with another: the CLI exits 2, as for
    argparse's own usage errors. The message starts with the option as the user typed it."""


class OptionError(InputError):
    """A value an options struct's Check() refused; `field` is the struct's field it names (None
    when the message names none), so that the CLI can name the option instead."""

    def __init__(self, message: str, field: str | None = None):
        super().__init__(message)
        self.field = field
