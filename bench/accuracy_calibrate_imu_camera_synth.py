"""Accuracy sweep: calibrate-imu-camera against the truth of `synth --scenario imu_april` at the
target length (60 s, two cameras, EuRoC IMU noise), over several seeds, with the generator's
offset (a few ms) and 0.3 s more (camera stamps shifted by -0.3 s). Detections are the true corner
projections plus 0.3 px Gaussian noise, the real EuRoC detections' residual level (no images are
rendered, so a run takes about a minute). Prints per run and camera the errors and the errors in
units of the reported standard deviation; exit 1 if an error exceeds the accuracy limits (0.03 deg,
2 mm, 0.1 ms) or 3 reported standard deviations.
Usage: accuracy_calibrate_imu_camera_synth.py [--seeds 1,2,3] [--duration 60]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
PIXEL_NOISE_PX = 0.3
LIMITS = {"rotation_deg": 0.03, "translation_mm": 2.0, "offset_ms": 0.1}


def one_run(tmp: Path, seed: int, shift: float, duration: float) -> list[dict]:
    from eurocalib import camera_imu, synthetic

    seq = tmp / f"seq_{seed}"
    if not seq.exists():
        synthetic.generate(seq, "imu_april", seed=seed, duration=duration, images=False)
    det = synthetic.noisy_detections(seq, tmp / f"det_{seed}_{shift}", sigma_px=PIXEL_NOISE_PX, seed=seed,
                                     shift_s=shift)
    problem = camera_imu.load_problem(seq, seq / "target.yaml", detections=det, intrinsics_from=seq / "truth",
                                      cameras=["cam0", "cam1"])
    t = time.perf_counter()
    gravity = float(np.linalg.norm(synthetic.read_truth(seq)["gravity_world"]))  # what synth simulated with
    result = camera_imu.calibrate(problem, gravity_magnitude=gravity)
    wall = time.perf_counter() - t
    report = camera_imu.build_report(problem, result)
    return [{"seed": seed, "shift_s": shift, **e, "status": report["status"], "wall_s": wall,
             "model_check_statistic": report["imu"]["model_check"]["statistic"]}
            for e in camera_errors(seq, report, shift)]


def camera_errors(seq: Path, report: dict, shift: float = 0.0) -> list[dict]:
    """Each camera's T_BS and time-offset error in a calibrate-imu-camera REPORT against the truth of
    the synth sequence SEQ (whose camera stamps were shifted by -SHIFT s), absolute and in units of
    the reported standard deviations."""
    from eurocalib import geometry
    from eurocalib.io import dataset

    rows = []
    for cam in report["cameras"]:
        truth = dataset.read_sensor_yaml(str(seq / "truth" / "mav0" / cam["name"] / "sensor.yaml"))
        T, Tt = np.array(cam["T_BS"]), np.array(truth.T_BS)
        rot = float(geometry.rotation_difference_deg(T[:3, :3], Tt[:3, :3]))
        trans = 1e3 * float(np.linalg.norm(T[:3, 3] - Tt[:3, 3]))
        off = 1e3 * abs(cam["time_offset_s"] - (truth.time_offset_s + shift))
        rows.append({"camera": cam["name"], "rotation_deg": rot, "translation_mm": trans, "offset_ms": off,
                     "rotation_sigmas": rot / cam["rotation_std_deg"],
                     "translation_sigmas": trans / cam["translation_std_mm"],
                     "offset_sigmas": off / (1e3 * cam["time_offset_std_s"])})
    return rows


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--duration", type=float, default=60.0)
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT / "python"))
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        for seed in (int(s) for s in args.seeds.split(",")):
            for shift in (0.0, 0.3):
                for r in one_run(Path(tmp), seed, shift, args.duration):
                    bad = [k for k, lim in LIMITS.items() if r[k] > lim]
                    bad += [k for k in ("rotation_sigmas", "translation_sigmas", "offset_sigmas") if r[k] > 3.0]
                    bad += ["status"] if r["status"] != "ok" else []
                    ok &= not bad
                    print(f"seed {r['seed']} offset +{r['shift_s']:.1f} s {r['camera']}: "
                          f"rotation {r['rotation_deg']:.4f} deg ({r['rotation_sigmas']:.2f} sigma), "
                          f"translation {r['translation_mm']:.3f} mm ({r['translation_sigmas']:.2f} sigma), "
                          f"offset {r['offset_ms']:.4f} ms ({r['offset_sigmas']:.2f} sigma), "
                          f"IMU model score {r['model_check_statistic']:.1f}/15, solve {r['wall_s']:.1f} s"
                          + (f"  FAIL {bad}" if bad else ""), flush=True)
    print("all within the limits and 3 sigma" if ok else "some runs outside the limits")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
