"""The truth that eurocalib synth writes agrees with its data, checked without our solvers.

- rendered corners (OpenCV cornerSubPix on noise-free renders) vs the corners projected with
  the true camera, T_BS, ground-truth body pose and time offset (OpenCV projectPoints);
- OpenCV's ArUco decoder reads the Kalibr tag ids, corner order BL, BR, TR, TL;
- IMU samples vs the analytic rates of the trajectory in truth.yaml, re-implemented here in numpy;
- Vicon poses vs the trajectory on the tracker clock (offset sign, drift);
- OpenCV calibrateCamera on the cam_checkerboard images recovers the true focal lengths.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import yaml


def _mat(d):
    return np.reshape(np.asarray(d["data"], float), (4, 4))


def _quat_to_R(q):
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def _skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def _exp_so3(theta):
    a = np.linalg.norm(theta)
    K = _skew(theta)
    if a < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + np.sin(a) / a * K + (1 - np.cos(a)) / a**2 * K @ K


def _right_jacobian(theta):
    a = np.linalg.norm(theta)
    K = _skew(theta)
    if a < 1e-8:
        return np.eye(3) - 0.5 * K + K @ K / 6
    return np.eye(3) - (1 - np.cos(a)) / a**2 * K + (a - np.sin(a)) / a**3 * K @ K


class Trajectory:
    """The sum-of-sinusoids body trajectory of truth.yaml, independently of the C++ code."""

    def __init__(self, truth):
        tr = truth["trajectory"]
        assert tr["model"] == "sum_of_sinusoids"
        self.t0 = int(truth["t0_ns"])
        self.p0 = np.array(tr["p0"], float)
        self.R0 = _quat_to_R(tr["q0_wxyz"])
        self.pos = [(np.array(t["amplitude"]), t["omega_rad_s"], t["phase_rad"]) for t in tr["position_terms"]]
        self.rot = [(np.array(t["amplitude"]), t["omega_rad_s"], t["phase_rad"]) for t in tr["rotation_terms"]]

    def seconds(self, t_ns):
        return (np.int64(t_ns) - self.t0) * 1e-9

    def pose(self, t):
        p = self.p0 + sum(a * np.sin(w * t + f) for a, w, f in self.pos)
        theta = sum(a * np.sin(w * t + f) for a, w, f in self.rot)
        return self.R0 @ _exp_so3(theta), p

    def imu(self, t, g_world):
        theta = sum(a * np.sin(w * t + f) for a, w, f in self.rot)
        theta_dot = sum(a * w * np.cos(w * t + f) for a, w, f in self.rot)
        acc = -sum(a * w * w * np.sin(w * t + f) for a, w, f in self.pos)
        R = self.R0 @ _exp_so3(theta)
        return _right_jacobian(theta) @ theta_dot, R.T @ (acc - g_world)


def _target_points(target):
    if target["target_type"] == "aprilgrid":
        C, R = 2 * target["tagCols"], 2 * target["tagRows"]
        s, sp = target["tagSize"], target["tagSpacing"]
        return np.array([[(c // 2) * (1 + sp) * s + (c % 2) * s, (r // 2) * (1 + sp) * s + (r % 2) * s, 0.0]
                         for r in range(R) for c in range(C)])
    return np.array([[c * target["colSpacingMeters"], r * target["rowSpacingMeters"], 0.0]
                     for r in range(target["targetRows"]) for c in range(target["targetCols"])])


def _camera(out, cam):
    y = yaml.safe_load((out / f"truth/mav0/cam{cam}/sensor.yaml").read_text())
    fu, fv, cu, cv = y["intrinsics"]
    K = np.array([[fu, 0, cu], [0, fv, cv], [0, 0, 1.0]])
    return K, np.array(y["distortion_coefficients"], float), _mat(y["T_BS"]), y["time_offset_s"]


def _frames(out, cam):
    lines = (out / f"mav0/cam{cam}/data.csv").read_text().splitlines()[1:]
    return [(int(t), name) for t, name in (line.split(",") for line in lines)]


def _groundtruth(out):
    path = out / "truth/mav0/state_groundtruth_estimate0/data.csv"
    t = np.loadtxt(path, delimiter=",", comments="#", usecols=0, dtype=np.int64)
    v = np.loadtxt(path, delimiter=",", comments="#")[:, 1:]
    return t, v


@pytest.fixture(scope="module")
def ideal_imu_april(tmp_path_factory):
    """Noise-free, blur-free stereo frames; offset 10 ms so mid-exposure body times fall on IMU stamps."""
    from eurocalib import synthetic

    out = tmp_path_factory.mktemp("ideal") / "imu_april"
    synthetic.generate(out, "imu_april", seed=5, duration=0.8, ideal=True, motion_blur=False,
                       supersampling=4, time_offset=0.01)
    return out


def test_rendered_corners_land_on_projected_truth(ideal_imu_april):
    out = ideal_imu_april
    truth = yaml.safe_load((out / "truth/truth.yaml").read_text())
    T_WT = _mat(truth["T_W_target"])
    pts = _target_points(yaml.safe_load((out / "target.yaml").read_text()))
    gt_t, gt = _groundtruth(out)
    errors = []
    n_listed = 0
    for cam in (0, 1):
        K, D, T_BS, offset = _camera(out, cam)
        assert offset == 0.01
        listed = np.loadtxt(out / f"truth/mav0/cam{cam}/corners.csv", delimiter=",", comments="#")
        listed_t = np.loadtxt(out / f"truth/mav0/cam{cam}/corners.csv", delimiter=",", comments="#",
                              usecols=0, dtype=np.int64)
        for t_cam, name in _frames(out, cam):
            t_body = t_cam + round(offset * 1e9)  # t_body = t_sensor + time_offset_s
            k = np.searchsorted(gt_t, t_body)
            assert gt_t[k] == t_body
            T_WB = np.eye(4)
            T_WB[:3, :3] = _quat_to_R(gt[k, 3:7])
            T_WB[:3, 3] = gt[k, 0:3]
            T_CT = np.linalg.inv(T_WB @ T_BS) @ T_WT
            pc = pts @ T_CT[:3, :3].T + T_CT[:3, 3]
            uv = cv2.projectPoints(pc, np.zeros(3), np.zeros(3), K, D)[0].reshape(-1, 2)
            # truth/.../corners.csv holds exactly these projections.
            rows = listed[listed_t == t_cam]
            assert len(rows) > 0
            assert np.abs(rows[:, 2:4] - uv[rows[:, 1].astype(int)]).max() < 1e-6
            n_listed += len(rows)
            # Corners well inside the image whose X-junction spans a 7x7 window (gap >= 7 px).
            ok = ((pc[:, 2] > 0.1) & (uv[:, 0] > 8) & (uv[:, 1] > 8) & (uv[:, 0] < 743) & (uv[:, 1] < 471)
                  & (K[0, 0] * 0.3 * 0.088 / np.maximum(pc[:, 2], 1e-3) > 7))
            img = cv2.imread(str(out / f"mav0/cam{cam}/data/{name}"), cv2.IMREAD_GRAYSCALE).astype(np.float32)
            start = (uv[ok] + [0.3, -0.2]).astype(np.float32).reshape(-1, 1, 2)
            crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-5)
            fit = cv2.cornerSubPix(img, start, (3, 3), (-1, -1), crit).reshape(-1, 2)
            errors.append(fit - uv[ok])
    e = np.vstack(errors)
    assert len(e) > 500 and n_listed > 500
    # No bias (a pixel-centre or time-offset mistake would show as >= 0.5 px), and a local fit
    # on the 8-bit render agrees to a few hundredths of a pixel.
    assert np.all(np.abs(e.mean(axis=0)) < 0.01), e.mean(axis=0)
    assert np.median(np.linalg.norm(e, axis=1)) < 0.05


def test_aruco_reads_kalibr_tag_ids_in_kalibr_corner_order(ideal_imu_april):
    out = ideal_imu_april
    target = yaml.safe_load((out / "target.yaml").read_text())
    C = 2 * target["tagCols"]
    corners = np.loadtxt(out / "truth/mav0/cam0/corners.csv", delimiter=",", comments="#")
    t_ns = np.loadtxt(out / "truth/mav0/cam0/corners.csv", delimiter=",", comments="#", usecols=0, dtype=np.int64)
    # OpenCV 4.6 API (Debian); 4.7+ wraps the same in cv2.aruco.ArucoDetector.
    params = cv2.aruco.DetectorParameters_create()
    params.markerBorderBits = 2
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    n_tags = 0
    for t_cam, name in _frames(out, 0)[::3]:
        img = cv2.imread(str(out / f"mav0/cam0/data/{name}"), cv2.IMREAD_GRAYSCALE)
        quads, ids, _ = cv2.aruco.detectMarkers(img, dictionary, parameters=params)
        truth_uv = {int(c[1]): c[2:4] for c, t in zip(corners, t_ns) if t == t_cam}
        for quad, tag in zip(quads, np.ravel(ids) if ids is not None else []):
            assert 0 <= tag < target["tagCols"] * target["tagRows"], f"foreign tag id {tag}"
            b = (tag // target["tagCols"]) * 2 * C + (tag % target["tagCols"]) * 2
            bl, br, tr, tl = b, b + 1, b + C + 1, b + C
            if not all(i in truth_uv for i in (bl, br, tr, tl)):
                continue
            # ArUco lists the marker's own top-left, top-right, bottom-right, bottom-left. On the
            # printed Kalibr board (the real EuRoC frames, test below) those are Kalibr's
            # BR, BL, TL, TR: the tags are printed rotated by 180 degrees.
            expected = np.array([truth_uv[br], truth_uv[bl], truth_uv[tl], truth_uv[tr]])
            assert np.abs(quad.reshape(4, 2) - expected).max() < 1.0, f"tag {tag} in {name}"
            n_tags += 1
    assert n_tags > 50


def _aruco_corner_names(img):
    """For each decoded tag with right and upper neighbours: where ArUco's 4 corners lie on the
    board (B/T, L/R along the board axes that the tag ids define)."""
    params = cv2.aruco.DetectorParameters_create()
    params.markerBorderBits = 2
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    quads, ids, _ = cv2.aruco.detectMarkers(img, dictionary, parameters=params)
    if ids is None:
        return []
    ids = np.ravel(ids)
    centre = {int(i): q.reshape(4, 2).mean(axis=0) for i, q in zip(ids, quads)}
    names = []
    for i, q in zip(ids, quads):
        i = int(i)
        if i + 1 in centre and i + 6 in centre and i % 6 != 5:
            axes = np.linalg.inv(np.stack([centre[i + 1] - centre[i], centre[i + 6] - centre[i]], axis=1))
            loc = [axes @ (p - centre[i]) for p in q.reshape(4, 2)]
            names.append(tuple(("T" if y > 0 else "B") + ("R" if x > 0 else "L") for x, y in loc))
    return names


def test_rendered_tags_are_oriented_like_the_real_euroc_board(ideal_imu_april, shared_data):
    frames = sorted((shared_data / "euroc/cam_april/frames").glob("cam*_1403709395937837056.png"))
    assert frames, "real EuRoC AprilGrid frames missing"
    real = {n for f in frames for n in _aruco_corner_names(cv2.imread(str(f), cv2.IMREAD_GRAYSCALE))}
    ours = {n for _, name in _frames(ideal_imu_april, 0)[::4]
            for n in _aruco_corner_names(cv2.imread(str(ideal_imu_april / f"mav0/cam0/data/{name}"),
                                                    cv2.IMREAD_GRAYSCALE))}
    assert real == {("BR", "BL", "TL", "TR")}
    assert ours == real


def test_imu_matches_the_analytic_rates_to_the_noise_level(tmp_path):
    from eurocalib import synthetic

    out = tmp_path / "imu"
    synthetic.generate(out, "imu_april", seed=2, duration=12.0, images=False)
    truth = yaml.safe_load((out / "truth/truth.yaml").read_text())
    traj = Trajectory(truth)
    g = np.array(truth["gravity_world"], float)
    path = out / "mav0/imu0/data.csv"
    t_ns = np.loadtxt(path, delimiter=",", comments="#", usecols=0, dtype=np.int64)
    meas = np.loadtxt(path, delimiter=",", comments="#")[:, 1:]
    gt_t, gt = _groundtruth(out)
    assert np.array_equal(gt_t, t_ns)
    rates = np.array([np.concatenate(traj.imu(traj.seconds(t), g)) for t in t_ns])
    white = meas - rates - gt[:, 10:16]  # minus the true biases b_w, b_a
    dt = 1.0 / truth["imu0"]["rate_hz"]
    n = truth["imu0"]["noise_used"]
    sigma = np.array([n["gyroscope_noise_density"]] * 3 + [n["accelerometer_noise_density"]] * 3) / np.sqrt(dt)
    N = len(white)
    ratio = white.std(axis=0) / sigma
    assert np.all(np.abs(ratio - 1) < 5 / np.sqrt(2 * N)), ratio
    assert np.all(np.abs(white.mean(axis=0)) < 5 * sigma / np.sqrt(N))
    # Excitation a camera-IMU calibration needs: every axis rotates and accelerates.
    assert np.all(np.abs(rates[:, :3]).max(axis=0) > 0.8)
    assert np.all((rates[:, 3:] - rates[:, 3:].mean(axis=0)).std(axis=0) > 0.8)
    # The biases are those of truth.yaml and random-walk away from them.
    assert np.allclose(gt[0, 10:13], truth["imu0"]["gyroscope_bias_initial"])
    assert np.allclose(gt[-1, 13:16], truth["imu0"]["accelerometer_bias_final"])


def test_vicon_poses_follow_the_trajectory_on_the_tracker_clock(tmp_path):
    from eurocalib import synthetic

    out = tmp_path / "vicon"
    synthetic.generate(out, "vicon_room", seed=4, duration=8.0, time_offset=-0.35)
    truth = yaml.safe_load((out / "truth/truth.yaml").read_text())
    v = truth["vicon0"]
    traj = Trajectory(truth)
    T_BS = _mat(yaml.safe_load((out / "truth/mav0/vicon0/sensor.yaml").read_text())["T_BS"])
    T_RW = np.linalg.inv(_mat(v["T_W_R"]))
    path = out / "mav0/vicon0/data.csv"
    t_ns = np.loadtxt(path, delimiter=",", comments="#", usecols=0, dtype=np.int64)
    data = np.loadtxt(path, delimiter=",", comments="#")[:, 1:]
    assert v["time_offset_s"] == -0.35
    pos_err, rot_err = [], []
    for t, row in zip(t_ns, data):
        ts = (t - traj.t0) * 1e-9
        tb = ts + v["time_offset_s"] + v["clock_drift"] * (t - v["clock_reference_ns"]) * 1e-9
        R, p = traj.pose(tb)
        T_WB = np.eye(4)
        T_WB[:3, :3], T_WB[:3, 3] = R, p
        T_RS = T_RW @ T_WB @ T_BS
        pos_err.append(np.linalg.norm(row[:3] - T_RS[:3, 3]))
        dR = _quat_to_R(row[3:7]).T @ T_RS[:3, :3]
        rot_err.append(np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1))))
    # Position noise 0.5 mm plus timestamp jitter 0.3 ms at flight speed; a wrong offset sign
    # would be 0.7 s of flight (metres).
    assert np.sqrt(np.mean(np.square(pos_err))) < 0.003
    assert np.median(rot_err) < 0.5
    assert len(t_ns) > 700 and np.all(np.diff(t_ns) > 0)


def test_opencv_calibrate_camera_recovers_the_true_focal_lengths(tmp_path):
    from eurocalib import synthetic

    out = tmp_path / "checker"
    # 4 Hz over 16 s: 64 views of the waved board, with the default noise, blur and motion blur.
    synthetic.generate(out, "cam_checkerboard", seed=1, duration=16.0, cameras=1, camera_rate_hz=4.0)
    target = yaml.safe_load((out / "target.yaml").read_text())
    cols, rows, s = target["targetCols"], target["targetRows"], target["colSpacingMeters"]
    obj = np.array([[c * s, r * s, 0] for r in range(rows) for c in range(cols)], np.float32)
    obj_pts, img_pts = [], []
    for _, name in _frames(out, 0):
        img = cv2.imread(str(out / f"mav0/cam0/data/{name}"), cv2.IMREAD_GRAYSCALE)
        found, c = cv2.findChessboardCorners(img, (cols, rows), flags=cv2.CALIB_CB_ADAPTIVE_THRESH)
        if not found:
            continue
        c = cv2.cornerSubPix(img, c, (5, 5), (-1, -1), (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-4))
        obj_pts.append(obj)
        img_pts.append(c)
    assert len(img_pts) >= 25
    rms, K, D, _, _ = cv2.calibrateCamera(obj_pts, img_pts, (752, 480), None, None,
                                          flags=cv2.CALIB_FIX_K3)
    K_true, D_true, _, _ = _camera(out, 0)
    assert rms < 0.3
    assert abs(K[0, 0] / K_true[0, 0] - 1) < 0.002, (K[0, 0], K_true[0, 0])
    assert abs(K[1, 1] / K_true[1, 1] - 1) < 0.002, (K[1, 1], K_true[1, 1])
