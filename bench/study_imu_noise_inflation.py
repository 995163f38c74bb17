"""Inflation study: which factors on the four sensor.yaml noise values make calibrate-imu-camera's
standard deviations honest when the IMU has a bias instability the camera-IMU model does not have?

Per seed: `synth --scenario imu_april --ideal --no-images` (exact IMU rates, true corner
projections), then through the Python API an ADIS16448-like IMU error on every axis, drawn per
seed like the imu_static scenario: white noise N, bias random walk K, a first-order Gauss-Markov
bias instability (sigma, T) and a turn-on bias, drawn by the library's IMU simulator
(synthetic.measure_imu). The detections are the true corners plus 0.3 px noise.
calibrate-imu-camera gets per sensor the largest N and K of the three axes (what
`eurocalib imu-noise` writes: the bias instability is not among the four keys) times the factors
under test. Per run and camera it records err / std of the rotation, the translation and the
time offset (std: the reported sqrt(trace), the rms error expected when the covariance is
honest) and prints, per factor set, the RMS of these ratios over all runs: 1 is honest, above 1
the stated uncertainty is too small.

Usage: study_imu_noise_inflation.py [--seeds 1,2,3] [--duration 40] [--factors 1:1,1:3]
       [--instability-scale S]
Exit 1 when the factors eurocalib.imu_noise.INFLATION ships are among those tried and leave the
RMS above MAX_HONEST_RMS.
       (each factor set N:K multiplies both noise densities by N and both random walks by K)
The runs are few and short on purpose (the machine is shared); each takes about a minute.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
PIXEL_NOISE_PX = 0.3
MAX_HONEST_RMS = 1.3  # err/std RMS of a few runs above this: the stated uncertainty is too small


def log_uniform(rng, lo, hi):
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


def draw_imu(seed: int) -> dict:
    """Per axis (gyro xyz, accel xyz) N, K, GM sigma and T, and a turn-on bias: imu_static's ranges."""
    rng = np.random.default_rng(1000 + seed)
    p = {k: np.zeros(6) for k in ("N", "K", "sigma", "T", "b0")}
    for i in range(6):
        g = i < 3
        p["N"][i] = log_uniform(rng, 1.2e-4, 2.6e-4) if g else log_uniform(rng, 1.2e-3, 2.5e-3)
        p["K"][i] = log_uniform(rng, 0.6e-5, 2.5e-5) if g else log_uniform(rng, 0.8e-4, 4.0e-4)
        p["sigma"][i] = log_uniform(rng, 5e-5, 1.5e-4) if g else log_uniform(rng, 4e-4, 1.2e-3)
        p["T"][i] = log_uniform(rng, 20.0, 300.0) if g else log_uniform(rng, 10.0, 200.0)
        p["b0"][i] = (0.01 if g else 0.05) * rng.standard_normal()
    return p


def make_sequence(tmp: Path, seed: int, duration: float, instability_scale: float = 1.0) -> tuple[Path, Path, dict]:
    from eurocalib import synthetic
    from eurocalib.io import dataset

    seq = tmp / f"seq_{seed}"
    synthetic.generate(seq, "imu_april", seed=seed, duration=duration, images=False, ideal=True)
    table = dataset.read_timed_table(str(seq / "mav0" / "imu0" / "data.csv"), "imu")
    t_ns = np.asarray(table["t_ns"], dtype=np.int64)
    p = draw_imu(seed)
    p["sigma"] = p["sigma"] * instability_scale
    # The ideal sequence's exact rates through the library's IMU simulator: white + random walk +
    # Gauss-Markov + turn-on bias, the imu_static scenario's model.
    values = synthetic.measure_imu(table["values"], int(np.median(np.diff(t_ns))), noise_density=p["N"],
                                   random_walk=p["K"], instability_sigma=p["sigma"], correlation_time_s=p["T"],
                                   initial_bias=p["b0"], seed=2000 + seed)
    dataset.write_timed_table(str(seq / "mav0" / "imu0" / "data.csv"), "imu", t_ns, values)
    det = synthetic.noisy_detections(seq, tmp / f"det_{seed}", sigma_px=PIXEL_NOISE_PX, seed=seed)
    return seq, det, p


def one_run(seq: Path, det: Path, p: dict, f_n: float, f_k: float) -> list[dict]:
    from accuracy_calibrate_imu_camera_synth import camera_errors  # the same error measure as the sweep

    from eurocalib import camera_imu, synthetic

    gravity = float(np.linalg.norm(synthetic.read_truth(seq)["gravity_world"]))  # what synth simulated with
    problem = camera_imu.load_problem(seq, seq / "target.yaml", detections=det, intrinsics_from=seq / "truth",
                                      cameras=["cam0", "cam1"])
    problem["noise"] = {"gyroscope_noise_density": f_n * float(p["N"][:3].max()),
                        "accelerometer_noise_density": f_n * float(p["N"][3:].max()),
                        "gyroscope_random_walk": f_k * float(p["K"][:3].max()),
                        "accelerometer_random_walk": f_k * float(p["K"][3:].max())}
    t = time.perf_counter()
    result = camera_imu.calibrate(problem, gravity_magnitude=gravity)
    wall = time.perf_counter() - t
    report = camera_imu.build_report(problem, result)
    return [{"camera": e["camera"], "status": report["status"], "wall_s": wall,
             "rotation": e["rotation_sigmas"], "translation": e["translation_sigmas"], "offset": e["offset_sigmas"],
             "gyro_rms_sigma": report["imu"]["gyro_residual_rms_sigma"],
             "accel_rms_sigma": report["imu"]["accel_residual_rms_sigma"],
             "variance_scales": {k: report["variance_scales"][k] for k in ("gyro", "accel")}}
            for e in camera_errors(seq, report)]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--duration", type=float, default=40.0)
    ap.add_argument("--factors", default="1:1,1:3", help="N:K factor sets, comma-separated")
    ap.add_argument("--instability-scale", type=float, default=1.0,
                    help="multiply every axis's Gauss-Markov sigma by this (a worse IMU than the ADIS16448)")
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT / "python"))
    factors = [tuple(float(x) for x in f.split(":")) for f in args.factors.split(",")]
    seeds = [int(s) for s in args.seeds.split(",")]
    ratios = {f: [] for f in factors}
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            seq, det, p = make_sequence(Path(tmp), seed, args.duration, args.instability_scale)
            for f in factors:
                for r in one_run(seq, det, p, *f):
                    ratios[f].append([r["rotation"], r["translation"], r["offset"]])
                    print(f"seed {seed} N x{f[0]:g} K x{f[1]:g} {r['camera']}: err/std rotation {r['rotation']:.2f} "
                          f"translation {r['translation']:.2f} offset {r['offset']:.2f}; IMU residual rms "
                          f"{r['gyro_rms_sigma']:.2f}/{r['accel_rms_sigma']:.2f} sigma, variance scales "
                          f"{r['variance_scales']['gyro']:.2f}/{r['variance_scales']['accel']:.2f}, "
                          f"{r['status']}, {r['wall_s']:.0f} s", flush=True)
    print("\nRMS of err/std over seeds and cameras (1 = honest):")
    for f in factors:
        a = np.array(ratios[f])
        rms = np.sqrt(np.mean(a ** 2, axis=0))
        print(f"  N x{f[0]:g}, K x{f[1]:g}: rotation {rms[0]:.2f}, translation {rms[1]:.2f}, offset {rms[2]:.2f}, "
              f"all {math.sqrt(np.mean(a ** 2)):.2f} ({len(a)} camera runs)")
    # The factors imu-noise --for-calibration ships must keep the stated uncertainty honest.
    from eurocalib import imu_noise

    shipped = (imu_noise.INFLATION["gyroscope_noise_density"], imu_noise.INFLATION["gyroscope_random_walk"])
    if shipped in ratios and math.sqrt(np.mean(np.array(ratios[shipped]) ** 2)) > MAX_HONEST_RMS:
        print(f"the shipped factors N x{shipped[0]:g}, K x{shipped[1]:g} leave err/std above {MAX_HONEST_RMS}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
