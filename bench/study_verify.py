"""What `eurocalib verify` must show, measured (not a unit test: minutes of solves).

Synthetic imu_april recordings (the generator's corner projections plus 0.3 px noise, EuRoC IMU
noise, two cameras; tests/test_verify.py's recipe):
  - five recordings with the exact truth written in as the calibration under test: every check
    (intrinsics, T_BS, time offset of both cameras: 6 per recording, 30 in all) and how many
    reject at 1 % (at most one is the promise; 0.3 are expected);
  - four injected errors in cam0, one at a time (2 mm translation, 0.1 deg rotation, 0.3 % focal
    length, 1 ms offset), three recordings each: whether the injected parameter is rejected (at
    least 11 of 12 is the promise), with its p-value and effect;
  - run time: one verify run against one calibrate-imu-camera run on the same recording and the
    same options (at most 2x is the promise).
Synthetic vicon_room flights that ship a ground truth (tests/test_verify.py's
flight_with_groundtruth), the groundtruth check on one free fit per flight:
  - five flights with the exact truth as the shipped ground truth (at most one rejection);
  - three injected errors, one at a time (the positions moved by a 5 mm body-frame lever arm,
    the stamps 3 ms late, the orientations turned 0.3 deg in the body frame), three flights
    each: all nine rejected.
Prints the tables; exit 1 when a promise fails.
Usage: study_verify.py [--duration S] [--first-seed N] [--part all|cameras|groundtruth]
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

ERRORS = {"translation": "T_BS", "rotation": "T_BS", "focal": "intrinsics", "offset": "time_offset"}


def recording(tmp: Path, seed: int, duration: float):
    from test_calibrate_imu_camera_synth import _gravity, _make

    d = tmp / f"seed{seed}"
    d.mkdir()
    seq, det = _make(d, 0.0, seed, duration=duration)
    return seq, det, float(_gravity(seq))


def _p(c: dict) -> float:
    return math.nan if c["p_value"] is None else c["p_value"]


def run_verify(seq, det, cal, gravity, intrinsics=True):
    from eurocalib import verify

    return verify.verify(seq, cal, target=seq / "target.yaml", detections=det, cameras=["cam0", "cam1"],
                         gravity=gravity, imu_model="calibrated", intrinsics=intrinsics)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=12.0, help="recording length in s (default 12)")
    ap.add_argument("--first-seed", type=int, default=101)
    ap.add_argument("--flight-duration", type=float, default=20.0, help="ground-truth flights' length in s (default 20)")
    ap.add_argument("--part", choices=("all", "cameras", "groundtruth"), default="all")
    args = ap.parse_args()
    ok = True
    if args.part in ("all", "groundtruth"):
        ok &= groundtruth_study(args.first_seed, args.flight_duration)
    if args.part in ("all", "cameras"):
        ok &= camera_study(args)
    print("\nall promises kept" if ok else "\nA PROMISE FAILED")
    return 0 if ok else 1


def groundtruth_study(first_seed: int, duration: float) -> bool:
    from test_verify import GT_ERRORS, flight_with_groundtruth, injected_groundtruth

    from eurocalib import groundtruth
    from eurocalib.verify import gt, tracker

    print(f"groundtruth check: five vicon_room flights of {duration:g} s, one free fit each")
    print(f"{'seed':>5} {'shipped':<10} {'chi2':>8} {'dof':>3} {'p':>9} {'verdict':<10} "
          f"{'rot deg':>8} {'t mm':>6} {'dt ms':>7} {'max sigma':>9} {'pos RMSE mm':>11} {'rot RMSE deg':>12}")
    truth_rejected, caught, cases = 0, 0, 0
    with tempfile.TemporaryDirectory(prefix="study-verify-gt-") as tmp:
        for i, seed in enumerate(range(first_seed, first_seed + 5)):
            seq, g = flight_with_groundtruth(Path(tmp) / f"seed{seed}", seed, duration)
            r = tracker.fit(seq, "vicon0", gravity=g)
            shipped = groundtruth.read_shipped_groundtruth(r)
            for error in (None, *GT_ERRORS) if i < 3 else (None,):
                c, _ = gt.check_groundtruth(r, injected_groundtruth(shipped, error))
                d, e = c["difference"], c["effect"]
                if error is None:
                    truth_rejected += c["verdict"] == "rejected"
                else:
                    cases += 1
                    caught += c["verdict"] == "rejected"
                print(f"{seed:>5} {error or 'truth':<10} {c['statistic'] or math.nan:8.3g} {c['dof'] or 0:>3} "
                      f"{_p(c):9.3g} {c['verdict']:<10} {d.get('rotation_deg') or math.nan:8.3f} "
                      f"{d.get('translation_mm', math.nan):6.2f} {d.get('time_offset_ms', math.nan):7.3f} "
                      f"{d.get('n_sigma_max') or math.nan:9.3g} {e.get('position_rmse_mm', math.nan):11.3f} "
                      f"{e.get('rotation_rmse_deg', math.nan):12.4f}")
    print(f"-> exact truth: {truth_rejected} of 5 rejected (promise: at most 1); injected: {caught} of {cases} "
          "rejected (promise: all)")
    return truth_rejected <= 1 and caught == cases


def camera_study(args) -> bool:
    from test_verify import injected_calibration

    ok = True
    with tempfile.TemporaryDirectory(prefix="study-verify-") as tmp:
        tmp = Path(tmp)
        recs = {s: recording(tmp, s, args.duration) for s in range(args.first_seed, args.first_seed + 5)}
        print(f"truth as the calibration: {len(recs)} recordings of {args.duration:g} s")
        print(f"{'seed':>5} {'sensor':<6} {'parameter':<12} {'p':>9} {'verdict':<11} effect")
        rejections, total = 0, 0
        for seed, (seq, det, g) in recs.items():
            cal = injected_calibration(seq, tmp / f"truth{seed}", None)
            r = run_verify(seq, det, cal, g)
            for c in r["checks"]:
                total += 1
                rejections += c["verdict"] == "rejected"
                e = c["effect"]
                eff = e.get("reprojection_px_p95", e.get("motion_px_p95"))
                print(f"{seed:>5} {c['sensor']:<6} {c['parameter']:<12} {_p(c):9.3g} "
                      f"{c['verdict']:<11} {'' if eff is None else f'{eff:.3g} px'}")
        print(f"-> {rejections} of {total} checks rejected at 1 % (promise: at most 1; expected 0.01 x {total})")
        ok &= rejections <= 1

        print("\ninjected errors in cam0, three recordings each")
        print(f"{'error':<12} {'seed':>5} {'parameter':<12} {'p':>9} {'verdict':<9} difference / effect")
        caught, cases = 0, 0
        seeds = list(recs)[:3]
        for error, parameter in ERRORS.items():
            for seed in seeds:
                seq, det, g = recs[seed]
                cal = injected_calibration(seq, tmp / f"{error}{seed}", error)
                r = run_verify(seq, det, cal, g, intrinsics=error == "focal")
                c = next(c for c in r["checks"] if c["sensor"] == "cam0" and c["parameter"] == parameter)
                cases += 1
                caught += c["verdict"] == "rejected"
                d, e = c["difference"], c["effect"]
                what = {"translation": f"{d.get('translation_mm', 0):.2f} mm, {e.get('position_mm_at_1m', 0):.2f} mm at 1 m",
                        "rotation": f"{d.get('rotation_deg', 0):.3f} deg, {e.get('position_mm_at_5m', 0):.2f} mm at 5 m, "
                                    f"{e.get('reprojection_px_p95') or 0:.2f} px p95",
                        "focal": f"{d.get('focal_percent', 0):.3f} % focal, {e.get('reprojection_px_p95') or 0:.2f} px p95",
                        "offset": f"{d.get('time_offset_ms', 0):.3f} ms, {e.get('motion_px_p95', 0):.2f} px of motion p95"}[error]
                print(f"{error:<12} {seed:>5} {parameter:<12} {_p(c):9.3g} {c['verdict']:<9} {what}")
        print(f"-> {caught} of {cases} injected errors rejected (promise: at least 11 of 12)")
        ok &= caught >= 11

        print("\nrun time on one recording (same options, one thread)")
        from eurocalib import camera_imu

        seq, det, g = recs[seeds[0]]
        cal = injected_calibration(seq, tmp / "timing", None)
        t = time.perf_counter()
        problem = camera_imu.load_problem(seq, seq / "target.yaml", detections=det, intrinsics_from=cal,
                                          cameras=["cam0", "cam1"])
        camera_imu.calibrate(problem, imu_model="calibrated", gravity_magnitude=g, num_threads=1)
        t_cal = time.perf_counter() - t
        t = time.perf_counter()
        r = run_verify(seq, det, cal, g)
        t_ver = time.perf_counter() - t
        stages = ", ".join(f"{k} {v:.1f} s" for k, v in r["seconds"].items())
        print(f"calibrate-imu-camera {t_cal:.1f} s, verify {t_ver:.1f} s ({stages}): ratio {t_ver / t_cal:.2f} "
              f"(promise: at most 2)")
        ok &= t_ver <= 2.0 * t_cal
        shutil.rmtree(tmp / "timing", ignore_errors=True)
    return ok


if __name__ == "__main__":
    np.seterr(all="ignore")
    sys.exit(main())
