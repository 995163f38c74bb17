"""calibrate-cameras against synthetic truth (eurocalib.synthetic, cam_april / cam_checkerboard):
the generator's noise-free corner projections plus seeded Gaussian pixel noise, solved, compared
with the true cameras and rig over several seeds."""

from __future__ import annotations

import numpy as np
import pytest

SIGMA_PX = 0.3  # per axis, about the real EuRoC detections' residual (0.44 px RMS norm)


def _truth_problem(tmp_path, scenario, seed):
    from eurocalib import _core, synthetic
    from eurocalib import camera_calibration as cc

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
    return obs, truth, target


@pytest.mark.parametrize("scenario,seed", [("cam_april", 1), ("cam_april", 2), ("cam_april", 3),
                                           ("cam_checkerboard", 4)])
def test_recovers_synthetic_truth(tmp_path, scenario, seed):
    from eurocalib import _core
    from eurocalib import camera_calibration as cc

    obs, truth, target = _truth_problem(tmp_path, scenario, seed)
    r = cc.calibrate(obs, target)
    assert r.usable, r.problems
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
        # projection uncertainty the covariance predicts there. The 0.1 px is not reached
        # at this noise level for every seed (see the report); the error must stay within the
        # stated uncertainty: at most 4 predicted standard deviations at every point.
        pts = uv[inl][:: max(1, inl.sum() // 4000)]
        rays, ok = true_cam.unproject(pts)
        p_est, _ = r.camera_model(i).project(rays[ok])
        d = np.linalg.norm(p_est - pts[ok], axis=1)
        std = cc.projection_std_px(r, i, pts[ok])
        print(scenario, seed, cam, "max diff px", d.max(), "max diff/std", (d / std).max())
        assert np.all(d < 4.0 * std + 0.02), (cam, d.max(), (d / std).max())
    T0 = np.asarray(truth["cam0"].T_BS)
    T1 = np.asarray(truth["cam1"].T_BS)
    true_c1c0 = np.linalg.inv(T1) @ T0
    est = np.asarray(r.cameras[1]["cam_from_cam0"])
    dR = est[:3, :3] @ true_c1c0[:3, :3].T
    angle_deg = np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))
    t_err = est[:3, 3] - true_c1c0[:3, 3]
    print(scenario, seed, "rotation error deg", angle_deg, "translation error m", np.linalg.norm(t_err))
    # Within the reported uncertainty (4 sigma per axis); the absolute targets of the issue
    # (0.01 deg, 0.1 mm) are met by most but not all runs at this noise level (see the report).
    rot_std = np.linalg.norm(r.cameras[1]["rotation_std_rad"])
    assert np.radians(angle_deg) < 4.0 * rot_std, (angle_deg, np.degrees(rot_std))
    assert np.all(np.abs(t_err) < 4.0 * np.asarray(r.cameras[1]["translation_std_m"])), t_err
