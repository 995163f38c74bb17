"""Run a plan of calibrations over many datasets, in parallel, resumably.

PLAN.yaml (data_specs/batch_plan.md) lists runs; a run is a dataset and a chain of steps, each an
eurocalib command with its own flags:

  runs:
    - name: rig-a
      dataset: /data/rig-a/imu_april          # a folder or a bag
      steps:
        - calibrate-imu-camera: [--target, /data/april_6x6.yaml]
        - compare: [/data/rig-a/shipped]     # candidate = the previous step's output

Batch supplies the dataset (to commands that take one), the output folder OUT/<run>/<nn>-<command>/,
for compare the previous step's output as the candidate, and --threads 1 to commands that take it
unless the step sets it. {previous} and {step:NN} in an argument name the output folder of the
previous / NN-th step of the run (e.g. --detections {step:01}). Relative paths are relative to the
plan's folder. Each step runs in its own process; its output lands whole, its log beside it
(OUT/<run>/<nn>-<command>.log).

Writes OUT/summary.csv and OUT/summary.html (a row per run: status, key figures of every step's
report.json, links; data_specs/batch_summary.md), and OUT/manifest.json + OUT/hashes.json (what
is finished, content hashes). A failing run fails alone: the others go on, the summary names the
failure, the exit status is 1. A rerun skips every step whose arguments and input contents are
unchanged (an interrupted batch resumes where it stopped); --force recomputes.

Engines: local (--jobs steps at once, default the core count) or dask (--engine dask: the cluster
at --scheduler, or a local cluster of --jobs workers started and stopped here). The results are
byte-identical across engines and job counts. A cluster needs the datasets and OUT on a shared
filesystem at the same paths, and the same eurocalib install on every worker (checked).

example:
  eurocalib batch plan.yaml -o out/batch --jobs 2
  eurocalib batch plan.yaml -o out/batch --engine dask --scheduler tcp://10.0.0.5:8786
"""

from __future__ import annotations

from eurocalib.commands import _runner

NAME = "batch"
HELP = "run a plan of steps over many datasets (local processes or Dask), resumably"
ORDER = 90


def add_arguments(p):
    p.add_argument("plan", metavar="PLAN.yaml", help="the plan (data_specs/batch_plan.md)")
    p.add_argument("-o", "--output", required=True, metavar="OUT", help="output folder")
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="steps at once (default: the core count; with --scheduler: the cluster's threads)")
    p.add_argument("--engine", choices=["local", "dask"], default="local",
                   help="local processes (default) or dask (distributed)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="dask scheduler, e.g. tcp://host:8786 (default with --engine dask: a local cluster)")
    p.add_argument("--force", action="store_true", help="recompute every step, even those up to date")


def _check(args) -> None:
    from eurocalib.errors import UsageError

    if args.scheduler and args.engine != "dask":
        raise UsageError(f"--scheduler {args.scheduler} needs --engine dask")


# An earlier batch's OUT resumes (batch.run refuses a folder that holds something else).
SPEC = _runner.Spec(inputs={"plan": "PLAN.yaml"}, stages="resumable", check=_check,
                    ranges=(_runner.Range("--jobs", lo=1),))


def run(args) -> int:
    return _runner.run(args, SPEC, _batch)


def _batch(args, out, src) -> int:
    from eurocalib import batch

    return batch.run(args.plan, args.output, engine=args.engine, jobs=args.jobs, scheduler=args.scheduler,
                     force=args.force).exit_status
