"""calibrate-cameras on real data: EuRoC imu_april detections (stereo AprilGrid) and OpenCV's
checkerboard stereo samples; bad and degenerate input exits 1 with the reason."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT

from eurocalib.geometry import rotation_difference_deg


def _euroc(shared_data: Path) -> Path:
    d = shared_data / "euroc" / "imu_april"
    if not (d / "detections" / "cam0" / "detections.csv").is_file():
        pytest.skip(f"missing {d / 'detections'}")
    return d


def _shipped(shared_data: Path, cam: str):
    import yaml

    p = shared_data / "euroc" / "V1_01_easy_excerpt" / "mav0" / cam / "sensor.yaml"
    y = yaml.safe_load(p.read_text())
    return y["intrinsics"] + y["distortion_coefficients"], np.array(y["T_BS"]["data"]).reshape(4, 4)


@pytest.fixture(scope="module")
def euroc_run(shared_data, tmp_path_factory):
    from conftest import run_cli

    d = _euroc(shared_data)
    out = tmp_path_factory.mktemp("calib_euroc")
    proc = run_cli("calibrate-cameras", d, "--target", d / "april_6x6.yaml", "--detections", d / "detections",
                   "-o", out, "--cross-validate", check=0)
    return d, out, proc


def test_real_euroc_stereo_matches_shipped_calibration(euroc_run, shared_data):
    import jsonschema

    d, out, _ = euroc_run
    report = json.loads((out / "report.json").read_text())
    schema = json.loads((ROOT / "data_specs" / "schemas" / "calibrate_cameras_report.schema.json").read_text())
    jsonschema.validate(report, schema)
    # usable, with one finding per camera: the halves of the cross-validation differ at the image
    # corners by over 10x what the noise explains (radtan-4 does not fit this lens there)
    assert report["status"] == "warning", report["status_reason"]
    assert [w.split(":")[0] for w in report["status_reason"]] == ["cam0", "cam1"], report["status_reason"]
    assert all("model does not fit this lens" in w and "(p95;" in w for w in report["status_reason"])
    assert "warning: cam0: the calibrations of two disjoint halves" in euroc_run[2].stderr
    for cam in ("cam0", "cam1"):
        c = report["cameras"][cam]
        shipped, _ = _shipped(shared_data, cam)
        # A recording from a later day than the shipped calibration: agreement to about 0.5 %
        # in focal length and a few pixels in the principal point, not to the reported std.
        assert abs(c["intrinsics"][0] - shipped[0]) / shipped[0] < 0.01, (cam, c["intrinsics"], shipped)
        assert abs(c["intrinsics"][1] - shipped[1]) / shipped[1] < 0.01
        assert np.hypot(c["intrinsics"][2] - shipped[2], c["intrinsics"][3] - shipped[3]) < 10.0
        assert c["reprojection_rms_px"] < 1.0
        assert c["frames_used"] > 1300
        assert all(s > 0 for s in c["intrinsics_std"])
        # The halves' difference beyond the noise widens every stated uncertainty by one factor,
        # the noise-only figures kept beside them, a note saying so.
        w = c["cross_validation"]["widening"]
        r = max(w["rms_ratio"], w["p95_ratio"])
        assert w["widened"] and r > w["threshold_ratio"] and w["factor"] == pytest.approx(np.sqrt(2 * r * r - 1)), w
        np.testing.assert_allclose(c["intrinsics_std"], w["factor"] * np.asarray(c["intrinsics_std_noise_only"]),
                                   rtol=1e-12)
        np.testing.assert_allclose(np.sqrt(np.diag(c["intrinsics_covariance"])), c["intrinsics_std"], rtol=1e-9)
        for k, no in c["projection_uncertainty_noise_only_px"].items():
            assert c[k]["p95"] == pytest.approx(w["factor"] * no["p95"], rel=1e-12), k
        # swapping intrinsics is less certain than a comparison with the rotation fitted
        assert (c["projection_uncertainty_intrinsics_only_px"]["median"]
                > c["projection_uncertainty_at_infinity_px"]["median"])
        assert any(n.startswith(f"{cam}: the halves differ by") and "widened" in n for n in report["notes"])
        print(cam, "widening", w, {k: (no["p95"], c[k]["p95"]) for k, no in c["projection_uncertainty_noise_only_px"].items()})
    _, T0 = _shipped(shared_data, "cam0")
    _, T1 = _shipped(shared_data, "cam1")
    shipped_c1c0 = np.linalg.inv(T1) @ T0
    est = np.array(report["T_cam1_cam0"]["T"])
    angle = rotation_difference_deg(est[:3, :3], shipped_c1c0[:3, :3])
    assert angle < 0.2, angle
    assert abs(np.linalg.norm(est[:3, 3]) - np.linalg.norm(shipped_c1c0[:3, 3])) < 0.002
    # sensor.yaml outputs are consistent: T_BS of cam1 = T_BS cam0 * inv(T_cam1_cam0).
    from eurocalib import _core

    s0 = _core.read_sensor_yaml(str(out / "mav0" / "cam0" / "sensor.yaml"))
    s1 = _core.read_sensor_yaml(str(out / "mav0" / "cam1" / "sensor.yaml"))
    np.testing.assert_allclose(np.asarray(s1.T_BS), np.asarray(s0.T_BS) @ np.linalg.inv(est), atol=1e-9)
    in0 = _core.read_sensor_yaml(str(d / "mav0" / "cam0" / "sensor.yaml"))
    np.testing.assert_allclose(np.asarray(s0.T_BS), np.asarray(in0.T_BS), atol=1e-12)
    assert (out / "camchain.yaml").is_file() and (out / "cam0.cameramodel").is_file()
    assert (out / "plots" / "cam0_residuals.png").is_file() and (out / "report.html").is_file()


def test_real_euroc_report_shows_baseline_and_uncertainty_maps(euroc_run, tmp_path):
    """report.html of the real run, as Chromium shows it: T_cam1_cam0 with the baseline in mm and
    its std, the projection uncertainty table and one map per camera."""
    from report_browser import check_report

    _, out, _ = euroc_run
    report = json.loads((out / "report.json").read_text())
    for cam in ("cam0", "cam1"):
        pu = report["cameras"][cam]["projection_uncertainty_noise_only_px"]["projection_uncertainty_px"]
        # The target fills about 1 m of view; hundreds of frames pin the projection to hundredths
        # of a pixel in the middle (noise only), less well in the corners the board rarely reached.
        assert 0 < pu["median"] < pu["p95"] <= pu["max"] < 1.0, pu
        pu = report["cameras"][cam]["projection_uncertainty_px"]
        assert 0.3 < pu["distance_m"] < 5.0, pu
        assert (out / "plots" / f"{cam}_projection_uncertainty.png").is_file()
    e = report["T_cam1_cam0"]
    assert 0 < e["baseline_std_m"] < 1e-3 and 0 < e["rotation_angle_std_deg"] < 0.1, e
    page = check_report(out / "report.html", tmp_path, banner="Status: warning", min_images=4,
                        tables={"T_cam1_cam0": ["quantity", "value"], "T_cam1_cam0 matrix": ["t [m]"],
                                "Projection uncertainty": ["camera", "distance [m]", "median [px]", "p95 [px]", "max [px]"]},
                        texts=["cam0: 1-sigma projection uncertainty", "cam1: 1-sigma projection uncertainty"])
    rows = {r[0]: r[1] for r in page.tables["T_cam1_cam0"].rows}
    value, pm, std = rows["baseline [mm]"].split()
    assert pm == "\u00b1" and abs(float(value) - 1e3 * e["baseline_m"]) < 0.01 and float(std) > 0, rows
    assert "\u00b1" in rows["rotation angle [deg]"], rows


def _checkerboard_detections(shared_data: Path):
    import cv2

    d = shared_data / "opencv_left_right"
    if not d.is_dir():
        pytest.skip(f"missing {d}")
    obs = {}
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
    for side, cam in (("left", "cam0"), ("right", "cam1")):
        t, ids, uvs = [], [], []
        for k in [1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 12, 13, 14]:
            img = cv2.imread(str(d / f"{side}{k:02d}.jpg"), cv2.IMREAD_GRAYSCALE)
            ok, corners = cv2.findChessboardCorners(img, (9, 6))
            if not ok:
                continue
            corners = cv2.cornerSubPix(img, corners, (11, 11), (-1, -1), crit).reshape(-1, 2)
            t += [k * 1_000_000_000] * len(corners)
            ids += list(range(len(corners)))
            uvs.append(corners)
        h, w = img.shape
        obs[cam] = dict(width=w, height=h, t_ns=np.array(t, np.int64), corner_id=np.array(ids, np.int32),
                        uv=np.vstack(uvs).astype(float))
    return obs


def _checkerboard_target():
    from eurocalib import _core

    t = _core.TargetConfig()
    t.type = _core.TargetConfig.Type.checkerboard
    t.target_cols, t.target_rows = 9, 6
    t.row_spacing_m = t.col_spacing_m = 0.025
    return t


def test_opencv_stereo_samples_and_rms_not_above_opencv(shared_data):
    """The same corners (our inliers) and model (k1 k2 p1 p2) as cv2.calibrateCamera: our RMS is
    not higher, since it is the same least-squares problem."""
    import cv2

    from eurocalib import cameras as cc

    obs = _checkerboard_detections(shared_data)
    target = _checkerboard_target()
    # 13 views of one board: coverage and frame-count checks apply as for any calibration.
    r = cc.calibrate(obs, target, options=cc.make_options(min_coverage=0.2))
    assert r.usable, r.problems
    P = np.asarray(target.points(), np.float32)
    for _i, cam in enumerate(("cam0", "cam1")):
        # The stereo solve ties the cameras together, so compare with a solve of this camera alone.
        d = obs[cam]
        mono = cc.calibrate({cam: d}, target, options=cc.make_options(min_coverage=0.2))
        assert mono.usable, mono.problems
        _, _, inlier, _ = mono.residuals(0)
        assert inlier.mean() > 0.98, "at most a few corners of these sharp images are outliers"
        objp, imgp = [], []
        for t in np.unique(d["t_ns"]):
            sel = (d["t_ns"] == t) & inlier
            objp.append(P[d["corner_id"][sel]])
            imgp.append(d["uv"][sel].astype(np.float32))
        rms_cv, *_ = cv2.calibrateCamera(objp, imgp, (d["width"], d["height"]), None, None, flags=cv2.CALIB_FIX_K3)
        c = mono.cameras[0]
        # Same least-squares problem: ours may only be lower (or equal to rounding).
        assert c["reprojection_rms_px"] <= rms_cv + 1e-4, (cam, c["reprojection_rms_px"], rms_cv)
    # OpenCV's stereo sample rig: about 3.3 checkerboard squares apart, nearly parallel.
    T = np.asarray(r.cameras[1]["cam_from_cam0"])
    assert 0.05 < np.linalg.norm(T[:3, 3]) < 0.2


def test_progress_reports_every_stage_and_its_exception_stops_the_run(shared_data):
    """Through the binding, on every 40th frame of the real EuRoC cam0: each stage start (in the
    order of stage_seconds) and Ceres iteration reaches the progress callable; an exception it
    raises stops the calibration and propagates."""
    from eurocalib import cameras as cc

    root = _euroc(shared_data)
    target = cc.read_target(root / "april_6x6.yaml")
    full = cc.load_detections(root / "detections", ["cam0"], {"cam0": (752, 480)})["cam0"]
    keep = np.isin(full["t_ns"], np.unique(full["t_ns"])[::40])
    d = {k: (v[keep] if k in ("t_ns", "corner_id", "uv") else v) for k, v in full.items()}
    seen = []
    r = cc.calibrate({"cam0": d}, target, progress=seen.append)
    assert r.usable, r.problems
    starts = [p["stage"] for p in seen if p["iteration"] < 0]
    assert starts == [name for name, _ in r.raw["stage_seconds"]]
    assert all(p["num_stages"] == len(starts) for p in seen)
    solves = [p for p in seen if p["iteration"] >= 0]
    assert len(solves) > 10 and all(p["cost"] >= 0 and p["max_iterations"] > 0 for p in solves)

    def fail(p):
        if p["iteration"] >= 1:
            raise ArithmeticError("stop here")

    with pytest.raises(ArithmeticError, match="stop here"):
        cc.calibrate({"cam0": d}, target, progress=fail)


def test_too_few_frames_exits_1_with_reason(shared_data, tmp_path, cli):
    from eurocalib import _core

    d = _euroc(shared_data)
    det = tmp_path / "det"
    for cam in ("cam0", "cam1"):
        src = _core.read_detections_csv(str(d / "detections" / cam / "detections.csv"))
        first = np.unique(src["t_ns"])[:2]
        sel = np.isin(src["t_ns"], first)
        (det / cam).mkdir(parents=True)
        _core.write_detections_csv(str(det / cam / "detections.csv"), src["t_ns"][sel], src["corner_id"][sel],
                                   src["uv"][sel])
    out = tmp_path / "out"
    proc = cli("calibrate-cameras", d, "--target", d / "april_6x6.yaml", "--detections", det, "-o", out, check=1)
    assert "frames" in proc.stderr
    assert not (out / "camchain.yaml").exists()


def test_missing_detections_exits_1_naming_the_file(shared_data, tmp_path, cli):
    d = _euroc(shared_data)
    (tmp_path / "det" / "cam0").mkdir(parents=True)
    proc = cli("calibrate-cameras", d, "--target", d / "april_6x6.yaml", "--detections", tmp_path / "det",
               "-o", tmp_path / "out", "--cameras", "cam0", check=1)
    assert "detections.csv" in proc.stderr


def _target_lattice(points: np.ndarray):
    """The regular grid mrcal 2.2 needs (one spacing, point (i, j) at (i, j) * spacing): the
    largest spacing s of which every target x and y is an integer multiple. A checkerboard is its
    own lattice; a Kalibr AprilGrid's corners (tag edge a, gap g = spacing * a, EuRoC 0.088 and
    0.0264 m) fall on the lattice s = gcd(a, g) (0.0088 m), whose other points get weight -1.
    Returns (s, col, row, width, height) with col/row the lattice indices of every target point."""
    xy = np.asarray(points, float)[:, :2]
    steps = np.diff(np.unique(np.round(xy, 9)))
    for k in range(1, 100):  # s = smallest step / k, the first that divides every coordinate
        s = steps.min() / k
        if np.allclose(xy / s, np.round(xy / s), atol=1e-6):
            break
    else:
        raise AssertionError("target points on no regular lattice (mrcal needs one)")
    ij = np.round(xy / s).astype(int)
    return s, ij[:, 0], ij[:, 1], int(ij[:, 0].max()) + 1, int(ij[:, 1].max()) + 1


def _mrcal_projection_difference(d: dict, target, inlier: np.ndarray, ours) -> float:
    """Independent cross-check: mrcal 2.2 (Debian's python3-mrcal), seeded by OpenCV's
    calibrateCamera (not by us), solving LENSMODEL_OPENCV4 (= our k1 k2 p1 p2) on the corners of
    d where inlier; returns the largest projection difference to our camera `ours` over them, px
    (intrinsics only, no fitted rotation)."""
    import cv2
    import mrcal

    from eurocalib import _core
    from eurocalib import cameras as cc

    P = np.asarray(target.points(), float)
    spacing, col, row, W, H = _target_lattice(P)
    frames = np.unique(d["t_ns"][inlier])
    ob = np.zeros((len(frames), H, W, 3))
    ob[..., 2] = -1.0  # mrcal: weight < 0 = not observed
    objp, imgp = [], []
    for i, t in enumerate(frames):
        s = (d["t_ns"] == t) & inlier
        ids = d["corner_id"][s]
        ob[i, row[ids], col[ids], :2] = d["uv"][s]
        ob[i, row[ids], col[ids], 2] = 1.0
        objp.append(P[ids].astype(np.float32))
        imgp.append(d["uv"][s].astype(np.float32))
    # OpenCV's default stop (30 iterations or a step of DBL_EPSILON) runs all 30 on the AprilGrid
    # (17 s); a relative step of 1e-6 stops it at the same solution (RMS equal to 1e-11 px) in 5 s.
    _, K, dist, rvecs, tvecs = cv2.calibrateCamera(objp, imgp, (d["width"], d["height"]), None, None,
                                                  flags=cv2.CALIB_FIX_K3,
                                                  criteria=(cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 30, 1e-6))
    intr = np.array([[K[0, 0], K[1, 1], K[0, 2], K[1, 2], *dist.ravel()[:4]]])
    # rvec, tvec map target points into the camera: mrcal's rt_cam_board = frames_rt_toref with
    # the camera as reference; the lattice shares the target's origin and axes.
    frames_rt = np.array([np.r_[rv.ravel(), tv.ravel()] for rv, tv in zip(rvecs, tvecs)])
    mrcal.optimize(intrinsics=intr, extrinsics_rt_fromref=np.zeros((0, 6)), frames_rt_toref=frames_rt,
                   points=None, observations_board=ob, observations_point=None,
                   indices_frame_camintrinsics_camextrinsics=np.array([[i, 0, -1] for i in range(len(frames))], np.int32),
                   indices_point_camintrinsics_camextrinsics=None, lensmodel="LENSMODEL_OPENCV4",
                   imagersizes=np.array([[d["width"], d["height"]]], np.int32), calibration_object_spacing=spacing,
                   do_optimize_intrinsics_core=True, do_optimize_intrinsics_distortions=True,
                   do_optimize_extrinsics=False, do_optimize_frames=True, do_optimize_calobject_warp=False,
                   do_apply_outlier_rejection=False, do_apply_regularization=False, verbose=False)
    theirs = _core.CameraModel("pinhole-radtan", d["width"], d["height"], intr[0].tolist())
    return cc.max_projection_difference(theirs, ours, d["uv"][inlier])


MRCAL_MAX_PROJECTION_DIFF_PX = 0.1
# evenly spread frames of the ~1400 (mrcal's lattice has 40x the points). The two solutions of the
# same corners differ by at most 1e-4 px at 60 as at 120 frames (two subsets each), a thousandth of
# the bound; mrcal's time grows faster than the frames (8 CPU-s at 120, 2 at 60).
MRCAL_EUROC_FRAMES = 60


def test_mrcal_agrees_on_checkerboard_corners(shared_data):
    """OpenCV's samples, left camera, our inlier corners."""
    pytest.importorskip("mrcal")
    from eurocalib import cameras as cc

    d = _checkerboard_detections(shared_data)["cam0"]
    r = cc.calibrate({"cam0": d}, _checkerboard_target(), options=cc.make_options(min_coverage=0.2))
    assert r.usable, r.problems
    _, _, inlier, _ = r.residuals(0)
    diff = _mrcal_projection_difference(d, _checkerboard_target(), inlier, r.camera_model(0))
    print("checkerboard: mrcal vs eurocalib max projection difference px", diff)
    assert diff < MRCAL_MAX_PROJECTION_DIFF_PX, diff


def test_mrcal_agrees_on_aprilgrid_corners(shared_data):
    """Real EuRoC imu_april cam0, a subsample of its frames, our inlier corners; the AprilGrid fed
    to mrcal as its 0.0088 m lattice."""
    pytest.importorskip("mrcal")
    from eurocalib import cameras as cc

    root = _euroc(shared_data)
    target = cc.read_target(root / "april_6x6.yaml")
    full = cc.load_detections(root / "detections", ["cam0"], {"cam0": (752, 480)})["cam0"]
    frames = np.unique(full["t_ns"])
    keep = np.isin(full["t_ns"], frames[np.linspace(0, len(frames) - 1, MRCAL_EUROC_FRAMES).astype(int)])
    d = {k: (v[keep] if k in ("t_ns", "corner_id", "uv") else v) for k, v in full.items()}
    r = cc.calibrate({"cam0": d}, target)
    assert r.usable, r.problems
    _, _, inlier, _ = r.residuals(0)
    diff = _mrcal_projection_difference(d, target, inlier, r.camera_model(0))
    print("AprilGrid: mrcal vs eurocalib max projection difference px", diff)
    assert diff < MRCAL_MAX_PROJECTION_DIFF_PX, diff


def test_cross_validation_halves_are_disjoint_alternating_time_blocks():
    from eurocalib import cameras as cc

    t = np.arange(0, 10_000_000_000, 50_000_000, dtype=np.int64) + 7  # 10 s at 20 Hz
    obs = {c: dict(width=752, height=480, t_ns=np.repeat(t, 3), corner_id=np.tile([0, 1, 2], len(t)),
                   uv=np.zeros((3 * len(t), 2))) for c in ("cam0", "cam1")}
    a, b = cc.split_frames(obs, 2.0)
    for c in obs:
        ta, tb = np.unique(a[c]["t_ns"]), np.unique(b[c]["t_ns"])
        assert not set(ta) & set(tb) and len(ta) + len(tb) == len(t)
        assert (len(ta), len(tb)) == (120, 80)  # blocks 0, 2, 4 and 1, 3 of 40 frames each
        assert ((ta - 7) // 2_000_000_000 % 2 == 0).all() and ((tb - 7) // 2_000_000_000 % 2 == 1).all()
        assert len(a[c]["corner_id"]) == len(a[c]["uv"]) == len(a[c]["t_ns"])


def test_bad_cross_validation_block_exits_2_naming_the_option(shared_data, tmp_path, cli):
    d = _euroc(shared_data)
    proc = cli("calibrate-cameras", d, "--target", d / "april_6x6.yaml", "--detections", d / "detections",
               "-o", tmp_path / "out", "--cross-validate", "--cross-validate-block", "0", check=2)
    assert "--cross-validate-block 0" in proc.stderr and "expected a positive" in proc.stderr
    assert not (tmp_path / "out").exists()


def test_cross_validation_beyond_the_noise_is_a_model_error_warning():
    """The rule on its inputs: halves differing by about the noise say nothing; three times more
    names the camera, the factor and the model."""
    from eurocalib.cameras import model_error_warnings

    def cam(diff, expected):  # (median, p95) each
        return {"cross_validation": {"projection_diff_px": {"median": diff[0], "p95": diff[1], "max": 0},
                                     "expected_px": {"median": expected[0], "p95": expected[1], "max": 0}}}

    assert model_error_warnings({"cam0": cam((0.05, 0.1), (0.04, 0.08))}, "radtan") == []
    assert model_error_warnings({"cam0": cam((0.1188, 0.2376), (0.04, 0.08))}, "radtan") == []  # 2.97x
    # real EuRoC cam0's figures: 2.6x at the median, 16x at the p95 (radtan-4 at the corners)
    found = model_error_warnings({"cam0": cam((0.05, 0.1), (0.04, 0.08)), "cam1": cam((0.238, 2.336), (0.092, 0.146))},
                                 "radtan")
    assert len(found) == 1 and found[0].startswith("cam1: "), found
    assert "2.336 px (p95; median 0.238 px), 16x what the noise explains (0.146 px)" in found[0], found
    assert "radtan model does not fit" in found[0]
    assert model_error_warnings({"cam0": {"cross_validation": {"projection_diff_px": None, "expected_px": None}},
                                 "cam1": {}}, "radtan") == []
