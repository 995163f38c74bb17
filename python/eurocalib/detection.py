"""Target detection in calibration sequences (the library behind `eurocalib detect`).

SYNOPSIS

    >>> from eurocalib import detection
    >>> target = detection.read_target("april_6x6.yaml")                      # doctest: +SKIP
    >>> det = detection.FrameDetector(target)                                 # doctest: +SKIP
    >>> r = det.detect(cv2.imread("frame.png", cv2.IMREAD_UNCHANGED))         # doctest: +SKIP
    >>> r["status"], r["corner_id"][:4], r["uv"].shape                        # doctest: +SKIP
    ('ok', array([0, 1, 2, 3], dtype=int32), (144, 2))
    >>> report = detection.detect_dataset("DATASET", "april_6x6.yaml", "OUT",
    ...                                   cameras=["cam0"], jobs=2, draw=4)   # doctest: +SKIP
    >>> report["cameras"]["cam0"]["frames_with_target"]                       # doctest: +SKIP
    1439

AprilGrids (Kalibr's 2-bit-border tag36h11 with squares at the crossings) and checkerboards, in
8- or 16-bit, grey or colour images. Corner ids and pixel conventions are those of
data_specs/detections_csv.md; the run report is data_specs/detect_report.md. The detection
itself runs in C++ (calib/targets), frame-parallel, with results identical for any `jobs`.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from eurocalib.errors import InputError
from eurocalib.io.dataset import frames_not_in_list

# Frame statuses, as in report.json.
STATUSES = ("ok", "no_target", "too_few_tags", "ambiguous_orientation", "labels_unproven", "missing", "unreadable")
COVERAGE_GRID = 8  # coverage is counted on a COVERAGE_GRID x COVERAGE_GRID grid of image cells


def read_target(path: str | os.PathLike):
    """The Kalibr target yaml at PATH as a TargetConfig (InputError naming the line if malformed)."""
    from eurocalib import _core

    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such target file (expected a Kalibr target yaml)")
    return _core.read_target_yaml(str(p))


def locate_detections(det_dir, camera: str, dataset_mav0=None) -> Path:
    """The detections.csv of CAMERA (data_specs/detections_csv.md), by the one rule every command uses:

    with det_dir: det_dir/<camera>/detections.csv (what `eurocalib detect -o det_dir` writes), or
    else det_dir/mav0/<camera>/detections.csv (detections kept in a dataset-shaped folder);
    without det_dir: dataset_mav0/<camera>/detections.csv (beside the camera's data.csv).
    Raises InputError naming every path looked at.
    """
    if det_dir is not None:
        d = Path(det_dir)
        looked = [d / camera / "detections.csv", d / "mav0" / camera / "detections.csv"]
    elif dataset_mav0 is not None:
        looked = [Path(dataset_mav0) / camera / "detections.csv"]
    else:
        raise TypeError("locate_detections needs det_dir or dataset_mav0")
    for p in looked:
        if p.is_file():
            return p
    raise InputError(f"{looked[0]}: no such file (expected the target detections of {camera}"
                     + (f"; also looked for {', '.join(map(str, looked[1:]))}" if len(looked) > 1 else "")
                     + "; run `eurocalib detect -o DIR` and pass --detections DIR)")


def make_options(jobs: int | None = None, allow_ambiguous_checkerboard: bool | None = None, **aprilgrid):
    """A DetectOptions: `jobs` threads (0 = all cores), AprilGrid options by name
    (max_filter, predict_missing, quad_decimate, min_tags, ...; see calib/targets/aprilgrid_detector.h).
    None keeps the C++ default (calib/targets/sequence.h, checkerboard_detector.h)."""
    from eurocalib import _core

    o = _core.DetectOptions()
    if jobs is not None:
        if jobs < 0:
            raise InputError(f"--jobs {jobs} (expected 0 for all cores, or a positive number)")
        o.jobs = int(jobs)
    a = o.aprilgrid
    for k, v in aprilgrid.items():
        if not hasattr(a, k):
            raise TypeError(f"unknown AprilGrid option {k!r}")
        setattr(a, k, v)
    o.aprilgrid = a
    if allow_ambiguous_checkerboard is not None:
        c = o.checkerboard
        c.allow_ambiguous = bool(allow_ambiguous_checkerboard)
        o.checkerboard = c
    try:
        o.check()
    except ValueError as e:
        raise InputError(f"detect options: {e}") from None
    return o


def to_grey8(image: np.ndarray) -> np.ndarray:
    """An 8-bit grey copy of IMAGE (grey or BGR/BGRA, 8 or 16 bit), converted as the C++ loader
    does: colour with OpenCV's weights, 16-bit scaled by 255 / its maximum."""
    import cv2

    a = np.asarray(image)
    if a.ndim == 3:
        if a.shape[2] == 3:
            a = cv2.cvtColor(a, cv2.COLOR_BGR2GRAY)
        elif a.shape[2] == 4:
            a = cv2.cvtColor(a, cv2.COLOR_BGRA2GRAY)
        elif a.shape[2] == 1:
            a = a[:, :, 0]
        else:
            raise InputError(f"image with {a.shape[2]} channels (expected grey or colour)")
    if a.ndim != 2:
        raise InputError(f"image of shape {a.shape} (expected H x W or H x W x 3)")
    if a.dtype == np.uint8:
        return np.ascontiguousarray(a)
    if a.dtype == np.uint16:
        hi = int(a.max())
        return cv2.convertScaleAbs(a, alpha=255.0 / hi if hi > 0 else 1.0)
    raise InputError(f"image of dtype {a.dtype} (expected uint8 or uint16)")


class FrameDetector:
    """Detects one target in single frames (not thread-safe: one per thread)."""

    def __init__(self, target, options=None):
        from eurocalib import _core

        self.target = target
        o = options if options is not None else make_options()
        if target.type == _core.TargetConfig.Type.aprilgrid:
            self._det = _core.AprilGridDetector(target, o.aprilgrid)
        else:
            self._det = _core.CheckerboardDetector(target, o.checkerboard)

    def detect(self, image: np.ndarray) -> dict:
        """dict(status, message, num_tags, corner_id=int32[N] ascending, uv=float[N, 2] px with the
        centre of the top-left pixel at (0, 0), stats={safeguard counters})."""
        return self._det.detect(to_grey8(image))


def detect_camera(cam_dir: str | os.PathLike, target, options=None, progress=None) -> dict:
    """Detect TARGET in every image of one camera folder (mav0/<cam>, with data.csv and data/).

    Returns the dict of _core.detect_sequence: t_ns, corner_id, uv (the detections.csv rows),
    frames (one dict per data.csv row: t_ns, path, status, message, num_tags, num_corners, width,
    height, seconds, stats), wall_seconds, jobs.
    """
    from eurocalib import _core

    cam_dir = Path(cam_dir)
    csv = cam_dir / "data.csv"
    if not csv.is_file():
        raise InputError(f"{csv}: no such file (expected the image list of camera {cam_dir.name})")
    frames = _core.read_camera_csv(str(csv))  # InputError on a duplicate or backward timestamp
    if len(frames["t_ns"]) and not (cam_dir / "data").is_dir():
        raise InputError(f"{cam_dir / 'data'}: no such folder (expected the {len(frames['t_ns'])} images "
                         f"listed in {csv})")
    paths = [str(cam_dir / "data" / f) for f in frames["filename"]]
    o = options if options is not None else make_options()
    return _core.detect_sequence(paths, np.asarray(frames["t_ns"], np.int64), target, o, progress)


def check_detections_match_frames(src, camera: str, det_t_ns, det_path) -> None:
    """InputError when the input SRC (eurocalib.io.sources) has the frames of CAMERA (a dataset's
    mav0/<camera>/data.csv, a bag's topic) and the detections name a timestamp that is not one
    of them (e.g. made on a longer copy of the sequence). Without an image list there is nothing
    to check against (a calibration-only dataset)."""
    listed = src.frame_list(camera) if camera in src.sensors("camera") else None
    if listed is None:
        return
    frames_t_ns, where = listed
    extra = frames_not_in_list(det_t_ns, frames_t_ns)
    if len(extra):
        raise InputError(f"{det_path}: timestamp {int(extra[0])} is not a frame of {where} ({len(extra)} of "
                         f"{len(np.unique(det_t_ns))} detection timestamps are not; expected detections made "
                         f"on this dataset)")


def _summary(values) -> dict:
    v = np.asarray(values, float)
    if v.size == 0:
        return {"min": 0, "median": 0.0, "mean": 0.0, "max": 0}
    return {"min": int(v.min()), "median": float(np.median(v)), "mean": float(v.mean()), "max": int(v.max())}


def coverage_cells(uv: np.ndarray, width: int, height: int, grid: int = COVERAGE_GRID) -> np.ndarray:
    """int[grid, grid]: corners per cell of a grid x grid division of the image."""
    counts = np.zeros((grid, grid), int)
    if len(uv) and width > 0 and height > 0:
        cx = np.clip((uv[:, 0] + 0.5) * grid // width, 0, grid - 1).astype(int)
        cy = np.clip((uv[:, 1] + 0.5) * grid // height, 0, grid - 1).astype(int)
        np.add.at(counts, (cy, cx), 1)
    return counts


def write_coverage_png(path, uv: np.ndarray, width: int, height: int, title: str) -> float:
    """Plot where corners were seen (corners per 16x16 px bin over the image, viridis on a log
    scale, empty bins white; the COVERAGE_GRID x COVERAGE_GRID cells outlined, those without a
    corner hatched; a colour bar and pixel ticks) and return the fraction of COVERAGE_GRID^2
    cells that hold a corner. Drawn in C++ (calib/targets/coverage_image.h) with OpenCV: importing
    and laying out matplotlib took longer than detecting the corners of a few hundred frames, and
    importing cv2 alone as long as a hundred."""
    from eurocalib import _core
    from eurocalib.util import write_atomic

    cells = coverage_cells(uv, width, height)
    fraction = float((cells > 0).mean())
    w, h = max(1, int(width)), max(1, int(height))
    counts = np.zeros((0, 0))
    if len(uv):
        bins = (max(8, w // 16), max(8, h // 16))
        counts, _, _ = np.histogram2d(uv[:, 1], uv[:, 0], bins=(bins[1], bins[0]),
                                      range=[[-0.5, h - 0.5], [-0.5, w - 0.5]])
    g = COVERAGE_GRID
    subtitle = f"{100 * fraction:.0f}% of the {g}x{g} image cells hold a corner (hatched: none)"
    write_atomic(path, _core.draw_coverage_png(counts, cells, w, h, title, subtitle))
    return fraction


def draw_frame(image, corner_id: np.ndarray, uv: np.ndarray, out_path, label: str) -> None:
    """Write IMAGE (a path, or an array as a bag's frames() gives it) with its detected corners
    (circle + id) for a person to check."""
    import cv2

    from eurocalib import _core
    from eurocalib.util import write_atomic

    if isinstance(image, np.ndarray):
        grey = to_grey8(image)  # what the detectors' loader makes of the same image as a PNG
    else:
        try:  # the detectors' loader: libpng's warnings stay off stderr
            grey = _core.load_grey_image(str(image))
        except InputError:
            return
    scale = 2 if max(grey.shape) < 1000 else 1  # ids stay legible on small frames
    big = cv2.resize(grey, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    img = cv2.cvtColor(big, cv2.COLOR_GRAY2BGR)
    for cid, (u, v) in zip(corner_id, uv):
        # pixel centre (0, 0) at the centre of the top-left pixel: scaled centre = s*u + (s-1)/2
        p = (int(round((u * scale + (scale - 1) / 2) * 16)), int(round((v * scale + (scale - 1) / 2) * 16)))
        cv2.circle(img, p, 3 * 16, (0, 0, 255), 1, cv2.LINE_AA, shift=4)
        cv2.putText(img, str(int(cid)), (p[0] // 16 + 4, p[1] // 16 - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.35,
                    (0, 255, 255), 1, cv2.LINE_AA)
    cv2.putText(img, label, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 255, 0), 1, cv2.LINE_AA)
    ok, buf = cv2.imencode(".png", img)
    if ok:
        write_atomic(out_path, buf.tobytes())


def target_dict(target) -> dict:
    from eurocalib import _core

    if target.type == _core.TargetConfig.Type.aprilgrid:
        return {"type": "aprilgrid", "tag_cols": target.tag_cols, "tag_rows": target.tag_rows,
                "tag_size_m": target.tag_size, "tag_spacing": target.tag_spacing,
                "num_points": target.num_points()}
    return {"type": "checkerboard", "target_cols": target.target_cols, "target_rows": target.target_rows,
            "row_spacing_m": target.row_spacing_m, "col_spacing_m": target.col_spacing_m,
            "num_points": target.num_points(),
            "orientation_resolvable": bool(_core.checkerboard_orientation_resolvable(target))}


def camera_report(name: str, result: dict, out: Path, target, draw: int = 0, images=None) -> dict:
    """Write OUT/<name>/{detections.csv, coverage.png, draw/*.png} and return the camera's report.

    images: callable(set of t_ns) -> iterable of (t_ns, image) for the frames to draw (a bag's
    frames, which have no file); default: the frames' image files."""
    from eurocalib import _core

    cam_out = out / name
    cam_out.mkdir(parents=True, exist_ok=True)
    t_ns, corner_id, uv = result["t_ns"], result["corner_id"], np.asarray(result["uv"], float).reshape(-1, 2)
    _core.write_detections_csv(str(cam_out / "detections.csv"), t_ns, corner_id, uv)

    frames = result["frames"]
    counts = {s: 0 for s in STATUSES}
    for f in frames:
        counts[f["status"]] += 1
    ok_frames = [f for f in frames if f["status"] == "ok"]
    read = [f for f in frames if f["status"] not in ("missing", "unreadable")]
    # Every missing or unreadable image is listed; frames without the target only counted.
    bad = [{"t_ns": f["t_ns"], "file": f["path"], "status": f["status"], "message": f["message"]}
           for f in frames if f["status"] in ("missing", "unreadable")]
    stats = {}
    for f in frames:
        for k, v in f["stats"].items():
            stats[k] = stats.get(k, 0) + int(v)
    width = next((f["width"] for f in read), 0)
    height = next((f["height"] for f in read), 0)
    sizes = sorted({(f["width"], f["height"]) for f in read})

    coverage = write_coverage_png(cam_out / "coverage.png", uv, width, height,
                                  f"{name}: {len(uv)} corners in {len(ok_frames)} of {len(frames)} frames")
    drawn = []
    if draw > 0 and ok_frames:
        picks = sorted({int(round(i)) for i in np.linspace(0, len(ok_frames) - 1, min(draw, len(ok_frames)))})
        chosen = [ok_frames[i] for i in picks]
        pictures = ({f["t_ns"]: f["path"] for f in chosen} if images is None
                    else dict(images({f["t_ns"] for f in chosen})))
        for f in chosen:
            sel = t_ns == f["t_ns"]
            rel = Path("draw") / f"{f['t_ns']}.png"
            draw_frame(pictures[f["t_ns"]], corner_id[sel], uv[sel], cam_out / rel,
                       f"{name} {f['t_ns']}: {f['num_corners']} corners" +
                       (f", {f['num_tags']} tags" if f["num_tags"] else ""))
            drawn.append(str(Path(name) / rel))
    wall = float(result["wall_seconds"])
    rep = {
        "frames_total": len(frames),
        "frames_read": len(read),
        "frames_with_target": len(ok_frames),
        "frames_skipped": {s: counts[s] for s in STATUSES if s != "ok"},
        "skipped_images": bad,
        "corners_total": int(len(uv)),
        "corners_per_frame": _summary([f["num_corners"] for f in ok_frames]),
        "corners_by_frame": [int(f["num_corners"]) for f in frames],
        "image_size": [int(width), int(height)],
        "image_sizes_differ": len(sizes) > 1,
        "safeguards": stats,
        "coverage_fraction": coverage,
        "seconds": wall,
        "frames_per_second": len(frames) / wall if wall > 0 else 0.0,
        "jobs": int(result["jobs"]),
        "detections_csv": str(Path(name) / "detections.csv"),
        "coverage_png": str(Path(name) / "coverage.png"),
        "drawn_frames": drawn,
    }
    if target_dict(target)["type"] == "aprilgrid":
        rep["tags_per_frame"] = _summary([f["num_tags"] for f in ok_frames])
    return rep


def detect_source(src, camera: str, target, options=None, show_progress: bool = True) -> dict:
    """Detect TARGET in every frame of CAMERA of the input SRC (eurocalib.io.sources: a dataset
    folder's PNGs through detect_camera, a bag's streamed frames through detect_frames; the same
    rows for the same images), with a progress bar. Returns detect_camera's dict."""
    import contextlib

    from eurocalib.util import progress

    o = options if options is not None else make_options()
    n = len(src.frame_stamps(camera))
    with progress(total=n, desc=f"detect {camera}", unit="frame") if show_progress else contextlib.nullcontext() as bar:
        def tick(done, total):
            if bar is not None:
                bar.update(done - bar.n)
        if src.kind == "dataset":
            return detect_camera(src.dataset().sensor_dir(camera), target, o, tick)
        return detect_frames(src.frames(camera, jobs=o.jobs), target, o, tick, total=n)


def detect_cameras(src, target, cameras, options=None, show_progress: bool = True) -> dict:
    """The observations calibrate-cameras solves with: camera name -> dict(width, height, t_ns,
    corner_id, uv), detected in the frames of SRC (detect_source)."""
    out = {}
    for name in cameras:
        r = detect_source(src, name, target, options, show_progress)
        sizes = {(f["width"], f["height"]) for f in r["frames"] if f.get("width")}
        if len(sizes) != 1:
            raise InputError(f"{src.shown(src.mav0 / name)}: images of {len(sizes)} different sizes (expected one)")
        w, h = sizes.pop()
        out[name] = dict(width=int(w), height=int(h), t_ns=r["t_ns"], corner_id=r["corner_id"], uv=r["uv"])
    return out


def detect_dataset(dataset, target_yaml, out, cameras=None, jobs: int | None = None, draw: int = 0,
                   allow_ambiguous_checkerboard: bool = False, show_progress: bool = True) -> dict:
    """Run detection over the cameras of DATASET and write OUT (see data_specs/detect_report.md).

    dataset: a path (a dataset folder, or a bag with the default topic mapping) or an open input
    of eurocalib.io.sources. cameras: names (default: every camera). Returns the report dict also
    written to OUT/report.json.
    """
    from eurocalib.io import sources

    if isinstance(dataset, (str, os.PathLike)):
        with sources.open_input(dataset, show_progress=show_progress) as src:
            return detect_dataset(src, target_yaml, out, cameras=cameras, jobs=jobs, draw=draw,
                                  allow_ambiguous_checkerboard=allow_ambiguous_checkerboard,
                                  show_progress=show_progress)
    from eurocalib._version import __version__
    from eurocalib.util import check_output_outside, write_json

    src = dataset
    target = read_target(target_yaml)
    cameras = src.require("camera", cameras, "target detection")
    if draw < 0:
        raise InputError(f"--draw {draw} (expected a number of frames >= 0)")
    out = check_output_outside(out, src.mav0 if src.kind == "dataset" else src.path, target_yaml)
    options = make_options(jobs=jobs, allow_ambiguous_checkerboard=allow_ambiguous_checkerboard)

    report = {
        "tool": "eurocalib detect",
        "version": __version__,
        "dataset": str(Path(src.path).resolve()),
        "target_yaml": str(Path(target_yaml).resolve()),
        "target": target_dict(target),
        "cameras": {},
    }
    started = time.time()
    for name in cameras:
        result = detect_source(src, name, target, options, show_progress)
        images = None if src.kind == "dataset" else (lambda only, name=name: src.frames(name, jobs=options.jobs,
                                                                                        only=only))
        report["cameras"][name] = camera_report(name, result, out, target, draw=draw, images=images)
    report["seconds"] = time.time() - started
    write_json(out / "report.json", report)
    return report


# ---------------------------------------------------------------------------------------------
# Frames given as arrays (a bag streamed by eurocalib.io.sources) instead of PNG paths.

def detect_frames(frames, target, options=None, progress=None, total: int | None = None) -> dict:
    """Detect TARGET in FRAMES, an iterable of (t_ns, image) consumed lazily (images grey or
    colour, 8 or 16 bit, turned grey by to_grey8 as detect_camera's loader does), frame-parallel
    on options.jobs threads with one FrameDetector each.

    Returns what detect_camera returns: t_ns, corner_id, uv (the detections.csv rows, sorted by
    timestamp as that file is), frames (one dict per frame, sorted by t_ns, path ""),
    wall_seconds, jobs. The rows equal detect_camera's on the same images stored as PNGs.
    progress(done, total) is optional (total: the number of frames if known).
    """
    import threading

    from eurocalib.util import ordered_map

    o = options if options is not None else make_options()
    jobs = o.jobs if o.jobs > 0 else (os.cpu_count() or 1)
    local = threading.local()

    def one(item):
        t, image = item
        if getattr(local, "detector", None) is None:
            local.detector = FrameDetector(target, o)
        start = time.perf_counter()
        r = local.detector.detect(image)
        return int(t), int(image.shape[1]), int(image.shape[0]), r, time.perf_counter() - start

    started = time.perf_counter()
    done = []
    for t, w, h, r, seconds in ordered_map(one, frames, jobs):
        done.append((t, w, h, r, seconds))
        if progress is not None:
            progress(len(done), total if total is not None else len(done))
    done.sort(key=lambda d: d[0])  # stable: frames with one stamp keep their order
    rows_t, rows_id, rows_uv, reports = [], [], [], []
    for t, w, h, r, seconds in done:
        if r["status"] == "ok":
            rows_t.append(np.full(len(r["corner_id"]), t, np.int64))
            rows_id.append(np.asarray(r["corner_id"], np.int32))
            rows_uv.append(np.asarray(r["uv"], float).reshape(-1, 2))
        reports.append({"t_ns": t, "path": "", "status": r["status"], "message": r["message"],
                        "num_tags": int(r["num_tags"]), "num_corners": int(len(r["corner_id"])), "width": w,
                        "height": h, "seconds": seconds, "stats": r["stats"]})
    return {
        "t_ns": np.concatenate(rows_t) if rows_t else np.zeros(0, np.int64),
        "corner_id": np.concatenate(rows_id) if rows_id else np.zeros(0, np.int32),
        "uv": np.concatenate(rows_uv) if rows_uv else np.zeros((0, 2)),
        "frames": reports,
        "wall_seconds": time.perf_counter() - started,
        "jobs": jobs,
    }
