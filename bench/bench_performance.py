"""The README's Performance table: each command on the real data, whole (Python start, reading,
solve, report, plots), wall time and peak memory, beside the same run's baselines.

Commands (default options, each a fresh process, best of --repeats, --force to rerun into its
output; peak RSS from wait4):
  calibrate-cameras     real imu_april, cam0 + cam1 from its detections
  calibrate-imu-camera  real imu_april, intrinsics from the V1_01 reference
  align-groundtruth     real V2_03_difficult, vicon0, the whole 117 s flight
  the three above again with --cross-validate (the recording's halves solved too)
  imu-noise             a synthetic 3 h, 200 Hz static log (--hours)
  detect                a rendered 752x480 AprilGrid sequence (--frames), --jobs 2
Baselines, measured here:
  OpenCV calibrateCamera on 150 of cam0's frames (its dense solver takes minutes on all 1,400),
  numpy.loadtxt + allantools.oadev of the same 3 h log (six columns, the same taus),
  bare AprilTag 3 (in memory, 2 threads) and cv2.imread (2 threads) of the same PNG files.
Targets (issue's): calibrate-imu-camera <= 8 s and 1.5 GB; align-groundtruth <= 6 s and 0.5 GB;
calibrate-cameras <= 4 s; each of the three with --cross-validate <= 2x its plain run; imu-noise <= 0.5x its baseline; detect >= 0.3x the imread rate.
Usage: bench_performance.py [--write PATH | --print-only] [--repeats 1] [--hours 3] [--frames 200]
                            [--only ROW[,ROW]]
Prints the table and writes it into README.md (or PATH) between its performance markers: `make bench`
regenerates the README's table. --only runs just those rows (calibrate-cameras, calibrate-imu-camera,
align-groundtruth: each with its --cross-validate row; imu-noise; detect) and only prints them.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("EUROCALIB_SHARED_DATA", ROOT.parent / "shared" / "data"))
BEGIN, END = "<!-- performance:begin -->", "<!-- performance:end -->"
ALLAN_BASELINE = """
import sys, numpy as np, allantools
data = np.loadtxt(sys.argv[1], delimiter=",", comments="#")
taus = np.load(sys.argv[2])
[allantools.oadev(data[:, c], rate=float(sys.argv[3]), data_type="freq", taus=taus) for c in range(1, 7)]
"""


def run(cmd, repeats: int) -> tuple[float, float]:
    """Best wall time (s) and the largest peak RSS (MB) of `repeats` runs of cmd."""
    best, peak = float("inf"), 0.0
    for _ in range(repeats):
        t = time.perf_counter()
        p = subprocess.Popen([str(c) for c in cmd], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        _, status, usage = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t
        if os.waitstatus_to_exitcode(status) != 0:
            raise SystemExit(f"failed ({os.waitstatus_to_exitcode(status)}): {' '.join(map(str, cmd))}\n"
                             f"{p.stderr.read().decode()[-2000:]}")
        best, peak = min(best, wall), max(peak, usage.ru_maxrss / 1024.0)
    return best, peak


def threaded(fn, items, threads: int = 2) -> float:
    """Seconds to apply fn to every item on `threads` threads (item i on thread i % threads)."""
    def work(j):
        for i in range(j, len(items), threads):
            fn(j, items[i])

    t = time.perf_counter()
    with ThreadPoolExecutor(threads) as ex:
        list(ex.map(work, range(threads)))
    return time.perf_counter() - t


def opencv_baseline(april: Path) -> float:
    import cv2

    from eurocalib import cameras as cc

    target = cc.read_target(april / "april_6x6.yaml")
    d = cc.load_detections(april / "detections", ["cam0"], {"cam0": (752, 480)})["cam0"]
    P = np.asarray(target.points(), np.float32)
    frames = np.unique(d["t_ns"])
    objp, imgp = [], []
    for t in frames[np.linspace(0, len(frames) - 1, 150).astype(int)]:
        s = d["t_ns"] == t
        if s.sum() >= 8:
            objp.append(P[d["corner_id"][s]])
            imgp.append(np.asarray(d["uv"][s], np.float32))
    K0 = np.array([[460.0, 0, 375.5], [0, 460.0, 239.5], [0, 0, 1]])
    t = time.perf_counter()
    cv2.calibrateCamera(objp, imgp, (752, 480), K0, None, flags=cv2.CALIB_FIX_K3 | cv2.CALIB_USE_INTRINSIC_GUESS)
    return time.perf_counter() - t


def imu_noise_row(args, tmp: Path, eurocalib, row) -> None:
    import json

    from eurocalib import synthetic

    log = tmp / "static"
    synthetic.generate(log, "imu_static", seed=2718281, duration=args.hours * 3600.0)
    wall, mb = run(eurocalib + ["imu-noise", log, "-o", tmp / "noise", "--force"], args.repeats)
    report = json.loads((tmp / "noise" / "report.json").read_text())
    np.save(tmp / "taus.npy", np.asarray(report["per_axis"][0]["allan"]["tau_s"]))
    base, _ = run([sys.executable, "-c", ALLAN_BASELINE, log / "mav0" / "imu0" / "data.csv", tmp / "taus.npy",
                   repr(report["recording"]["rate_hz"])], args.repeats)
    row("imu-noise", f"synthetic {args.hours:g} h at 200 Hz", wall, mb,
        f"numpy.loadtxt + allantools.oadev: {base:.1f} s (ratio {wall / base:.2f}, target <= 0.5)",
        lambda w, m: w <= 0.5 * base)


def detect_row(args, tmp: Path, eurocalib, row) -> None:
    """The whole detect command against the bare decode and AprilTag rates of the same files on
    the same 2 threads, each the best of --repeats like the command."""
    import cv2

    from eurocalib import _core, detection, synthetic

    seq = tmp / "render"
    synthetic.generate(seq, "cam_april", seed=11, duration=args.frames / 20.0, cameras=1)
    wall, mb = run(eurocalib + ["detect", seq, "--target", seq / "target.yaml", "-o", tmp / "det", "--jobs", "2",
                                "--force"], args.repeats)
    paths = sorted((seq / "mav0" / "cam0" / "data").glob("*.png"))
    t_read = min(threaded(lambda j, p: cv2.imread(str(p), cv2.IMREAD_GRAYSCALE), paths) for _ in range(args.repeats))
    frames = [cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) for p in paths]
    target = detection.read_target(seq / "target.yaml")
    dets = [_core.AprilGridDetector(target, detection.make_options(jobs=2).aprilgrid) for _ in range(2)]
    t_tag = min(threaded(lambda j, f: dets[j].detect_raw_tags(f), frames) for _ in range(args.repeats))
    n = len(paths)
    rate = n / wall
    row("detect", f"rendered, {n} frames of 752x480", wall, mb,
        f"cv2.imread {n / t_read:.0f} frames/s, bare AprilTag 3 {n / t_tag:.0f} frames/s; "
        f"detect {rate:.0f} frames/s = {rate / (n / t_read):.2f}x imread (target >= 0.3)",
        lambda w, m: n / w >= 0.3 * n / t_read)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--write", type=Path, default=ROOT / "README.md")
    ap.add_argument("--print-only", action="store_true")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--hours", type=float, default=3.0)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--only", default=None, metavar="ROW[,ROW]",
                    help="run only these rows and print them (the README's table needs all)")
    args = ap.parse_args()
    names = ("calibrate-cameras", "calibrate-imu-camera", "align-groundtruth", "imu-noise", "detect")
    only = set(names) if args.only is None else {n.strip() for n in args.only.split(",")}
    if only - set(names):
        ap.error(f"--only {args.only}: unknown row {sorted(only - set(names))[0]!r} (expected some of {', '.join(names)})")
    args.print_only |= args.only is not None
    sys.path.insert(0, str(ROOT / "python"))
    april, v1, v203 = (SHARED / "euroc" / n for n in ("imu_april", "V1_01_easy_excerpt", "V2_03_difficult"))
    for p in (april, v1, v203):
        if not p.is_dir():
            print(f"skip: real data not found at {p}")
            return 0
    eurocalib = [sys.executable, "-m", "eurocalib.cli"]
    rows, ok = [], True

    def row(name, data, wall, mb, baseline, limit):
        nonlocal ok
        met = limit(wall, mb)
        ok &= met
        rows.append((name, data, f"{wall:.1f}", f"{mb:,.0f}", baseline, "met" if met else "**missed**"))

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        det = april / "detections"
        solves = [  # (command, data, arguments, baseline, limit)
            ("calibrate-cameras", "imu_april, 2 cameras, 358k corners",
             [april, "--detections", det, "--target", april / "april_6x6.yaml"],
             lambda: f"OpenCV calibrateCamera, 150 frames of cam0: {opencv_baseline(april):.1f} s", lambda w, m: w <= 4),
            ("calibrate-imu-camera", "imu_april, 2 cameras",
             [april, "--detections", det, "--target", april / "april_6x6.yaml", "--intrinsics-from", v1, "--cameras",
              "cam0,cam1"], lambda: "Kalibr's C++ port: 84 s (reported; not run here)", lambda w, m: w <= 8 and m <= 1536),
            ("align-groundtruth", "V2_03, vicon0, 117 s", [v203, "--sensor", "vicon0"], lambda: "",
             lambda w, m: w <= 6 and m <= 512),
        ]
        # The honesty work within the same budget: a cross-validated run (the halves solved too)
        # costs at most twice the plain run of the same bench.
        for i, (name, data, cmd, baseline, limit) in enumerate(solves):
            if name not in only:
                continue
            wall, mb = run(eurocalib + [name, *cmd, "-o", tmp / f"plain{i}", "--force"], args.repeats)
            row(name, data, wall, mb, baseline(), limit)
            wall_cv, mb_cv = run(eurocalib + [name, *cmd, "--cross-validate", "-o", tmp / f"cv{i}", "--force"], args.repeats)
            row(f"{name} --cross-validate", data, wall_cv, mb_cv,
                f"the plain run above: {wall_cv / wall:.2f}x (target <= 2)", lambda w, m, plain=wall: w <= 2 * plain)

        if "imu-noise" in only:
            imu_noise_row(args, tmp, eurocalib, row)
        if "detect" in only:
            detect_row(args, tmp, eurocalib, row)

    load = os.getloadavg()[0]
    head = ["command", "data", "wall [s]", "peak memory [MB]", "baseline (same run)", "target"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    lines.append("")
    lines.append(f"Measured by `make bench` (bench/bench_performance.py) on {os.cpu_count()} cores, load average "
                 f"{load:.1f} at the end, {time.strftime('%Y-%m-%d')}: whole commands, default options.")
    table = "\n".join(lines)
    print(table)
    if not args.print_only:
        text = args.write.read_text()
        if BEGIN not in text or END not in text:
            raise SystemExit(f"{args.write}: no {BEGIN} ... {END} markers to write the table between")
        pre, rest = text.split(BEGIN, 1)
        post = rest.split(END, 1)[1]
        args.write.write_text(pre + BEGIN + "\n" + table + "\n" + END + post)
    print("all targets met" if ok else "some targets missed")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
