"""Synthetic ASL/EuRoC sequences with exact truth (the generator behind `eurocalib synth`).

SYNOPSIS

    >>> from eurocalib import synthetic
    >>> s = synthetic.generate("/tmp/seq", "imu_april", seed=1, duration=5.0)   # doctest: +SKIP
    >>> s.frames_per_camera, s.imu_samples                                       # doctest: +SKIP
    (94, 1001)
    >>> truth = synthetic.read_truth("/tmp/seq")                                 # doctest: +SKIP
    >>> truth["cameras"]["cam0"]["time_offset_s"]                                # doctest: +SKIP
    0.004

Layout of the output and of the truth: data_specs/synth.md and data_specs/truth_yaml.md.
"""

from __future__ import annotations

import os
from pathlib import Path

from eurocalib.errors import InputError

# The generator's scenarios (calib/synthetic/scene.cc Specs(), then imu_static with its own
# streaming writer, imu_static.h; a test checks they agree), here so that the CLI can list them
# without loading the extension.
SCENARIOS = ("cam_april", "cam_checkerboard", "imu_april", "vicon_room", "machine_hall", "imu_static")


def generate(
    out: str | os.PathLike,
    scenario: str,
    *,
    seed: int = 0,
    duration: float | None = None,
    cameras: int | None = None,
    time_offset: float | None = None,
    images: bool = True,
    ideal: bool = False,
    motion_blur: bool = True,
    threads: int | None = None,
    supersampling: int | None = None,
    blur_sigma_px: float | None = None,
    vignetting: float | None = None,
    camera_rate_hz: float | None = None,
    imu_rate_hz: float | None = None,
    gravity_magnitude: float | None = None,
    imu_correlated_error: tuple[float, float] | None = None,
    progress=None,
):
    """Write a synthetic dataset to OUT and return the generator's summary.

    out: folder to write (OUT/mav0, OUT/target.yaml, OUT/truth/...).
    scenario: one of SCENARIOS.
    seed: every random quantity (intrinsics, extrinsics, trajectory, noise) derives from it.
    duration: seconds (None: the scenario default).
    cameras: number of cameras (None: 2 with a target, 0 without).
    time_offset: t_body = t_sensor + offset, camera-IMU for imu_april, tracker-IMU for
        vicon_room / machine_hall (None: 0.004 s / 0.2 s).
    images: False writes no camera folders under mav0 (the truth, incl. corner projections,
        is still written).
    ideal: no sensor noise, biases, jitter or drift (for tests of the truth itself).
    motion_blur: integrate the motion over each exposure.
    threads: worker threads for rendering (0: all cores; None: SynthOptions' default, all cores); the
    output does not depend on it.
    supersampling, blur_sigma_px, vignetting: image formation (None: defaults, renderer.h).
    gravity_magnitude: local gravity of the simulated world, m/s^2 (None: the standard 9.80655).
    imu_correlated_error: (sigma, correlation time s): per-axis first-order Gauss-Markov IMU
        errors that the written sensor.yaml noise does not state, sigma in units of the axis'
        white-noise sigma (None: none).
    progress: optional callable(done, total).

    Returns an object with scenario, duration_s, num_cameras, frames_per_camera, imu_samples,
    tracker_samples, mean_corners_per_frame, frames_with_target, seconds.
    Raises InputError on invalid options.
    """
    from eurocalib import _core

    if scenario == "imu_static":  # hours of an IMU at rest: its own streaming writer (imu_static.h)
        return _imu_static(out, seed, duration, ideal, cameras, time_offset, imu_rate_hz, progress)
    o = _core.SynthOptions()
    o.output = str(out)
    o.scenario = scenario
    o.seed = int(seed)
    if duration is not None:
        if not duration > 0:
            raise InputError(f"duration {duration} s (expected a positive number of seconds)")
        o.duration_s = float(duration)
    if cameras is not None:
        o.num_cameras = int(cameras)
    if time_offset is not None:
        o.time_offset_s = float(time_offset)
    o.write_images = bool(images)
    o.ideal = bool(ideal)
    o.motion_blur = bool(motion_blur)
    if threads is not None:
        o.num_threads = int(threads)
    if camera_rate_hz is not None:
        o.camera_rate_hz = float(camera_rate_hz)
    if imu_rate_hz is not None:
        o.imu_rate_hz = float(imu_rate_hz)
    if gravity_magnitude is not None:
        o.gravity_magnitude = float(gravity_magnitude)
    if imu_correlated_error is not None:
        o.imu_correlated_error_sigma, o.imu_correlated_error_time_s = (float(v) for v in imu_correlated_error)
    r = o.render
    if supersampling is not None:
        r.supersampling = int(supersampling)
    if blur_sigma_px is not None:
        r.blur_sigma_px = float(blur_sigma_px)
    if vignetting is not None:
        r.vignetting = float(vignetting)
    o.render = r
    try:
        return _core.synth_generate(o, progress)
    except ValueError as e:  # std::invalid_argument
        raise InputError(f"synth: {e}") from None


def _imu_static(out, seed, duration, ideal, cameras, time_offset, imu_rate_hz, progress):
    from eurocalib import _core

    if ideal or cameras or time_offset is not None:
        raise InputError("synth: imu_static is a noise recording of one IMU at rest (no --ideal, --cameras or "
                         "--time-offset)")
    if duration is not None and not duration > 0:
        raise InputError(f"duration {duration} s (expected a positive number of seconds)")
    o = _core.ImuStaticOptions()  # duration and rate not given: the C++ defaults (imu_static.h)
    o.output, o.seed = str(out), int(seed)
    if duration is not None:
        o.duration_s = float(duration)
    if imu_rate_hz is not None:
        o.rate_hz = float(imu_rate_hz)
    try:
        return _core.imu_static_generate(o, progress)
    except ValueError as e:
        raise InputError(f"synth: {e}") from None


def read_truth(out: str | os.PathLike) -> dict:
    """OUT/truth/truth.yaml as a dict (data_specs/truth_yaml.md)."""
    import yaml

    path = Path(out) / "truth" / "truth.yaml"
    if not path.is_file():
        raise InputError(f"{path}: no truth.yaml (expected the output of eurocalib synth)")
    with open(path) as f:
        return yaml.safe_load(f)


def noisy_detections(out: str | os.PathLike, det_dir: str | os.PathLike, cameras=("cam0", "cam1"), *,
                     sigma_px: float, seed: int, shift_s: float = 0.0, camera_folders: bool = False) -> Path:
    """DET_DIR/<cam>/detections.csv for each camera: the exact corners of OUT/truth/mav0/<cam>/
    corners.csv plus N(0, sigma_px^2) pixel noise on each coordinate, drawn camera after camera
    from one numpy Generator seeded with SEED (so a given seed gives the same detections), stamps
    moved by -shift_s seconds (detections of a camera whose clock runs shift_s ahead). Returns
    DET_DIR. The noisy observations of the camera tests, benches and studies. camera_folders: also
    give a sequence generated without images OUT/mav0/<cam>/sensor.yaml (the truth's) and a
    data.csv listing the frames of the corners, as a recording whose images were detected."""
    import shutil

    import numpy as np

    from eurocalib.io import dataset

    rng = np.random.default_rng(seed)
    det_dir = Path(det_dir)
    for cam in cameras:
        d = dataset.read_detections_csv(str(Path(out) / "truth" / "mav0" / cam / "corners.csv"))
        uv = np.asarray(d["uv"]) + rng.normal(0.0, sigma_px, size=np.shape(d["uv"]))
        (det_dir / cam).mkdir(parents=True, exist_ok=True)
        t_ns = np.asarray(d["t_ns"], dtype=np.int64) - np.int64(round(shift_s * 1e9))
        dataset.write_detections_csv(str(det_dir / cam / "detections.csv"), t_ns, d["corner_id"], uv)
        if camera_folders:
            folder = Path(out) / "mav0" / cam
            folder.mkdir(parents=True, exist_ok=True)
            shutil.copy(Path(out) / "truth" / "mav0" / cam / "sensor.yaml", folder / "sensor.yaml")
            frames = np.unique(t_ns)
            dataset.write_camera_csv(str(folder / "data.csv"), frames, [f"{t}.png" for t in frames])
    return det_dir


def measure_imu(true_rates, period_ns: int, *, noise_density, random_walk, instability_sigma=None,
                correlation_time_s=None, initial_bias=None, seed: int):
    """The IMU measurements of n x 6 true rates (omega_body rad/s, specific force m/s^2) sampled every
    period_ns, through the one IMU simulator of the library (calib/synthetic/imu_simulator.h): per
    axis (gyro xyz, accel xyz) white noise of density noise_density, a bias random walk of density
    random_walk starting at initial_bias, and a first-order Gauss-Markov bias instability of
    stationary std instability_sigma and correlation time correlation_time_s (None: none). Each of
    these is 6 numbers. The same seed gives the same draws. Returns the n x 6 measurements."""
    import numpy as np

    from eurocalib import _core

    def six(v, default=0.0):
        return np.full(6, default) if v is None else np.asarray(v, dtype=float).reshape(6)

    try:  # without an instability its correlation time is unused (any positive value)
        return _core.synth_measure_imu(np.asarray(true_rates, dtype=float), int(period_ns), six(noise_density),
                                       six(random_walk), six(instability_sigma), six(correlation_time_s, 1.0),
                                       six(initial_bias), int(seed))
    except ValueError as e:
        raise InputError(f"measure_imu: {e}") from None


def contact_sheet(out: str | os.PathLike, path: str | os.PathLike, frames: int = 6, columns: int = 3) -> Path:
    """Write a PNG contact sheet of `frames` evenly spaced frames of every camera of OUT.

    Rows are frames, each row shows the cameras side by side at half resolution with the
    timestamp written in the corner. Returns the path written.
    """
    import cv2
    import numpy as np

    from eurocalib.util import write_atomic

    mav0 = Path(out) / "mav0"
    cams = sorted(p for p in mav0.glob("cam*") if (p / "data").is_dir())
    if not cams:
        raise InputError(f"{mav0}: no camera images to preview (generated with --no-images?)")
    names = sorted(f.name for f in (cams[0] / "data").glob("*.png"))
    if not names:
        raise InputError(f"{cams[0] / 'data'}: no images")
    picks = [names[int(round(i))] for i in np.linspace(0, len(names) - 1, min(frames, len(names)))]
    tiles = []
    for name in picks:
        row = []
        for cam in cams:
            img = cv2.imread(str(cam / "data" / name), cv2.IMREAD_GRAYSCALE)
            if img is None:
                img = np.zeros((480, 752), np.uint8)
            small = cv2.resize(img, (img.shape[1] // 2, img.shape[0] // 2), interpolation=cv2.INTER_AREA)
            small = cv2.cvtColor(small, cv2.COLOR_GRAY2BGR)
            cv2.putText(small, f"{cam.name} {name[:-4]}", (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                        (0, 200, 255), 1, cv2.LINE_AA)
            row.append(small)
        tiles.append(np.hstack(row))
    # Frames flow over `columns` columns of camera rows.
    columns = max(1, min(columns, len(tiles)))
    h, w = tiles[0].shape[:2]
    rows = (len(tiles) + columns - 1) // columns
    sheet = np.zeros((rows * h, columns * w, 3), np.uint8)
    for i, t in enumerate(tiles):
        r, c = divmod(i, columns)
        sheet[r * h:(r + 1) * h, c * w:(c + 1) * w] = t
    ok, buf = cv2.imencode(".png", sheet)
    if not ok:
        raise InputError(f"{path}: cannot encode the contact sheet")
    write_atomic(path, buf.tobytes())
    return Path(path)
