"""Held-out camera observations from mrcal's generator, not eurocalib's (calib/synthetic).

mrcal.synthesize_board_observations projects a chessboard through mrcal's own lens models at
random poses (uniform around a nominal one); white Gaussian noise of a known sigma is added here.
Nothing of eurocalib's projection, pose sampling or target code is used to make the corners, so
a calibration of them checks eurocalib's solver and its stated uncertainty against an
independent truth. Used by tests/test_camera_uncertainty_heldout.py and
bench/accuracy_camera_uncertainty_heldout.py.

SYNOPSIS

    >>> from heldout_mrcal import synthesize, honesty                    # doctest: +SKIP
    >>> obs, target, truth = synthesize(seed=1)                          # doctest: +SKIP
    >>> r = cameras.calibrate(obs, target)                    # doctest: +SKIP
    >>> honesty(r, truth)["cam0"]["intrinsics_only"]["ratio_rms"]        # doctest: +SKIP
    1.07
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

WIDTH, HEIGHT = 752, 480
BOARD_W, BOARD_H, SPACING_M = 10, 8, 0.07
# An EuRoC-like radtan camera (mrcal LENSMODEL_OPENCV4 = eurocalib pinhole-radtan, same order).
BASE_INTRINSICS = np.array([458.0, 457.0, 367.0, 248.0, -0.28, 0.075, 2e-4, 1.8e-5])
# cam1 relative to cam0: a 110 mm baseline along x and a small rotation (mrcal rt_cam_ref).
RT_CAM1_CAM0 = np.array([0.004, -0.012, 0.002, -0.110, 0.0005, -0.001])


class BoardTarget:
    """The chessboard's corners in the target frame (data_specs/conventions.md: origin at the
    first corner, x along a row, y down the columns), corner id = row * BOARD_W + column; mrcal's
    ref_calibration_object has the same layout. Duck-types TargetConfig.points()."""

    def points(self):
        j, i = np.meshgrid(np.arange(BOARD_W), np.arange(BOARD_H))
        return np.column_stack([j.ravel() * SPACING_M, i.ravel() * SPACING_M, np.zeros(j.size)])


@dataclass
class Truth:
    params: dict                       # camera name -> 8 intrinsics (eurocalib order)
    lensmodel: dict                    # camera name -> mrcal lens model name
    mrcal_models: dict                 # camera name -> mrcal.cameramodel
    cam_from_cam0: dict                # camera name -> 4x4
    target_from_cam0: dict = field(default_factory=dict)  # t_ns -> 4x4 (inverse of the board pose)


def synthesize(seed: int, frames: int = 60, sigma_px: float = 0.2, lensmodel: str = "LENSMODEL_OPENCV4",
               extra_distortion=(), cameras: int = 2):
    """Noisy corners of `frames` board poses seen by a stereo pair (partial views kept: a pose
    is kept when some camera sees at least half the board; corners outside an imager dropped).

    lensmodel / extra_distortion: the true lens (e.g. LENSMODEL_OPENCV8 with (k3, k4, k5, k6)) for
    a camera that pinhole-radtan cannot describe exactly (model error). Returns (observations in
    cameras.calibrate's layout, BoardTarget(), Truth)."""
    import mrcal

    rng = np.random.default_rng(seed)
    names = [f"cam{c}" for c in range(cameras)]
    models, params, lens = [], {}, {}
    for c, n in enumerate(names):
        p = BASE_INTRINSICS * (1 + rng.normal(0, [0.01, 0.01, 0.01, 0.01, 0.05, 0.05, 0.5, 0.5]))
        params[n] = p
        full = np.concatenate([p, np.asarray(extra_distortion, float)])
        lens[n] = lensmodel
        rt = np.zeros(6) if c == 0 else RT_CAM1_CAM0 * c
        models.append(mrcal.cameramodel(intrinsics=(lensmodel, full), imagersize=(WIDTH, HEIGHT), extrinsics_rt_fromref=rt))
    # mrcal draws its poses from numpy's global generator: seed it, and put the state back.
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        q, Rt_ref_board = mrcal.synthesize_board_observations(
            models, object_width_n=BOARD_W, object_height_n=BOARD_H, object_spacing=SPACING_M, calobject_warp=None,
            rt_ref_boardcenter=np.array([0.0, 0.0, 0.0, 0.05, 0.0, 1.1]),
            rt_ref_boardcenter__noiseradius=np.array([np.radians(35), np.radians(35), np.radians(25), 0.55, 0.35, 0.4]),
            Nframes=frames, which="some-cameras-must-see-half-board")
    finally:
        np.random.set_state(state)
    t_ns = (np.arange(frames, dtype=np.int64) + 1) * 250_000_000  # independent poses, 4 Hz
    obs = {}
    for c, n in enumerate(names):
        uv = q[:, c].reshape(frames, -1, 2)
        inside = np.all(np.isfinite(uv), axis=-1) & (uv[..., 0] >= 0) & (uv[..., 0] <= WIDTH - 1) & \
            (uv[..., 1] >= 0) & (uv[..., 1] <= HEIGHT - 1)
        f, k = np.nonzero(inside)
        noisy = uv[f, k] + rng.normal(0.0, sigma_px, (len(f), 2))
        obs[n] = dict(width=WIDTH, height=HEIGHT, t_ns=t_ns[f], corner_id=k.astype(np.int32), uv=noisy)
    truth = Truth(params=params, lensmodel=lens, mrcal_models=dict(zip(names, models)),
                  cam_from_cam0={n: _Rt_to_T(mrcal.Rt_from_rt(m.extrinsics_rt_fromref())) for n, m in zip(names, models)})
    for f in range(frames):
        truth.target_from_cam0[int(t_ns[f])] = np.linalg.inv(_Rt_to_T(Rt_ref_board[f]))
    return obs, BoardTarget(), truth


def write_truth_dataset(root, obs: dict, truth: Truth, target_yaml=True):
    """A dataset-shaped truth folder ROOT/mav0/<cam>/sensor.yaml (true intrinsics, T_BS =
    cam0_from_cam: the body frame is cam0), ROOT/det/<cam>/detections.csv of obs and
    ROOT/target.yaml (a checkerboard whose corner ids are BoardTarget's); returns
    (dataset, detections folder, target yaml) paths. Radtan truths only (a sensor.yaml has no
    rational model)."""
    from pathlib import Path

    from eurocalib import _core
    from eurocalib.io.formats import Camera, format_sensor_yaml_camera

    root = Path(root)
    for n, o in obs.items():
        p = truth.params[n]
        cam = Camera(name=n, model="pinhole-radtan", intrinsics=list(map(float, p[:4])), distortion=list(map(float, p[4:])),
                     resolution=[WIDTH, HEIGHT], T_BS=np.linalg.inv(truth.cam_from_cam0[n]))
        (root / "mav0" / n).mkdir(parents=True, exist_ok=True)
        (root / "mav0" / n / "sensor.yaml").write_text(format_sensor_yaml_camera(cam, rate_hz=4))
        (root / "det" / n).mkdir(parents=True, exist_ok=True)
        _core.write_detections_csv(str(root / "det" / n / "detections.csv"), np.asarray(o["t_ns"], np.int64),
                                   np.asarray(o["corner_id"], np.int32), np.asarray(o["uv"], float))
    (root / "target.yaml").write_text(f"target_type: 'checkerboard'\ntargetCols: {BOARD_W}\ntargetRows: {BOARD_H}\n"
                                      f"rowSpacingMeters: {SPACING_M}\ncolSpacingMeters: {SPACING_M}\n")
    return root, root / "det", root / "target.yaml"


def _Rt_to_T(Rt):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = Rt[:3], Rt[3]
    return T


def _stats(e) -> dict:
    e = np.asarray(e, float)
    e = e[np.isfinite(e)]
    return {"median": float(np.median(e)), "p95": float(np.percentile(e, 95)), "rms": float(np.sqrt(np.mean(e ** 2)))}


def _ratio(err: np.ndarray, std: np.ndarray) -> dict:
    """real / stated over the grid points where both are finite: of the medians, of the p95s, and
    sqrt(sum e^2 / sum std^2) (what the map states, E[e^2] = std^2 at each point)."""
    ok = np.isfinite(err) & np.isfinite(std) & (std > 0)
    e, s = err[ok], std[ok]
    return {"real": _stats(e), "stated": _stats(s), "ratio_median": float(np.median(e) / np.median(s)),
            "ratio_p95": float(np.percentile(e, 95) / np.percentile(s, 95)),
            "ratio_rms": float(np.sqrt(np.sum(e ** 2) / np.sum(s ** 2)))}


def true_rays(truth: Truth, name: str, q: np.ndarray) -> np.ndarray:
    """Rays (camera frame) of pixels q (N, 2) through the true lens (mrcal's unprojection)."""
    import mrcal

    return mrcal.unproject(np.ascontiguousarray(q, float), *truth.mrcal_models[name].intrinsics())


def honesty(result, truth: Truth, widening: dict | None = None) -> dict:
    """Per camera, the real error of the calibration `result` (cameras.calibrate of
    synthesize's corners) against the truth, next to each stated uncertainty map:

    intrinsics_only: |pi_est(ray_true(q))| - q| over the intrinsics-only map's grid, nothing
      fitted (what a user swapping in the estimated intrinsics sees), against the map;
    frames_tied: the point the true rig sees at q at the map's distance, carried into every used
      frame with the true board poses and back with the estimated ones (their mean), projected
      by the estimated camera: the exact counterpart of the frame-tied map;
    fitted: the projection difference from the truth over the imager with the implied rotation
      fitted (compare's fitted mode), against the frame-tied map at infinity.
    widening: camera name -> factor (uncertainty_widening) multiplying every stated map."""
    from eurocalib import _core

    names = result.names
    used = np.asarray(result.raw["frame_used"])
    est = [np.asarray(T) for T, u in zip(result.raw["cam0_from_target"], used) if u]
    true = [truth.target_from_cam0[int(t)] for t, u in zip(result.raw["frame_t_ns"], used) if u]
    est_from_true = np.mean([E @ T for E, T in zip(est, true)], axis=0)
    out = {}
    for i, n in enumerate(names):
        s = (widening or {}).get(n, 1.0)
        cam = result.camera_model(i)
        entry = {}
        u = result.projection_uncertainty_intrinsics_only(i)
        gu, gv = np.meshgrid(u["grid_u"], u["grid_v"])
        q = np.column_stack([gu.ravel(), gv.ravel()])
        rays = true_rays(truth, n, q)
        p, ok = cam.project(rays)
        err = np.where(ok, np.linalg.norm(p - q, axis=1), np.nan)
        entry["intrinsics_only"] = _ratio(err, s * np.asarray(u["std_px"]).ravel())

        u = result.projection_uncertainty(i)
        gu, gv = np.meshgrid(u["grid_u"], u["grid_v"])
        q = np.column_stack([gu.ravel(), gv.ravel()])
        rays = true_rays(truth, n, q)
        p_c = u["distance_m"] * rays / np.linalg.norm(rays, axis=1, keepdims=True)
        p_0 = np.linalg.inv(truth.cam_from_cam0[n]) @ np.column_stack([p_c, np.ones(len(p_c))]).T
        p_est = (np.asarray(result.cameras[i]["cam_from_cam0"]) @ est_from_true @ p_0)[:3].T
        pe, ok = cam.project(p_est)
        err = np.where(ok, np.linalg.norm(pe - q, axis=1), np.nan)
        entry["frames_tied"] = _ratio(err, s * np.asarray(u["std_px"]).ravel())

        if truth.lensmodel[n] == "LENSMODEL_OPENCV4":
            ui = result.projection_uncertainty_infinity(i)
            d = _core.projection_difference("pinhole-radtan", list(truth.params[n]), [cam.width, cam.height],
                                            "pinhole-radtan", list(cam.params), [cam.width, cam.height], True,
                                            len(ui["grid_u"]))
            entry["fitted"] = _ratio(np.asarray(d["diff_px"]).ravel(), s * np.asarray(ui["std_px"]).ravel())
        out[n] = entry
    return out
