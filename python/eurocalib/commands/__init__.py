"""One module per CLI command (see eurocalib/cli.py), each run through commands/_runner.py, and the
arguments several of them share."""

from __future__ import annotations


def add_dataset_target_output(p, output_help: str = "output folder (outside the dataset)") -> None:
    """DATASET (a folder or a bag, with --topic / --stamps), --target TARGET.yaml and -o/--output
    OUT: the inputs of every command that reads a calibration sequence."""
    from eurocalib.io.sources import add_dataset_argument

    add_dataset_argument(p)
    p.add_argument("--target", required=True, metavar="TARGET.yaml", help="Kalibr target yaml (aprilgrid or checkerboard)")
    p.add_argument("-o", "--output", required=True, metavar="OUT", help=output_help)


def camera_list(text: str | None) -> list[str] | None:
    """--cameras "cam0,cam1" -> ["cam0", "cam1"]; None (every camera) when the option is not given.
    UsageError when it names no camera."""
    from eurocalib.errors import UsageError

    if text is None:
        return None
    cameras = [c.strip() for c in text.split(",") if c.strip()]
    if not cameras:
        raise UsageError(f"--cameras {text!r} (expected names such as cam0,cam1)")
    return cameras


def add_imu_noise_argument(p) -> None:
    """--imu-noise-from, for the commands that weight an IMU by its noise densities."""
    p.add_argument("--imu-noise-from", metavar="PATH",
                   help="the IMU noise densities to use: an `eurocalib imu-noise` output, a Kalibr imu.yaml, or a "
                        "dataset whose mav0/<imu>/sensor.yaml has them (default the input's own; a bag has none)")


def check_solver_options(make, flags: dict, **fields):
    """make(**fields) (a task's make_options, whose C++ Check() holds each range), with a refused
    field named as its command-line option: UsageError "--knot-spacing 5.0: must be in (0, 1] s"
    (flags: field -> option) instead of "CameraImuOptions: knot_spacing_s must be ..."."""
    from eurocalib.errors import OptionError, UsageError

    try:
        return make(**fields)
    except OptionError as e:
        if e.field not in flags:
            raise
        reason = str(e).split(e.field, 1)[1].strip(" :")
        raise UsageError(f"{flags[e.field]} {fields[e.field]}: {reason}") from None


class CppDefault:
    """The default of a field of a bound C++ Options class, read from its default instance when
    --help shows it (%(cpp_default)s in the help), so that the one home of a default is the C++
    struct and building the parser imports no extension. show(instance) -> str formats an option
    whose text combines fields (default: the field's value)."""

    def __init__(self, options: str, field: str, show=None):
        self.options, self.field, self.show = options, field, show

    def instance(self):
        from eurocalib import _core

        return getattr(_core, self.options)()

    def value(self):
        return getattr(self.instance(), self.field)

    def __str__(self) -> str:
        if self.show is not None:
            return self.show(self.instance())
        v = self.value()
        return f"{v:g}" if isinstance(v, float) else str(v)


def add_cpp_default_argument(p, *flags, options: str, field: str, show=None, **kwargs):
    """p.add_argument(*flags, default=None, ...): an option not given is None, which the API takes
    as "keep the default" of the C++ Options field options.field; the help names that default
    where it says %(cpp_default)s (formatted by show, see CppDefault)."""
    action = p.add_argument(*flags, default=None, **kwargs)
    action.cpp_default = CppDefault(options, field, show)
    return action
