"""`eurocalib compare` against known answers: the shipped V1_01 calibration vs copies altered by
known amounts, vs itself, and vs its Kalibr and mrcal versions. Projection differences are checked
against an independent computation with OpenCV (cv2.undistortPointsIter + cv2.projectPoints, and a
scipy rotation fit)."""

from __future__ import annotations

import json
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from eurocalib.io.formats import (
    camera_from_sensor_yaml,
    format_sensor_yaml_camera,
    write_kalibr_camchain,
    write_mrcal_cameramodel,
)

REL = 0.01  # the bar: known amounts reported within 1 %
ZERO_PX = 1e-8
ZERO_DEG = 1e-9
ZERO_MM = 1e-9


@pytest.fixture(scope="module")
def shipped(shared_data):
    return shared_data / "euroc" / "V1_01_easy_excerpt"


def _copy(shipped: Path, dst: Path) -> Path:
    shutil.copytree(shipped, dst)
    return dst


def _alter_camera(ds: Path, name: str, **changes):
    """Rewrite mav0/<name>/sensor.yaml with changed fields (intrinsics index/values, T_BS, ...)."""
    p = ds / "mav0" / name / "sensor.yaml"
    cam = camera_from_sensor_yaml(p)
    for k, v in changes.items():
        setattr(cam, k, v)
    p.write_text(format_sensor_yaml_camera(cam, rate_hz=20))
    return cam


def _run(cli, cand, ref, out, *extra, check=0, plots=False):
    """compare through the CLI; the report.json, checked against its schema. Without `plots` the
    heatmaps are skipped (--no-plots): most of a run's time, and the verdicts do not read them."""
    import jsonschema

    from eurocalib.util import SPECS_DIR

    cli("compare", cand, ref, "-o", out, *extra, *([] if plots else ["--no-plots"]), check=check)
    r = json.loads((Path(out) / "report.json").read_text())
    jsonschema.validate(r, json.loads((SPECS_DIR / "schemas" / "compare_report.schema.json").read_text()))
    return r


def _set_sensor(ds: Path, name: str, T_BS=None, comment=None, extra=None, time_offset_s=None):
    """Rewrite mav0/<name>/sensor.yaml with the io layer, changing only the fields given."""
    from eurocalib import _core

    p = ds / "mav0" / name / "sensor.yaml"
    s = _core.read_sensor_yaml(str(p))
    if T_BS is not None:
        s.T_BS = np.asarray(T_BS, float)
    if comment is not None:
        s.comment = comment
    if extra is not None:
        s.extra = extra
    if time_offset_s is not None:
        s.time_offset_s = time_offset_s
    _core.write_sensor_yaml(str(p), s)
    return np.asarray(s.T_BS, float)


def _rotated(T, deg, axis=(1, 2, 3)):
    """T with its rotation turned by deg about axis in the body frame: R <- Rot R."""
    out = np.array(T, float)
    out[:3, :3] = _rot(axis, deg) @ out[:3, :3]
    return out


def _rot(axis, deg):
    import cv2

    a = np.asarray(axis, float)
    return cv2.Rodrigues(a / np.linalg.norm(a) * math.radians(deg))[0]


# -- the independent computation ---------------------------------------------------------------


def _grid(w, h, n=60):
    nv = int(round(h / w * n))  # mrcal.sample_imager
    u, v = np.meshgrid(np.linspace(0, w - 1, n), np.linspace(0, h - 1, nv))
    return np.column_stack([u.ravel(), v.ravel()])


def _cv_rays(cam, q):
    import cv2

    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-15)
    xy = cv2.undistortPointsIter(q.reshape(-1, 1, 2), cam.camera_matrix(), np.array(cam.distortion), None, None,
                                 crit).reshape(-1, 2)
    return np.column_stack([xy, np.ones(len(xy))])


def _cv_diff(ref, cand, rvec=np.zeros(3)):
    import cv2

    q = _grid(*ref.resolution)
    rays = _cv_rays(ref, q)
    uv, _ = cv2.projectPoints(rays, rvec, np.zeros(3), cand.camera_matrix(), np.array(cand.distortion))
    return np.linalg.norm(uv.reshape(-1, 2) - q, axis=1)


def _cv_fitted_diff(ref, cand):
    import cv2
    from scipy.optimize import least_squares

    q = _grid(*ref.resolution)
    rays = _cv_rays(ref, q)

    def res(r):
        uv, _ = cv2.projectPoints(rays, r, np.zeros(3), cand.camera_matrix(), np.array(cand.distortion))
        return (uv.reshape(-1, 2) - q).ravel()

    sol = least_squares(res, np.zeros(3), xtol=1e-15, ftol=1e-15, gtol=1e-15)
    return _cv_diff(ref, cand, sol.x), math.degrees(np.linalg.norm(sol.x))


def _stats(d):
    return {"median": np.median(d), "p95": np.percentile(d, 95), "max": d.max()}


def _assert_stats(got: dict, want: dict, what: str):
    for k, v in want.items():
        assert got[k] == pytest.approx(v, rel=REL, abs=1e-9), f"{what} {k}: {got[k]} vs independent {v}"


# -- tests -------------------------------------------------------------------------------------


def test_identical_inputs_report_zeros(cli, shipped, tmp_path):
    r = _run(cli, shipped, shipped, tmp_path / "out", plots=True)
    assert r["verdict"]["status"] == "agree" and r["verdict"]["reasons"] == []
    assert r["candidate"]["placeholder_T_BS"] == {}, "imu0's and the ground truth's identity T_BS are the body frame"
    assert set(r["cameras"]) == {"cam0", "cam1"}
    assert set(r["sensors"]) == {"cam0", "cam1", "imu0", "state_groundtruth_estimate0"}
    for c in r["cameras"].values():
        for mode in ("intrinsics_only", "fitted"):
            assert c["projection_diff_px"][mode]["max"] < ZERO_PX
            assert c["projection_diff_px"][mode]["num_valid"] == c["projection_diff_px"][mode]["num_points"] == 60 * 38
        assert all(p["difference"] == 0.0 for p in c["parameters"])
    for s in r["sensors"].values():
        assert s["rotation_deg"] < ZERO_DEG and s["translation_mm"]["total"] < ZERO_MM
    assert r["camera_pairs"][0]["baseline_mm"]["difference"] == pytest.approx(0, abs=ZERO_MM)
    html = (tmp_path / "out" / "report.html").read_text()
    assert "data:image/png;base64," in html and "cam0" in html
    # --no-plots: the same verdict and numbers, no heatmap
    r2 = _run(cli, shipped, shipped, tmp_path / "out_np")
    assert not list((tmp_path / "out_np").glob("*.png")) and "data:image/png;base64," not in (
        tmp_path / "out_np" / "report.html").read_text()
    assert r2["verdict"] == r["verdict"] and r2["cameras"]["cam0"]["projection_diff_px"] == r["cameras"]["cam0"]["projection_diff_px"]


@pytest.mark.parametrize("index,delta,label", [(0, 1.5, "fu"), (2, 0.7, "cu"), (4, 0.005, "k1"), (7, 2e-4, "p2")])
def test_intrinsic_change_matches_opencv(shipped, tmp_path, index, delta, label):
    """In-process (the CLI path is covered by the other tests): known change -> OpenCV's numbers."""
    from eurocalib.compare import compare_calibrations, load_calibration

    ds = _copy(shipped, tmp_path / "cand")
    ref = camera_from_sensor_yaml(shipped / "mav0" / "cam0" / "sensor.yaml")
    params = list(ref.intrinsics + ref.distortion)
    params[index] += delta
    cand = _alter_camera(ds, "cam0", intrinsics=params[:4], distortion=params[4:])
    r = compare_calibrations(load_calibration(ds), load_calibration(shipped)).report
    c = r["cameras"]["cam0"]
    row = next(p for p in c["parameters"] if p["name"] == label)
    assert row["difference"] == pytest.approx(delta, rel=1e-9)
    pd = c["projection_diff_px"]
    _assert_stats(pd["intrinsics_only"], _stats(_cv_diff(ref, cand)), f"{label} intrinsics-only")
    fitted, rot_deg = _cv_fitted_diff(ref, cand)
    _assert_stats(pd["fitted"], _stats(fitted), f"{label} fitted")
    assert pd["fitted"]["rotation_deg"] == pytest.approx(rot_deg, rel=REL, abs=1e-6)
    assert pd["fitted"]["rms"] <= pd["intrinsics_only"]["rms"] + 1e-12, "the fit minimises the squared differences"
    if label == "cu":  # the same ray lands 0.7 px to the right everywhere
        for k in ("median", "p95", "max"):
            assert pd["intrinsics_only"][k] == pytest.approx(0.7, rel=1e-6)
        assert pd["fitted"]["median"] < 0.5 * 0.7, "the fit absorbs most of a principal-point shift"
    # cam1 untouched
    assert r["cameras"]["cam1"]["projection_diff_px"]["intrinsics_only"]["max"] < ZERO_PX


def test_intrinsics_only_difference_matches_mrcal(shipped):
    """mrcal.projection_diff without the fit (focus_radius=0) on the same grid gives the same map."""
    import copy

    import mrcal

    from eurocalib.compare import projection_difference

    ref = camera_from_sensor_yaml(shipped / "mav0" / "cam0" / "sensor.yaml")
    cand = copy.deepcopy(ref)
    cand.distortion[0] += 0.005
    cand.intrinsics[1] -= 0.8

    def model(c):
        return mrcal.cameramodel(intrinsics=("LENSMODEL_OPENCV4", c.params), imagersize=c.resolution,
                                 extrinsics_rt_fromref=np.zeros(6))

    want = mrcal.projection_diff((model(ref), model(cand)), gridn_width=60, focus_radius=0, use_uncertainties=False)[0]
    got = projection_difference(ref, cand, fit_rotation=False)["diff_px"]
    assert got.shape == want.shape == (38, 60)
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-8)


def test_extrinsics_and_time_offset_changes(cli, shipped, tmp_path):
    ds = _copy(shipped, tmp_path / "cand")
    c0 = camera_from_sensor_yaml(shipped / "mav0" / "cam0" / "sensor.yaml")
    c1 = camera_from_sensor_yaml(shipped / "mav0" / "cam1" / "sensor.yaml")
    T0 = c0.T_BS.copy()
    T0[:3, :3] = _rot([1, 2, 3], 0.3) @ T0[:3, :3]  # 0.3 deg in the body frame
    T1 = c1.T_BS.copy()
    dt_mm = np.array([3.0, -2.0, 1.0])
    T1[:3, 3] += dt_mm / 1000
    _alter_camera(ds, "cam0", T_BS=T0, time_offset_s=0.0025)
    _alter_camera(ds, "cam1", T_BS=T1)
    r = _run(cli, ds, shipped, tmp_path / "out")
    s0, s1 = r["sensors"]["cam0"], r["sensors"]["cam1"]
    assert s0["rotation_deg"] == pytest.approx(0.3, rel=REL)
    axis = np.array(s0["rotation_vector_deg"])
    np.testing.assert_allclose(axis, np.array([1, 2, 3]) / np.linalg.norm([1, 2, 3]) * 0.3, rtol=REL)
    assert s0["translation_mm"]["total"] < 1e-9
    assert s0["time_offset_ms"]["difference"] == pytest.approx(2.5, rel=REL)
    assert s0["time_offset_ms"]["reference"] is None and s0["time_offset_ms"]["candidate"] == pytest.approx(2.5)
    assert s1["rotation_deg"] < ZERO_DEG
    assert s1["translation_mm"]["total"] == pytest.approx(math.sqrt(14), rel=REL)
    for k, v in zip("xyz", dt_mm):
        assert s1["translation_mm"][k] == pytest.approx(v, rel=REL)
    pair = r["camera_pairs"][0]
    assert pair["pair"] == ["cam0", "cam1"]
    assert pair["relative_rotation_deg"] == pytest.approx(0.3, rel=REL)
    # baseline, independently: |t of inv(T0) T1| in both
    base_c = np.linalg.norm((np.linalg.inv(T0) @ T1)[:3, 3]) * 1000
    base_r = np.linalg.norm((np.linalg.inv(c0.T_BS) @ c1.T_BS)[:3, 3]) * 1000
    assert pair["baseline_mm"]["difference"] == pytest.approx(base_c - base_r, rel=REL)
    # the intrinsics did not change
    assert r["cameras"]["cam0"]["projection_diff_px"]["fitted"]["max"] < ZERO_PX


def test_kalibr_and_mrcal_versions_report_zeros(cli, shipped, tmp_path):
    cams = [camera_from_sensor_yaml(shipped / "mav0" / n / "sensor.yaml") for n in ("cam0", "cam1")]
    write_kalibr_camchain(tmp_path / "k" / "camchain-imucam.yaml", cams)
    (tmp_path / "m").mkdir()
    for c in cams:
        write_mrcal_cameramodel(tmp_path / "m" / f"{c.name}.cameramodel", c)
    for cand, kind in ((tmp_path / "k" / "camchain-imucam.yaml", "kalibr"), (tmp_path / "k", "kalibr"),
                       (tmp_path / "m", "mrcal")):
        r = _run(cli, cand, shipped, tmp_path / f"out-{kind}-{Path(cand).name}")
        assert r["candidate"]["kind"] == kind
        assert r["unmatched"]["reference_only"] == ["imu0", "state_groundtruth_estimate0"]
        for n in ("cam0", "cam1"):
            c = r["cameras"][n]
            assert all(p["difference"] == 0.0 for p in c["parameters"]), (kind, n)
            assert c["projection_diff_px"]["intrinsics_only"]["max"] < ZERO_PX
            assert r["sensors"][n]["rotation_deg"] < 1e-7  # mrcal stores a Rodrigues vector
            assert r["sensors"][n]["translation_mm"]["total"] < 1e-9
        assert abs(r["camera_pairs"][0]["baseline_mm"]["difference"]) < 1e-9


def test_kalibr_camchain_without_imu_compares_pairs_only(cli, shipped, tmp_path):
    cams = [camera_from_sensor_yaml(shipped / "mav0" / n / "sensor.yaml") for n in ("cam0", "cam1")]
    write_kalibr_camchain(tmp_path / "camchain.yaml", cams)
    r = _run(cli, tmp_path / "camchain.yaml", shipped, tmp_path / "out")
    assert "rotation_deg" not in r["sensors"]["cam1"] and "cam0" in r["sensors"]["cam1"]["extrinsics_note"]
    # no pair either: the per-sensor T_BS are in different frames, but the relative pose is not
    # (compare uses each side's own T_BS for the pair)
    assert r["camera_pairs"][0]["relative_rotation_deg"] < 1e-9


def test_parameter_differences_in_candidate_sigmas(cli, shipped, tmp_path):
    ds = _copy(shipped, tmp_path / "cand")
    ref = camera_from_sensor_yaml(shipped / "mav0" / "cam0" / "sensor.yaml")
    _alter_camera(ds, "cam0", intrinsics=[ref.intrinsics[0] + 1.0] + ref.intrinsics[1:])
    std = [0.5, 0.5, 0.4, 0.4, 1e-3, 1e-3, 1e-4, 1e-4]
    (ds / "report.json").write_text(json.dumps({"cameras": {"cam0": {"intrinsics_std": std}}}))
    r = _run(cli, ds, shipped, tmp_path / "out")
    rows = {p["name"]: p for p in r["cameras"]["cam0"]["parameters"]}
    assert rows["fu"]["difference_sigma"] == pytest.approx(2.0, rel=1e-9)
    assert rows["fv"]["difference_sigma"] == 0.0 and rows["fu"]["candidate_std"] == 0.5
    assert "difference_sigma" not in r["cameras"]["cam1"]["parameters"][0]


def _report_with_covariance(ds: Path, cam: str, cov: np.ndarray, intrinsics) -> None:
    """A calibrate-cameras report.json stating cov as cam's intrinsics covariance."""
    (ds / "report.json").write_text(json.dumps({"command": "calibrate-cameras", "cameras": {cam: {
        "intrinsics": list(intrinsics), "intrinsics_std": np.sqrt(np.diag(cov)).tolist(),
        "intrinsics_covariance": cov.tolist()}}}))


def test_intrinsics_are_tested_jointly_with_their_covariance(cli, shipped, tmp_path):
    """fu + 0.5 px and fv - 0.5 px, each 2 sigma on its own, against a covariance in which fu and
    fv move together (correlation 0.99): jointly 28 sigma. A per-parameter 3-sigma test passes it;
    the joint test does not, and the difference (a few tenths of a px at the edges, within the
    default projection tolerances) is above the practical 0.1 px."""
    ds = _copy(shipped, tmp_path / "cand")
    ref = camera_from_sensor_yaml(shipped / "mav0" / "cam0" / "sensor.yaml")
    cand = _alter_camera(ds, "cam0", intrinsics=[ref.intrinsics[0] + 0.5, ref.intrinsics[1] - 0.5] + ref.intrinsics[2:])
    cov = np.diag(np.square([0.25, 0.25, 0.4, 0.4, 1e-3, 1e-3, 1e-4, 1e-4]))
    cov[0, 1] = cov[1, 0] = 0.99 * 0.25 ** 2
    _report_with_covariance(ds, "cam0", cov, list(cand.intrinsics) + list(cand.distortion))
    r = _run(cli, ds, shipped, tmp_path / "out")
    j = r["cameras"]["cam0"]["parameters_joint"]
    # d = (0.5, -0.5) lies along the eigenvector of eigenvalue 0.25^2 (1 - 0.99): chi2 = 0.5 / 6.25e-4
    assert j["chi2"] == pytest.approx(800.0, rel=1e-6) and j["dof"] == 8 and j["covariance"]["candidate"] == "full"
    assert j["distinguishable"] and j["sigma_equivalent"] > 20
    rows = {p["name"]: p for p in r["cameras"]["cam0"]["parameters"]}
    assert abs(rows["fu"]["difference_sigma"]) < 3 and abs(rows["fv"]["difference_sigma"]) < 3
    v = r["verdict"]
    assert v["status"] == "differ"
    assert len(v["reasons"]) == 1 and v["reasons"][0].startswith("cam0 intrinsics (8 parameters jointly"), v["reasons"]
    assert not r["cameras"]["cam0"]["practical_agreement"]["agree"]


def test_distinguishable_but_below_the_practical_tolerance_agrees(cli, shipped, tmp_path):
    """fu + 0.02 px stated to 0.001 px: 20 sigma, but the projections differ by under 0.02 px
    (p95): the camera agrees with the significance kept beside it; --agree-below 0.001 makes it
    differ."""
    ds = _copy(shipped, tmp_path / "cand")
    ref = camera_from_sensor_yaml(shipped / "mav0" / "cam0" / "sensor.yaml")
    cand = _alter_camera(ds, "cam0", intrinsics=[ref.intrinsics[0] + 0.02] + ref.intrinsics[1:])
    cov = np.diag(np.square([1e-3, 1e-3, 1e-3, 1e-3, 1e-5, 1e-5, 1e-6, 1e-6]))
    _report_with_covariance(ds, "cam0", cov, list(cand.intrinsics) + list(cand.distortion))
    r = _run(cli, ds, shipped, tmp_path / "out")
    assert r["cameras"]["cam0"]["parameters_joint"]["mahalanobis"] == pytest.approx(20.0, rel=1e-6)
    agree = r["cameras"]["cam0"]["practical_agreement"]
    assert agree["agree"] and agree["limit_px"] == 0.1 and agree["projection_diff_p95_px"] < 0.02
    assert r["verdict"]["status"] == "agree", r["verdict"]["reasons"]
    joint = [c for c in r["verdict"]["checks"] if c["key"] == "intrinsics_joint"]
    assert len(joint) == 1 and joint[0]["passed"] and joint[0]["significant"]
    assert joint[0]["below_practical_tolerance"]["limit_px"] == 0.1
    r = _run(cli, ds, shipped, tmp_path / "out2", "--agree-below", "0.001")
    assert r["verdict"]["status"] == "differ" and r["practical_tolerance"] == {"projection_agree_px": 0.001}
    assert r["verdict"]["reasons"][0].startswith("cam0 intrinsics (8 parameters jointly"), r["verdict"]["reasons"]
    proc = cli("compare", ds, shipped, "-o", tmp_path / "out3", "--agree-below", "-1", check=2)
    assert "--agree-below -1" in proc.stderr, proc.stderr
    # The grid's range is ProjectionDiffOptions::Check()'s, named as the option.
    proc = cli("compare", ds, shipped, "-o", tmp_path / "out4", "--grid-width", "1", check=2)
    assert "--grid-width 1: must be in [2, 2000]" in proc.stderr, proc.stderr


def test_tolerances_set_exit_status(cli, shipped, tmp_path):
    ds = _copy(shipped, tmp_path / "cand")
    c0 = camera_from_sensor_yaml(shipped / "mav0" / "cam0" / "sensor.yaml")
    T0 = c0.T_BS.copy()
    T0[:3, :3] = _rot([0, 0, 1], 0.2) @ T0[:3, :3]
    _alter_camera(ds, "cam0", T_BS=T0)
    loose = tmp_path / "loose.yaml"
    loose.write_text("projection_diff_px: 0.1\nrotation_deg: 0.5\ntranslation_mm: 2\ntime_offset_ms: 1\n")
    r = _run(cli, ds, shipped, tmp_path / "o1", "--tolerances", loose, check=0)
    assert r["status"] == "ok" and r["tolerance_checks"] and not any(c["exceeded"] for c in r["tolerance_checks"])
    tight = tmp_path / "tight.yaml"
    tight.write_text("rotation_deg: 0.1\nprojection_diff_px:\n  fitted: {max: 0.01}\n")
    r = _run(cli, ds, shipped, tmp_path / "o2", "--tolerances", tight, check=1)
    assert r["status"] == "exceeded"
    bad = [c["quantity"] for c in r["tolerance_checks"] if c["exceeded"]]
    assert bad == ["cam0 rotation_deg"], bad
    assert "EXCEEDED cam0 rotation_deg" in cli("compare", ds, shipped, "-o", tmp_path / "o3", "--tolerances", tight).stdout


def test_bad_inputs_exit_1_with_a_message(cli, shipped, tmp_path):
    p = cli("compare", tmp_path / "nope", shipped, "-o", tmp_path / "o", check=1)
    assert "no such file or folder" in p.stderr
    bad_tol = tmp_path / "t.yaml"
    bad_tol.write_text("rotation_deg: 0.1\nfocal: 3\n")
    p = cli("compare", shipped, shipped, "-o", tmp_path / "o", "--tolerances", bad_tol, check=1)
    assert "t.yaml:2: unknown tolerance 'focal'" in p.stderr
    p = cli("compare", shipped, shipped, "-o", shipped / "out", check=1)
    assert "inside the input" in p.stderr
    empty = tmp_path / "empty"
    empty.mkdir()
    p = cli("compare", empty, shipped, "-o", tmp_path / "o", check=1)
    assert "no mav0" in p.stderr
    broken = _copy(shipped, tmp_path / "broken")
    (broken / "mav0" / "cam0" / "sensor.yaml").write_text("sensor_type: camera\nT_BS:\n  data: [1, 2\n")
    p = cli("compare", broken, shipped, "-o", tmp_path / "o", check=1)
    assert "sensor.yaml" in p.stderr and "Traceback" not in p.stderr


def test_report_satisfies_the_schema(cli, shipped, tmp_path):
    import jsonschema

    from eurocalib.util import SPECS_DIR

    schema = json.loads((SPECS_DIR / "schemas" / "compare_report.schema.json").read_text())
    ds = _copy(shipped, tmp_path / "cand")
    ref = camera_from_sensor_yaml(shipped / "mav0" / "cam0" / "sensor.yaml")
    _alter_camera(ds, "cam0", intrinsics=[ref.intrinsics[0] + 1.0] + ref.intrinsics[1:], time_offset_s=1e-3)
    (ds / "report.json").write_text(json.dumps({"cameras": [{"name": "cam0", "intrinsics_std": [0.5] * 8}]}))
    tol = tmp_path / "tol.yaml"
    tol.write_text("projection_diff_px: 1.0\nparameter_sigma: 3\ntime_offset_ms: 0.5\n")
    r = _run(cli, ds, shipped, tmp_path / "out", "--tolerances", tol, check=1)
    jsonschema.validate(r, schema)
    assert r["status_reason"] == ["cam0 time_offset_ms = 1 > 0.5"]


# -- reprojection on shared detections ----------------------------------------------------------


def _synthetic_detections(cam, target_yaml: Path, out: Path, sigma_px: float, n_frames=12, seed=3):
    """Detections of cam looking at the target from seeded random poses, with Gaussian pixel noise."""
    import cv2

    from eurocalib import _core

    pts = np.asarray(_core.read_target_yaml(str(target_yaml)).points())
    centre = pts.mean(axis=0)
    rng = np.random.default_rng(seed)
    rows = []
    for f in range(n_frames):
        rvec = rng.normal(0, 0.25, 3)
        R = cv2.Rodrigues(rvec)[0]
        tvec = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(0.6, 0.9)]) - R @ centre
        uv, _ = cv2.projectPoints(pts, rvec, tvec, cam.camera_matrix(), np.array(cam.distortion))
        uv = uv.reshape(-1, 2) + rng.normal(0, sigma_px, (len(pts), 2))
        inside = (uv[:, 0] > 2) & (uv[:, 0] < cam.resolution[0] - 3) & (uv[:, 1] > 2) & (uv[:, 1] < cam.resolution[1] - 3)
        t = 1_403_715_273_262_142_976 + f * 50_000_000
        rows += [f"{t},{i},{u!r},{v!r}" for i, (u, v) in enumerate(uv) if inside[i]]
    (out / cam.name).mkdir(parents=True)
    (out / cam.name / "detections.csv").write_text("#timestamp [ns],corner_id,u [px],v [px]\n" + "\n".join(rows) + "\n")


def test_reprojection_on_shared_corners(cli, shipped, shared_data, tmp_path):
    target = shared_data / "euroc" / "imu_april" / "april_6x6.yaml"
    ref = camera_from_sensor_yaml(shipped / "mav0" / "cam0" / "sensor.yaml")
    sigma = 0.2
    _synthetic_detections(ref, target, tmp_path / "det", sigma)
    ds = _copy(shipped, tmp_path / "cand")
    # a radial-distortion error: target poses cannot absorb it (a focal or principal-point error
    # they largely can, by moving the target)
    _alter_camera(ds, "cam0", distortion=[ref.distortion[0] + 0.02] + ref.distortion[1:])
    r = _run(cli, ds, shipped, tmp_path / "out", "--detections", tmp_path / "det", "--target", target)
    rep = r["reprojection"]
    assert set(rep) == {"cam0"}, "cam1 has no detections and is not compared"
    rc = rep["cam0"]
    assert rc["frames"] == 12 and rc["frames_skipped"] == 0
    # the true model leaves only the noise: rms of the 2-D residual norms is
    # sqrt(2) sigma sqrt(1 - 6 / (2 N)) with N corners per frame (6 pose parameters re-solved)
    assert rc["reference"]["rms_px"] == pytest.approx(math.sqrt(2) * sigma, rel=0.05)
    assert rc["candidate"]["rms_px"] > 2 * rc["reference"]["rms_px"], "the altered model explains the corners worse"


def test_pose_solve_is_exact_without_noise(shipped, shared_data, tmp_path):
    import cv2

    from eurocalib import _core
    from eurocalib.compare import solve_target_pose

    cam = camera_from_sensor_yaml(shipped / "mav0" / "cam0" / "sensor.yaml")
    pts = np.asarray(_core.read_target_yaml(str(shared_data / "euroc/imu_april/april_6x6.yaml")).points())
    rvec, tvec = np.array([0.2, -0.3, 0.1]), np.array([-0.35, -0.3, 1.2])
    uv, _ = cv2.projectPoints(pts, rvec, tvec, cam.camera_matrix(), np.array(cam.distortion))
    T, res = solve_target_pose(cam, pts, uv.reshape(-1, 2))
    assert res.max() < 1e-6
    np.testing.assert_allclose(T[:3, 3], tvec, atol=1e-7)
    np.testing.assert_allclose(T[:3, :3], cv2.Rodrigues(rvec)[0], atol=1e-9)


def test_reprojection_on_real_imu_april_corners(cli, shipped, shared_data, tmp_path):
    """Shipped V1_01 intrinsics on real EuRoC imu_april corners: both sides identical, RMS plausible."""
    det = shared_data / "euroc" / "imu_april" / "detections"
    target = shared_data / "euroc" / "imu_april" / "april_6x6.yaml"
    r = _run(cli, shipped, shipped, tmp_path / "out", "--detections", det, "--target", target, "--max-frames", "40")
    for n in ("cam0", "cam1"):
        rc = r["reprojection"][n]
        assert rc["frames"] >= 35 and rc["corners"] > 35 * 50
        assert rc["candidate"] == rc["reference"]
        # a good calibration on corners of another day: well under a pixel (measured ~0.2-0.4 px)
        assert 0.05 < rc["reference"]["median_px"] < 1.0


def test_relative_only_compares_cameras_with_each_other(cli, shipped, tmp_path):
    """A camera-only calibration with a placeholder body frame: T_BS and time offsets are skipped."""
    ds = _copy(shipped, tmp_path / "cand")
    c0 = camera_from_sensor_yaml(shipped / "mav0" / "cam0" / "sensor.yaml")
    T0 = c0.T_BS.copy()
    T0[:3, :3] = _rot([0, 1, 0], 0.4) @ T0[:3, :3]
    _alter_camera(ds, "cam0", T_BS=T0, time_offset_s=0.01)
    r = _run(cli, ds, shipped, tmp_path / "out", "--relative-only")
    assert r["relative_only"] is True
    assert all("rotation_deg" not in s and "time_offset_ms" not in s for s in r["sensors"].values())
    assert r["camera_pairs"][0]["relative_rotation_deg"] == pytest.approx(0.4, rel=REL)


def test_equidistant_cameras_compare_and_resolve_poses(shared_data, tmp_path):
    """Fisheye (equidistant) path: Kalibr file vs itself is zero, a cv shift is reported exactly,
    and the pose re-solve is exact without noise on corners projected by cv2.fisheye."""
    import copy

    import cv2

    from eurocalib import _core
    from eurocalib.compare import compare_calibrations, load_calibration, solve_target_pose
    from eurocalib.io.formats import Camera

    cam = Camera(name="cam0", model="pinhole-equi", intrinsics=[190.978, 190.973, 254.932, 256.897],
                 distortion=[0.00348, 0.000715, -0.00205, 0.000203], resolution=[512, 512], T_BS=np.eye(4),
                 time_offset_s=0.0)
    moved = copy.deepcopy(cam)
    moved.intrinsics[3] += 0.4
    write_kalibr_camchain(tmp_path / "a" / "camchain-imucam.yaml", [cam])
    write_kalibr_camchain(tmp_path / "b" / "camchain-imucam.yaml", [moved])
    same = compare_calibrations(load_calibration(tmp_path / "a"), load_calibration(tmp_path / "a")).report
    assert same["cameras"]["cam0"]["projection_diff_px"]["fitted"]["max"] < ZERO_PX
    r = compare_calibrations(load_calibration(tmp_path / "b"), load_calibration(tmp_path / "a")).report
    pd = r["cameras"]["cam0"]["projection_diff_px"]["intrinsics_only"]
    assert pd["median"] == pytest.approx(0.4, rel=1e-6) and pd["max"] == pytest.approx(0.4, rel=1e-6)
    assert pd["num_valid"] < pd["num_points"], "corners beyond 90 deg are left out"
    pts = np.asarray(_core.read_target_yaml(str(shared_data / "euroc/imu_april/april_6x6.yaml")).points())
    rvec, tvec = np.array([0.1, 0.3, -0.2]), np.array([-0.3, -0.35, 0.6])
    uv, _ = cv2.fisheye.projectPoints(pts.reshape(-1, 1, 3), rvec, tvec, cam.camera_matrix(), np.array(cam.distortion))
    T, res = solve_target_pose(cam, pts, uv.reshape(-1, 2))
    assert res.max() < 1e-6
    np.testing.assert_allclose(T[:3, 3], tvec, atol=1e-6)


def test_synth_truth_folder_is_a_calibration(cli, shipped, tmp_path):
    """`eurocalib synth`'s OUT/truth (what `make demo` compares with) loads and compares."""
    import yaml

    cli("synth", tmp_path / "seq", "--scenario", "imu_april", "--duration", "1", "--no-images", check=0)
    truth = tmp_path / "seq" / "truth"
    r = _run(cli, truth, truth, tmp_path / "same")
    assert {"cam0", "cam1", "imu0"} <= set(r["cameras"]) | set(r["sensors"])
    assert r["sensors"]["cam0"]["time_offset_ms"]["candidate"] == pytest.approx(
        yaml.safe_load((truth / "mav0/cam0/sensor.yaml").read_text())["time_offset_s"] * 1e3)
    assert r["sensors"]["cam0"]["time_offset_ms"]["difference"] == 0.0
    assert all(c["projection_diff_px"]["intrinsics_only"]["max"] < ZERO_PX for c in r["cameras"].values())
    r = _run(cli, truth, shipped, tmp_path / "vs-shipped")
    T = {}
    for side, root in (("c", truth), ("r", shipped)):
        for n in ("cam0", "cam1"):
            T[side, n] = np.array(yaml.safe_load((root / "mav0" / n / "sensor.yaml").read_text())["T_BS"]["data"]).reshape(4, 4)
    rel_c = np.linalg.inv(T["c", "cam0"]) @ T["c", "cam1"]
    rel_r = np.linalg.inv(T["r", "cam0"]) @ T["r", "cam1"]
    dR = rel_c[:3, :3] @ rel_r[:3, :3].T
    want = math.degrees(math.acos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))
    assert r["camera_pairs"][0]["relative_rotation_deg"] == pytest.approx(want, rel=REL)


def test_python_api_one_call(shipped, tmp_path):
    from eurocalib.compare import compare

    ds = _copy(shipped, tmp_path / "cand")
    ref = camera_from_sensor_yaml(shipped / "mav0" / "cam1" / "sensor.yaml")
    _alter_camera(ds, "cam1", intrinsics=ref.intrinsics[:3] + [ref.intrinsics[3] - 0.5])
    res = compare(ds, shipped, out_dir=tmp_path / "out", tolerances={"projection_diff_px": {"intrinsics_only": {"max": 0.4}}})
    assert res.report["status"] == "exceeded"
    raw, fit = res.heatmaps["cam1"]
    assert raw["diff_px"].shape == (38, 60) and np.nanmax(raw["diff_px"]) == pytest.approx(0.5, rel=1e-6)
    assert (tmp_path / "out" / "report.html").is_file() and (tmp_path / "out" / "projection_diff_cam1.png").is_file()


# -- the verdict ---------------------------------------------------------------------------------

HELD_OUT_SEED = 73  # never used while the verdict was developed (that was seed 11)
# 6 s (120 frames per camera): every check of the verdict is judged by the stated sigmas, so a
# shorter sequence widens the limits with the errors. Over seeds 73-76 the largest value/limit of
# a check was 0.54-0.91 at 6 s and 0.64-1.00 at 10 s; the relative rotation's limit at 6 s is
# 0.006 deg, 80 times below the 0.5 deg that must differ.
RENDERED_S = 6


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """A rendered cam_april sequence calibrated by calibrate-cameras (detection included)."""
    from conftest import run_cli

    work = tmp_path_factory.mktemp("rendered")
    seq, cal = work / "seq", work / "cal"
    run_cli("synth", seq, "--scenario", "cam_april", "--seed", HELD_OUT_SEED, "--duration", RENDERED_S, check=0)
    run_cli("calibrate-cameras", seq, "--target", seq / "target.yaml", "-o", cal, check=0)
    return seq, cal


def test_rendered_cameras_only_calibration_agrees_with_truth(cli, rendered, tmp_path):
    from report_browser import check_report

    seq, cal = rendered
    r = _run(cli, cal, seq / "truth", tmp_path / "out", plots=True)
    v = r["verdict"]
    assert v["status"] == "agree", v["reasons"]
    by_sigma = {(c["subject"], c["key"]) for c in v["checks"] if c["basis"] == "uncertainty"}
    for want in (("cam0", "intrinsics_joint"), ("cam1", "intrinsics_joint"), ("cam0-cam1", "relative_rotation_deg"),
                 ("cam0-cam1", "baseline_mm")):
        assert want in by_sigma, f"{want} not judged by the stated sigmas: {sorted(by_sigma)}"
    # one joint test per camera against calibrate-cameras' full intrinsics covariance, no
    # per-parameter 3-sigma tests
    assert not any(c["key"] == "parameter_sigma" for c in v["checks"])
    for n in ("cam0", "cam1"):
        assert r["cameras"][n]["parameters_joint"]["covariance"] == {"candidate": "full", "reference": None}
    # the rotation-fitted projection difference is judged against the candidate's projection
    # uncertainty at infinity (its counterpart: translations drop out of both), not at the
    # target's distance
    stated = json.loads((cal / "report.json").read_text())["cameras"]
    for n in ("cam0", "cam1"):
        used = r["cameras"][n]["projection_uncertainty_px"]["candidate"]
        assert used["p95"] == stated[n]["projection_uncertainty_at_infinity_px"]["p95"], (used, stated[n])
        assert used["p95"] != stated[n]["projection_uncertainty_px"]["p95"]
    # synth's cam0 T_BS is a placeholder, so the calibration's T_BS are relative to cam0 and are
    # not set against the truth's body-frame T_BS (89 deg apart), with a note
    assert r["candidate"]["cameras_relative_to"] == "cam0"
    for n in ("cam0", "cam1"):
        assert "rotation_deg" not in r["sensors"][n] and "cameras-only" in r["sensors"][n]["extrinsics_note"]
    assert any(s.startswith("cam0, cam1: T_BS and time offset not compared") for s in v["skipped"]), v["skipped"]
    check_report(tmp_path / "out" / "report.html", tmp_path, banner="Verdict: agree", min_images=2,
                 tables={"Summary: agree": ["difference", "limit", "judged by", "result"]},
                 texts=["cameras-only calibration", "colour scale fixed at 0 to 2 px"])


def test_rendered_calibration_differs_from_truth_with_a_rotated_camera(cli, rendered, tmp_path):
    from eurocalib import _core

    seq, cal = rendered
    bad = shutil.copytree(seq / "truth", tmp_path / "truth-cam1")
    _set_sensor(bad, "cam1", T_BS=_rotated(_core.read_sensor_yaml(str(bad / "mav0/cam1/sensor.yaml")).T_BS, 0.5))
    r = _run(cli, cal, bad, tmp_path / "out", check=0)  # a differ verdict is a finding, not an error
    v = r["verdict"]
    assert v["status"] == "differ"
    # the one reason: the 0.5 deg turn, give or take the calibration's own error (printed to 3 digits)
    m = re.match(r"cam0-cam1 relative rotation (\S+) deg > ", v["reasons"][0])
    assert len(v["reasons"]) == 1 and m and abs(float(m[1]) - 0.5) < 0.005, v["reasons"]
    # the whole rig turned in the body frame: a cameras-only calibration cannot see that, and says
    # only what it compared
    rig = shutil.copytree(seq / "truth", tmp_path / "truth-rig")
    for n in ("cam0", "cam1"):
        _set_sensor(rig, n, T_BS=_rotated(_core.read_sensor_yaml(str(rig / "mav0" / n / "sensor.yaml")).T_BS, 0.5))
    assert _run(cli, cal, rig, tmp_path / "out-rig")["verdict"]["status"] == "agree"


def test_rotated_T_BS_differs_by_the_default_tolerance(cli, shipped, tmp_path):
    """No uncertainty on either side: the default tolerances judge (tolerances.md); exit 0."""
    ds = _copy(shipped, tmp_path / "cand")
    _set_sensor(ds, "cam0", T_BS=_rotated(camera_from_sensor_yaml(shipped / "mav0/cam0/sensor.yaml").T_BS, 0.5))
    r = _run(cli, ds, shipped, tmp_path / "out", check=0)
    assert r["verdict"]["status"] == "differ" and r["status"] == "compared"
    assert r["verdict"]["reasons"] == ["cam0 T_BS rotation 0.5 deg > 0.2 deg (default tolerance)",
                                       "cam0-cam1 relative rotation 0.5 deg > 0.1 deg (default tolerance)"]
    out = cli("compare", ds, shipped, "-o", tmp_path / "again", check=0).stdout
    assert "verdict: differ" in out and "differs: cam0 T_BS rotation 0.5 deg" in out


def test_placeholder_T_BS_is_not_compared(cli, shipped, tmp_path):
    """import-bag's templates: identity T_BS marked `T_BS_placeholder: true`, except imu0's, which is
    the body frame by definition."""
    ds = _copy(shipped, tmp_path / "cand")
    for n in ("cam0", "cam1", "state_groundtruth_estimate0"):
        _set_sensor(ds, n, T_BS=np.eye(4), extra=[("T_BS_placeholder", "true")], comment="imported by import-bag")
    r = _run(cli, ds, shipped, tmp_path / "out")
    assert r["candidate"]["placeholder_T_BS"] == {n: "T_BS_placeholder: true"
                                                  for n in ("cam0", "cam1", "state_groundtruth_estimate0")}
    for n in ("cam0", "cam1", "state_groundtruth_estimate0"):
        assert "rotation_deg" not in r["sensors"][n]
        assert "candidate's T_BS is a placeholder (T_BS_placeholder: true)" in r["sensors"][n]["extrinsics_note"]
    assert r["camera_pairs"] == [] and any("camera pair cam0-cam1 not compared" in s for s in r["verdict"]["skipped"])
    assert r["sensors"]["imu0"]["rotation_deg"] == 0.0, "imu0's identity is the body frame, compared"
    assert r["verdict"]["status"] == "agree"
    # the same without the key: an identity camera T_BS cannot be the body frame
    _set_sensor(ds, "cam0", extra=[])
    r = _run(cli, ds, shipped, tmp_path / "out2")
    assert "identity T_BS" in r["candidate"]["placeholder_T_BS"]["cam0"]
    # nothing left to judge (a template without intrinsics): inconclusive, not agree
    from eurocalib import _core

    s = _core.SensorYaml()
    s.sensor_type, s.comment, s.T_BS, s.rate_hz, s.resolution = "camera", "template", np.eye(4), 20.0, [752, 480]
    (tmp_path / "tpl" / "cam0").mkdir(parents=True)
    _core.write_sensor_yaml(str(tmp_path / "tpl" / "cam0" / "sensor.yaml"), s)
    r = _run(cli, tmp_path / "tpl" / "cam0" / "sensor.yaml", shipped, tmp_path / "out3")
    assert r["verdict"]["status"] == "inconclusive" and r["verdict"]["checks"] == [], r["verdict"]


def test_cameras_only_calibration_with_cam0_as_body(cli, shipped, tmp_path):
    """What calibrate-cameras writes when the input has no T_BS: cam0 identity (the body frame
    is cam0), cam1 = cam0_from_cam1. Compared through the pair, on either side."""
    from eurocalib.geometry import invert_T

    ds = _copy(shipped, tmp_path / "cand")
    T0 = camera_from_sensor_yaml(shipped / "mav0/cam0/sensor.yaml").T_BS
    T1 = camera_from_sensor_yaml(shipped / "mav0/cam1/sensor.yaml").T_BS
    _set_sensor(ds, "cam0", T_BS=np.eye(4), comment="VI-Sensor cam0 (T_BS: body frame = cam0, no input T_BS)")
    _set_sensor(ds, "cam1", T_BS=invert_T(T0) @ T1)
    for cand, ref, side in ((ds, shipped, "candidate"), (shipped, ds, "reference")):
        r = _run(cli, cand, ref, tmp_path / f"out-{side}")
        assert r[side]["cameras_relative_to"] == "cam0" and r[side]["placeholder_T_BS"] == {}
        assert all("rotation_deg" not in r["sensors"][n] for n in ("cam0", "cam1"))
        assert f"the {side}'s T_BS is relative to cam0" in r["sensors"]["cam1"]["extrinsics_note"]
        pair = r["camera_pairs"][0]
        assert pair["relative_rotation_deg"] < 1e-6 and abs(pair["baseline_mm"]["difference"]) < 1e-6
        assert r["verdict"]["status"] == "agree"


def _imucam_report(ds: Path, rot_std_deg: float, T_BS=None):
    """A calibrate-imu-camera report.json stating cam0's T_BS (as the file has it) with per-axis sigmas."""
    from eurocalib import _core

    T = _core.read_sensor_yaml(str(ds / "mav0/cam0/sensor.yaml")).T_BS if T_BS is None else T_BS
    (ds / "report.json").write_text(json.dumps({
        "format": "eurocalib-calibrate-imu-camera-report",
        "cameras": [{"name": "cam0", "T_BS": np.asarray(T).tolist(), "rotation_axis_std_deg": [rot_std_deg] * 3,
                     "translation_axis_std_mm": [0.5] * 3, "time_offset_std_s": 2e-5}]}))


def test_stated_sigmas_judge_T_BS(cli, shipped, tmp_path):
    """A camera-IMU calibration's sigmas judge its T_BS (3-sigma-equivalent ellipsoid in 3-D) and
    time offset (3 sigma), over a placeholder comment inherited from the input; the reference's
    sigmas combine with them; a report.json for another T_BS lends none."""
    ds = _copy(shipped, tmp_path / "cand")
    T = _rotated(camera_from_sensor_yaml(shipped / "mav0/cam0/sensor.yaml").T_BS, 0.05, axis=(0, 0, 1))
    _set_sensor(ds, "cam0", T_BS=T, comment="eurocalib synth: simulated camera (T_BS is a placeholder)",
                time_offset_s=5e-5)
    _imucam_report(ds, 0.01)
    r = _run(cli, ds, shipped, tmp_path / "o1")
    checks = {c["quantity"]: c for c in r["verdict"]["checks"]}
    rot, dt = checks["cam0 T_BS rotation"], checks["cam0 time offset"]
    assert rot["basis"] == "uncertainty" and rot["dof"] == 3 and rot["n_sigma"] == pytest.approx(5.0, rel=1e-3)
    assert rot["limit"] == pytest.approx(0.05 / 5.0 * 3.7625, rel=1e-3)  # sqrt(chi2.ppf(0.9973, 3)) = 3.7625
    assert dt["basis"] == "uncertainty" and dt["limit"] == pytest.approx(0.06) and dt["passed"]
    assert r["verdict"]["status"] == "differ" and r["verdict"]["reasons"][0].startswith("cam0 T_BS rotation 0.05 deg > 0.0376 deg")
    assert any("placeholder mark inherited" in n for n in r["notes"])
    _imucam_report(ds, 0.02)  # 2.5 sigma: inside
    assert _run(cli, ds, shipped, tmp_path / "o2")["verdict"]["status"] == "agree"
    # the reference states sigmas too: combined, 5 / sqrt(2) = 3.5 sigma, inside the 3.76 ellipsoid
    _imucam_report(ds, 0.01)
    ref = _copy(shipped, tmp_path / "ref")
    _imucam_report(ref, 0.01)
    r = _run(cli, ds, ref, tmp_path / "o3")
    c = next(c for c in r["verdict"]["checks"] if c["quantity"] == "cam0 T_BS rotation")
    assert c["sigma_from"] == ["candidate", "reference"] and c["n_sigma"] == pytest.approx(5 / math.sqrt(2), rel=1e-3)
    # a report.json that states another T_BS is not this calibration's: it lends no sigmas, and
    # does not outvote the comment
    _imucam_report(ds, 0.01, T_BS=np.eye(4))
    r = _run(cli, ds, shipped, tmp_path / "o4")
    assert "rotation_deg" not in r["sensors"]["cam0"] and any("does not describe" in n for n in r["notes"])
    _set_sensor(ds, "cam0", comment="VI-Sensor cam0")
    r = _run(cli, ds, shipped, tmp_path / "o5")
    assert next(c for c in r["verdict"]["checks"] if c["quantity"] == "cam0 T_BS rotation")["basis"] == "default tolerance"
    assert any("does not describe" in n for n in r["notes"])


def test_heatmap_scale_is_fixed_by_the_limit():
    """A 0.02 px map stays at the bottom of a scale twice the limit; a map beyond it sets the scale
    by its 99th percentile instead of saturating."""
    from eurocalib.compare import heatmap_scale

    limits = {"intrinsics_only": (1.0, ""), "fitted": (0.5, "")}
    small = {"diff_px": np.full((4, 6), 0.02)}
    assert heatmap_scale(small, small, limits) == 2.0
    big = {"diff_px": np.linspace(0, 5, 200).reshape(10, 20)}
    assert heatmap_scale(big, small, limits) == pytest.approx(np.percentile(np.r_[big["diff_px"].ravel(), [0.02] * 24], 99))
