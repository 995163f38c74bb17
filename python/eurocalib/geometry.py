"""Rigid transforms and rotations in the Python layer: the one home of every helper.

Conventions (data_specs/conventions.md): a 4x4 ``T_b_a`` (``b_from_a``) maps a point in frame a
into frame b, ``x_b = R x_a + t``; EuRoC's ``T_BS`` is ``body_from_sensor``. Quaternions are
Hamilton, stored w x y z (the file order). Angles are radians unless a name ends in ``_deg``.

SYNOPSIS

    >>> import numpy as np
    >>> from eurocalib import geometry
    >>> T = geometry.make_T(geometry.rotvec_to_rot([0.0, 0.0, np.pi / 2]), [1.0, 0.0, 0.0])
    >>> np.allclose(geometry.invert_T(T) @ T, np.eye(4))
    True
    >>> round(geometry.rotation_angle_deg(T[:3, :3]), 6)
    90.0

Every function accepts stacks (..., 3, 3) / (..., 4, 4) / (..., 4) where that makes sense.
"""

from __future__ import annotations

import numpy as np


def make_T(R, t) -> np.ndarray:
    """4x4 transform from a rotation matrix and a translation."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(R, float)
    T[:3, 3] = np.asarray(t, float).ravel()
    return T


def invert_T(T) -> np.ndarray:
    """Inverse of rigid transforms (..., 4, 4): [R^T, -R^T t]. R is used as given (project it
    with nearest_rotation first when it may be off SO(3))."""
    T = np.asarray(T, float)
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    Rt = np.swapaxes(R, -1, -2)
    out = np.zeros(T.shape)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


def nearest_rotation(M) -> np.ndarray:
    """The rotation closest to M in the Frobenius norm (a matrix read from a file may be off
    SO(3) by rounding): U diag(1, 1, det(U V^T)) V^T from the SVD M = U S V^T."""
    U, _, Vt = np.linalg.svd(np.asarray(M, float))
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.zeros(U.shape)
    D[..., 0, 0] = 1.0
    D[..., 1, 1] = 1.0
    D[..., 2, 2] = d
    return U @ D @ Vt


def rotation_angle(R) -> np.ndarray | float:
    """Angle of rotation matrices (..., 3, 3) in [0, pi], rad.

    theta = atan2(|vee(R - R^T)| / 2, (trace R - 1) / 2): both sin and cos enter, so it is
    accurate at every angle (acos of the trace alone loses half the digits near 0)."""
    R = np.asarray(R, float)
    s = 0.5 * np.linalg.norm(
        np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], axis=-1),
        axis=-1)
    c = 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0)
    out = np.arctan2(s, c)
    return float(out) if np.ndim(out) == 0 else out


def rotation_angle_deg(R) -> np.ndarray | float:
    """rotation_angle in degrees."""
    out = np.degrees(rotation_angle(R))
    return float(out) if np.ndim(out) == 0 else out


def rotation_difference_deg(R_a, R_b) -> np.ndarray | float:
    """Angle of R_a R_b^T (the rotation taking b to a), degrees."""
    R_a, R_b = np.asarray(R_a, float), np.asarray(R_b, float)
    return rotation_angle_deg(R_a @ np.swapaxes(R_b, -1, -2))


def rot_to_rotvec(R) -> np.ndarray:
    """Rotation vector (axis * angle, rad) of rotation matrices (..., 3, 3)."""
    from scipy.spatial.transform import Rotation

    R = np.asarray(R, float)
    return Rotation.from_matrix(R.reshape(-1, 3, 3)).as_rotvec().reshape(R.shape[:-2] + (3,))


def rotvec_to_rot(w) -> np.ndarray:
    """Rotation matrices of rotation vectors (..., 3) (rad): Exp(w)."""
    from scipy.spatial.transform import Rotation

    w = np.asarray(w, float)
    return Rotation.from_rotvec(w.reshape(-1, 3)).as_matrix().reshape(w.shape[:-1] + (3, 3))


def quat_wxyz_to_rot(q) -> np.ndarray:
    """Rotation matrices of quaternions (..., 4) stored w x y z (normalised first)."""
    from scipy.spatial.transform import Rotation

    q = np.asarray(q, float)
    flat = q.reshape(-1, 4)
    return Rotation.from_quat(flat[:, [1, 2, 3, 0]]).as_matrix().reshape(q.shape[:-1] + (3, 3))


def rot_to_quat_wxyz(R) -> np.ndarray:
    """Quaternions w x y z (w >= 0) of rotation matrices (..., 3, 3)."""
    from scipy.spatial.transform import Rotation

    R = np.asarray(R, float)
    xyzw = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat()
    xyzw *= np.where(xyzw[:, 3:4] < 0, -1.0, 1.0)
    return xyzw[:, [3, 0, 1, 2]].reshape(R.shape[:-2] + (4,))


def transform_difference(T_a, T_b) -> dict:
    """How far transform T_a is from T_b, both b_from_a-style maps into the same frame (e.g. two
    T_BS of one sensor): rotation of R_a R_b^T (deg, and its rotation vector in that frame) and
    the translation difference t_a - t_b (mm, total and per axis)."""
    Ra, Rb = nearest_rotation(np.asarray(T_a, float)[:3, :3]), nearest_rotation(np.asarray(T_b, float)[:3, :3])
    dR = Ra @ Rb.T
    dt = (np.asarray(T_a, float)[:3, 3] - np.asarray(T_b, float)[:3, 3]) * 1000.0
    return {
        "rotation_deg": rotation_angle_deg(dR),
        "rotation_vector_deg": [float(v) for v in np.degrees(rot_to_rotvec(dR))],
        "translation_mm": {"total": float(np.linalg.norm(dt)), "x": float(dt[0]), "y": float(dt[1]), "z": float(dt[2])},
    }


def slerp_rot(t_src, R_src, t_query) -> np.ndarray:
    """Rotation matrices at times t_query by spherical linear interpolation between the
    rotations R_src (N, 3, 3) at increasing times t_src (N >= 2); t_query must lie within
    [t_src[0], t_src[-1]]."""
    from scipy.spatial.transform import Rotation, Slerp

    R_src = np.asarray(R_src, float)
    return Slerp(np.asarray(t_src, float), Rotation.from_matrix(R_src))(np.asarray(t_query, float)).as_matrix()
