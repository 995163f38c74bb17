"""Measurement: is calibrate-cameras' stated projection uncertainty the size of its real error?

Rendered, detected synthetic sequences (eurocalib synth with images -> detect -> calibrate-cameras
--cross-validate), per camera: the stated projection uncertainty ({median, p95} of the 1-sigma
map, report.json projection_uncertainty_px) against the real projection difference of the
estimated intrinsics from the truth over the imager (calib/eval/projection_diff.h, the implied
rotation fitted; against the map at infinity; a proxy biased low, as the fit over the whole imager
absorbs more than a rotation of the rig; intrinsics only printed too) and the frames-tied error
(tests/test_calibrate_cameras_synth.py), the exact counterpart of the uncertainty, which the 3x
verdict uses: a point that the true rig sees at a grid pixel q (at the map's distance) is carried
into every frame with the true poses and back with the estimated ones (the mean over the frames),
then projected by the estimated camera; the error is |q' - q|. The ratio real / stated should be
about 1 (within 3x either way); the cross-validation difference of the two halves is printed next
to what noise predicts for it.

Usage: accuracy_projection_uncertainty_synth.py [--runs scenario:seed[:cameras],...] [--duration S] [--work DIR]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))


def main() -> int:
    from test_calibrate_cameras_synth import errors_against_truth, frames_tied_error_of_run, render_detect_calibrate

    p = argparse.ArgumentParser()
    p.add_argument("--runs", default="imu_april:41,cam_checkerboard:42,cam_april:43:3")
    p.add_argument("--duration", type=float, default=20.0)
    p.add_argument("--work", type=Path, default=None, help="keep the sequences here (default: a temporary folder)")
    a = p.parse_args()
    worst = 1.0
    with tempfile.TemporaryDirectory() as tmp:
        work = a.work or Path(tmp)
        for run in a.runs.split(","):
            scenario, seed, *ncam = run.split(":")
            synth_args = ("--cameras", ncam[0]) if ncam else ()
            seq, det, cal, sec = render_detect_calibrate(work / run.replace(":", "_"), scenario, int(seed), a.duration,
                                                         synth_args, ("--cross-validate",))
            e = errors_against_truth(seq, det, cal)
            tied = frames_tied_error_of_run(seq, det, cal)
            for cam, c in e["cameras"].items():
                u, f, io = c["projection_uncertainty_px"], c["truth_diff_fitted_px"], c["truth_diff_intrinsics_only_px"]
                ui = c["projection_uncertainty_at_infinity_px"]
                cv = c["cross_validation"] or {}
                tied_ratios = [tied[cam][k] / u[k] for k in ("median", "p95")]
                ratios = [f[k] / ui[k] for k in ("median", "p95")]
                worst = max(worst, *[max(r, 1 / r) for r in tied_ratios])
                print(f"{run} {cam}: stated uncertainty median {u['median']:.4f} p95 {u['p95']:.4f} px at "
                      f"{u['distance_m']:.2f} m; frames-tied error median {tied[cam]['median']:.4f} p95 "
                      f"{tied[cam]['p95']:.4f} px (real/stated {tied_ratios[0]:.2f}, {tied_ratios[1]:.2f}); "
                      f"at infinity: stated median {ui['median']:.4f} p95 {ui['p95']:.4f} px, fitted truth difference "
                      f"median {f['median']:.4f} p95 {f['p95']:.4f} px (real/stated {ratios[0]:.2f}, {ratios[1]:.2f}); "
                      f"intrinsics only median {io['median']:.4f} px; "
                      f"cross-validation median {(cv.get('projection_diff_px') or {}).get('median')} px vs noise "
                      f"{(cv.get('expected_px') or {}).get('median')} px")
            print(f"{run}: status {e['status']}; " + ", ".join(f"{k} {v:.1f} s" for k, v in sec.items()), flush=True)
    print(f"worst frames-tied real/stated ratio (either way) {worst:.2f}: {'within' if worst <= 3 else 'NOT within'} 3x")
    return 0 if worst <= 3 else 1


if __name__ == "__main__":
    sys.exit(main())
