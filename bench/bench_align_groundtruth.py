"""Benchmark: `align-groundtruth` on the real V2_03_difficult (117 s of IMU at 200 Hz, Vicon at 100 Hz).

Target: aligns in under 6 s on an idle 2-core machine (and 0.5 GB: run it under /usr/bin/time -v). Baseline measured in the same run: numpy's
loadtxt of the two input CSVs plus a cross-correlation of angular-rate norms on a 200 Hz grid over
+-2 s (what an offset-only tool such as basalt_time_alignment does), so the ratio shows what the
full batch smoother costs on top of the cheapest possible offset estimate.

usage: bench_align_groundtruth.py [--imu-model calibrated|scale-misalignment|auto]
                                  [--imu-intrinsics-from DIR | --imu-april]
       bench_align_groundtruth.py --scaling [--minutes 1,2,5,10,20]

--scaling: synthetic vicon_room flights of 1 to 20 min, each aligned in a fresh process (its peak
RSS its own), wall and CPU time and peak memory against the 1-min flight's in the same run: a
solver linear in the flight's length shows ratios near the length ratio, never above it by much
(the solver iterations are listed, and the CPU per iteration against the 1-min flight's).
--imu-april first runs calibrate-imu-camera on ../shared's imu_april (the same ADIS16448; not timed)
and aligns with its IMU matrices: the 0.40 deg / 6.6 mm / 30 s figures of the IMU-model work.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT.parent / "shared" / "data" / "euroc" / "V2_03_difficult"


def baseline() -> float:
    from scipy.spatial.transform import Rotation

    imu = np.loadtxt(DATA / "mav0" / "imu0" / "data.csv", delimiter=",", comments="#")
    vic = np.loadtxt(DATA / "mav0" / "vicon0" / "data.csv", delimiter=",", comments="#")
    t0 = imu[0, 0]
    ti = (imu[:, 0] - t0) * 1e-9
    tv = (vic[:, 0] - t0) * 1e-9
    q = vic[:, [5, 6, 7, 4]]
    rv = (Rotation.from_quat(q[:-1]).inv() * Rotation.from_quat(q[1:])).as_rotvec()
    wv = np.linalg.norm(rv, axis=1) / np.diff(tv)
    tm = 0.5 * (tv[1:] + tv[:-1])
    grid = np.arange(tm[0] + 2, tm[-1] - 2, 0.005)
    a = np.interp(grid, tm, wv)
    wi = np.linalg.norm(imu[:, 1:4], axis=1)
    best, best_lag = -2.0, 0.0
    for lag in np.arange(-2, 2, 0.005):
        b = np.interp(grid + lag, ti, wi)
        c = np.corrcoef(a, b)[0, 1]
        if c > best:
            best, best_lag = c, lag
    return best_lag


def imu_april_intrinsics(out: Path) -> Path:
    """calibrate-imu-camera on the real imu_april problem with its defaults (auto IMU model)."""
    import subprocess

    d = DATA.parent / "imu_april"
    subprocess.run([sys.executable, "-c", "import sys; from eurocalib.cli import main; sys.exit(main())", "--quiet",
                    "calibrate-imu-camera", str(d), "--target",
                    str(d / "april_6x6.yaml"), "--detections", str(d / "detections"), "--intrinsics-from",
                    str(DATA.parent / "V1_01_easy_excerpt"), "--cameras", "cam0,cam1", "-o", str(out),
                    "--no-plots"], check=True, stdout=subprocess.DEVNULL)
    return out


def _one_flight(minutes: float) -> dict:
    """Generate and align one synthetic flight in this process; its figures as a dict."""
    import resource
    import tempfile

    from eurocalib import groundtruth, synthetic

    with tempfile.TemporaryDirectory() as tmp:
        seq = Path(tmp) / "seq"
        synthetic.generate(seq, "vicon_room", seed=1, duration=60.0 * minutes, images=False, time_offset=0.1)
        rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
        t, c = time.perf_counter(), time.process_time()
        r = groundtruth.align(seq, sensor="vicon0")
        wall, cpu = time.perf_counter() - t, time.process_time() - c
    return {"minutes": minutes, "states": int(len(r.state_t_ns)), "wall_s": wall, "cpu_s": cpu,
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
            "rss_before_align_mb": rss_before, "usable": r.usable,
            "iterations": int(r.solver["iterations"])}


def scaling(minutes: list[float]) -> int:
    """Each flight in its own process (python -c), so that every peak RSS is that flight's."""
    import json
    import subprocess

    rows = []
    for m in minutes:
        code = (f"import json, sys; sys.path.insert(0, {str(Path(__file__).resolve().parent)!r}); "
                f"import bench_align_groundtruth as b; print(json.dumps(b._one_flight({m})))")
        out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout
        rows.append(json.loads(out.strip().splitlines()[-1]))
    base = rows[0]
    print(f"align-groundtruth on synthetic vicon_room flights (default options), ratios against the "
          f"{base['minutes']:g}-min flight of this run:")
    print(f"{'min':>5} {'states':>8} {'wall s':>8} {'cpu s':>8} {'peak MB':>8} {'len x':>6} {'cpu x':>6} "
          f"{'solver MB x':>11} {'iters':>5} {'cpu/iter x':>10}")
    for r in rows:
        mem = (r["peak_rss_mb"] - r["rss_before_align_mb"]) / max(1.0, base["peak_rss_mb"] - base["rss_before_align_mb"])
        print(f"{r['minutes']:>5g} {r['states']:>8d} {r['wall_s']:>8.1f} {r['cpu_s']:>8.1f} {r['peak_rss_mb']:>8.0f} "
              f"{r['states'] / base['states']:>6.1f} {r['cpu_s'] / base['cpu_s']:>6.1f} {mem:>11.1f} {r['iterations']:>5d} "
              f"{r['cpu_s'] / r['iterations'] / (base['cpu_s'] / base['iterations']):>10.1f}")
    worst = max(r["cpu_s"] / base["cpu_s"] / (r["states"] / base["states"]) for r in rows)
    print(f"worst CPU ratio per length ratio: {worst:.2f} (linear: about 1; a longer flight may take a few more "
          f"solver iterations, which cpu/iter x leaves out)")
    return 0


def main() -> int:
    import argparse
    import tempfile

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scaling", action="store_true", help="synthetic flights of --minutes, time and memory ratios")
    ap.add_argument("--minutes", default="1,2,5,10,20", help="flight lengths for --scaling (default 1,2,5,10,20)")
    ap.add_argument("--imu-model", default="calibrated", choices=["calibrated", "scale-misalignment", "auto"])
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--imu-intrinsics-from", type=Path, metavar="DIR")
    g.add_argument("--imu-april", action="store_true")
    args = ap.parse_args()
    if args.scaling:
        return scaling([float(m) for m in args.minutes.split(",")])
    if not DATA.is_dir():
        print(f"skipped: {DATA} not found")
        return 0
    from eurocalib import camera_imu, groundtruth

    tmp = tempfile.TemporaryDirectory()
    source = imu_april_intrinsics(Path(tmp.name) / "imu_april") if args.imu_april else args.imu_intrinsics_from
    intrinsics = camera_imu.read_imu_intrinsics(source / "mav0" / "imu0" / "sensor.yaml") if source else None

    t = time.perf_counter()
    lag = baseline()
    t_base = time.perf_counter() - t
    t = time.perf_counter()
    c = time.process_time()
    imu_model = args.imu_model
    r = groundtruth.align(DATA, sensor="vicon0", imu_model=imu_model, imu_intrinsics=intrinsics)
    t_ours = time.perf_counter() - t
    cpu_ours = time.process_time() - c
    rep = groundtruth.build_report(r, groundtruth.read_shipped_groundtruth(r))
    off, gt, tbs = rep["time_offset"], rep["reference"]["shipped_groundtruth"], rep["reference"]["shipped_T_BS"]
    stages = ", ".join(f"{k} {v:.1f}" for k, v in r.solver["stage_seconds"].items())
    report = [
        f"align-groundtruth V2_03_difficult ({len(r.inputs.imu_table['t_ns'])} IMU, "
        f"{len(r.inputs.tracker_table['t_ns'])} Vicon samples, {r.solver['iterations']} iterations), "
        f"status {rep['status']}, IMU model {imu_model} -> {rep['imu_model']}, IMU matrices applied: "
        f"{'from ' + str(source) if source else 'none'}:",
        f"  {rep['imu_model_selection']['reason']}",
        f"  wall {t_ours:.1f} s (target < 6 s: {'met' if t_ours < 6 else 'MISSED'}), CPU {cpu_ours:.1f} s "
        f"(wall/CPU > 1 means a shared machine); stages [s]: {stages}",
        f"  offset {off['offset_s']:.6f} s +- {off['offset_std_s'] * 1e3:.3f} ms, "
        f"drift {off['drift_ppm']:.2f} +- {off['drift_std_ppm']:.2f} ppm",
        f"  vs shipped ground truth (position + yaw aligned): {gt['rotation_rmse_deg']:.3f} deg, "
        f"{gt['position_rmse_mm']:.2f} mm RMSE (vicon2gt: 0.79 deg / 18 mm)",
        f"  {groundtruth.shipped_T_BS_sentence(tbs)}",
        f"baseline loadtxt + angular-rate-norm cross-correlation: {t_base:.1f} s (offset {lag:.3f} s), "
        f"ratio {t_ours / t_base:.1f}x",
    ]
    print("\n".join(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
