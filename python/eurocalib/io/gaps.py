"""Gaps in time streams (IMU samples, camera frames, tracker samples), for reports and warnings.

SYNOPSIS

    >>> from eurocalib.io import gaps
    >>> g = gaps.find("imu0", t_ns, lines)                                    # doctest: +SKIP
    >>> g[0]                                                                   # doctest: +SKIP
    {'stream': 'imu0', 'start_ns': 1403715525000000000, 'length_s': 2.005, 'line': 1202}
    >>> gaps.warning(g[0], t0_ns=t_ns[0])                                      # doctest: +SKIP
    'imu0 has a 2.005 s gap at t=6.000 s (data.csv line 1202)'

The rule is the core's (calib/core/gaps.h, the one the ground-truth solver splits at): an interval
between consecutive stamps longer than max(5 median periods, 20 ms). `start_ns` is the last stamp
before the gap, `line` its line in the stream's data.csv (1-based; absent when the stamps did not
come with lines). The `gaps` list of a report holds these dicts (data_specs/gaps.md).
"""

from __future__ import annotations

import numpy as np


def find(stream: str, t_ns, lines=None) -> list[dict]:
    """The gaps of one stream: [{stream, start_ns, length_s, line}] in time order."""
    from eurocalib import _core

    t = np.asarray(t_ns, np.int64)
    found = _core.find_gaps(t)
    out = []
    for i in found["index"]:
        g = {"stream": stream, "start_ns": int(t[i]), "length_s": float((t[i + 1] - t[i]) * 1e-9)}
        if lines is not None:
            g["line"] = int(lines[i])
        out.append(g)
    return out


def warning(g: dict, t0_ns: int | None = None) -> str:
    """One line naming a gap: '<stream> has a 2.005 s gap at t=6.000 s (data.csv line 1202)';
    t is relative to t0_ns when given (else the absolute stamp in ns)."""
    at = f"t={(g['start_ns'] - t0_ns) * 1e-9:.3f} s" if t0_ns is not None else f"t={g['start_ns']} ns"
    where = f" (data.csv line {g['line']})" if "line" in g else ""
    return f"{g['stream']} has a {g['length_s']:.3f} s gap at {at}{where}"


def of_input(src, imu: str, cameras, imu_table: dict | None = None) -> list[dict]:
    """The gaps of an input (eurocalib.io.sources.DatasetInput or BagInput): IMU samples, then each
    camera's frames. Lines only for a dataset folder: a bag's stamps come from no data.csv. A
    camera folder without data.csv (detections only) has no frame list to look at. imu_table:
    the IMU's data.csv as already read (t_ns, line), instead of reading it again."""
    from_file = src.kind == "dataset"
    t = imu_table if imu_table is not None else src.dataset().read_table(imu)
    out = find(imu, t["t_ns"], t["line"] if from_file else None)
    for cam in cameras:
        if from_file:
            if not (src.mav0 / cam / "data.csv").is_file():
                continue
            d = src.dataset().camera_frames(cam)
            out += find(cam, d["t_ns"], d["line"])
        else:
            out += find(cam, np.sort(src.frame_stamps(cam)))
    return out
