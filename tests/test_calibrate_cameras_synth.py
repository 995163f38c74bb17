"""calibrate-cameras against synthetic truth (eurocalib.synthetic, cam_april / cam_checkerboard).

Two experiments: (1) the generator's noise-free corner projections plus white Gaussian noise of a
known, pessimistic sigma (no images, fast), which checks that the reported uncertainty matches
the error over several seeds; (2) end to end, rendered images -> `eurocalib detect` ->
`eurocalib calibrate-cameras`, which must meet the issue's absolute targets."""

from __future__ import annotations

import json

import numpy as np
import pytest

from eurocalib.geometry import rot_to_rotvec, rotation_difference_deg

SIGMA_PX = 0.3  # per axis, about the real EuRoC detections' residual (0.44 px RMS norm); our
# detector's error on rendered frames is ten times smaller (median 0.034 px)


MAX_UNCERTAINTY_RATIO = 3.0  # real / stated projection error, either way, of the median and the p95


def fitted_truth_difference(true_params, params, resolution) -> dict:
    """{median, p95, max} of the projection difference of params from true_params over the imager
    with the implied rotation fitted (calib/eval/projection_diff.h): a proxy of the real error at
    infinity, biased low (the fit over the whole imager absorbs more than a rotation of the rig)."""
    from eurocalib import _core

    d = _core.projection_difference("pinhole-radtan", list(true_params), list(resolution), "pinhole-radtan",
                                    list(params), list(resolution), True, 60)
    return {k: float(d[k]) for k in ("median", "p95", "max")}


def assert_stated_uncertainty_honest(u: dict, real: dict, cam):
    """The stated projection uncertainty u ({median, p95} of the map) within MAX_UNCERTAINTY_RATIO
    of the real error `real` (frames_tied_error), either way."""
    for k in ("median", "p95"):
        print(cam, k, "real", real[k], "stated", u[k], "ratio", real[k] / u[k])
        assert 1 / MAX_UNCERTAINTY_RATIO < real[k] / u[k] < MAX_UNCERTAINTY_RATIO, (cam, k, real[k], u[k])


def _truth_poses(csv):
    """t_ns -> target_from_camera 4x4 of a truth target_from_camera.csv (data_specs/synth.md)."""
    from eurocalib import _core
    from eurocalib.geometry import make_T, quat_wxyz_to_rot

    d = _core.read_timed_table(str(csv), "pose")
    return {int(t): make_T(quat_wxyz_to_rot(v[3:7]), v[:3]) for t, v in zip(d["t_ns"], d["values"])}


def frames_tied_error(r, seq) -> dict:
    """The real error that the projection uncertainty map states, per camera {median, p95, max}
    over the map's grid: a point the true rig sees at grid pixel q of camera c (at the map's
    distance) is carried into every used frame with the true target poses and back with the
    estimated ones (averaged over the frames, as the uncertainty's point is), then projected by the
    estimated camera c: |q' - q|, px. r: a camera_calibration result of the synthetic sequence seq."""
    from eurocalib import _core
    from eurocalib.geometry import invert_T

    names = r.names
    truth = {n: _core.read_sensor_yaml(str(seq / "truth" / "mav0" / n / "sensor.yaml")) for n in names}
    target_from_cam0 = _truth_poses(seq / "truth" / "mav0" / names[0] / "target_from_camera.csv")
    used = np.asarray(r.raw["frame_used"])
    est = [np.asarray(T) for T, u in zip(r.raw["cam0_from_target"], used) if u]
    true = [target_from_cam0[int(t)] for t, u in zip(r.raw["frame_t_ns"], used) if u]
    est_from_true = np.mean([E @ T for E, T in zip(est, true)], axis=0)  # linear in the point: average once
    out = {}
    for i, n in enumerate(names):
        u = r.projection_uncertainty(i)
        s = truth[n]
        cam = r.camera_model(i)
        true_cam = _core.CameraModel(cam.model, cam.width, cam.height, list(s.intrinsics) + list(s.distortion_coefficients))
        true_c_from_0 = invert_T(np.asarray(s.T_BS)) @ np.asarray(truth[names[0]].T_BS)
        gu, gv = np.meshgrid(u["grid_u"], u["grid_v"])
        q = np.column_stack([gu.ravel(), gv.ravel()])
        rays, ok = true_cam.unproject(q)
        p_c = u["distance_m"] * rays[ok] / np.linalg.norm(rays[ok], axis=1, keepdims=True)
        p_0 = invert_T(true_c_from_0) @ np.column_stack([p_c, np.ones(len(p_c))]).T
        p_c_est = (np.asarray(r.cameras[i]["cam_from_cam0"]) @ est_from_true @ p_0)[:3].T
        q_est, ok2 = cam.project(p_c_est)
        e = np.linalg.norm(q_est[ok2] - q[ok][ok2], axis=1)
        out[n] = {"median": float(np.median(e)), "p95": float(np.percentile(e, 95)), "max": float(e.max())}
    return out


def frames_tied_error_of_run(seq, det, cal) -> dict:
    """frames_tied_error of the library's calibration of det's corners (what calibrate-cameras
    computed for OUT = cal, with the target poses that report.json omits)."""
    from eurocalib import cameras as cc

    report = json.loads((cal / "report.json").read_text())
    names = list(report["cameras"])
    obs = cc.load_detections(det, names, {n: tuple(report["cameras"][n]["resolution"]) for n in names})
    return frames_tied_error(cc.calibrate(obs, cc.read_target(seq / "target.yaml"), model=report["model"]), seq)


def _truth_problem(tmp_path, scenario, seed):
    from eurocalib import _core, synthetic
    from eurocalib import cameras as cc

    out = tmp_path / f"{scenario}_{seed}"
    synthetic.generate(out, scenario, seed=seed, images=False)
    target = cc.read_target(out / "target.yaml")
    rng = np.random.default_rng(seed)
    obs, truth = {}, {}
    for cam in ("cam0", "cam1"):
        s = _core.read_sensor_yaml(str(out / "truth" / "mav0" / cam / "sensor.yaml"))
        d = _core.read_detections_csv(str(out / "truth" / "mav0" / cam / "corners.csv"))
        d["uv"] = d["uv"] + rng.normal(0.0, SIGMA_PX, d["uv"].shape)
        obs[cam] = dict(width=s.resolution[0], height=s.resolution[1], **d)
        truth[cam] = s
    return obs, truth, target, out


def map_at(uncertainty: dict, uv: np.ndarray) -> np.ndarray:
    """A stated projection-uncertainty map (grid_v x grid_u, px) read at pixels uv, bilinearly."""
    from scipy.interpolate import RegularGridInterpolator

    f = RegularGridInterpolator((np.asarray(uncertainty["grid_v"]), np.asarray(uncertainty["grid_u"])),
                                np.asarray(uncertainty["std_px"], float), bounds_error=False, fill_value=None)
    return f(np.asarray(uv, float)[:, ::-1])


@pytest.mark.parametrize("scenario,seed", [("cam_april", 1), ("cam_april", 2), ("cam_april", 3),
                                           ("cam_checkerboard", 4)])
def test_recovers_synthetic_truth(tmp_path, scenario, seed):
    from eurocalib import _core
    from eurocalib import cameras as cc

    obs, truth, target, seq = _truth_problem(tmp_path, scenario, seed)
    r = cc.calibrate(obs, target)
    assert r.usable, r.problems
    tied = frames_tied_error(r, seq)
    for i, cam in enumerate(("cam0", "cam1")):
        s = truth[cam]
        true_params = np.array(list(s.intrinsics) + list(s.distortion_coefficients))
        c = r.cameras[i]
        err = np.asarray(c["params"]) - true_params
        std = np.asarray(c["params_std"])
        # Honest uncertainty: every parameter within 3 reported standard deviations (8 params x
        # 2 cameras x 4 runs: a 3-sigma miss has probability ~0.3 % each).
        assert np.all(np.abs(err) < 3.0 * std), (cam, err / std)
        true_cam = _core.CameraModel("pinhole-radtan", s.resolution[0], s.resolution[1], true_params.tolist())
        uv, _, inl, _ = r.residuals(i)
        # Projection difference over the covered area (the inlier corners, thinned), against the
        # projection uncertainty the covariance predicts there: at most 4 predicted standard
        # deviations at every point. (At this noise the absolute 0.1 px is not reached on
        # cam_checkerboard; the end-to-end test below checks it at the detector's real noise.)
        pts = uv[inl][:: max(1, inl.sum() // 4000)]
        rays, ok = true_cam.unproject(pts)
        p_est, _ = r.camera_model(i).project(rays[ok])
        d = np.linalg.norm(p_est - pts[ok], axis=1)
        std = map_at(r.projection_uncertainty_intrinsics_only(i), pts[ok])
        print(scenario, seed, cam, "max diff px", d.max(), "max diff/std", (d / std).max())
        assert np.all(d < 4.0 * std + 0.02), (cam, d.max(), (d / std).max())
        # The map over the whole imager (every parameter's covariance propagated, target poses
        # included) against the real error it states, that of a point tied to the true frames.
        assert_stated_uncertainty_honest(r.projection_uncertainty(i), tied[cam], cam)
        print(cam, "fitted truth difference", fitted_truth_difference(true_params, c["params"], s.resolution),
              "stated at infinity", {k: r.projection_uncertainty_infinity(i)[k] for k in ("median", "p95")})
    T0 = np.asarray(truth["cam0"].T_BS)
    T1 = np.asarray(truth["cam1"].T_BS)
    true_c1c0 = np.linalg.inv(T1) @ T0
    est = np.asarray(r.cameras[1]["cam_from_cam0"])
    angle_deg = rotation_difference_deg(est[:3, :3], true_c1c0[:3, :3])
    t_err = est[:3, 3] - true_c1c0[:3, 3]
    print(scenario, seed, "rotation error deg", angle_deg, "translation error m", np.linalg.norm(t_err))
    # Within the reported uncertainty (4 sigma per axis).
    rot_std = np.linalg.norm(r.cameras[1]["rotation_std_rad"])
    assert np.radians(angle_deg) < 4.0 * rot_std, (angle_deg, np.degrees(rot_std))
    assert np.all(np.abs(t_err) < 4.0 * np.asarray(r.cameras[1]["translation_std_m"])), t_err


# ----------------------------------------------------------------------------------------------
# End to end: rendered images (optical and motion blur, vignetting, noise) -> `eurocalib detect`
# -> `eurocalib calibrate-cameras`, compared with OUT/truth. The issue's absolute targets.

MAX_PROJECTION_DIFF_PX = 0.1   # over the area the detected corners cover
MAX_ROTATION_ERROR_DEG = 0.01  # cam1_from_cam0
MAX_BASELINE_ERROR_MM = 0.1
MAX_SIGMAS = 3.0               # every intrinsic within this many reported std of the truth
# 300 frames per camera; the bench measures the margin over seeds. Shorter does not hold: over
# seeds 11/12, 21/22, 31/32 the largest assertion value/bound was 0.70-0.95 at 15 s, and at 10 s
# cam_checkerboard's projection difference reached 1.3-1.7x its 0.1 px bound and seed 22's
# cross-validation widened the stated uncertainty.
E2E_DURATION_S = 15.0


def render_detect_calibrate(work, scenario, seed, duration, synth_args=(), calibrate_args=()):
    """synth, detect and calibrate-cameras through the CLI; returns (seq, det, cal, seconds)."""
    import time

    from conftest import run_cli

    seq, det, cal = work / "seq", work / "det", work / "cal"
    seconds = {}
    for stage, args in (("synth", ("synth", seq, "--scenario", scenario, "--seed", seed, "--duration", duration,
                                   *synth_args)),
                        ("detect", ("detect", seq, "--target", seq / "target.yaml", "-o", det)),
                        ("calibrate", ("calibrate-cameras", seq, "--target", seq / "target.yaml",
                                       "--detections", det, "-o", cal, *calibrate_args))):
        t0 = time.perf_counter()
        run_cli(*args, check=0)
        seconds[stage] = time.perf_counter() - t0
    return seq, det, cal, seconds


def errors_against_truth(seq, det, cal) -> dict:
    """Per camera: (estimate - truth) / reported std of the 8 intrinsics, the largest projection
    difference over the detected corners, the projection difference against the truth over the
    imager (rotation fitted, as the projection uncertainty means it; and intrinsics only) next to
    the stated projection uncertainty; cam1_from_cam0 rotation (deg) and baseline (mm) errors."""
    import json

    from eurocalib import _core
    from eurocalib import cameras as cc

    report = json.loads((cal / "report.json").read_text())
    out = {"status": report["status"], "cameras": {}}
    T_BS = {}
    for cam, c in report["cameras"].items():
        s = _core.read_sensor_yaml(str(seq / "truth" / "mav0" / cam / "sensor.yaml"))
        T_BS[cam] = np.asarray(s.T_BS)
        true_params = list(s.intrinsics) + list(s.distortion_coefficients)
        w, h = c["resolution"]
        true_cam = _core.CameraModel("pinhole-radtan", w, h, true_params)
        est_cam = _core.CameraModel("pinhole-radtan", w, h, c["intrinsics"])
        uv = _core.read_detections_csv(str(det / cam / "detections.csv"))["uv"]
        out["cameras"][cam] = {
            "err_over_std": (np.asarray(c["intrinsics"]) - true_params) / np.asarray(c["intrinsics_std"]),
            "max_projection_diff_px": cc.max_projection_difference(true_cam, est_cam, uv),
            "projection_uncertainty_px": c.get("projection_uncertainty_px"),
            "projection_uncertainty_at_infinity_px": c.get("projection_uncertainty_at_infinity_px"),
            "cross_validation": c.get("cross_validation"),
        }
        out["cameras"][cam]["truth_diff_fitted_px"] = fitted_truth_difference(true_params, c["intrinsics"], [w, h])
        d = _core.projection_difference("pinhole-radtan", true_params, [w, h], "pinhole-radtan", c["intrinsics"],
                                        [w, h], False, 60)
        out["cameras"][cam]["truth_diff_intrinsics_only_px"] = {k: float(d[k]) for k in ("median", "p95", "max")}
    true_c1c0 = np.linalg.inv(T_BS["cam1"]) @ T_BS["cam0"]  # cam1_from_cam0
    est = np.asarray(report["T_cam1_cam0"]["T"])
    dR = est[:3, :3] @ true_c1c0[:3, :3].T
    out["rotation_error_deg"] = rotation_difference_deg(est[:3, :3], true_c1c0[:3, :3])
    # The report's rotation std is of delta in R = exp(delta) R_true (rad, in cam1).
    out["rotation_err_over_std"] = rot_to_rotvec(dR) / np.asarray(report["T_cam1_cam0"]["rotation_std_rad"])
    out["baseline_error_mm"] = 1e3 * float(np.linalg.norm(est[:3, 3]) - np.linalg.norm(true_c1c0[:3, 3]))
    out["translation_err_over_std"] = (est[:3, 3] - true_c1c0[:3, 3]) / np.asarray(report["T_cam1_cam0"]["translation_std_m"])
    return out


@pytest.mark.parametrize("scenario,seed", [("cam_april", 11), ("cam_checkerboard", 12)])
def test_rendered_images_detected_and_calibrated_meet_the_targets(tmp_path, scenario, seed):
    """The issue's bar on the real pipeline; bench/accuracy_calibrate_cameras_synth.py runs it over
    more seeds (uncertainty honesty)."""
    seq, det, cal, seconds = render_detect_calibrate(tmp_path, scenario, seed, E2E_DURATION_S,
                                                     calibrate_args=("--cross-validate",))
    e = errors_against_truth(seq, det, cal)
    tied = frames_tied_error_of_run(seq, det, cal)
    print(scenario, seed, seconds, e, tied)
    assert e["status"] == "ok"
    for cam, c in e["cameras"].items():
        assert np.all(np.abs(c["err_over_std"]) < MAX_SIGMAS), (cam, c["err_over_std"])
        assert c["max_projection_diff_px"] < MAX_PROJECTION_DIFF_PX, (cam, c["max_projection_diff_px"])
        assert_stated_uncertainty_honest(c["projection_uncertainty_px"], tied[cam], cam)
        # No model error in a synthetic radtan camera: the halves differ by about what noise predicts.
        cv = c["cross_validation"]
        assert cv["projection_diff_px"]["median"] < MAX_UNCERTAINTY_RATIO * cv["expected_px"]["median"], (cam, cv)
        # and the stated uncertainty is not widened (noise alone exceeds the bound in 1 % of runs)
        assert not cv["widening"]["widened"], (cam, cv["widening"])
    assert e["rotation_error_deg"] < MAX_ROTATION_ERROR_DEG, e["rotation_error_deg"]
    assert abs(e["baseline_error_mm"]) < MAX_BASELINE_ERROR_MM, e["baseline_error_mm"]
    if scenario == "cam_april":  # what a reader sees (one scenario: Chromium takes seconds)
        from report_browser import check_report

        page = check_report(cal / "report.html", tmp_path, banner="Status: ok", min_images=6,
                            tables={"T_cam1_cam0": ["quantity", "value"],
                                    "Projection uncertainty": ["camera", "median [px]", "p95 [px]"],
                                    "Cross-validation": ["camera", "difference median [px]", "noise-only median [px]"],
                                    "T_cam1_cam0 matrix": ["t [m]"]},
                            texts=["baseline [mm]", "cam0: projection difference [px] between the calibrations of two disjoint halves",
                                   "cam1: 1-sigma projection uncertainty"])
        baseline = page.tables["T_cam1_cam0"].rows[0][1]
        assert "\u00b1" in baseline and abs(float(baseline.split()[0]) - 1e3 * float(np.linalg.norm(
            np.asarray(json.loads((cal / "report.json").read_text())["T_cam1_cam0"]["T"])[:3, 3]))) < 0.01, baseline
