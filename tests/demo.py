"""`make demo`: the whole tool on a fresh machine, end to end, in a few minutes.

Synthesises a short imu_april sequence with exact truth (`eurocalib synth`), detects the target
(`eurocalib detect`), calibrates the cameras (`eurocalib calibrate-cameras`) and camera-IMU
(`eurocalib calibrate-imu-camera`), then compares each result with the truth
(`eurocalib compare RESULT OUT/seq/truth`) and prints the tables and the report paths.

Every step runs the real CLI in a subprocess, exactly as a user would. A step that fails is
reported as FAILED and the demo stops there (the later steps are listed as SKIPPED); the exit status is 0 only when
every step succeeded.

usage: python tests/demo.py [--out DIR] [--duration S] [--seed N]
Default OUT is build/demo (inside the build tree, never committed); it is replaced on each run.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MARKER = ".eurocalib-demo"


class Demo:
    def __init__(self, out: Path):
        self.out = out
        self.t0 = time.monotonic()
        self.done: list[tuple[str, str, float]] = []  # (step, status, seconds)
        self.reports: list[Path] = []

    def step(self, title: str, name: str, argv: list) -> bool:
        """Run `eurocalib NAME ARGV`; False (and a FAILED line) when it did not succeed."""
        print(f"\n=== [{time.monotonic() - self.t0:6.1f} s] {title}: eurocalib {name} "
              f"{' '.join(str(a) for a in argv)}", flush=True)
        env = {**os.environ, "PYTHONPATH": str(ROOT / "python")
               + (os.pathsep + os.environ["PYTHONPATH"] if os.environ.get("PYTHONPATH") else "")}
        t = time.monotonic()
        proc = subprocess.run([sys.executable, "-m", "eurocalib.cli", name, *map(str, argv)], env=env)
        dt = time.monotonic() - t
        if proc.returncode != 0:
            self._record(title, f"FAILED (exit {proc.returncode})", dt)
            return False
        self._record(title, "ok", dt)
        return True

    def skip(self, title: str, why: str):
        self._record(title, f"SKIPPED: {why}", 0.0)

    def _record(self, title, status, dt):
        self.done.append((title, status, dt))
        if status != "ok":
            print(f"\n=== {title}: {status}", flush=True)

    def summary(self) -> int:
        total = time.monotonic() - self.t0
        print(f"\n=== demo summary ({total:.0f} s) ===")
        for title, status, dt in self.done:
            print(f"  {title:<42} {status}" + (f"  ({dt:.0f} s)" if status == "ok" else ""))
        for r in self.reports:
            print(f"  report: {r}")
        ok = all(s == "ok" for _, s, _ in self.done)
        return 0 if ok else 1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "build" / "demo", help="output folder (replaced)")
    ap.add_argument("--duration", type=float, default=12.0, help="seconds of synthetic recording (default 12)")
    ap.add_argument("--seed", type=int, default=1, help="synth seed (default 1)")
    args = ap.parse_args(argv)

    out = args.out.resolve()
    if out.exists():
        if not (out / MARKER).exists():
            print(f"demo: {out} exists and was not made by the demo; choose another --out", file=sys.stderr)
            return 2
        shutil.rmtree(out)
    out.mkdir(parents=True)
    (out / MARKER).write_text("made by tests/demo.py; replaced on each run\n")
    d = Demo(out)
    print(f"demo: output in {out}")

    seq, truth = out / "seq", out / "seq" / "truth"
    target = seq / "target.yaml"
    det, cams, imucam = out / "detections", out / "calib-cameras", out / "calib-imu-camera"
    steps = [
        ("synthesise imu_april sequence", "synth",
         [seq, "--scenario", "imu_april", "--seed", args.seed, "--duration", args.duration]),
        ("detect the target", "detect", [seq, "--target", target, "-o", det]),
        ("calibrate cameras", "calibrate-cameras", [seq, "--target", target, "-o", cams, "--detections", det]),
        # a camera-only calibration ties the cameras to each other, not to the IMU: compare
        # intrinsics and the camera pair, not T_BS (its body frame is the recording's placeholder)
        ("compare camera calibration with truth", "compare",
         [cams, truth, "-o", out / "compare-cameras", "--relative-only"]),
        ("calibrate camera-IMU", "calibrate-imu-camera",
         [seq, "--target", target, "-o", imucam, "--detections", det, "--intrinsics-from", cams]),
        ("compare camera-IMU calibration with truth", "compare", [imucam, truth, "-o", out / "compare-imu-camera"]),
    ]
    # each step reads what the ones before it wrote: the demo stops at the first failure
    for i, (title, name, argv) in enumerate(steps):
        if not d.step(title, name, argv):
            for later, _, _ in steps[i + 1:]:
                d.skip(later, f"not run after the failure of '{title}'")
            break
        if name == "compare":
            d.reports.append(Path(argv[argv.index("-o") + 1]) / "report.html")
    return d.summary()


if __name__ == "__main__":
    sys.exit(main())
