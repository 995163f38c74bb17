"""Exceptions the CLI turns into exit statuses (0 ok, 1 failed check / invalid input, 2 usage)."""


class EurocalibError(Exception):
    """Base class: a problem the user can act on; the CLI prints it and exits 1."""


class InputError(EurocalibError):
    """Malformed or missing input. The message names the file, the line and what was expected."""


class UntrustedResult(EurocalibError):
    """A solve finished but its result cannot be trusted (degeneracy, too few views, ...)."""
