"""eurocalib.geometry: the transform and rotation helpers against independent formulas."""

import doctest

import numpy as np

from eurocalib import geometry


def _random_rotations(n, seed):
    rng = np.random.default_rng(seed)
    w = rng.normal(size=(n, 3))
    w *= (rng.uniform(0, np.pi, size=n) / np.linalg.norm(w, axis=1))[:, None]
    return w, geometry.rotvec_to_rot(w)


def test_docstring_synopsis_runs():
    assert doctest.testmod(geometry).failed == 0


def test_inverse_composes_to_identity_for_stacks():
    w, R = _random_rotations(20, 1)
    T = np.tile(np.eye(4), (20, 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = np.random.default_rng(2).normal(size=(20, 3))
    assert np.allclose(geometry.invert_T(T) @ T, np.eye(4), atol=1e-12)


def test_rotation_angle_accurate_from_tiny_to_pi():
    for angle in [1e-10, 1e-7, 1e-3, 1.0, 3.0, np.pi - 1e-6]:
        R = geometry.rotvec_to_rot(np.array([0.0, angle, 0.0]))
        assert abs(geometry.rotation_angle(R) - angle) <= 1e-12 + 1e-9 * angle, angle
    w, R = _random_rotations(50, 3)
    assert np.allclose(geometry.rotation_angle(R), np.linalg.norm(w, axis=1), atol=1e-12)


def test_quaternion_round_trip_and_order():
    # 90 deg about z: w = cos 45, z = sin 45 (w first, as in the files).
    q = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])
    R = geometry.quat_wxyz_to_rot(q)
    assert np.allclose(R @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    assert np.allclose(geometry.rot_to_quat_wxyz(R), q)
    _, Rs = _random_rotations(10, 4)
    assert np.allclose(geometry.quat_wxyz_to_rot(geometry.rot_to_quat_wxyz(Rs)), Rs, atol=1e-12)


def test_nearest_rotation_repairs_rounding():
    _, R = _random_rotations(1, 5)
    noisy = R[0] + 1e-9 * np.random.default_rng(6).normal(size=(3, 3))
    fixed = geometry.nearest_rotation(noisy)
    assert np.allclose(fixed @ fixed.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(fixed) > 0


def test_transform_difference_reports_rotation_and_translation():
    T_b = np.eye(4)
    T_a = geometry.make_T(geometry.rotvec_to_rot([0.0, 0.0, np.radians(0.5)]), [0.003, -0.004, 0.0])
    d = geometry.transform_difference(T_a, T_b)
    assert abs(d["rotation_deg"] - 0.5) < 1e-12
    assert abs(d["translation_mm"]["total"] - 5.0) < 1e-12
    assert abs(d["rotation_vector_deg"][2] - 0.5) < 1e-12


def test_slerp_follows_the_geodesic_at_constant_rate():
    # Between identity and 90 deg about an axis, slerp at fraction f is f * 90 deg about that axis.
    axis = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    R = geometry.rotvec_to_rot(np.stack([np.zeros(3), axis * np.pi / 2]))
    f = np.array([0.0, 0.25, 0.5, 1.0])
    got = geometry.slerp_rot([10.0, 12.0], R, 10.0 + 2.0 * f)
    want = geometry.rotvec_to_rot(f[:, None] * axis * np.pi / 2)
    assert np.allclose(got, want, atol=1e-12)
