"""Ground-truth alignment in space and time (EuRoC paper, section 5.2; `eurocalib align-groundtruth`).

SYNOPSIS

    >>> from eurocalib import groundtruth
    >>> r = groundtruth.align("../shared/data/euroc/V2_03_difficult", sensor="vicon0")  # doctest: +SKIP
    >>> round(float(r.offset.at(r.offset.reference_ns)), 3)                            # doctest: +SKIP
    0.2
    >>> r.T_BS.shape, r.groundtruth.shape, r.usable                                    # doctest: +SKIP
    ((4, 4), (22981, 16), True)
    >>> report = groundtruth.write_outputs("out/gt", r)                                # doctest: +SKIP
    >>> report["reference"]["shipped_groundtruth"]["rotation_rmse_deg"]                # doctest: +SKIP
    0.455

The estimator (C++, calib/solvers/groundtruth_alignment.h) is a batch nonlinear least-squares
smoother over one body state per IMU sample, the marker (pose tracker) or prism (position tracker)
extrinsics T_BS, gravity in the tracker frame and the tracker clock offset
`t_imu = t_sensor + offset(t_sensor)` (constant, linear drift, or piecewise linear). Outputs and
the report are described in data_specs/align_groundtruth_report.md.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from eurocalib import geometry
from eurocalib.errors import InputError
from eurocalib.gt_tables import bias_statistics, compare_groundtruth, implied_T_BS  # noqa: F401  (this module's API)
from eurocalib.report import groundtruth as gt_report
from eurocalib.report.groundtruth import shipped_T_BS_sentence  # noqa: F401  (part of this module's API)

OFFSET_MODELS = ("constant", "linear", "piecewise-linear")
IMU_MODELS = ("calibrated", "scale-misalignment", "auto")
TRACKER_TYPES = ("pose", "position")
REPORT_VERSION = 1


@dataclass
class ClockOffset:
    """The fitted tracker clock offset, offset(t) = t_imu - t_sensor [s] at tracker stamps t.

    model: constant | linear | piecewise-linear; reference_ns: t_ref (tracker clock, int64 ns);
    params: constant [o]; linear [o, drift (s/s)]; piecewise-linear the knot values at
    t_ref + j knot_spacing_s; cov: their covariance (empty when it could not be computed)."""

    model: str
    reference_ns: int
    knot_spacing_s: float
    params: np.ndarray
    cov: np.ndarray
    cov_white: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # as if the residuals were white

    def jacobian(self, t_ns) -> np.ndarray:
        """d offset(t) / d params, one row per stamp."""
        t = np.atleast_1d((np.asarray(t_ns, dtype=np.int64) - np.int64(self.reference_ns)) * 1e-9)
        n = len(self.params)
        J = np.zeros((t.size, n))
        if self.model == "constant":
            J[:, 0] = 1
        elif self.model == "linear":
            J[:, 0] = 1
            J[:, 1] = t
        else:
            u = t / self.knot_spacing_s
            j = np.clip(np.floor(u).astype(int), 0, n - 2)
            f = u - j  # extrapolates linearly past the last knot
            J[np.arange(t.size), j] = 1 - f
            J[np.arange(t.size), j + 1] += f
        return J

    def at(self, t_ns) -> np.ndarray:
        """offset(t) [s] at tracker stamps t_ns (int64, scalar or array)."""
        out = self.jacobian(t_ns) @ np.asarray(self.params, float)
        return out.reshape(np.shape(t_ns))

    def std_at(self, t_ns, white: bool = False) -> np.ndarray:
        """Standard deviation [s] of offset(t) (zeros when there is no covariance); white: from
        cov_white, the covariance that takes the residuals as independent."""
        J = self.jacobian(t_ns)
        cov = self.cov_white if white else self.cov
        if cov.shape != (J.shape[1], J.shape[1]):
            return np.zeros(J.shape[0])
        return np.sqrt(np.maximum(0.0, np.einsum("ij,jk,ik->i", J, cov, J)))


@dataclass
class AlignmentInputs:
    """What align() read and was asked: the dataset, the two sensors and their tables."""

    dataset: object  # eurocalib.io.dataset.Dataset
    sensor: str
    imu: str
    sensor_type: str  # pose | position
    sensor_yaml: object
    imu_yaml: object
    imu_table: dict
    tracker_table: dict
    search_range_s: float
    smoothing_s: float
    gravity: float

    @property
    def tracker_values(self) -> np.ndarray:
        """N x 7 (p, q wxyz) for a pose tracker, N x 3 (p) for a position tracker."""
        v = self.tracker_table["values"]
        return v if self.sensor_type == "pose" else v[:, :3]


@dataclass
class AlignmentResult:
    """The solver's result (SI units; names as in data_specs/align_groundtruth_report.md).

    T_BS: 4x4 body_from_sensor; T_BS_covariance: 6x6 [rotation (rad, left perturbation, body
    frame), translation (m)], robust to time-correlated residuals (the stated one);
    T_BS_covariance_white: the same taking the residuals as independent; residual_correlation:
    bandwidth_s and each stream's variance inflation (imu, tracker_position, tracker_rotation); gravity_in_tracker (m/s^2); offset: ClockOffset; state_t_ns (int64
    [N]) and groundtruth (N x 16, the columns of state_groundtruth_estimate0); search: the offset
    search curves; residuals: stats dicts (rms, p50, p95, max, count); cleaning: tracker stream
    counts; solver: iterations, convergence, times per stage; problems (the result must not be
    used) and warnings."""

    inputs: AlignmentInputs
    T_BS: np.ndarray
    T_BS_covariance: np.ndarray
    gravity_in_tracker: np.ndarray
    gravity_direction_std_rad: float
    offset: ClockOffset
    state_t_ns: np.ndarray
    groundtruth: np.ndarray
    search: dict
    initial_rotation_BS_wxyz: np.ndarray
    initial_gyro_bias: np.ndarray
    angular_rate_rms_rad_s: float
    residuals: dict
    tracker_position_sigma_m: float
    tracker_rotation_sigma_rad: float
    residual_t_ns: np.ndarray
    residual_position_m: np.ndarray
    residual_rotation_rad: np.ndarray
    cleaning: dict
    solver: dict
    segments: list = field(default_factory=list)  # IMU stretches between gaps: first_ns, last_ns, num_samples, used
    fit: dict = field(default_factory=dict)  # the final residuals against the noise model (report "trust")
    fit_limits: dict = field(default_factory=dict)
    gaps: list = field(default_factory=list)  # eurocalib.io.gaps entries of the IMU and tracker streams
    # model (calibrated | scale-misalignment), selection {statistic, dof, p_value, rejected,
    # skipped, reason}, gyro_matrix, accel_matrix and their _std (3x3 each)
    imu_model: dict = field(default_factory=dict)
    problems: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    T_BS_covariance_white: np.ndarray = field(default_factory=lambda: np.zeros((6, 6)))
    gravity_direction_std_white_rad: float = 0.0
    residual_correlation: dict = field(default_factory=dict)
    # |g|: value_m_s2, estimated (False: held at the option), std_m_s2, std_white_m_s2
    gravity_magnitude: dict = field(default_factory=dict)

    @property
    def usable(self) -> bool:
        return not self.problems

    @property
    def pose(self) -> bool:
        return self.inputs.sensor_type == "pose"


def _result_from_core(d: dict, inputs: AlignmentInputs, wall_time_s: float) -> AlignmentResult:
    """The one place where the binding's dict becomes an AlignmentResult."""
    o = d["offset"]
    cov = np.asarray(o["cov"], float)
    offset = ClockOffset(model=o["model"], reference_ns=int(o["reference_ns"]), knot_spacing_s=float(o["knot_spacing_s"]),
                         params=np.asarray(o["params"], float), cov=cov,
                         cov_white=np.asarray(o["cov_white"], float))
    solver = dict(d["solver"], wall_time_s=float(wall_time_s), stage_seconds=dict(d["solver"]["stage_seconds"]))
    return AlignmentResult(
        inputs=inputs, T_BS=np.asarray(d["T_BS"]), T_BS_covariance=np.asarray(d["T_BS_covariance"]),
        gravity_in_tracker=np.asarray(d["gravity_in_tracker"]),
        gravity_direction_std_rad=float(d["gravity_direction_std_rad"]), offset=offset,
        state_t_ns=np.asarray(d["state_t_ns"], np.int64), groundtruth=np.asarray(d["groundtruth"]),
        search=dict(d["search"]), initial_rotation_BS_wxyz=np.asarray(d["initial_rotation_BS_wxyz"]),
        initial_gyro_bias=np.asarray(d["initial_gyro_bias"]),
        angular_rate_rms_rad_s=float(d["angular_rate_rms_rad_s"]),
        residuals={k: dict(v) for k, v in d["residuals"].items()},
        tracker_position_sigma_m=float(d["tracker_position_sigma_m"]),
        tracker_rotation_sigma_rad=float(d["tracker_rotation_sigma_rad"]),
        residual_t_ns=np.asarray(d["residual_t_ns"], np.int64),
        residual_position_m=np.asarray(d["residual_position_m"]),
        residual_rotation_rad=np.asarray(d["residual_rotation_rad"]), cleaning=dict(d["cleaning"]), solver=solver,
        segments=[dict(g) for g in d["segments"]], fit=dict(d["fit"]), fit_limits=dict(d["fit_limits"]),
        imu_model={k: (dict(v) if k == "selection" else v if isinstance(v, str) else np.asarray(v))
                   for k, v in d["imu_model"].items()},
        problems=list(d["problems"]), warnings=list(d["warnings"]),
        T_BS_covariance_white=np.asarray(d["T_BS_covariance_white"]),
        gravity_direction_std_white_rad=float(d["gravity_direction_std_white_rad"]),
        residual_correlation=dict(d["residual_correlation"]), gravity_magnitude=dict(d["gravity_magnitude"]))


def _gap_findings(r: AlignmentResult) -> None:
    """The gaps of both streams into r.gaps, and a warning per gap and per dropped segment: an IMU
    gap splits the states (not bridged), a tracker gap is a dropout the IMU bridges."""
    from eurocalib.io import gaps

    inp = r.inputs
    t0 = int(inp.imu_table["t_ns"][0])
    imu_gaps = gaps.find(inp.imu, inp.imu_table["t_ns"], inp.imu_table["line"])
    trk_gaps = gaps.find(inp.sensor, inp.tracker_table["t_ns"], inp.tracker_table["line"])
    r.gaps = imu_gaps + trk_gaps
    notes = [f"{gaps.warning(g, t0)}: not bridged; the ground truth is split there into segments that share "
             "T_BS, the clock offset and gravity" for g in imu_gaps]
    notes += [f"{gaps.warning(g, t0)}: a tracker dropout, bridged by the IMU" for g in trk_gaps]
    for s in r.segments:
        if not s["used"]:
            a, b = (s["first_ns"] - t0) * 1e-9, (s["last_ns"] - t0) * 1e-9
            notes.append(f"{inp.imu}: the {b - a:.3f} s stretch from t={a:.3f} s to t={b:.3f} s, cut off by a gap, "
                         f"is shorter than {r.fit_limits['min_segment_s']:g} s and was dropped (no ground truth there)")
    r.warnings = notes + r.warnings


def pick_tracker(ds, name: str | None = None) -> str:
    """NAME if given, else the dataset's tracker: vicon0, then leica0, then any pose or position sensor."""
    if name:
        return name
    trackers = ds.sensor_names("pose") + ds.sensor_names("position")
    if not trackers:
        raise InputError(f"{ds.mav0}: no pose or position sensor (expected e.g. vicon0/ or leica0/ with a sensor.yaml)")
    for preferred in ("vicon0", "leica0"):
        if preferred in trackers:
            return preferred
    return trackers[0]


def _read_inputs(ds, sensor: str, imu: str):
    s = ds.sensor(sensor)
    if s.sensor_type not in TRACKER_TYPES:
        raise InputError(f"{ds.mav0 / sensor / 'sensor.yaml'}: sensor_type {s.sensor_type!r} "
                         f"(expected pose or position for a tracker)")
    i = ds.sensor(imu)
    if i.sensor_type != "imu":
        raise InputError(f"{ds.mav0 / imu / 'sensor.yaml'}: sensor_type {i.sensor_type!r} (expected imu)")
    if i.imu_noise is None:
        raise InputError(f"{ds.mav0 / imu / 'sensor.yaml'}: no noise model (expected gyroscope_noise_density, "
                         "gyroscope_random_walk, accelerometer_noise_density, accelerometer_random_walk)")
    imu_table = ds.read_table(imu)
    trk_table = ds.read_table(sensor)
    if len(imu_table["t_ns"]) < 100:
        raise InputError(f"{ds.mav0 / imu / 'data.csv'}: {len(imu_table['t_ns'])} rows (expected at least 100)")
    if len(trk_table["t_ns"]) < 10:
        raise InputError(f"{ds.mav0 / sensor / 'data.csv'}: {len(trk_table['t_ns'])} rows (expected at least 10)")
    bad = np.nonzero(np.diff(imu_table["t_ns"]) <= 0)[0]
    if bad.size:
        line = int(imu_table["line"][bad[0] + 1])
        raise InputError(f"{ds.mav0 / imu / 'data.csv'}:{line}: timestamp not after the previous row "
                         "(expected strictly increasing IMU stamps)")
    if s.sensor_type == "pose":
        n = np.linalg.norm(trk_table["values"][:, 3:7], axis=1)
        badq = np.nonzero(~((n > 0.5) & (n < 1.5)))[0]
        if badq.size:
            line = int(trk_table["line"][badq[0]])
            raise InputError(f"{ds.mav0 / sensor / 'data.csv'}:{line}: quaternion norm {n[badq[0]]:.3g} "
                             "(expected a unit quaternion)")
    return s, i, imu_table, trk_table


def _window(table: dict, window) -> dict:
    """The rows of a read_table() dict stamped in [start, end) (None: open)."""
    t = np.asarray(table["t_ns"], np.int64)
    sel = np.ones(len(t), bool)
    if window[0] is not None:
        sel &= t >= int(window[0])
    if window[1] is not None:
        sel &= t < int(window[1])
    return {k: (v[sel] if isinstance(v, np.ndarray) and len(v) == len(t) else v) for k, v in table.items()}


# The API's option names, by the GroundTruthOptions field each one sets (None keeps the C++
# default of calib/solvers/groundtruth_alignment.h, the one home of every default).
OPTION_FIELDS = {"offset_model": "offset_model", "knot_spacing_s": "knot_spacing_s",
                 "search_range_s": "search_range_s", "smoothing_s": "search_smoothing_s",
                 "gravity": "gravity_magnitude", "estimate_gravity": "estimate_gravity_magnitude",
                 "outlier_threshold": "outlier_threshold", "max_iterations": "max_iterations",
                 "imu_model": "imu_model",
                 "imu_model_check_robust": "imu_model_check_robust"}


def make_options(tracker_noise: tuple | None = None, **options):
    """GroundTruthOptions from align()'s option names (OPTION_FIELDS; None keeps the default),
    checked by the C++ Check(): OptionError names the refused field."""
    unknown = [k for k in options if k not in OPTION_FIELDS]
    if unknown:
        raise TypeError(f"unknown option {unknown[0]!r} (expected one of {', '.join(OPTION_FIELDS)})")
    if options.get("offset_model") not in (None, *OFFSET_MODELS):
        raise InputError(f"offset model {options['offset_model']!r} (expected one of {', '.join(OFFSET_MODELS)})")
    if options.get("imu_model") not in (None, *IMU_MODELS):
        raise InputError(f"IMU model {options['imu_model']!r} (expected one of {', '.join(IMU_MODELS)})")
    fields = {OPTION_FIELDS[k]: v for k, v in options.items()}
    sp, sr = tracker_noise or (None, None)
    return options_from_fields(**fields, tracker_position_sigma_m=sp, tracker_rotation_sigma_rad=sr)


def options_from_fields(**fields):
    """GroundTruthOptions with the given fields (their C++ names; None keeps the default), checked."""
    from eurocalib import _core, _solver

    return _solver.set_options(_core.GroundTruthOptions(), **fields)


def align(dataset, *, sensor: str | None = None, imu: str = "imu0", offset_model: str | None = None,
          knot_spacing_s: float | None = None, search_range_s: float | None = None,
          smoothing_s: float | None = None, gravity: float | None = None, estimate_gravity: bool | None = None,
          outlier_threshold: float | None = None, max_iterations: int | None = None,
          imu_model: str | None = None, imu_model_check_robust: bool | None = None,
          progress=None,
          imu_intrinsics: dict | None = None, tracker_noise: tuple | None = None,
          time_window_ns: tuple | None = None) -> AlignmentResult:
    """Align the tracker SENSOR of DATASET with its IMU.

    Every solver option left None keeps the default of the C++ GroundTruthOptions
    (_core.GroundTruthOptions(); calib/solvers/groundtruth_alignment.h).
    dataset: path or eurocalib.Dataset. sensor: a pose (vicon0) or position (leica0) tracker
    (None: pick_tracker). offset_model: constant | linear | piecewise-linear (knots every
    knot_spacing_s, tracker clock). search_range_s: the initial offset search covers
    [-range, +range] (>= 1 s). gravity: |g| in m/s^2 where it is held (Kalibr's 9.80655 by
    default; a synth sequence's truth.yaml states its |gravity_world|). estimate_gravity: estimate
    |g| where the motion determines it (the calibrated IMU model; default True), reported in
    result.gravity_magnitude with its std. imu_model:
    calibrated (the IMU's scale and axes are right) | scale-misalignment (gyro and accelerometer
    matrices estimated, calib/imu/imu_intrinsics.h) | auto (calibrated, then a score test of the
    matrices robust to time-correlated residuals; scale-misalignment when it rejects at p < 1e-4
    and the refit is plausible; imu_model_check_robust=False decides by the white form instead).
    tracker_noise: (position m, rotation rad), the tracker's 1-sigma noise per axis that the first
    solve weights with and the trust check measures the residuals against (None, or either entry
    None: the core's 1 mm, 0.29 deg of motion capture). progress: optional
    callable(dict(stage, stage_index, num_stages, iteration, max_iterations, cost)), called at
    every stage start (iteration -1) and every solver iteration. imu_intrinsics: the
    gyroscope_matrix / accelerometer_matrix of a calibrate-imu-camera output
    (camera_imu.read_imu_intrinsics), applied to the raw samples first: w = M_g^-1 w_raw (the
    smoother's bias is then M_g^-1 b_g). time_window_ns: (start, end) to use only the IMU and
    tracker rows stamped in [start, end) (either None: open), both streams cut at the same
    instants (cross-validation's blocks).
    Returns an AlignmentResult. Raises InputError on missing or malformed input,
    KeyboardInterrupt on Ctrl-C.
    """
    from eurocalib import _core
    from eurocalib.io.dataset import Dataset, open_dataset

    options = make_options(tracker_noise=tracker_noise, offset_model=offset_model, knot_spacing_s=knot_spacing_s,
                           search_range_s=search_range_s, smoothing_s=smoothing_s, gravity=gravity,
                           estimate_gravity=estimate_gravity, outlier_threshold=outlier_threshold,
                           max_iterations=max_iterations, imu_model=imu_model,
                           imu_model_check_robust=imu_model_check_robust)
    ds = dataset if isinstance(dataset, Dataset) else open_dataset(dataset)
    sensor = pick_tracker(ds, sensor)
    s, i, imu_table, trk_table = _read_inputs(ds, sensor, imu)
    if time_window_ns is not None:
        imu_table, trk_table = (_window(t, time_window_ns) for t in (imu_table, trk_table))
        for name, t in ((imu, imu_table), (sensor, trk_table)):
            if len(t["t_ns"]) < (100 if t is imu_table else 10):
                raise InputError(f"{ds.mav0 / name / 'data.csv'}: {len(t['t_ns'])} rows in the time window "
                                 f"{time_window_ns} (expected at least {100 if t is imu_table else 10})")
    if imu_intrinsics is not None:
        from eurocalib.camera_imu import correct_imu

        v = np.asarray(imu_table["values"], dtype=float)
        w, f = correct_imu(v[:, :3], v[:, 3:6], imu_intrinsics["gyroscope_matrix"],
                           imu_intrinsics["accelerometer_matrix"])
        imu_table = {**imu_table, "values": np.hstack([w, f])}
    inputs = AlignmentInputs(dataset=ds, sensor=sensor, imu=imu, sensor_type=s.sensor_type, sensor_yaml=s,
                             imu_yaml=i, imu_table=imu_table, tracker_table=trk_table,
                             search_range_s=options.search_range_s, smoothing_s=options.search_smoothing_s,
                             gravity=options.gravity_magnitude)
    t = time.perf_counter()
    try:
        d = _core.align_groundtruth(imu_table["t_ns"], imu_table["values"], i.imu_noise, trk_table["t_ns"],
                                    inputs.tracker_values, options, progress=progress)
    except ValueError as e:  # std::invalid_argument: inconsistent data or options
        from eurocalib.io import gaps

        imu_gaps = gaps.find(imu, imu_table["t_ns"], imu_table["line"])
        longest = max(imu_gaps, key=lambda g: g["length_s"], default=None)
        named = f" ({gaps.warning(longest, int(imu_table['t_ns'][0]))}, the longest of {len(imu_gaps)})" if longest else ""
        raise InputError(f"{ds.mav0}: {e}{named}") from None
    r = _result_from_core(d, inputs, time.perf_counter() - t)
    _gap_findings(r)
    return r


def angular_rate_rms(result: AlignmentResult, R_BS) -> float:
    """RMS [rad/s] of |gyro - bias - R_BS w_tracker| on the smoothed signals matched at the
    fitted offset: how well a candidate marker rotation explains the gyroscope."""
    from eurocalib import _core

    inp = result.inputs
    return float(_core.groundtruth_angular_rate_rms(
        inp.imu_table["t_ns"], inp.imu_table["values"], inp.tracker_table["t_ns"], inp.tracker_table["values"],
        float(result.offset.at(result.offset.reference_ns)), np.asarray(R_BS), inp.smoothing_s))


# ---------------------------------------------------------------------------------------------
# report.json (data_specs/align_groundtruth_report.md): the sections that need the task (the
# implied T_BS, the shipped ground truth); the others are in report/groundtruth.py.

def _shipped_T_BS_section(r: AlignmentResult) -> dict | None:
    """The input T_BS against ours and against the gyroscope (pose trackers with a T_BS)."""
    T_in = np.asarray(r.inputs.sensor_yaml.T_BS)
    if not r.pose or np.allclose(T_in, np.eye(4)):
        return None
    R_in = geometry.nearest_rotation(T_in[:3, :3])
    rms_ours, rms_in = angular_rate_rms(r, r.T_BS[:3, :3]), angular_rate_rms(r, R_in)
    return {
        "T_BS": T_in.tolist(),
        "rotation_difference_deg": geometry.rotation_difference_deg(r.T_BS[:3, :3], R_in),
        "translation_difference_mm": float(np.linalg.norm(T_in[:3, 3] - r.T_BS[:3, 3]) * 1e3),
        "angular_rate_rms_ours_rad_s": rms_ours,
        "angular_rate_rms_shipped_rad_s": rms_in,
        "supported_by_gyro": "ours" if rms_ours < rms_in else "shipped",
        "note": "RMS of |gyro - bias - R_BS w_tracker| on the smoothed, offset-matched signals",
    }


def _shipped_groundtruth_section(r: AlignmentResult, shipped: dict, c: dict) -> dict:
    """Ours vs the shipped ground truth (table `shipped`, comparison c), and the extrinsics each
    implies with the raw tracker samples."""
    entry = {k: v for k, v in c.items() if not isinstance(v, np.ndarray)}
    trk = r.inputs.tracker_table
    offs = r.offset.at(trk["t_ns"])
    tv = r.inputs.tracker_values
    imp = implied_T_BS(shipped["t_ns"], shipped["values"], trk["t_ns"], tv, offs)
    own = implied_T_BS(r.state_t_ns, r.groundtruth, trk["t_ns"], tv, offs)
    entry["implied_t_BS_m"] = imp["t_BS"].tolist()
    entry["implied_t_BS_vs_ours_mm"] = float(np.linalg.norm(imp["t_BS"] - r.T_BS[:3, 3]) * 1e3)
    entry["implied_t_BS_scatter_mm"] = (imp["t_BS_scatter_m"] * 1e3).tolist()
    entry["ours_t_BS_scatter_mm"] = (own["t_BS_scatter_m"] * 1e3).tolist()
    if r.pose:
        R_impl = imp["R_BS"]
        R_in = geometry.nearest_rotation(np.asarray(r.inputs.sensor_yaml.T_BS)[:3, :3])
        entry["implied_R_BS"] = R_impl.tolist()
        entry["implied_R_BS_vs_ours_deg"] = geometry.rotation_difference_deg(r.T_BS[:3, :3], R_impl)
        entry["implied_R_BS_vs_input_deg"] = geometry.rotation_difference_deg(R_in, R_impl)
        entry["angular_rate_rms_implied_rad_s"] = angular_rate_rms(r, R_impl)
    entry["implied_note"] = ("implied_*: the extrinsics the shipped ground truth implies with the raw tracker "
                             "samples (mean of R_RB^T R_RS and of R_RB^T (p_RS - p_RB) at t + offset); "
                             "*_scatter_mm: per-axis std of the per-sample lever arms (how closely a ground "
                             "truth follows the tracker)")
    return entry


def read_shipped_groundtruth(r: AlignmentResult) -> dict | None:
    """The dataset's own state_groundtruth_estimate0/data.csv as a table, if it has one."""
    from eurocalib import _core

    path = r.inputs.dataset.mav0 / "state_groundtruth_estimate0" / "data.csv"
    return _core.read_timed_table(str(path), "groundtruth") if path.is_file() else None


def compare_with_shipped(r: AlignmentResult, shipped: dict) -> dict:
    """compare_groundtruth of ours against the shipped table."""
    return compare_groundtruth(r.state_t_ns, r.groundtruth, shipped["t_ns"], shipped["values"])


def build_report(r: AlignmentResult, shipped: dict | None = None, comparison: dict | None = None) -> dict:
    """The report.json content. shipped: read_shipped_groundtruth(r) (None: the dataset ships
    none); comparison: compare_with_shipped(r, shipped), computed here when not given."""
    cov, cov_w = r.T_BS_covariance, r.T_BS_covariance_white
    g = r.gravity_in_tracker
    problems, warnings = list(r.problems), list(r.warnings)
    report = {
        "format": "eurocalib-align-groundtruth-report",
        "version": REPORT_VERSION,
        "command": "align-groundtruth",
        "status": "untrusted" if problems else ("warning" if warnings else "ok"),
        "status_reason": problems + warnings,
        "dataset": str(r.inputs.dataset.root),
        "sensor": r.inputs.sensor,
        "sensor_type": r.inputs.sensor_type,
        "imu": r.inputs.imu,
        "T_BS": r.T_BS.tolist(),
        "T_BS_rotation_std_deg": np.degrees(np.sqrt(np.maximum(0, np.diag(cov)[:3]))).tolist() if r.pose else [0.0] * 3,
        "T_BS_translation_std_mm": (np.sqrt(np.maximum(0, np.diag(cov)[3:])) * 1e3).tolist(),
        "T_BS_rotation_std_white_deg": (np.degrees(np.sqrt(np.maximum(0, np.diag(cov_w)[:3]))).tolist()
                                        if r.pose else [0.0] * 3),
        "T_BS_translation_std_white_mm": (np.sqrt(np.maximum(0, np.diag(cov_w)[3:])) * 1e3).tolist(),
        "residual_correlation": {k: float(v) for k, v in r.residual_correlation.items()},
        "T_BS_rotation_estimated": r.pose,
        "imu_model": r.imu_model["model"],
        "imu_model_selection": {k: r.imu_model["selection"][k]
                                for k in ("statistic", "statistic_robust", "dof", "p_value", "rejected", "skipped",
                                          "reason")},
        "imu_intrinsics": gt_report.imu_model_section(r),
        "time_offset": gt_report.time_offset_section(r),
        "gravity": {"in_tracker_m_s2": g.tolist(), "magnitude_m_s2": float(np.linalg.norm(g)),
                    "tilt_from_minus_z_deg": float(np.degrees(np.arctan2(np.linalg.norm(g[:2]), -g[2]))),
                    "direction_std_deg": float(np.degrees(r.gravity_direction_std_rad)),
                    "direction_std_white_deg": float(np.degrees(r.gravity_direction_std_white_rad)),
                    "magnitude_estimated": bool(r.gravity_magnitude["estimated"]),
                    "magnitude_std_m_s2": float(r.gravity_magnitude["std_m_s2"]),
                    "magnitude_std_white_m_s2": float(r.gravity_magnitude["std_white_m_s2"])},
        "biases": bias_statistics(r.groundtruth),
        "residuals": gt_report.residual_section(r),
        "tracker_stream": dict(r.cleaning),
        "gaps": list(r.gaps),
        "trust": gt_report.trust_section(r),
        "groundtruth": {"num_states": int(len(r.state_t_ns)), "first_ns": int(r.state_t_ns[0]),
                        "last_ns": int(r.state_t_ns[-1]), "segments": [dict(s) for s in r.segments]},
        "solver": dict(r.solver),
        "reference": {},
    }
    shipped_T_BS = _shipped_T_BS_section(r)
    if shipped_T_BS is not None:
        report["reference"]["shipped_T_BS"] = shipped_T_BS
    if shipped is not None:
        comparison = compare_with_shipped(r, shipped) if comparison is None else comparison
        report["reference"]["shipped_groundtruth"] = _shipped_groundtruth_section(r, shipped, comparison)
    return report


# ---------------------------------------------------------------------------------------------
# Files

def _yaml_float(x) -> str:
    """A float YAML 1.1 readers (PyYAML) also parse as a number: a dot and a signed exponent."""
    return f"{float(x):.12e}"


def _write_sensor_yaml(path: Path, r: AlignmentResult, std_note: str | None = None) -> None:
    """The input tracker's sensor.yaml (every key kept) with our T_BS and clock offset (and
    std_note, the cross-validated stds, in its comment)."""
    from eurocalib import _core
    from eurocalib.util import amend_comment, mark_T_BS_estimated

    s = _core.read_sensor_yaml(str(r.inputs.dataset.mav0 / r.inputs.sensor / "sensor.yaml"))
    mark_T_BS_estimated(s, "T_BS and the time offset estimated by eurocalib align-groundtruth")
    if std_note:
        amend_comment(s, "cross-validated over halves", std_note)
    o = r.offset
    s.T_BS = r.T_BS
    s.time_offset_s = float(o.at(o.reference_ns))
    extra = [(k, v) for k, v in s.extra if not k.startswith("time_offset_")]
    extra += [("time_offset_model", o.model), ("time_offset_reference_ns", str(int(o.reference_ns)))]
    if o.model == "linear":
        extra.append(("time_offset_drift", _yaml_float(o.params[1])))
    elif o.model == "piecewise-linear":
        extra.append(("time_offset_knot_spacing_s", _yaml_float(o.knot_spacing_s)))
        extra.append(("time_offset_knots_s", "[" + ", ".join(_yaml_float(v) for v in o.params) + "]"))
    s.extra = extra
    path.parent.mkdir(parents=True, exist_ok=True)
    _core.write_sensor_yaml(str(path), s)


def _write_groundtruth(gt_dir: Path, r: AlignmentResult) -> None:
    from eurocalib import _core

    gt_dir.mkdir(parents=True, exist_ok=True)
    _core.write_timed_table(str(gt_dir / "data.csv"), "groundtruth", r.state_t_ns, r.groundtruth)
    g = _core.SensorYaml()
    g.sensor_type = "visual-inertial"
    g.comment = (f"eurocalib align-groundtruth: batch nonlinear least-squares solution over the "
                 f"{r.inputs.sensor} {r.inputs.sensor_type} and {r.inputs.imu} measurements including time "
                 "offset estimation.")
    g.T_BS = np.eye(4)
    _core.write_sensor_yaml(str(gt_dir / "sensor.yaml"), g)


def write_outputs(out: str | os.PathLike, r: AlignmentResult, *, plots: bool = True,
                  report_extra: dict | None = None, cross_validation: dict | None = None, recording=()) -> dict:
    """Write OUT/mav0/<sensor>/sensor.yaml, OUT/mav0/state_groundtruth_estimate0/{data.csv,
    sensor.yaml}, OUT/report.json (with REPORT_EXTRA's keys added), the plots and OUT/report.html
    (each file atomically). cross_validation: eurocalib.cross_validation.groundtruth_cross_validate's
    result: its spread in the report, and the stds widened where the halves disagree (also in the
    sensor.yaml comment); recording: the streams of the page's Recording table (io.sources'
    recording_streams). Returns the report dict."""
    from eurocalib.report import recording_summary, write_report_from_json
    from eurocalib.util import write_json

    out = Path(out)
    shipped = read_shipped_groundtruth(r)
    comparison = compare_with_shipped(r, shipped) if shipped is not None else None
    report = build_report(r, shipped, comparison)
    report.update(report_extra or {})
    note = None
    if cross_validation is not None:
        from eurocalib.report import cross_validation as cv

        cv.apply_to_groundtruth_report(report, cross_validation)
        note = cv.groundtruth_std_note(report)
    _write_sensor_yaml(out / "mav0" / r.inputs.sensor / "sensor.yaml", r, note)
    gt_dir = out / "mav0" / "state_groundtruth_estimate0"
    _write_groundtruth(gt_dir, r)
    report["outputs"] = [f"mav0/{r.inputs.sensor}/sensor.yaml", "mav0/state_groundtruth_estimate0/data.csv",
                         "mav0/state_groundtruth_estimate0/sensor.yaml", "report.json"]
    if plots:
        from eurocalib.report.groundtruth import write_plots

        report["outputs"] += write_plots(out, r, comparison)
    if r.problems:  # an untrusted result says so in its files too
        from eurocalib.util import mark_untrusted

        mark_untrusted(out, r.problems)
    write_json(out / "report.json", report)
    notes = ["EuRoC data: ETH Zurich ASL, Burri et al., IJRR 2016."]
    if "shipped_T_BS" in report["reference"]:
        notes.append(shipped_T_BS_sentence(report["reference"]["shipped_T_BS"]))
    extra_tables = []
    if "cross_validation" in report:
        from eurocalib.report import cross_validation as cv

        extra_tables.append(cv.spread_table(report["cross_validation"]))
    write_report_from_json(out, f"align-groundtruth: {r.inputs.sensor} of {r.inputs.dataset.root}",
                           command="align-groundtruth", notes=notes, extra_tables=extra_tables,
                           summary=recording_summary(recording))
    return report
