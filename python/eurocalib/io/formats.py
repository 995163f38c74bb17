"""Interop formats: Kalibr camchain(-imucam).yaml and mrcal .cameramodel, read and write.

A camera is a :class:`Camera` (or a dict with the same keys, see :func:`as_camera`):

    name           str                        "cam0"
    model          str                        "pinhole-radtan" | "pinhole-equi"
    intrinsics     list of 4 float            [fu, fv, cu, cv] px
    distortion     list of float              radtan [k1, k2, p1, p2]; equi [k1, k2, k3, k4]
    resolution     list of 2 int              [width, height] px
    T_BS           (4, 4) numpy array | None  body_from_sensor: x_in_body = T_BS @ x_in_cam
    time_offset_s  float | None               t_body = t_cam + time_offset_s
    rostopic       str | None                 Kalibr's rostopic (default /<name>/image_raw)
    cam_overlaps   list of int | None         Kalibr's cam_overlaps (default: every other camera)
    reference      str                        frame T_BS maps into: "body" (the IMU), or "cam0"
                                              when the file ties cameras only to each other

Conventions (data_specs/conventions.md): Kalibr's ``T_cam_imu`` = inv(T_BS);
``T_cn_cnm1`` = inv(T_BS[n]) @ T_BS[n-1]; ``timeshift_cam_imu`` = time_offset_s (both mean
t_imu = t_cam + shift). mrcal's extrinsics are ``rt_cam_ref`` with the body frame as reference,
i.e. rt of inv(T_BS).

Round trips are lossless: numbers are written with Python's shortest exact repr (mrcal's own
writer keeps only 10 significant digits, so the mrcal file is written here, in mrcal's layout,
and checked by reading it back with ``mrcal.cameramodel``). The one loss is mrcal's rotation
parametrisation: a T_BS whose rotation is not exactly orthonormal comes back orthonormalised.

mrcal 2.2 has no equidistant (Kannala-Brandt / OpenCV fisheye) lens model; writing a
pinhole-equi camera as a .cameramodel raises InputError rather than silently approximating it.

SYNOPSIS

    >>> import numpy as np, tempfile, os
    >>> from eurocalib.io.formats import Camera, write_kalibr_camchain, read_kalibr_camchain
    >>> cam = Camera(name="cam0", model="pinhole-radtan",
    ...              intrinsics=[458.654, 457.296, 367.215, 248.375],
    ...              distortion=[-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05],
    ...              resolution=[752, 480], T_BS=np.eye(4), time_offset_s=0.0)
    >>> d = tempfile.mkdtemp()
    >>> write_kalibr_camchain(os.path.join(d, "camchain-imucam.yaml"), [cam])
    >>> read_kalibr_camchain(os.path.join(d, "camchain-imucam.yaml"))[0].intrinsics
    [458.654, 457.296, 367.215, 248.375]
"""

from __future__ import annotations

import ast
import math
import sys
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from eurocalib.errors import InputError
from eurocalib.geometry import invert_T, rotation_angle
from eurocalib.io.yamlio import load_yaml_with_lines
from eurocalib.util import write_atomic

MODELS = ("pinhole-radtan", "pinhole-equi")
_N_DIST = {"pinhole-radtan": 4, "pinhole-equi": 4}

# Distortion-model names of EuRoC sensor.yaml and Kalibr, to our model names.
_DIST_TO_MODEL = {
    "radial-tangential": "pinhole-radtan",
    "radtan": "pinhole-radtan",
    "equidistant": "pinhole-equi",
    "equi": "pinhole-equi",
}
_MODEL_TO_KALIBR = {"pinhole-radtan": "radtan", "pinhole-equi": "equidistant"}
_MODEL_TO_EUROC = {"pinhole-radtan": "radial-tangential", "pinhole-equi": "equidistant"}

# A camchain-imucam.yaml holds T_cam_imu and T_cn_cnm1 for the same cameras; Kalibr writes them
# consistently. Beyond these the file contradicts itself and we refuse to guess which to use.
_CHAIN_MAX_ROTATION_RAD = 1e-4
_CHAIN_MAX_TRANSLATION_M = 1e-4


@dataclass
class Camera:
    """One calibrated camera; see the module docstring for units and conventions."""

    name: str
    model: str
    intrinsics: list
    distortion: list
    resolution: list
    T_BS: Any = None
    time_offset_s: float | None = None
    rostopic: str | None = None
    cam_overlaps: list | None = None
    reference: str = "body"
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.model not in MODELS:
            raise InputError(f"camera {self.name}: model {self.model!r} (expected one of {', '.join(MODELS)})")
        self.intrinsics = [float(v) for v in self.intrinsics]
        self.distortion = [float(v) for v in self.distortion]
        self.resolution = [int(v) for v in self.resolution]
        if len(self.intrinsics) != 4:
            raise InputError(f"camera {self.name}: intrinsics has {len(self.intrinsics)} numbers (expected 4: fu, fv, cu, cv)")
        n = _N_DIST[self.model]
        if len(self.distortion) != n:
            raise InputError(f"camera {self.name}: {len(self.distortion)} distortion coefficients for {self.model} (expected {n})")
        if len(self.resolution) != 2 or min(self.resolution) <= 0:
            raise InputError(f"camera {self.name}: resolution {self.resolution} (expected [width, height] > 0)")
        if self.T_BS is not None:
            T = np.array(self.T_BS, dtype=float)
            if T.shape != (4, 4):
                raise InputError(f"camera {self.name}: T_BS has shape {T.shape} (expected 4x4)")
            self.T_BS = T
        if self.time_offset_s is not None:
            self.time_offset_s = float(self.time_offset_s)

    @property
    def params(self) -> np.ndarray:
        """[fu, fv, cu, cv, d0, d1, d2, d3] (the C++ CameraModel parameter order)."""
        return np.array(self.intrinsics + self.distortion, dtype=float)

    @property
    def euroc_distortion_model(self) -> str:
        return _MODEL_TO_EUROC[self.model]

    @property
    def kalibr_distortion_model(self) -> str:
        return _MODEL_TO_KALIBR[self.model]

    def camera_matrix(self) -> np.ndarray:
        fu, fv, cu, cv = self.intrinsics
        return np.array([[fu, 0.0, cu], [0.0, fv, cv], [0.0, 0.0, 1.0]])

    def core_model(self):
        """The same camera as the C++ core's CameraModel (eurocalib._core), for projection."""
        from eurocalib import _core

        return _core.CameraModel(self.model, self.resolution[0], self.resolution[1], self.params.tolist())


def model_from_distortion(name: str, where: str = "") -> str:
    """'radial-tangential' | 'radtan' | 'equidistant' | 'equi' -> 'pinhole-radtan' | 'pinhole-equi'."""
    try:
        return _DIST_TO_MODEL[str(name).strip()]
    except KeyError:
        raise InputError(
            f"{where}distortion_model {name!r} (expected radial-tangential, radtan or equidistant)"
        ) from None


def as_camera(obj, name: str | None = None) -> Camera:
    """A Camera from a Camera, or from a dict with Camera's keys (distortion_model and
    distortion_coefficients, the sensor.yaml names, are accepted for model and distortion)."""
    if isinstance(obj, Camera):
        return obj
    if not isinstance(obj, dict):
        raise TypeError(f"expected a Camera or a dict, not {type(obj).__name__}")
    d = dict(obj)
    if name is not None:
        d.setdefault("name", name)
    if "model" not in d and "distortion_model" in d:
        d["model"] = model_from_distortion(d.pop("distortion_model"))
    if "distortion" not in d and "distortion_coefficients" in d:
        d["distortion"] = d.pop("distortion_coefficients")
    known = Camera.__dataclass_fields__.keys()
    return Camera(**{k: v for k, v in d.items() if k in known})


# ----------------------------------------------------------------------------------------------
# Small numeric helpers


def _fmt(v: float) -> str:
    """Shortest exact decimal of a double (round-trips bit for bit)."""
    v = float(v)
    if not math.isfinite(v):
        raise InputError(f"cannot write non-finite number {v}")
    return repr(v)


def yaml_number(v: float) -> str:
    """Shortest exact decimal of a double with a '.' in the mantissa (1.0e-05, never 1e-05, which
    YAML 1.1 readers such as PyYAML take for a string); OpenCV's FileStorage reads it too."""
    text = _fmt(v)
    mantissa, e, exponent = text.partition("e")
    if e and "." not in mantissa:
        text = f"{mantissa}.0e{exponent}"
    return text


def yaml_flow(values: Iterable) -> str:
    """[a, b, ...] of yaml_number."""
    return "[" + ", ".join(yaml_number(v) for v in values) + "]"


def _flow(values: Iterable) -> str:
    return "[" + ", ".join(_number_or_int(v) for v in values) + "]"


class _Where:
    """where(*key_path) -> "path:line" of that key in a file read by load_yaml_with_lines."""

    def __init__(self, path, line_of):
        self.path, self.line_of = path, line_of

    def __call__(self, *key) -> str:
        line = self.line_of(key)
        return f"{self.path}:{line}" if line else str(self.path)


def _numbers(value, n, where, what):
    if not isinstance(value, (list, tuple)) or (n is not None and len(value) != n):
        raise InputError(f"{where}: {what} is {value!r} (expected a list of {n} numbers)")
    try:
        out = [float(v) for v in value]
    except (TypeError, ValueError):
        raise InputError(f"{where}: {what} is {value!r} (expected numbers)") from None
    if not all(math.isfinite(v) for v in out):
        raise InputError(f"{where}: {what} has a non-finite value")
    return out


def _matrix4(value, where, what):
    if not isinstance(value, (list, tuple)) or len(value) != 4:
        raise InputError(f"{where}: {what} (expected 4 rows of 4 numbers)")
    T = np.array([_numbers(r, 4, where, what + " row") for r in value])
    if np.abs(T[3] - [0, 0, 0, 1]).max() > 1e-9:
        raise InputError(f"{where}: {what} last row is {T[3].tolist()} (expected [0, 0, 0, 1])")
    R = T[:3, :3]
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
        raise InputError(f"{where}: {what} rotation part is not a rotation (R^T R != I or det < 0)")
    return T


# ----------------------------------------------------------------------------------------------
# Kalibr camchain.yaml / camchain-imucam.yaml

# Every Kalibr-format yaml we write is read by two parsers: PyYAML (Kalibr, Python users) and
# OpenCV's cv::FileStorage (OpenVINS). PyYAML rejects OpenCV's "%YAML:1.0" directive; OpenCV 4
# refuses a file without a "%YAML" first line, and block sequences not indented under their key.
# A "%YAML 1.1" line, a "---" line and rows indented under their key open in both; comments go
# after the header (OpenCV wants the directive first), numbers are yaml_number (a "." in the
# mantissa, so that PyYAML reads a float).
KALIBR_YAML_HEADER = "%YAML 1.1\n---\n"


def _number_or_int(v) -> str:
    return str(int(v)) if isinstance(v, (int, np.integer)) and not isinstance(v, bool) else yaml_number(v)


def _rows(key: str, matrix, indent: str = "  ") -> list[str]:
    """A matrix as a block sequence of flow rows, indented under its key."""
    return [f"{indent}{key}:"] + [f"{indent}  - {yaml_flow(row)}" for row in np.asarray(matrix, float)]



def write_kalibr_camchain(path, cameras: Sequence, imucam: bool | None = None, comment: str | None = None) -> None:
    """Write cameras as a Kalibr camchain.yaml (imucam False) or camchain-imucam.yaml (True).

    cameras: sequence of Camera or dicts (see module docstring), in chain order (cam0 first).
    imucam: whether to write T_cam_imu and timeshift_cam_imu; None = True when the file name
    contains "imucam". Every camera needs T_BS (the chain T_cn_cnm1 is computed from it); with
    imucam, time_offset_s defaults to 0.0 when missing. comment: lines written after the YAML
    header, as # comments.
    Atomic (eurocalib.util.write_atomic).
    """
    path = Path(path)
    if imucam is None:
        imucam = "imucam" in path.name
    cams = [as_camera(c) for c in cameras]
    if not cams:
        raise InputError(f"{path}: no cameras to write")
    for c in cams:
        if c.T_BS is None:
            raise InputError(f"camera {c.name}: no T_BS (needed for T_cn_cnm1 / T_cam_imu)")
    if imucam and any(c.reference != "body" for c in cams):
        raise InputError(f"{path}: T_cam_imu needs extrinsics relative to the IMU body frame, "
                         f"these are relative to {cams[0].reference}")
    out = [f"# {line}" for line in (comment or "").splitlines()]
    for i, c in enumerate(cams):
        out.append(f"cam{i}:")
        if imucam:
            out += _rows("T_cam_imu", invert_T(c.T_BS))
        if i > 0:
            T_cn_cnm1 = invert_T(c.T_BS) @ cams[i - 1].T_BS
            T_cn_cnm1[3] = [0.0, 0.0, 0.0, 1.0]
            out += _rows("T_cn_cnm1", T_cn_cnm1)
        overlaps = c.cam_overlaps if c.cam_overlaps is not None else [j for j in range(len(cams)) if j != i]
        out.append(f"  cam_overlaps: [{', '.join(str(int(j)) for j in overlaps)}]")
        out.append("  camera_model: pinhole")
        out.append(f"  distortion_coeffs: {_flow(c.distortion)}")
        out.append(f"  distortion_model: {c.kalibr_distortion_model}")
        out.append(f"  intrinsics: {_flow(c.intrinsics)}")
        out.append(f"  resolution: [{c.resolution[0]}, {c.resolution[1]}]")
        out.append(f"  rostopic: {c.rostopic or '/' + c.name + '/image_raw'}")
        if imucam:
            out.append(f"  timeshift_cam_imu: {yaml_number(c.time_offset_s or 0.0)}")
    write_atomic(path, KALIBR_YAML_HEADER + "\n".join(out) + "\n")


def openvins_imu_intrinsics(gyro_matrix, accel_matrix) -> dict:
    """OpenVINS' "kalibr" IMU model, w_m = Tw R_IMUtoGYRO w_I + b_g, a_m = Ta R_IMUtoACC a_I + b_a
    with Dw = Tw^-1 and Da = Ta^-1 lower triangular (it keeps only that triangle) and the IMU
    frame the accelerometer's (R_IMUtoACC = I), from eurocalib's w_m = M_g w + b_g,
    a_m = M_a a + b_a (M_a lower triangular, the same frame): Ta = M_a, and M_g = Tw R_IMUtoGYRO
    with Tw lower triangular (positive diagonal) and R_IMUtoGYRO a rotation, from the QR
    decomposition M_g^T = Q U: Tw = U^T, R_IMUtoGYRO = Q^T."""
    Mg, Ma = np.asarray(gyro_matrix, dtype=float), np.asarray(accel_matrix, dtype=float)
    if np.abs(np.triu(Ma, 1)).max() > 0:
        raise ValueError("accel_matrix is not lower triangular")
    Q, U = np.linalg.qr(Mg.T)
    D = np.diag(np.sign(np.diag(U)))
    Q, U = Q @ D, D @ U
    return {"Tw": U.T, "R_IMUtoGYRO": Q.T, "Ta": Ma, "R_IMUtoACC": np.eye(3), "Tg": np.zeros((3, 3))}


def write_kalibr_imu_chain(path, noise: dict, rate_hz: float, gyro_matrix, accel_matrix, rostopic: str = "/imu0",
                           comment: str | None = None) -> None:
    """Write a Kalibr imu chain yaml as OpenVINS reads it (kalibr_imu_chain.yaml: the four noise
    densities, update_rate, model "kalibr" and Tw, R_IMUtoGYRO, Ta, R_IMUtoACC, Tg from
    openvins_imu_intrinsics; KALIBR_YAML_HEADER, so that OpenCV and PyYAML both read it). Atomic."""
    m = openvins_imu_intrinsics(gyro_matrix, accel_matrix)
    out = [f"# {line}" for line in (comment or "").splitlines()]
    out += ["imu0:"] + _rows("T_i_b", np.eye(4))
    for k in ("accelerometer_noise_density", "accelerometer_random_walk", "gyroscope_noise_density",
              "gyroscope_random_walk"):
        out.append(f"  {k}: {yaml_number(noise[k])}")
    out += [f"  rostopic: {rostopic}", "  time_offset: 0.0", f"  update_rate: {yaml_number(rate_hz)}",
            '  model: "kalibr"']
    for k in ("Tw", "R_IMUtoGYRO", "Ta", "R_IMUtoACC", "Tg"):
        out += _rows(k, m[k])
    write_atomic(path, KALIBR_YAML_HEADER + "\n".join(out) + "\n")


def read_kalibr_camchain(path) -> list[Camera]:
    """Read a Kalibr camchain.yaml or camchain-imucam.yaml into a list of Camera (cam0 first).

    Camera names are the file's keys (cam0, cam1, ...). With T_cam_imu: T_BS = inv(T_cam_imu),
    reference "body", time_offset_s = timeshift_cam_imu. Without (camchain.yaml): T_BS is relative
    to cam0 (cam0 = identity, then the T_cn_cnm1 chain), reference "cam0", time_offset_s None.
    Only camera_model pinhole with radtan or equidistant distortion is supported.
    Raises InputError naming file and line for anything malformed.
    """
    path = Path(path)
    data, line_of = load_yaml_with_lines(path)
    where = _Where(path, line_of)
    if not isinstance(data, dict) or not data:
        raise InputError(f"{path}: expected a mapping cam0: {{...}}, cam1: ... (a Kalibr camchain)")
    names = sorted(data.keys(), key=lambda k: (len(str(k)), str(k)))
    for k in names:
        if not (isinstance(k, str) and k.startswith("cam") and k[3:].isdigit()):
            raise InputError(f"{where(k)}: key {k!r} (expected cam0, cam1, ... in a Kalibr camchain)")
    if [int(k[3:]) for k in names] != list(range(len(names))):
        raise InputError(f"{path}: camera keys {names} (expected consecutive cam0, cam1, ...)")
    has_imu = ["T_cam_imu" in (data[k] or {}) for k in names]
    if any(has_imu) and not all(has_imu):
        missing = [k for k, h in zip(names, has_imu) if not h]
        raise InputError(f"{where(missing[0])}: {missing[0]} has no T_cam_imu while other cameras do")
    imucam = all(has_imu)
    cams: list[Camera] = []
    for i, k in enumerate(names):
        d = data[k]
        if not isinstance(d, dict):
            raise InputError(f"{where(k)}: {k} is not a mapping")
        for req in ("camera_model", "intrinsics", "distortion_model", "distortion_coeffs", "resolution"):
            if req not in d:
                raise InputError(f"{where(k)}: {k} has no {req}")
        if str(d["camera_model"]) != "pinhole":
            raise InputError(f"{where(k, 'camera_model')}: camera_model {d['camera_model']!r} "
                             f"(only pinhole is supported; omni/eucm/ds are not)")
        model = model_from_distortion(d["distortion_model"], where=f"{where(k, 'distortion_model')}: ")
        intr = _numbers(d["intrinsics"], 4, where(k, "intrinsics"), "intrinsics")
        dist = _numbers(d["distortion_coeffs"], _N_DIST[model], where(k, "distortion_coeffs"), "distortion_coeffs")
        res = _numbers(d["resolution"], 2, where(k, "resolution"), "resolution")
        T_rel = None
        if i > 0:
            if "T_cn_cnm1" not in d:
                if not imucam:
                    raise InputError(f"{where(k)}: {k} has no T_cn_cnm1 (needed without T_cam_imu)")
            else:
                T_rel = _matrix4(d["T_cn_cnm1"], where(k, "T_cn_cnm1"), "T_cn_cnm1")
        if imucam:
            T_BS = invert_T(_matrix4(d["T_cam_imu"], where(k, "T_cam_imu"), "T_cam_imu"))
            ts = d.get("timeshift_cam_imu", 0.0)
            time_offset = _numbers([ts], 1, where(k, "timeshift_cam_imu"), "timeshift_cam_imu")[0]
            reference = "body"
        else:
            T_BS = np.eye(4) if i == 0 else cams[-1].T_BS @ invert_T(T_rel)
            time_offset = None
            reference = "cam0"
        if imucam and T_rel is not None:
            # T_cn_cnm1 must agree with inv(T_BS[n]) @ T_BS[n-1]
            implied = invert_T(T_BS) @ cams[-1].T_BS
            dR = rotation_angle(implied[:3, :3].T @ T_rel[:3, :3])
            dt = float(np.linalg.norm(implied[:3, 3] - T_rel[:3, 3]))
            if dR > _CHAIN_MAX_ROTATION_RAD or dt > _CHAIN_MAX_TRANSLATION_M:
                raise InputError(
                    f"{where(k, 'T_cn_cnm1')}: T_cn_cnm1 disagrees with the T_cam_imu of {names[i-1]} and {k} "
                    f"by {math.degrees(dR):.4g} deg / {dt*1000:.4g} mm (expected a consistent camchain-imucam)")
        overlaps = d.get("cam_overlaps")
        cams.append(Camera(
            name=k, model=model, intrinsics=intr, distortion=dist, resolution=[int(r) for r in res],
            T_BS=T_BS, time_offset_s=time_offset, rostopic=d.get("rostopic"),
            cam_overlaps=None if overlaps is None else [int(j) for j in overlaps],
            reference=reference,
        ))
    return cams


# ----------------------------------------------------------------------------------------------
# mrcal .cameramodel


def _mrcal():
    # mrcal's numpysane imports distutils, which a venv's setuptools hands to its own copy through
    # an import hook installed at start-up, importing most of setuptools (a quarter of a second).
    # Python's own distutils (gone in 3.12) is enough for the version comparison numpysane makes;
    # its deprecation warning is for the importer.
    if sys.version_info < (3, 12) and "distutils" not in sys.modules:
        try:
            import _distutils_hack

            _distutils_hack.remove_shim()
        except (ImportError, AttributeError):
            pass
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            import mrcal
    except ImportError as e:  # pragma: no cover - Debian's python3-mrcal is a dependency
        raise InputError(f"the mrcal Python module is needed for .cameramodel files ({e}); "
                         f"use Debian's /usr/bin/python3 with python3-mrcal") from None
    return mrcal


def write_mrcal_cameramodel(path, camera, note: str | None = None) -> None:
    """Write one camera as an mrcal .cameramodel (LENSMODEL_OPENCV4 for pinhole-radtan).

    camera: Camera or dict (module docstring). Extrinsics are rt_cam_ref with the body frame as
    reference: rt of inv(T_BS) (identity when T_BS is None). time_offset_s, if set, is stored in
    the extra key 'time_offset_s' (mrcal ignores keys it does not know). The layout is mrcal's
    own, at full precision; the result is checked by reading it back with mrcal.cameramodel.
    Raises InputError for pinhole-equi (mrcal 2.2 has no equidistant model). Atomic.
    """
    mrcal = _mrcal()
    path = Path(path)
    cam = as_camera(camera)
    if cam.model != "pinhole-radtan":
        raise InputError(f"camera {cam.name}: {cam.model} cannot be written as an mrcal .cameramodel "
                         f"(mrcal 2.2 has no equidistant / Kannala-Brandt lens model); use Kalibr's camchain")
    T = np.eye(4) if cam.T_BS is None else cam.T_BS
    cam_from_ref = invert_T(T)
    rt = mrcal.rt_from_Rt(np.vstack([cam_from_ref[:3, :3], cam_from_ref[:3, 3]]))
    intr = cam.intrinsics + cam.distortion
    lines = []
    for ln in (note or f"eurocalib: {cam.name}, reference frame = {cam.reference} (IMU body)").splitlines():
        lines.append("# " + ln)
    lines += [
        "{",
        "    'lensmodel':  'LENSMODEL_OPENCV4',",
        "",
        "    # intrinsics are fx,fy,cx,cy,distortion0,distortion1,....",
        "    'intrinsics': [" + ", ".join(_fmt(v) for v in intr) + "],",
        "",
        "    # extrinsics are rt_fromref",
        "    'extrinsics': [" + ", ".join(_fmt(v) for v in rt) + "],",
        "",
        f"    'imagersize': [{cam.resolution[0]}, {cam.resolution[1]}],",
    ]
    if cam.time_offset_s is not None:
        lines += ["", "    # eurocalib: t_body = t_cam + time_offset_s",
                  f"    'time_offset_s': {_fmt(cam.time_offset_s)},"]
    lines += ["}", ""]
    text = "\n".join(lines)
    try:  # validate with mrcal itself before writing
        import io

        mrcal.cameramodel(io.StringIO(text))
    except Exception as e:  # pragma: no cover - would be a bug here
        raise RuntimeError(f"mrcal rejects the model written for {cam.name}: {e}") from e
    write_atomic(path, text)


def read_mrcal_cameramodel(path, name: str | None = None) -> Camera:
    """Read an mrcal .cameramodel as a Camera (name defaults to the file stem).

    Supports LENSMODEL_OPENCV4 (= pinhole-radtan) and, read-only, LENSMODEL_PINHOLE (zero
    distortion) and LENSMODEL_OPENCV5/8 when their extra coefficients are all zero. Other models
    raise InputError. T_BS = inverse of the rt_cam_ref extrinsics (reference = body).
    """
    mrcal = _mrcal()
    path = Path(path)
    try:
        m = mrcal.cameramodel(str(path))
    except Exception as e:
        raise InputError(f"{path}: not a readable mrcal .cameramodel ({e})") from None
    lensmodel, intr = m.intrinsics()
    intr = [float(v) for v in intr]
    if lensmodel == "LENSMODEL_OPENCV4":
        dist = intr[4:8]
    elif lensmodel == "LENSMODEL_PINHOLE":
        dist = [0.0, 0.0, 0.0, 0.0]
    elif lensmodel in ("LENSMODEL_OPENCV5", "LENSMODEL_OPENCV8") and all(v == 0.0 for v in intr[8:]):
        dist = intr[4:8]
    else:
        raise InputError(f"{path}: lens model {lensmodel} (expected LENSMODEL_OPENCV4: pinhole with "
                         f"radial-tangential k1 k2 p1 p2)")
    Rt_toref = m.extrinsics_Rt_toref()  # body_from_cam, 4x3: R stacked on t
    T_BS = np.eye(4)
    T_BS[:3, :3] = Rt_toref[:3]
    T_BS[:3, 3] = Rt_toref[3]
    time_offset = None
    try:
        raw = ast.literal_eval(path.read_text())
        if isinstance(raw, dict) and "time_offset_s" in raw:
            time_offset = float(raw["time_offset_s"])
    except (ValueError, SyntaxError, TypeError):
        pass
    return Camera(
        name=name or path.name.split(".")[0], model="pinhole-radtan", intrinsics=intr[:4],
        distortion=dist, resolution=[int(v) for v in m.imagersize()], T_BS=T_BS,
        time_offset_s=time_offset,
    )


# ----------------------------------------------------------------------------------------------
# EuRoC sensor.yaml (cameras): parsed by the io layer (calib/io/sensor_yaml.h via eurocalib._core)


def camera_from_sensor_yaml(path, name: str | None = None) -> Camera:
    """A Camera from a camera sensor.yaml (EuRoC keys; optional time_offset_s), read by the io
    layer, which names file and line on errors. name defaults to the sensor's folder name."""
    from eurocalib import _core

    path = Path(path)
    s = _core.read_sensor_yaml(str(path))
    if not s.intrinsics:
        raise InputError(f"{path}: camera sensor.yaml has no intrinsics")
    return camera_from_sensor(s, name or path.parent.name, path)


def camera_from_sensor(s, name: str, path) -> Camera:
    """A Camera from a parsed camera sensor.yaml (_core.SensorYaml with intrinsics); path for messages."""
    if (s.camera_model or "pinhole") != "pinhole":
        raise InputError(f"{path}: camera_model {s.camera_model!r} (only pinhole is supported)")
    for what, missing in (("distortion_model", not s.distortion_model),
                          ("distortion_coefficients", not s.distortion_coefficients),
                          ("resolution", s.resolution is None)):
        if missing:
            raise InputError(f"{path}: camera sensor.yaml has intrinsics but no {what}")
    return Camera(name=name, model=model_from_distortion(s.distortion_model, f"{path}: "),
                  intrinsics=list(s.intrinsics), distortion=list(s.distortion_coefficients),
                  resolution=list(s.resolution), T_BS=np.array(s.T_BS, dtype=float), time_offset_s=s.time_offset_s)


def format_sensor_yaml_camera(camera, comment: str | None = None, rate_hz: float | None = None) -> str:
    """A camera sensor.yaml (EuRoC keys, full precision) for a Camera, by the io layer's writer."""
    from eurocalib import _core

    c = as_camera(camera)
    s = _core.SensorYaml()
    s.sensor_type = "camera"
    s.comment = comment or c.name
    s.T_BS = np.eye(4) if c.T_BS is None else c.T_BS
    if rate_hz is not None:
        s.rate_hz = float(rate_hz)
    s.resolution = list(c.resolution)
    s.camera_model = "pinhole"
    s.intrinsics = list(c.intrinsics)
    s.distortion_model = c.euroc_distortion_model
    s.distortion_coefficients = list(c.distortion)
    s.time_offset_s = c.time_offset_s
    return _core.format_sensor_yaml(s)
