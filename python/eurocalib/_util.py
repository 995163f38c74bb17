"""Small helpers shared by the commands: paths, atomic writes, progress, JSON reports."""

from __future__ import annotations

import importlib.resources
import json
import os
import sys
import tempfile
from pathlib import Path

from eurocalib.errors import InputError

# data_specs/ ships inside the package (a link to the repository's folder, copied by the build);
# installs are plain directories, so the resource is a real path.
SPECS_DIR = Path(str(importlib.resources.files("eurocalib") / "data_specs"))


def resolve_mav0(path: str | os.PathLike) -> Path:
    """Return the mav0 folder of DATASET (a folder containing mav0/, or mav0 itself)."""
    p = Path(path)
    if not p.is_dir():
        raise InputError(f"{p}: not a folder (expected a dataset folder containing mav0/)")
    if (p / "mav0").is_dir():
        return p / "mav0"
    if p.name == "mav0" or any((c / "sensor.yaml").is_file() for c in p.iterdir() if c.is_dir()):
        return p
    raise InputError(f"{p}: no mav0/ folder (expected a dataset folder containing mav0/, or mav0 itself)")


def check_output_outside(output: str | os.PathLike, *inputs: str | os.PathLike) -> Path:
    """Refuse an output folder inside (or equal to) an input dataset: inputs are never modified."""
    out = Path(output).resolve()
    for inp in inputs:
        if inp is None:
            continue
        src = Path(inp).resolve()
        if out == src or src in out.parents:
            raise InputError(f"{output}: output folder is inside the input {inp} (expected a folder elsewhere)")
    out.mkdir(parents=True, exist_ok=True)
    return out


def write_atomic(path: str | os.PathLike, data: str | bytes) -> None:
    """Write a file atomically: temp file in the same folder, fsync, rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    mode = "wb" if isinstance(data, bytes) else "w"
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, mode) as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        # mkstemp makes the file 0600; outputs get the usual 0666 & ~umask, like open() would.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def write_json(path: str | os.PathLike, obj) -> None:
    write_atomic(path, json.dumps(obj, indent=2, sort_keys=False, default=_json_default) + "\n")


def _json_default(o):
    try:
        import numpy as np

        if isinstance(o, np.ndarray):
            return o.tolist()
        if isinstance(o, np.generic):
            return o.item()
    except ImportError:  # pragma: no cover
        pass
    raise TypeError(f"not JSON serialisable: {type(o)}")


def save_figure(fig, path: str | os.PathLike) -> None:
    """Save a matplotlib figure as PNG atomically and close it."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    write_atomic(path, buf.getvalue())


def progress(iterable=None, total=None, desc="", unit="it"):
    """A tqdm progress bar on stderr; quiet when stderr is not a terminal unless forced."""
    from tqdm import tqdm

    disable = not sys.stderr.isatty() and os.environ.get("EUROCALIB_PROGRESS") != "1"
    return tqdm(iterable, total=total, desc=desc, unit=unit, disable=disable, file=sys.stderr)
