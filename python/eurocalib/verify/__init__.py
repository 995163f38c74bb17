"""`eurocalib verify`: does a recording support the calibration it ships (or one given)?

For every parameter the data can test, the given value is held and tested against what the data
support (data_specs/verify.md): each camera's T_BS and time offset to the IMU by the robust score
test at the given values (camera-IMU solves with them held, verify.extrinsics), each camera's
intrinsics by a Wald test of the free camera fit (verify.intrinsics), a tracker's T_BS by a Wald
test of align-groundtruth's free fit (verify.tracker), and a ground truth the flight ships by a
Wald test of the T_BS and clock offset it implies with the tracker against that same fit
(verify.gt). Each check states its statistic, p-value, the difference in physical units and in
sigmas, its effect in practice and a verdict at 1 %: consistent, rejected, or untestable with the
reason.

SYNOPSIS

    >>> from eurocalib import verify                                        # doctest: +SKIP
    >>> r = verify.verify("../shared/data/euroc/imu_april",
    ...         calibration="../shared/data/euroc/V1_01_easy_excerpt",
    ...         target="../shared/data/euroc/imu_april/april_6x6.yaml",
    ...         detections="../shared/data/euroc/imu_april/detections")     # doctest: +SKIP
    >>> [(c["sensor"], c["parameter"], c["verdict"]) for c in r["checks"]]  # doctest: +SKIP
    >>> verify.write_outputs("out/verify", r)                               # doctest: +SKIP

verify(dataset, calibration=None, *, target=None, detections=None, sensor=None, imu="imu0",
       imu_noise_from=None, gravity=None, cameras=None, intrinsics=True, threads=None, **camera_imu_options)
    dataset      a folder with mav0/ (a camera or camera-IMU calibration sequence, or a flight with a
                 tracker)
    calibration  the calibration under test: a dataset folder, an eurocalib output folder, a Kalibr
                 camchain / camchain-imucam yaml (compare.load_calibration); default DATASET's own
                 sensor.yaml files
    target       Kalibr target yaml: needed by the camera checks
    detections   folder of <cam>/detections.csv (default DATASET/mav0/<cam>/detections.csv)
    sensor       the tracker (vicon0, leica0; default: the dataset's, when it has one with data)
Returns the report.json dict (checks, counts, verdict, the solves' figures and timings); its key
`_camera_imu_result` (the held solve at the given values, whose residuals the plots show) and
`_groundtruth_comparison` (the per-row ground-truth differences the plot shows) are not JSON and
are dropped by write_outputs.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from eurocalib.errors import InputError
from eurocalib.report.verify import summary_line  # noqa: F401  (the API)
from eurocalib.verify.stats import ALPHA, check

REPORT_FORMAT = "eurocalib-verify-report"
REPORT_VERSION = 1


def _given_cameras(cal, names) -> tuple[dict, list]:
    """The cameras of the calibration that can be tested (name -> formats.Camera with T_BS to the
    IMU) and an untestable check for each named one that cannot."""
    usable, skipped = {}, []
    for name in names:
        s = cal.sensors.get(name)
        why = None
        if s is None or s.sensor_type != "camera":
            why = f"no observations: the calibration {cal.path} has no camera {name}"
        elif s.camera is None:
            why = f"the calibration gives no intrinsics for {name}"
        if why:
            skipped += [check(name, p, test="-", reason=why) for p in ("intrinsics", "T_BS", "time_offset")]
            continue
        usable[name] = s
    return usable, skipped


def _detections_of(dataset_mav0: Path, detections, name: str) -> Path | None:
    p = (Path(detections) / name if detections is not None else dataset_mav0 / name) / "detections.csv"
    return p if p.is_file() else None


def _camera_checks(ds, cal, target, detections, imu, imu_noise_from, cameras, intrinsics: bool,
                   options: dict, report: dict) -> list:
    from eurocalib import cameras as cam_task
    from eurocalib.verify import extrinsics

    names = cameras or [n for n, s in cal.sensors.items() if s.sensor_type == "camera"]
    given, out = _given_cameras(cal, names)
    with_det = {}
    for name, s in given.items():
        p = _detections_of(ds.mav0, detections, name)
        if p is None:
            where = Path(detections) / name if detections is not None else ds.mav0 / name
            out += [check(name, q, test="-", reason=f"no observations: no {where / 'detections.csv'}")
                    for q in ("intrinsics", "T_BS", "time_offset")]
        else:
            with_det[name] = s
    if not with_det:
        return out
    if target is None:
        raise InputError("the camera checks need the target (expected --target TARGET.yaml)")
    t = time.perf_counter()
    if intrinsics:
        from eurocalib.verify.intrinsics import check_camera

        tgt = cam_task.read_target(target)
        for name, s in with_det.items():
            det = cam_task.load_detections(Path(_detections_of(ds.mav0, detections, name)).parent.parent, [name],
                                           {name: s.camera.resolution})[name]
            out.append(check_camera(name, s.camera, det, tgt))
    report["seconds"]["intrinsics"] = time.perf_counter() - t
    has_imu = imu in ds.sensor_names() and (ds.mav0 / imu / "data.csv").is_file()
    if not has_imu:
        out += [check(n, q, test="-", reason=f"no observations: {ds.mav0} has no {imu} data (a camera-only recording)")
                for n in with_det for q in ("T_BS", "time_offset")]
        return out
    body = {n: s for n, s in with_det.items() if s.reference == "body" and not s.placeholder}
    for n, s in with_det.items():
        if n not in body:
            why = (f"the calibration's T_BS of {n} is a placeholder ({s.placeholder})" if s.placeholder else
                   f"the calibration ties {n} to {s.reference}, not to the IMU")
            out += [check(n, q, test="-", reason=why) for q in ("T_BS", "time_offset")]
    if not body:
        return out
    cams = {n: _with_given_extrinsics(s) for n, s in body.items()}
    t = time.perf_counter()
    problem = extrinsics.held_problem(ds.root, cams, target, detections, imu,
                                      imu_noise_from)
    at_given, at_supported, steps = extrinsics.score_and_variance(problem, cams, **options)
    report["seconds"]["camera_imu_held_solves"] = time.perf_counter() - t
    report["camera_imu"] = {"at_given": _solve_summary(at_given), "at_supported": _solve_summary(at_supported)}
    report["_camera_imu_result"] = at_given  # for the plots; dropped before report.json is written
    out += extrinsics.checks(problem, cams, at_supported, steps)
    return out


def _with_given_extrinsics(s):
    """The sensor's Camera with its T_BS and time offset as the calibration states them."""
    import dataclasses

    return dataclasses.replace(s.camera, T_BS=np.asarray(s.T_BS, float), time_offset_s=s.time_offset_s)


def _solve_summary(result) -> dict:
    r = result.raw
    return {"status": result.status, "status_reason": result.status_reason, "imu_model": result.imu_model,
            "gyro_residual_rms_sigma": r["gyro_rms_sigma"], "accel_residual_rms_sigma": r["accel_rms_sigma"],
            "final_cost": r["final_cost"],
            "cameras": [{"name": c["name"], "reprojection_rms_px": c["reprojection_rms_px"],
                         "num_frames": c["num_frames"], "num_corners": c["num_corners"]} for c in r["cameras"]]}


def _tracker_checks(ds, cal, sensor, imu, gravity, report) -> list:
    """The tracker's T_BS check and, when the flight ships a ground truth, the groundtruth check:
    both from one free fit (the ground truth's check needs no given T_BS)."""
    from eurocalib import groundtruth
    from eurocalib.verify import gt, tracker

    try:
        name = groundtruth.pick_tracker(ds, sensor)
    except InputError:
        if sensor is not None:
            raise
        return []
    s = cal.sensors.get(name)
    why = (f"the calibration {cal.path} has no {name}" if s is None else
           f"the calibration's T_BS of {name} is a placeholder ({s.placeholder})" if s.placeholder else None)
    out = [check(name, "T_BS", test="-", reason=why)] if why else []
    if why and not (ds.mav0 / gt.SENSOR / "data.csv").is_file():
        return out
    t = time.perf_counter()
    r = tracker.fit(ds, name, imu=imu, gravity=gravity)
    report["seconds"]["tracker_fit"] = time.perf_counter() - t
    report["tracker"] = {"name": name, "status": "untrusted" if r.problems else ("warning" if r.warnings else "ok"),
                         "problems": list(r.problems), "T_BS_fit": np.asarray(r.T_BS).tolist(),
                         "offset_s": float(r.offset.at(r.offset.reference_ns))}
    if not why:
        out.append(tracker.check_tracker(r, s.T_BS, name))
    shipped = groundtruth.read_shipped_groundtruth(r)
    if shipped is not None:
        t = time.perf_counter()
        c, comparison = gt.check_groundtruth(r, shipped)
        report["seconds"]["groundtruth_check"] = time.perf_counter() - t
        out.append(c)
        if comparison is not None:  # for the plot; dropped before report.json is written
            report["_groundtruth_comparison"] = {k: comparison[k] for k in
                                                 ("t_ns", "position_error_m", "rotation_error_deg")}
    return out


def verify(dataset, calibration=None, *, target=None, detections=None, sensor=None, imu: str = "imu0",
           imu_noise_from=None, gravity: float | None = None, cameras=None, intrinsics: bool = True,
           threads: int | None = None, **camera_imu_options) -> dict:
    """Test the calibration (default DATASET's own) against DATASET; see the module docstring."""
    from eurocalib.compare.load import load_calibration
    from eurocalib.io.dataset import open_dataset

    t0 = time.perf_counter()
    ds = open_dataset(dataset)
    cal = load_calibration(calibration if calibration is not None else ds.root)
    if imu_noise_from is not None and imu in ds.sensor_names("imu"):  # the tracker fit reads ds's IMU noise
        from eurocalib.io.sources import read_imu_noise

        ds.sensor(imu).imu_noise = read_imu_noise(imu_noise_from, imu)[0]
    report = {"format": REPORT_FORMAT, "version": REPORT_VERSION, "dataset": str(ds.root),
              "calibration": str(cal.path), "calibration_kind": cal.kind, "alpha": ALPHA, "seconds": {}}
    opts = dict(camera_imu_options, num_threads=threads)
    if gravity is not None:
        opts["gravity_magnitude"] = float(gravity)
    checks = []
    has_cams = cameras or any(s.sensor_type == "camera" for s in cal.sensors.values())
    if has_cams and (target is not None or detections is not None or _any_detections(ds)):
        checks += _camera_checks(ds, cal, target, detections, imu, imu_noise_from, cameras, intrinsics, opts, report)
    checks += _tracker_checks(ds, cal, sensor, imu, gravity, report)
    if not checks:
        raise InputError(f"{ds.root}: nothing to verify (expected target detections with --target, or a tracker "
                         f"such as vicon0 with its data.csv)")
    from eurocalib.report.verify import overall

    report["checks"] = checks
    report["counts"] = {v: sum(c["verdict"] == v for c in checks) for v in ("consistent", "rejected", "untestable")}
    report["verdict"] = overall(report)
    report["seconds"]["total"] = time.perf_counter() - t0
    return report


def _any_detections(ds) -> bool:
    return any((ds.mav0 / n / "detections.csv").is_file() for n in ds.sensor_names("camera"))


def summary_lines(report: dict) -> list[str]:
    """One line per check (verify.stats.summary_line)."""
    return [summary_line(c) for c in report["checks"]]


def write_outputs(out, report: dict, plots: bool = True, recording=()) -> dict:
    """OUT/report.json and OUT/report.html (with plots; recording: the streams of the page's
    Recording table, io.sources' recording_streams). Returns the report as written."""
    from eurocalib.report import verify as verify_report
    from eurocalib.util import write_json

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    result = report.pop("_camera_imu_result", None)
    comparison = report.pop("_groundtruth_comparison", None)
    images = verify_report.plots(out, report, result, comparison) if plots else []
    write_json(out / "report.json", report)
    verify_report.write_html(out, report, images, recording=recording)
    return report
