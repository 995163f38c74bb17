"""Consistency of calibrate-imu-camera's stated uncertainty on held-out simulations: `synth
--scenario imu_april` (two cameras, EuRoC IMU noise, no images: the true corner projections plus
0.3 px noise) with local gravity 9.81 m/s^2 while the solver starts |g| at the standard 9.80655, once
with white IMU noise only and once with time-correlated IMU errors that sensor.yaml does not state
(per axis first-order Gauss-Markov, sigma = the white-noise sigma, correlation time 30 ms).
Per run, camera and body axis the T_BS error (translation, and rotation as Log(R R_true^T)) in
units of the stated std; pooled over seeds, the RMS of these ratios (1 when the std is honest),
beside the same with the white-noise std; and the IMU model auto chose.
Targets: white 0.5-1.6, correlated at most 2.0 with the calibrated model kept on every seed.
tests/test_calibrate_imu_camera_consistency.py runs a short version of the same.
Usage: consistency_synth.py [--seeds 1,2,3,4] [--duration 30]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
PIXEL_NOISE_PX = 0.3
LOCAL_GRAVITY = 9.81  # near 50 deg latitude; the solver starts its estimate at 9.80655
CORRELATED = (1.0, 0.03)  # Gauss-Markov sigma in units of the white-noise sigma, correlation time s


def one_run(tmp: Path, seed: int, duration: float, correlated: bool) -> dict:
    """Simulate, calibrate with the defaults, and return {"model", "ratios", "ratios_white", "rows"}:
    per camera and axis the error over the stated (and the white) std."""
    from eurocalib import camera_imu, geometry, synthetic
    from eurocalib.io import dataset

    seq = tmp / f"seq_{seed}_{int(correlated)}"
    synthetic.generate(seq, "imu_april", seed=seed, duration=duration, images=False, gravity_magnitude=LOCAL_GRAVITY,
                       imu_correlated_error=CORRELATED if correlated else None)
    det = synthetic.noisy_detections(seq, tmp / f"det_{seed}_{int(correlated)}", sigma_px=PIXEL_NOISE_PX, seed=seed)
    problem = camera_imu.load_problem(seq, seq / "target.yaml", detections=det, intrinsics_from=seq / "truth",
                                      cameras=["cam0", "cam1"])
    # auto, whose choice is under test (the default model is calibrated); |g| estimated from the standard value
    r = camera_imu.calibrate(problem, imu_model="auto")
    ratios, ratios_white, rows = [], [], []
    for c in r.cameras:
        truth = dataset.read_sensor_yaml(str(seq / "truth" / "mav0" / c["name"] / "sensor.yaml"))
        T, Tt = np.asarray(c["T_BS"]), np.asarray(truth.T_BS)
        err_t = T[:3, 3] - Tt[:3, 3]
        err_r = geometry.rot_to_rotvec(T[:3, :3] @ Tt[:3, :3].T)  # left perturbation, body frame
        for err, std, std_w in ((err_t, c["translation_std_m"], c["translation_std_white_m"]),
                                (err_r, c["rotation_std_rad"], c["rotation_std_white_rad"])):
            ratios += list(np.asarray(err) / np.asarray(std))
            ratios_white += list(np.asarray(err) / np.asarray(std_w))
        rows.append(f"{c['name']}: t error [{' '.join(f'{1e3 * v:+.3f}' for v in err_t)}] mm, std "
                    f"[{' '.join(f'{1e3 * v:.3f}' for v in c['translation_std_m'])}] (white "
                    f"[{' '.join(f'{1e3 * v:.3f}' for v in c['translation_std_white_m'])}]) mm")
    return {"model": r.imu_model, "ratios": ratios, "ratios_white": ratios_white, "rows": rows,
            "score": r.raw["imu_model_score"], "score_white": r.raw["imu_model_score_white"],
            "bandwidth_s": r.raw["covariance_bandwidth_s"], "status": r.status}


def sweep(tmp: Path, seeds, duration: float, correlated: bool, out=print) -> dict:
    """one_run over SEEDS; returns {"rms", "rms_white", "models"} and prints a line per run."""
    ratios, ratios_white, models = [], [], []
    for seed in seeds:
        run = one_run(tmp, seed, duration, correlated)
        ratios += run["ratios"]
        ratios_white += run["ratios_white"]
        models.append(run["model"])
        out(f"{'correlated' if correlated else 'white'} seed {seed}: model {run['model']} (score {run['score']:.1f}, "
            f"white {run['score_white']:.1f} on 15 dof), bandwidth {run['bandwidth_s']:.3f} s, error/std rms "
            f"{np.sqrt(np.mean(np.square(run['ratios']))):.2f} (white std {np.sqrt(np.mean(np.square(run['ratios_white']))):.2f}); "
            + "; ".join(run["rows"]))
    return {"rms": float(np.sqrt(np.mean(np.square(ratios)))),
            "rms_white": float(np.sqrt(np.mean(np.square(ratios_white)))), "models": models}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1,2,3,4")
    ap.add_argument("--duration", type=float, default=30.0)
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT / "python"))
    seeds = [int(s) for s in args.seeds.split(",")]
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        for correlated, lo, hi in ((False, 0.5, 1.6), (True, 0.0, 2.0)):
            s = sweep(Path(tmp), seeds, args.duration, correlated)
            kept = all(m == "calibrated" for m in s["models"])
            met = lo <= s["rms"] <= hi and kept
            ok &= met
            print(f"{'correlated' if correlated else 'white'} IMU errors, gravity {LOCAL_GRAVITY} (solver starts at 9.80655): "
                  f"T_BS error/std RMS {s['rms']:.2f} (target {lo}-{hi}), with the white std {s['rms_white']:.2f}; "
                  f"models {s['models']}: {'met' if met else 'MISSED'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
