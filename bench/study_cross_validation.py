"""Real-data consistency figures of --cross-validate (not a unit test: minutes of solves).

imu_april (72 s, two cameras, detections in imu_april/detections, intrinsics from V1_01_easy_excerpt):
  - a plain default run (--imu-model auto, the score test) and its wall time;
  - the halves of both IMU models, with the held-out prediction that picks one (both candidates'
    held-out costs, the halves' T_BS differences against their stated stds), the cross-validated
    run's wall time against the plain one's;
  - the check that the IMU model prediction picks has halves no further apart than the
    calibrated model's (+0.5 mm), and the distance of both models' full fits to Basalt's published
    EuRoC calibration (references/basalt/euroc_ds_calib.json, T_imu_cam = T_BS).
V2_03_difficult (vicon0): align-groundtruth's halves, the marker T_BS and offsets against their
stated stds.
Prints the figures so they can be quoted; exit 1 when the model check fails.
Usage: study_cross_validation.py [--skip-groundtruth] [--skip-imu-camera] [--jobs N]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("EUROCALIB_SHARED_DATA", ROOT.parent / "shared" / "data"))


def _groups(c: dict) -> str:
    out = []
    for key, unit in (("rotation", "deg"), ("translation", "mm"), ("time_offset", "ms")):
        g = c.get(key)
        if g is None:
            continue
        d = " ".join(f"{v:+.3f}" for v in g[f"difference_{unit}"])
        s = " ".join(f"{v:.3f}" for v in g[f"difference_std_{unit}"])
        n = " ".join(f"{v:.1f}" for v in g["n_sigma"])
        out.append(f"    {key:<11} diff [{d}] {unit}, std [{s}], n-sigma [{n}] -> {'pass' if g['passed'] else 'FAIL'}")
    return "\n".join(out)


def _basalt(name: str):
    p = SHARED / "references" / "basalt" / "euroc_ds_calib.json"
    if not p.is_file():
        return None
    v = json.loads(p.read_text())["value0"]["T_imu_cam"][int(name[-1])]
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat([v["qx"], v["qy"], v["qz"], v["qw"]]).as_matrix()
    T[:3, 3] = [v["px"], v["py"], v["pz"]]
    return T


def imu_camera(jobs: int) -> bool:
    from eurocalib import camera_imu, cross_validation

    d = SHARED / "euroc" / "imu_april"
    if not (d / "mav0" / "imu0" / "data.csv").is_file():
        print(f"skipped: {d} not found")
        return True
    problem = camera_imu.load_problem(d, d / "april_6x6.yaml", detections=d / "detections",
                                      intrinsics_from=SHARED / "euroc" / "V1_01_easy_excerpt")
    opts = dict(num_threads=1)
    t = time.perf_counter()
    plain = camera_imu.calibrate(problem, imu_model="auto", **opts)
    t_plain = time.perf_counter() - t
    print(f"imu_april plain run (auto, score test): {t_plain:.1f} s, model {plain.imu_model}, "
          f"score chi^2 {plain.raw['imu_model_score']:.0f} on {plain.raw['imu_model_score_dof']} dof")
    t = time.perf_counter()
    cv = cross_validation.camera_imu_cross_validate(problem, jobs=jobs, predict_model=True, **opts)
    t_cv = time.perf_counter() - t
    chosen = cv["imu_model"]
    t = time.perf_counter()
    full = camera_imu.calibrate(problem, imu_model=chosen, **opts)
    t_full = time.perf_counter() - t
    print(f"cross-validated run: halves and held-out solves {t_cv:.1f} s (jobs {jobs}) + full solve {t_full:.1f} s "
          f"= {t_cv + t_full:.1f} s, {(t_cv + t_full) / t_plain:.2f}x the plain run")
    sel = cv["selection"]
    print(f"IMU model by prediction: {chosen}: {sel['reason']}")
    for m, f in sel["candidates"].items():
        print(f"  {m}: held-out cost first->second {f['held_out_cost'][0]}, second->first {f['held_out_cost'][1]}, "
              f"total {f['held_out_cost_total']}; halves' lever arms {f['halves_translation_difference_mm']} mm apart "
              f"(std {f['halves_translation_difference_std_mm']}), worst n-sigma {f['halves_n_sigma_max']}")
        for c in cv["candidates"][m]["cameras"] or []:
            print(f"  {m} {c['name']}: halves' T_BS {c['translation']['difference_norm_mm']:.2f} mm / "
                  f"{c['rotation']['difference_norm_deg']:.3f} deg apart")
            print(_groups(c))
    report = camera_imu.build_report(problem, full)
    warnings = cross_validation.apply_to_camera_imu_report(report, cv)
    for w in warnings:
        print(f"  warning: {w}")
    for c in report["cameras"]:
        print(f"  {c['name']} stds {c['std_source']}: translation {np.round(c['translation_axis_std_mm'], 3)} mm "
              f"(stated {np.round(c['std_stated']['translation_axis_std_mm'], 3)})")
    other = "scale-misalignment" if chosen == "calibrated" else "calibrated"
    fits = {chosen: full, "auto": plain}
    for m, r in fits.items():
        for c in r.cameras:
            B = _basalt(c["name"])
            if B is not None:
                print(f"  {m} full fit {c['name']}: {1e3 * np.linalg.norm(np.asarray(c['T_BS'])[:3, 3] - B[:3, 3]):.2f} mm "
                      f"from Basalt's T_imu_cam")
    dc = sel["candidates"]["calibrated"]["halves_translation_difference_mm"]
    dm = sel["candidates"][chosen]["halves_translation_difference_mm"]
    ok = dm is not None and dc is not None and dm <= dc + 0.5
    print(f"check: the chosen model's halves {dm:.2f} mm apart <= calibrated's {dc:.2f} mm + 0.5 mm: "
          f"{'pass' if ok else 'FAIL'} (the other candidate, {other}: "
          f"{sel['candidates'][other]['halves_translation_difference_mm']:.2f} mm)")
    return ok


def groundtruth(jobs: int) -> bool:
    from eurocalib import cross_validation
    from eurocalib import groundtruth as gt

    d = SHARED / "euroc" / "V2_03_difficult"
    if not (d / "mav0" / "imu0" / "data.csv").is_file():
        print(f"skipped: {d} not found")
        return True
    t = time.perf_counter()
    r = gt.align(d, sensor="vicon0")
    t_plain = time.perf_counter() - t
    t = time.perf_counter()
    cv = cross_validation.groundtruth_cross_validate(d, jobs=jobs, sensor="vicon0")
    t_cv = time.perf_counter() - t
    print(f"V2_03 vicon0: plain alignment {t_plain:.1f} s, halves {t_cv:.1f} s (jobs {jobs}); blocks "
          f"{[b['status'] for b in cv['blocks']]}")
    m = cv["marker"]
    if m is None:
        print("  a half did not solve: " + "; ".join(p for b in cv["blocks"] for p in b["problems"]))
        return False
    print(f"  halves' marker T_BS {m['translation']['difference_norm_mm']:.2f} mm / "
          f"{m.get('rotation', {}).get('difference_norm_deg', float('nan')):.3f} deg apart")
    print(_groups(m))
    report = gt.build_report(r)
    for w in cross_validation.apply_to_groundtruth_report(report, cv):
        print(f"  warning: {w}")
    print(f"  stds {report['std_source']}: translation {np.round(report['T_BS_translation_std_mm'], 3)} mm (stated "
          f"{np.round(report['std_stated']['T_BS_translation_std_mm'], 3)}), rotation "
          f"{np.round(report['T_BS_rotation_std_deg'], 4)} deg (stated "
          f"{np.round(report['std_stated']['T_BS_rotation_std_deg'], 4)})")
    return True


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--skip-groundtruth", action="store_true")
    ap.add_argument("--skip-imu-camera", action="store_true")
    ap.add_argument("--jobs", type=int, default=2, help="halves solved side by side (default 2)")
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT / "python"))
    ok = True
    if not args.skip_imu_camera:
        ok &= imu_camera(args.jobs)
    if not args.skip_groundtruth:
        ok &= groundtruth(args.jobs)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
