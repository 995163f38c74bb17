"""Consistency of the stated uncertainty on real data: each recording cut in two at one instant,
each half calibrated on its own; the halves' difference against the combined stated std.

- calibrate-imu-camera on real imu_april (detections in detections/cam{0,1}, intrinsics from
  V1_01_easy_excerpt), cut after the first 36 s (IMU samples and detections at the same stamp):
  per camera and body axis, the T_BS translation difference |t_1 - t_2| against
  sqrt(std_1^2 + std_2^2), for the stated (correlation-robust) std and the white one.
- align-groundtruth on real V2_03_difficult cut into halves of 58.5 s: the marker T_BS
  translation per axis and the rotation difference Log(R_1 R_2^T) per body axis likewise.

- Basalt's published EuRoC calibration (../shared/data/references/basalt, euroc_ds_calib.json)
  against our calibrate-imu-camera fit of the whole imu_april recording, per model: the T_BS
  translation and rotation differences (Basalt states no uncertainty: a second opinion, not a truth).

Independent halves differ by about the combined std if it is honest; the target is every ratio
at most 3.5. Prints one row per quantity: difference, combined stated std, ratio, combined white
std, ratio. Exit 1 when a stated ratio exceeds --max-ratio (3.5).
--write PATH writes the same figures as a Markdown page (data_specs/consistency.md is this
script's output: regenerate it, never edit it by hand).
Usage: study_consistency_real.py [--imu-model auto|calibrated|scale-misalignment ...] [--skip-imu-april]
                           [--skip-v2-03] [--threads N] [--write PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("EUROCALIB_SHARED_DATA", ROOT.parent / "shared" / "data")) / "euroc"
AXES = "xyz"
# The page's sections, in order: (title, note, rows), each row a tuple of cells.
PAGE: list = []


def _section(title: str, note: str) -> list:
    rows: list = []
    PAGE.append((title, note, rows))
    return rows


def _row(name: str, diff: float, std: float, std_white: float, unit: str, rows: list | None = None) -> float:
    ratio, ratio_w = diff / std, diff / std_white
    print(f"  {name:28s} diff {diff:8.3f} {unit:3s}  stated std {std:7.3f} -> {ratio:5.2f}x   "
          f"white std {std_white:7.3f} -> {ratio_w:5.2f}x")
    if rows is not None:
        rows.append((name, f"{diff:.3f} {unit}", f"{std:.3f}", f"{ratio:.2f}", f"{std_white:.3f}", f"{ratio_w:.2f}",
                     "pass" if ratio <= 3.5 else "FAIL"))
    return ratio


HALVES_HEADER = ("quantity", "halves' difference", "combined stated std", "ratio", "combined white std",
                 "white ratio", "stated ratio <= 3.5")


def _basalt_T(index: int) -> np.ndarray | None:
    p = SHARED.parent / "references" / "basalt" / "euroc_ds_calib.json"
    if not p.is_file():
        return None
    from eurocalib import geometry

    v = json.loads(p.read_text())["value0"]["T_imu_cam"][index]
    T = np.eye(4)
    T[:3, :3] = geometry.quat_wxyz_to_rot([v["qw"], v["qx"], v["qy"], v["qz"]])
    T[:3, 3] = [v["px"], v["py"], v["pz"]]
    return T


def basalt(problem: dict, models: list[str], threads: int) -> None:
    """Our fit of the whole recording, per model, against Basalt's published T_imu_cam."""
    from eurocalib import camera_imu, geometry

    rows = _section("Basalt's published calibration against ours (imu_april, whole recording)",
                    "Basalt's euroc_ds_calib.json T_imu_cam against our T_BS of the same cameras; Basalt states "
                    "no uncertainty, and its fit used other data and another camera model: a second opinion.")
    for model in models:
        wall = time.perf_counter()
        r = camera_imu.calibrate(problem, imu_model=model, num_threads=threads)
        print(f"imu_april whole, --imu-model {model}: chose {r.imu_model}, {time.perf_counter() - wall:.1f} s")
        for i, c in enumerate(r.cameras):
            Tb = _basalt_T(i)
            if Tb is None:
                print("skipped: Basalt's calibration not found")
                return
            T = np.asarray(c["T_BS"])
            d_mm = 1e3 * np.linalg.norm(T[:3, 3] - Tb[:3, 3])
            d_deg = geometry.rotation_difference_deg(T[:3, :3], Tb[:3, :3])
            std_mm = 1e3 * float(np.linalg.norm(c["translation_std_m"]))
            print(f"  {c['name']}: {d_mm:.2f} mm, {d_deg:.3f} deg from Basalt's (stated std {std_mm:.2f} mm)")
            rows.append((f"{c['name']}, --imu-model {model} (chose {r.imu_model})", f"{d_mm:.2f} mm",
                         f"{d_deg:.3f} deg", f"{std_mm:.2f} mm"))


def _cut_problem(problem: dict, lo_ns: int, hi_ns: int) -> dict:
    """The camera-IMU problem restricted to stamps in [lo_ns, hi_ns) (IMU and camera clocks alike)."""
    t = problem["imu_t_ns"]
    k = (t >= lo_ns) & (t < hi_ns)
    out = dict(problem, imu_t_ns=t[k], imu_line=problem["imu_line"][k], gyro=problem["gyro"][k],
               accel=problem["accel"][k])
    cams = []
    for c in problem["cameras"]:
        j = (c["t_ns"] >= lo_ns) & (c["t_ns"] < hi_ns)
        cams.append(dict(c, t_ns=c["t_ns"][j], corner_id=c["corner_id"][j], uv=c["uv"][j]))
    out["cameras"] = cams
    return out


def imu_april(models: list[str], threads: int) -> float:
    from eurocalib import camera_imu

    d = SHARED / "imu_april"
    if not (d / "mav0" / "imu0" / "data.csv").is_file():
        print(f"skipped: real data not found at {d}")
        return 0.0
    problem = camera_imu.load_problem(d, d / "april_6x6.yaml", detections=d / "detections",
                                      intrinsics_from=SHARED / "V1_01_easy_excerpt", cameras=["cam0", "cam1"])
    t0 = int(problem["imu_t_ns"][0])
    cut = t0 + 36_000_000_000
    worst = 0.0
    for model in models:
        rows = _section(f"imu_april camera-IMU halves, --imu-model {model}",
                        "calibrate-imu-camera on the first 36 s and on the rest (intrinsics from V1_01_easy_excerpt): "
                        "per camera and body axis, the halves' T_BS translation difference against the combined "
                        "std of the two halves, correlation-robust (stated) and white.")
        halves = []
        for lo, hi in ((t0, cut), (cut, np.iinfo(np.int64).max)):
            wall = time.perf_counter()
            r = camera_imu.calibrate(_cut_problem(problem, lo, hi), imu_model=model, num_threads=threads)
            halves.append(r)
            print(f"imu_april [{(lo - t0) * 1e-9:.0f} s, {'end' if hi > cut else f'{(hi - t0) * 1e-9:.0f} s'}), "
                  f"--imu-model {model}: chose {r.imu_model}, {time.perf_counter() - wall:.1f} s, status {r.status}; "
                  f"score test {r.raw['imu_model_score']:.1f} (white {r.raw['imu_model_score_white']:.1f}) on "
                  f"{r.raw['imu_model_score_dof']} dof; bandwidth {r.raw['covariance_bandwidth_s']:.3f} s, "
                  f"autocorrelation gyro {r.raw['gyro_residual_autocorrelation']:.2f} accel "
                  f"{r.raw['accel_residual_autocorrelation']:.2f} "
                  + " ".join(f"{c['name']} {c['residual_autocorrelation']:.2f}" for c in r.cameras))
        a, b = halves
        print(f"imu_april halves, --imu-model {model} ({a.imu_model} / {b.imu_model}): T_BS translation")
        for ca, cb in zip(a.cameras, b.cameras):
            dt = np.abs(np.asarray(ca["T_BS"])[:3, 3] - np.asarray(cb["T_BS"])[:3, 3]) * 1e3
            s = np.hypot(ca["translation_std_m"], cb["translation_std_m"]) * 1e3
            sw = np.hypot(ca["translation_std_white_m"], cb["translation_std_white_m"]) * 1e3
            for k in range(3):
                worst = max(worst, _row(f"{ca['name']} t_{AXES[k]}", dt[k], s[k], sw[k], "mm", rows))
            dt_o = abs(ca["time_offset_s"] - cb["time_offset_s"]) * 1e3
            _row(f"{ca['name']} time offset", dt_o, np.hypot(ca["time_offset_std_s"], cb["time_offset_std_s"]) * 1e3,
                 np.hypot(ca["time_offset_std_white_s"], cb["time_offset_std_white_s"]) * 1e3, "ms", rows)
    basalt(problem, models, threads)
    return worst


def _cut_csv(src: Path, dst: Path, lo_ns: int, hi_ns: int) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    with open(src) as f, open(dst, "w") as g:
        for line in f:
            if line.startswith("#") or not line.strip():
                g.write(line)
                continue
            t = int(line.split(",", 1)[0])
            if lo_ns <= t < hi_ns:
                g.write(line)


def v2_03(threads: int) -> float:
    from eurocalib import geometry, groundtruth

    d = SHARED / "V2_03_difficult"
    if not (d / "mav0" / "imu0" / "data.csv").is_file():
        print(f"skipped: real data not found at {d}")
        return 0.0
    with open(d / "mav0" / "imu0" / "data.csv") as f:
        t0 = next(int(line.split(",", 1)[0]) for line in f if line.strip() and not line.startswith("#"))
    cut = t0 + 58_500_000_000
    halves = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, (lo, hi) in enumerate(((t0, cut), (cut, np.iinfo(np.int64).max))):
            h = Path(tmp) / f"half{i}"
            for s in ("imu0", "vicon0"):
                (h / "mav0" / s).mkdir(parents=True)
                shutil.copy(d / "mav0" / s / "sensor.yaml", h / "mav0" / s / "sensor.yaml")
                _cut_csv(d / "mav0" / s / "data.csv", h / "mav0" / s / "data.csv", lo, hi)
            wall = time.perf_counter()
            r = groundtruth.align(h, sensor="vicon0", threads=threads)
            rc = r.residual_correlation
            print(f"V2_03 half {i + 1}: {time.perf_counter() - wall:.1f} s, {'usable' if r.usable else 'UNTRUSTED'}; "
                  f"bandwidth {rc['bandwidth_s']:.3f} s, autocorrelation imu {rc['imu']:.2f} tracker position "
                  f"{rc['tracker_position']:.2f} rotation {rc['tracker_rotation']:.2f}")
            halves.append(r)
    a, b = halves
    print("V2_03 halves: marker T_BS")
    rows = _section("V2_03 ground-truth halves (align-groundtruth, default options)",
                    "align-groundtruth on the two 58.5 s halves of V2_03_difficult: the marker T_BS translation and "
                    "rotation (about each body axis) differences against the combined std of the halves. |g| "
                    f"estimated: {a.gravity_magnitude['value_m_s2']:.4f} +- {a.gravity_magnitude['std_m_s2']:.4f} and "
                    f"{b.gravity_magnitude['value_m_s2']:.4f} +- {b.gravity_magnitude['std_m_s2']:.4f} m/s^2.")
    worst = 0.0
    dt = np.abs(a.T_BS[:3, 3] - b.T_BS[:3, 3]) * 1e3
    ca, cb = a.T_BS_covariance, b.T_BS_covariance
    wa, wb = a.T_BS_covariance_white, b.T_BS_covariance_white
    for k in range(3):
        worst = max(worst, _row(f"t_{AXES[k]}", dt[k], np.sqrt(ca[3 + k, 3 + k] + cb[3 + k, 3 + k]) * 1e3,
                                np.sqrt(wa[3 + k, 3 + k] + wb[3 + k, 3 + k]) * 1e3, "mm", rows))
    # Left perturbation in the body frame: R_1 = Exp(d) R_2.
    dr = np.abs(np.degrees(geometry.rot_to_rotvec(a.T_BS[:3, :3] @ b.T_BS[:3, :3].T)))
    for k in range(3):
        worst = max(worst, _row(f"rotation about body {AXES[k]}", dr[k],
                                np.degrees(np.sqrt(ca[k, k] + cb[k, k])), np.degrees(np.sqrt(wa[k, k] + wb[k, k])),
                                "deg", rows))
    return worst


def write_page(path: Path, argv: list[str]) -> None:
    """The figures as Markdown (one table per section), staged and renamed into place."""
    lines = ["# Consistency of the stated uncertainty on real data", "",
             f"Written by `bench/study_consistency_real.py {' '.join(argv)}` on "
             f"{time.strftime('%Y-%m-%d', time.gmtime())}; regenerate it with that command, do not edit it by hand.",
             "Each recording is cut in two at one instant and each half solved on its own: independent halves "
             "differ by about the combined std of the two if the stated std is honest (the target: every stated "
             "ratio at most 3.5). The stated std is the correlation-robust sandwich; the white one takes the "
             "residuals as independent (README, \"What a stated uncertainty means\").", ""]
    for title, note, rows in PAGE:
        lines += [f"## {title}", "", note, ""]
        header = HALVES_HEADER if rows and len(rows[0]) == len(HALVES_HEADER) else (
            "camera, model", "translation difference", "rotation difference", "our stated std (norm)")
        lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        lines.append("")
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text("\n".join(lines))
    tmp.replace(path)
    print(f"wrote {path}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--imu-model", action="append", choices=["auto", "calibrated", "scale-misalignment"],
                    help="camera-IMU models to run (repeatable; default: auto, the command's default)")
    ap.add_argument("--skip-imu-april", action="store_true")
    ap.add_argument("--skip-v2-03", action="store_true")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--max-ratio", type=float, default=3.5)
    ap.add_argument("--write", type=Path, metavar="PATH", help="also write the figures as a Markdown page")
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT / "python"))
    worst = 0.0
    if not args.skip_imu_april:
        worst = max(worst, imu_april(args.imu_model or ["auto"], args.threads))
    if not args.skip_v2_03:
        worst = max(worst, v2_03(args.threads))
    print(f"worst stated ratio {worst:.2f} (target <= {args.max_ratio})")
    if args.write:
        write_page(args.write, sys.argv[1:])
    return 0 if worst <= args.max_ratio else 1


if __name__ == "__main__":
    sys.exit(main())
