"""One module per CLI command (see eurocalib/cli.py), and the arguments several of them share."""

from __future__ import annotations


def add_dataset_target_output(p, output_help: str = "output folder (outside the dataset)") -> None:
    """DATASET, --target TARGET.yaml and -o/--output OUT: the inputs of every command that reads a
    calibration sequence."""
    p.add_argument("dataset", metavar="DATASET", help="dataset folder (containing mav0/, or mav0 itself)")
    p.add_argument("--target", required=True, metavar="TARGET.yaml", help="Kalibr target yaml (aprilgrid or checkerboard)")
    p.add_argument("-o", "--output", required=True, metavar="OUT", help=output_help)


def camera_list(text: str | None) -> list[str] | None:
    """--cameras "cam0,cam1" -> ["cam0", "cam1"]; None (every camera) when the option is not given.
    InputError when it names no camera."""
    from eurocalib.errors import InputError

    if text is None:
        return None
    cameras = [c.strip() for c in text.split(",") if c.strip()]
    if not cameras:
        raise InputError(f"--cameras {text!r} (expected names such as cam0,cam1)")
    return cameras
