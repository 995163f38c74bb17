"""`make demo`: the whole tool on a fresh machine, end to end, in a few minutes.

Synthesises a short imu_april sequence with exact truth (`eurocalib synth`), detects the target
(`eurocalib detect`), calibrates the cameras (`eurocalib calibrate-cameras`) and camera-IMU
(`eurocalib calibrate-imu-camera`), then compares each result with the truth
(`eurocalib compare RESULT OUT/seq/truth`) and prints the tables and the report paths.

Every step runs the real CLI in a subprocess, exactly as a user would. A step whose command does not
exist yet (see `eurocalib --help`) is reported as SKIPPED with the reason, as are the steps that
need its output; the exit status is 0 only when every available step succeeded and at least one
comparison with the truth was printed.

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


def _commands() -> dict:
    """name -> argparse parser of every registered command (what `eurocalib --help` lists)."""
    sys.path.insert(0, str(ROOT / "python"))
    from eurocalib import cli

    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def _options(parser) -> set:
    return {s for a in parser._actions for s in a.option_strings}


class Demo:
    def __init__(self, out: Path):
        self.out = out
        self.t0 = time.monotonic()
        self.commands = _commands()
        self.done: list[tuple[str, str, float]] = []  # (step, status, seconds)
        self.reports: list[Path] = []

    def has(self, name: str) -> bool:
        return name in self.commands

    def step(self, title: str, name: str, argv: list, needs: list[str] = ()) -> bool:
        """Run `eurocalib NAME ARGV`; False (and a SKIPPED/FAILED line) when it did not succeed."""
        missing = [n for n in [name, *needs] if not self.has(n)]
        if missing:
            self._record(title, f"SKIPPED: command {', '.join(missing)} does not exist yet", 0.0)
            return False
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
        failed = any(s.startswith("FAILED") for _, s, _ in self.done)
        if not self.reports:
            print("  no comparison with the truth was made")
        return 0 if self.reports and not failed else 1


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
    print(f"demo: commands available: {', '.join(sorted(d.commands))}")
    print(f"demo: output in {out}")

    seq, truth = out / "seq", out / "seq" / "truth"
    target = seq / "target.yaml"
    det, cams, imucam = out / "detections", out / "calib-cameras", out / "calib-imu-camera"

    if not d.step("synthesise imu_april sequence", "synth",
                  [seq, "--scenario", "imu_april", "--seed", args.seed, "--duration", args.duration]):
        d.skip("detect", "no synthetic sequence")
        d.skip("calibrate cameras", "no synthetic sequence")
        d.skip("calibrate camera-IMU", "no synthetic sequence")
        return d.summary()

    have_det = d.step("detect the target", "detect", [seq, "--target", target, "-o", det])

    cam_args = [seq, "--target", target, "-o", cams] + (["--detections", det] if have_det else [])
    have_cams = d.step("calibrate cameras", "calibrate-cameras", cam_args)
    if have_cams:
        # a camera-only calibration ties the cameras to each other, not to the IMU: compare
        # intrinsics and the camera pair, not T_BS (its body frame is the recording's placeholder)
        if d.step("compare camera calibration with truth", "compare",
                  [cams, truth, "-o", out / "compare-cameras", "--relative-only"]):
            d.reports.append(out / "compare-cameras" / "report.html")

    imu_args = [seq, "--target", target, "-o", imucam] + (["--detections", det] if have_det else [])
    title = "calibrate camera-IMU"
    if "--intrinsics-from" in _options(d.commands.get("calibrate-imu-camera", argparse.ArgumentParser())):
        if have_cams:
            imu_args += ["--intrinsics-from", cams]
        else:
            # the recording's camera sensor.yaml has no intrinsics (it is uncalibrated): without a
            # camera calibration of our own, the demo lends the camera-IMU step the true intrinsics
            imu_args += ["--intrinsics-from", truth]
            title = "calibrate camera-IMU (with TRUE intrinsics)"
            print("\ndemo: no camera calibration to start from; camera-IMU uses the true intrinsics", flush=True)
    if have_det or not d.has("calibrate-imu-camera"):
        have_imu = d.step(title, "calibrate-imu-camera", imu_args)
    else:  # it reads detections (it does not detect by itself)
        d.skip(title, "needs the target detections (the detect step did not produce them)")
        have_imu = False
    if have_imu:
        if d.step("compare camera-IMU calibration with truth", "compare", [imucam, truth, "-o", out / "compare-imu-camera"]):
            d.reports.append(out / "compare-imu-camera" / "report.html")

    if not d.reports and d.has("compare"):
        d.skip("compare with truth", "no calibration result to compare (calibrate commands missing or failed)")
    return d.summary()


if __name__ == "__main__":
    sys.exit(main())
