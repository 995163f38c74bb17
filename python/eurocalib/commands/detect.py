"""Detect the calibration target in every frame of the camera streams of DATASET.

Reads mav0/<cam>/data.csv and the images it lists (8/16-bit PNG, grey or colour), or the image
topics of a ROS bag given as DATASET (streamed, converted to grey as import-bag does; --topic,
--stamps as for import-bag; the same detections as on the imported folder), and writes

  OUT/<cam>/detections.csv   corners: timestamp, corner_id, u, v (data_specs/detections_csv.md)
  OUT/<cam>/coverage.png     where in the image corners were seen
  OUT/<cam>/draw/*.png       with --draw N: N frames with their corners and ids, to check by eye
  OUT/report.json            per camera: frames read, with the target, skipped and why, corners
                             per frame, safeguard counters, time taken (data_specs/detect_report.md)

OUT appears whole when the run ends (an existing non-empty OUT is replaced only with --force).

Targets are Kalibr target yaml files: aprilgrid (tag36h11 with Kalibr's 2-bit border and black
squares at the crossings; partial views are fine) or checkerboard (the whole board per frame).
Frames run in parallel (--jobs); results do not depend on the number of jobs. A missing or
unreadable image is reported and skipped.
"""

from __future__ import annotations

from eurocalib.commands import _runner, add_cpp_default_argument, add_dataset_target_output, camera_list

NAME = "detect"
HELP = "detect AprilGrid / checkerboard corners in the camera streams of a dataset"
ORDER = 30


def add_arguments(p):
    add_dataset_target_output(p)
    p.add_argument("--cameras", default=None, metavar="cam0,cam1",
                   help="comma-separated camera sensors (default: every camera of the dataset)")
    add_cpp_default_argument(p, "--jobs", options="DetectOptions", field="jobs", type=int, metavar="N",
                             help="worker threads (default %(cpp_default)s: all cores)")
    p.add_argument("--draw", type=int, default=0, metavar="N",
                   help="also write N evenly spaced annotated frames per camera (default 0)")
    p.add_argument("--allow-ambiguous-checkerboard", action="store_true",
                   help="keep frames of a checkerboard whose orientation cannot be told (rows + cols even); "
                        "ids then follow the image, not the board (see data_specs/detections_csv.md)")
    from eurocalib.util import add_force_argument

    add_force_argument(p)


SPEC = _runner.Spec(inputs={"dataset": "DATASET", "target": "--target"}, source="dataset",
                    ranges=(_runner.Range("--jobs", lo=0, expected="0 for all cores, or a positive number"),
                            _runner.Range("--draw", lo=0)))


def run(args) -> int:
    return _runner.run(args, SPEC, _detect, then=_summary)


def _detect(args, out, src) -> dict:
    from eurocalib import detection

    return detection.detect_dataset(src, args.target, out, cameras=camera_list(args.cameras), jobs=args.jobs,
                                    draw=args.draw, allow_ambiguous_checkerboard=args.allow_ambiguous_checkerboard)


def _summary(args, report) -> int:
    import sys

    for name, cam in report["cameras"].items():
        skipped = ", ".join(f"{v} {k}" for k, v in cam["frames_skipped"].items() if v) or "none"
        print(f"{name}: {cam['frames_with_target']}/{cam['frames_total']} frames with the target, "
              f"{cam['corners_total']} corners, {cam['frames_per_second']:.0f} frames/s; skipped: {skipped}")
        for b in cam["skipped_images"][:5]:
            print(f"  {b['status']}: {b['message']}", file=sys.stderr)
        if len(cam["skipped_images"]) > 5:
            print(f"  ... {len(cam['skipped_images']) - 5} more in report.json", file=sys.stderr)
    print(f"wrote {args.output}/report.json")
    return 0
