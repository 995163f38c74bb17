"""eurocalib: reproduce and check the calibrations and time synchronisation of ASL/EuRoC datasets.

SYNOPSIS

    >>> import eurocalib
    >>> ds = eurocalib.open_dataset("../shared/data/euroc/V1_01_easy_excerpt")  # doctest: +SKIP
    >>> ds.sensor("cam0").intrinsics                                          # doctest: +SKIP
    [458.654, 457.296, 367.215, 248.375]

The command-line tool `eurocalib` is a thin layer over this package; see `eurocalib --help`.
Conventions (frames, time-offset sign, pixel centre, units) are in data_specs/conventions.md.
"""

from eurocalib._version import __version__  # noqa: F401
from eurocalib.errors import EurocalibError, InputError  # noqa: F401
from eurocalib.io.dataset import Dataset, open_dataset  # noqa: F401
