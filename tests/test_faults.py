"""Fault injection: the input people really bring, and what every command must do with it.

Each case runs the CLI (eurocalib.cli.main in this process, or a subprocess where the fault is
at the file-descriptor level) on small synthetic data with one fault, and checks the answer:
the exit status, a message naming the cause, no traceback, no stale or mixed output folder, and
inputs byte-identical afterwards. The classes: output folders (reused, forced, unwritable,
inside / equal to / containing an input, interrupted, a full disk), camera timestamps
(duplicated, decreasing), detections of frames the dataset does not have, validate's value
checks (focal length, principal point, noise densities, PNGs cut short), libpng's messages, and
an untrusted result that must say so inside its files.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli

from eurocalib import cli

SEED_APRIL = 21  # seeds of the fault suite's own sequences
SEED_IMU = 22


# ---------------------------------------------------------------------------------------------
# Helpers


def tree_hash(path: Path) -> str:
    """Hash of every file's relative path and bytes under PATH (or of the file itself)."""
    h = hashlib.sha256()
    path = Path(path)
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    for f in files:
        h.update(str(f.relative_to(path) if f != path else f.name).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def files_of(path: Path) -> set:
    return {str(p.relative_to(path)) for p in Path(path).rglob("*")}


def run(capfd, *args) -> tuple[int, str, str]:
    """eurocalib ARGS in this process: (exit status, stdout, stderr). An exception escaping main
    (it would print a traceback) fails the test."""
    code = cli.main([str(a) for a in args])
    out, err = capfd.readouterr()
    assert "Traceback" not in err, err
    return code, out, err


def refused(capfd, *args, cause: str) -> str:
    code, _, err = run(capfd, *args)
    assert code == 1, err
    assert cause in err, err
    return err


def no_staging_left(parent: Path) -> None:
    left = [p.name for p in Path(parent).iterdir() if ".staging-" in p.name or ".old-" in p.name]
    assert not left, left


@contextlib.contextmanager
def unchanged(*paths):
    """Asserts that PATHS are byte-identical after the block."""
    before = [tree_hash(p) for p in paths]
    yield
    assert [tree_hash(p) for p in paths] == before, "an input was modified"


def copy_dataset(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


# ---------------------------------------------------------------------------------------------
# Data: a short rendered AprilGrid sequence with its detections, and an IMU sequence with
# corner detections (from the truth) and camera lists, no images.


@pytest.fixture(scope="module")
def april(tmp_path_factory):
    from eurocalib import synthetic

    root = tmp_path_factory.mktemp("april")
    seq = root / "seq"
    synthetic.generate(seq, "cam_april", seed=SEED_APRIL, duration=0.5, supersampling=1)
    det = root / "det"
    assert cli.main(["detect", str(seq), "--target", str(seq / "target.yaml"), "-o", str(det), "--jobs", "2"]) == 0
    return seq, det


@pytest.fixture(scope="module")
def imu(tmp_path_factory):
    """imu_april without images: mav0/cam*/{sensor.yaml, data.csv} (the frames of the truth
    corners) and det/cam*/detections.csv (the truth corners plus 0.2 px noise)."""
    from eurocalib import synthetic

    root = tmp_path_factory.mktemp("imu")
    seq = root / "seq"
    synthetic.generate(seq, "imu_april", seed=SEED_IMU, duration=4.0, images=False)
    det = synthetic.noisy_detections(seq, root / "det", sigma_px=0.2, seed=SEED_IMU, camera_folders=True)
    return seq, det


@pytest.fixture(scope="module")
def vicon(tmp_path_factory):
    from eurocalib import synthetic

    seq = tmp_path_factory.mktemp("vicon") / "seq"
    synthetic.generate(seq, "vicon_room", seed=SEED_IMU, duration=6.0)
    return seq


def commands_that_write(april, imu, vicon):
    """(name, argv without -o) of every command that writes an output folder, on good inputs."""
    seq, det = april
    iseq, idet = imu
    target = seq / "target.yaml"
    return [
        ("validate", ["validate", seq]),
        ("detect", ["detect", seq, "--target", target, "--jobs", "2"]),
        ("calibrate-cameras", ["calibrate-cameras", seq, "--target", target, "--detections", det, "--no-plots"]),
        ("calibrate-imu-camera", ["calibrate-imu-camera", iseq, "--target", iseq / "target.yaml", "--detections",
                                  idet, "--intrinsics-from", iseq / "truth", "--no-plots"]),
        ("align-groundtruth", ["align-groundtruth", vicon, "--no-plots"]),
        ("compare", ["compare", seq / "truth", seq / "truth"]),
    ]


# ---------------------------------------------------------------------------------------------
# Output folders


def test_output_inside_equal_to_or_containing_an_input_is_refused(april, imu, vicon, tmp_path, capfd):
    seq, det = april
    iseq, idet = imu
    for _name, argv in commands_that_write(april, imu, vicon):
        src = Path(argv[1])
        with unchanged(seq, det, iseq, idet, vicon):
            refused(capfd, *argv, "-o", src, cause="is the input")
            refused(capfd, *argv, "-o", src / "mav0" / "out", cause="is inside the input")
            refused(capfd, *argv, "-o", src.parent, cause="contains the input")
        no_staging_left(src.parent)
    # detect, the one that used to write into its dataset, and the other inputs of a command
    with unchanged(seq, det):
        refused(capfd, "detect", seq, "--target", seq / "target.yaml", "-o", seq, cause="is the input")
        refused(capfd, "calibrate-cameras", seq, "--target", seq / "target.yaml", "--detections", det, "-o", det,
                cause="is the input")
        refused(capfd, "calibrate-cameras", seq, "--target", seq / "target.yaml", "--detections", det,
                "-o", det / "cam0", cause="is inside the input")


def test_reused_output_is_refused_and_force_replaces_it_whole(april, imu, vicon, tmp_path, capfd):
    for name, argv in commands_that_write(april, imu, vicon):
        out = tmp_path / name
        code, _, err = run(capfd, *argv, "-o", out)
        assert code in (0, 1), err  # 1: an untrusted calibration of a short sequence still lands
        first = files_of(out)
        # A stale file of an earlier run that this run does not write.
        (out / "mav0" / "cam9").mkdir(parents=True, exist_ok=True)
        (out / "mav0" / "cam9" / "sensor.yaml").write_text("sensor_type: camera\n")
        before = tree_hash(out)
        refused(capfd, *argv, "-o", out, cause="exists and is not empty (use --force to replace it)")
        assert tree_hash(out) == before, name
        code2, _, err = run(capfd, *argv, "-o", out, "--force")
        assert code2 == code, err
        assert not (out / "mav0" / "cam9").exists(), f"{name}: stale sensor.yaml kept"
        assert files_of(out) == first, name  # exactly the files of one run: none stale, none missing
        assert (out / "report.json").is_file(), name
        no_staging_left(tmp_path)


def test_same_output_twice_gives_the_same_files(april, tmp_path, capfd):
    """--force replaces the folder by the new run's files only (validate writes deterministically)."""
    seq, _ = april
    out = tmp_path / "v"
    assert run(capfd, "validate", seq, "-o", out)[0] == 0
    first = tree_hash(out)
    (out / "extra.txt").write_text("left over")
    assert run(capfd, "validate", seq, "-o", out, "--force")[0] == 0
    assert tree_hash(out) == first


def _readonly_folder(tmp_path):
    """A folder this process cannot write into: a read-only tmpfs when running as root (root
    ignores permissions), else a chmod 555 folder. None when neither is possible."""
    ro = tmp_path / "ro"
    ro.mkdir()
    if os.geteuid() != 0:
        ro.chmod(0o555)
        return ro, lambda: ro.chmod(0o755)
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(ro)], capture_output=True).returncode:
        return None, None
    return ro, lambda: subprocess.run(["umount", str(ro)], check=True)


def test_unwritable_output_is_refused_before_any_work(april, tmp_path, capfd, monkeypatch):
    from eurocalib import detection

    seq, det = april
    ro, undo = _readonly_folder(tmp_path)
    if ro is None:
        pytest.skip("cannot make a read-only folder here")
    try:
        def no_work(*a, **k):
            raise AssertionError("detection ran before the output folder was checked")

        monkeypatch.setattr(detection, "detect_camera", no_work)
        with unchanged(seq):
            err = refused(capfd, "detect", seq, "--target", seq / "target.yaml", "-o", ro / "out",
                          cause=f"cannot write the output folder in {ro}")
        assert "Read-only file system" in err or "Permission denied" in err, err
        refused(capfd, "validate", seq, "-o", ro / "out", cause=str(ro))
        refused(capfd, "synth", ro / "s", "--scenario", "vicon_room", "--duration", "1", cause=str(ro))
    finally:
        undo()
    # A file where the parent folder should be.
    blocker = tmp_path / "file"
    blocker.write_text("x")
    refused(capfd, "validate", seq, "-o", blocker / "out", cause=str(blocker))
    refused(capfd, "validate", seq, "-o", blocker, cause="exists and is not a folder")


def test_interrupted_run_leaves_the_earlier_output_untouched(april, tmp_path, capfd, monkeypatch):
    from eurocalib import detection
    from eurocalib import util as _util

    seq, _ = april
    out = tmp_path / "det"
    target = seq / "target.yaml"
    assert run(capfd, "detect", seq, "--target", target, "-o", out, "--jobs", "2")[0] == 0
    before = tree_hash(out)
    real = detection.write_coverage_png
    calls = []

    def interrupt_midway(*a, **k):  # the first camera's files are written, then Ctrl-C
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(detection, "write_coverage_png", interrupt_midway)
    code, _, err = run(capfd, "detect", seq, "--target", target, "-o", out, "--jobs", "2", "--force")
    assert code == 130 and "interrupted" in err, err
    assert tree_hash(out) == before
    no_staging_left(tmp_path)
    # Interrupted on a first run: nothing at OUT.
    calls.clear()
    code, _, err = run(capfd, "detect", seq, "--target", target, "-o", tmp_path / "new", "--jobs", "2")
    assert code == 130 and not (tmp_path / "new").exists()
    no_staging_left(tmp_path)
    # Interrupted while another command writes its report: nothing at OUT.
    def interrupt(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(_util, "write_json", interrupt)
    code, _, _ = run(capfd, "validate", seq, "-o", tmp_path / "v")
    assert code == 130 and not (tmp_path / "v").exists()
    no_staging_left(tmp_path)


def test_killed_run_leaves_the_earlier_output_untouched(tmp_path, capfd):
    """A real interruption: SIGTERM (what a job scheduler sends) while synth renders into its
    staging folder with --force over an earlier output."""
    import signal
    import time

    out = tmp_path / "s"
    assert run(capfd, "synth", out, "--scenario", "vicon_room", "--duration", "2")[0] == 0
    before = tree_hash(out)
    p = subprocess.Popen([sys.executable, "-m", "eurocalib.cli", "synth", str(out), "--scenario", "cam_april",
                          "--duration", "20", "--threads", "1", "--force"], stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while not any(tmp_path.glob(".s.staging-*/mav0/cam0/data/*.png")) and time.time() < deadline and p.poll() is None:
        time.sleep(0.1)
    p.send_signal(signal.SIGTERM)
    err = p.communicate(timeout=120)[1]
    assert p.returncode == 130 and "interrupted" in err and "Traceback" not in err, err
    assert tree_hash(out) == before
    no_staging_left(tmp_path)


@pytest.fixture
def tiny_disk(small_disk):
    """A 400 kB tmpfs: enough for the first files, not for the images."""
    return small_disk(400)


def test_full_disk_is_an_error_naming_the_file(april, tiny_disk):
    seq, _ = april
    for argv in (["detect", seq, "--target", seq / "target.yaml", "--draw", "3", "--jobs", "2"],
                 ["synth", "--scenario", "cam_april", "--duration", "0.3", "--supersampling", "1"]):
        out = tiny_disk / argv[0]
        args = argv[:1] + [out] + argv[1:] if argv[0] == "synth" else argv + ["-o", out]
        with unchanged(seq):
            p = run_cli(*args)
        assert p.returncode == 1, p.stderr
        assert "No space left on device" in p.stderr and str(out) in p.stderr, p.stderr
        assert "Traceback" not in p.stderr and "libpng" not in p.stderr, p.stderr
        assert not out.exists()
        no_staging_left(tiny_disk)


def test_file_size_limit_is_an_error_not_a_traceback(april, tmp_path):
    """The same through the kernel's file-size limit (EFBIG), where no tmpfs can be mounted."""
    import resource
    import signal

    seq, _ = april

    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (20000, 20000))

    out = tmp_path / "d"
    p = subprocess.run([sys.executable, "-m", "eurocalib.cli", "detect", str(seq), "--target", str(seq / "target.yaml"),
                        "-o", str(out), "--jobs", "2"], capture_output=True, text=True, preexec_fn=limit)
    assert p.returncode == 1, p.stderr
    assert "File too large" in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert not out.exists()
    no_staging_left(tmp_path)


def test_missing_or_unreadable_inputs_are_named(april, tmp_path, capfd):
    seq, det = april
    bad = copy_dataset(seq, tmp_path / "noimages")
    shutil.rmtree(bad / "mav0" / "cam0" / "data")
    refused(capfd, "detect", bad, "--target", bad / "target.yaml", "-o", tmp_path / "o",
            cause=f"{bad / 'mav0' / 'cam0' / 'data'}: no such folder")
    refused(capfd, "calibrate-cameras", bad, "--target", bad / "target.yaml", "-o", tmp_path / "o",
            cause=f"{bad / 'mav0' / 'cam0' / 'data'}: no such folder")
    (bad / "mav0" / "cam1" / "data.csv").unlink()
    (bad / "mav0" / "cam1" / "data.csv").mkdir()  # a folder where a file should be
    refused(capfd, "detect", bad, "--target", bad / "target.yaml", "--cameras", "cam1", "-o", tmp_path / "o",
            cause=str(bad / "mav0" / "cam1" / "data.csv"))
    no_staging_left(tmp_path)


# ---------------------------------------------------------------------------------------------
# synth into an earlier output


def test_synth_replaces_an_earlier_output_only_with_force(tmp_path, capfd):
    out = tmp_path / "s"
    argv = ["synth", out, "--scenario", "vicon_room", "--duration", "2", "--seed", "5"]
    assert run(capfd, *argv)[0] == 0
    (out / "my_notes.txt").write_text("the user's own file")
    before = tree_hash(out)
    refused(capfd, *argv[:-1], "6", cause="exists and is not empty (use --force to replace it)")
    assert tree_hash(out) == before
    assert run(capfd, *argv[:-1], "6", "--force")[0] == 0
    assert not (out / "my_notes.txt").exists()
    assert "seed: 6" in (out / "truth" / "truth.yaml").read_text()
    no_staging_left(tmp_path)


# ---------------------------------------------------------------------------------------------
# Camera timestamps: the same message from every command


def _edit_camera_csv(seq: Path, dst: Path, how: str) -> tuple[Path, str]:
    """A copy of SEQ whose cam0/data.csv has its 4th frame duplicated or moved before the 3rd;
    returns the copy and the message every command must give."""
    ds = copy_dataset(seq, dst)
    csv = ds / "mav0" / "cam0" / "data.csv"
    lines = csv.read_text().splitlines()
    t3, t4 = lines[3].split(",")[0], lines[4].split(",")[0]
    if how == "duplicate":
        lines.insert(5, lines[4])
        msg = f"{csv}:6: duplicate timestamp {t4} (also on line 5) (expected strictly increasing timestamps)"
    else:
        lines[3], lines[4] = lines[4], lines[3]
        msg = f"{csv}:5: timestamp {t3} is earlier than the previous row's {t4} (expected strictly increasing timestamps)"
    csv.write_text("\n".join(lines) + "\n")
    return ds, msg


@pytest.mark.parametrize("how", ["duplicate", "decreasing"])
def test_bad_camera_timestamps_are_the_same_error_everywhere(april, imu, tmp_path, capfd, how):
    seq, det = april
    ds, msg = _edit_camera_csv(seq, tmp_path / "ds", how)
    target = ds / "target.yaml"
    with unchanged(ds, det):
        code, out, _ = run(capfd, "validate", ds)
        assert code == 1 and f"error: {msg}" in out, out
        refused(capfd, "detect", ds, "--target", target, "-o", tmp_path / "o1", cause=msg)
        refused(capfd, "calibrate-cameras", ds, "--target", target, "-o", tmp_path / "o2", cause=msg)
        refused(capfd, "calibrate-cameras", ds, "--target", target, "--detections", det, "-o", tmp_path / "o3",
                cause=msg)
    assert not any((tmp_path / f"o{i}").exists() for i in (1, 2, 3))
    iseq, idet = imu
    ids, imsg = _edit_camera_csv(iseq, tmp_path / "ids", how)
    with unchanged(ids, idet):
        refused(capfd, "calibrate-imu-camera", ids, "--target", ids / "target.yaml", "--detections", idet,
                "--intrinsics-from", ids / "truth", "-o", tmp_path / "o4", cause=imsg)
    no_staging_left(tmp_path)


def test_detections_of_frames_the_dataset_does_not_have_are_refused(april, imu, tmp_path, capfd):
    """Detections made on a longer copy of the sequence: the first stamp that is not a frame is named."""
    seq, det = april
    ds = copy_dataset(seq, tmp_path / "short")
    csv = ds / "mav0" / "cam1" / "data.csv"
    lines = csv.read_text().splitlines()
    csv.write_text("\n".join(lines[:-3]) + "\n")  # the last 3 frames are gone
    first_gone = next(int(l.split(",")[0]) for l in lines[-3:]
                      if l.split(",")[0] in (det / "cam1" / "detections.csv").read_text())
    with unchanged(ds, det):
        refused(capfd, "calibrate-cameras", ds, "--target", ds / "target.yaml", "--detections", det,
                "-o", tmp_path / "o", cause=f"timestamp {first_gone} is not a frame of {csv}")
    # validate checks a detections.csv kept beside the images the same way
    shutil.copy(det / "cam1" / "detections.csv", ds / "mav0" / "cam1" / "detections.csv")
    code, out, _ = run(capfd, "validate", ds)
    assert code == 1 and f"detection timestamps are not frames of {csv} (first: {first_gone})" in out, out
    iseq, idet = imu
    ids = copy_dataset(iseq, tmp_path / "ishort")
    icsv = ids / "mav0" / "cam0" / "data.csv"
    ilines = icsv.read_text().splitlines()
    icsv.write_text("\n".join(ilines[:-5]) + "\n")
    with unchanged(ids, idet):
        refused(capfd, "calibrate-imu-camera", ids, "--target", ids / "target.yaml", "--detections", idet,
                "--intrinsics-from", ids / "truth", "-o", tmp_path / "io",
                cause=f"timestamp {ilines[-5].split(',')[0]} is not a frame of {icsv}")
    assert not (tmp_path / "o").exists() and not (tmp_path / "io").exists()


# ---------------------------------------------------------------------------------------------
# validate's value checks


def _set_yaml_key(path: Path, key: str, value: str) -> int:
    """Replace KEY's value in a sensor.yaml; returns its line number."""
    lines = path.read_text().splitlines()
    n = next(i for i, l in enumerate(lines) if l.startswith(key + ":"))
    comment = lines[n].split("#", 1)[1] if "#" in lines[n] else ""
    lines[n] = f"{key}: {value}" + (f" #{comment}" if comment else "")
    path.write_text("\n".join(lines) + "\n")
    return n + 1


@pytest.mark.parametrize("intrinsics,problem", [
    ("[0.0, 457.0, 367.0, 248.0]", "focal length fu = 0 (expected a focal length > 0 px)"),
    ("[458.0, -457.0, 367.0, 248.0]", "focal length fv = -457 (expected a focal length > 0 px)"),
    ("[458.0, 457.0, 800.0, 248.0]", "principal point (800, 248) is outside the 752x480 image"),
    ("[458.0, 457.0, 367.0, -3.0]", "principal point (367, -3) is outside the 752x480 image"),
])
def test_validate_rejects_impossible_intrinsics(april, tmp_path, capfd, intrinsics, problem):
    seq, _ = april
    ds = copy_dataset(seq / "truth", tmp_path / "t")
    yaml_path = ds / "mav0" / "cam0" / "sensor.yaml"
    line = _set_yaml_key(yaml_path, "intrinsics", intrinsics)
    with unchanged(ds):
        code, out, _ = run(capfd, "validate", ds)
    assert code == 1 and f"error: {yaml_path}:{line}: intrinsics: {problem}" in out, out


def test_validate_noise_densities(imu, tmp_path, capfd):
    iseq, _ = imu
    ds = tmp_path / "n"
    shutil.copytree(iseq / "mav0" / "imu0", ds / "mav0" / "imu0")
    yaml_path = ds / "mav0" / "imu0" / "sensor.yaml"
    line = _set_yaml_key(yaml_path, "gyroscope_random_walk", "0.0")
    with unchanged(ds):
        code, out, _ = run(capfd, "validate", ds)
    assert code == 0, out  # a warning: not measured yet
    assert f"warning: {yaml_path}:{line}: gyroscope_random_walk = 0: not measured yet" in out, out
    _set_yaml_key(yaml_path, "gyroscope_random_walk", "-1.0e-5")
    code, out, _ = run(capfd, "validate", ds)
    assert code == 1 and f"error: {yaml_path}:{line}: gyroscope_random_walk: -1e-05 is less than the minimum of 0" in out, out


def test_png_cut_short_is_found_without_decoding_and_libpng_stays_quiet(april, tmp_path, capfd):
    seq, _ = april
    ds = copy_dataset(seq, tmp_path / "cut")
    png = sorted((ds / "mav0" / "cam0" / "data").glob("*.png"))[4]
    data = png.read_bytes()
    png.write_bytes(data[: len(data) * 2 // 3])  # an interrupted copy
    with unchanged(ds):
        code, out, _ = run(capfd, "validate", ds)
        assert code == 1 and f"error: {png}: PNG cut short" in out, out
        # detect reports the frame as unreadable in its own words; libpng prints nothing itself.
        p = run_cli("detect", ds, "--target", ds / "target.yaml", "-o", tmp_path / "d", "--draw", "20", "--jobs", "2")
    assert p.returncode == 0, p.stderr
    assert "libpng" not in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert f"unreadable: {png}: cannot decode the image (the PNG file is cut short)" in p.stderr, p.stderr


# ---------------------------------------------------------------------------------------------
# An untrusted result lands, marked inside its files


def test_untrusted_result_says_so_inside_its_files(imu, tmp_path, capfd):
    """Camera-IMU with cam0's first 12 frames only (of 4 s of IMU data): T_BS is not observable.
    The run ends untrusted, and every calibration file it writes says so."""
    from eurocalib.io import dataset

    iseq, idet = imu
    d = dataset.read_detections_csv(str(idet / "cam0" / "detections.csv"))
    t = np.asarray(d["t_ns"])
    keep = np.isin(t, np.unique(t)[:12])
    few = tmp_path / "few"
    (few / "cam0").mkdir(parents=True)
    dataset.write_detections_csv(str(few / "cam0" / "detections.csv"), t[keep], np.asarray(d["corner_id"])[keep],
                                 np.asarray(d["uv"])[keep])
    out = tmp_path / "u"
    code, _, err = run(capfd, "calibrate-imu-camera", iseq, "--target", iseq / "target.yaml", "--detections", few,
                       "--cameras", "cam0", "--intrinsics-from", iseq / "truth", "--no-plots", "-o", out)
    assert code == 1 and "not observable" in err and "marked untrusted" in err, err
    reason = err.split("error: ", 1)[1].split(" (outputs written")[0]
    for sensor in ("cam0", "imu0"):
        comment = dataset.read_sensor_yaml(str(out / "mav0" / sensor / "sensor.yaml")).comment
        assert comment.startswith(f"UNTRUSTED RESULT (eurocalib): {reason}"), comment
    assert (out / "camchain-imucam.yaml").read_text().startswith(f"%YAML 1.1\n---\n# UNTRUSTED RESULT (eurocalib): {reason}")
    no_staging_left(tmp_path)


def test_untrusted_marks_written_files(imu, tmp_path):
    """staged_output lands an UntrustedResult and marks every calibration file it holds, whatever
    the writer; a trusted run's files carry no mark."""
    from eurocalib.errors import UntrustedResult
    from eurocalib.io import dataset
    from eurocalib.util import staged_output, untrusted_note

    iseq, _ = imu
    out = tmp_path / "o"
    with pytest.raises(UntrustedResult):
        with staged_output(out) as stage:
            (stage / "mav0" / "cam0").mkdir(parents=True)
            shutil.copy(iseq / "truth/mav0/cam0/sensor.yaml", stage / "mav0/cam0/sensor.yaml")
            (stage / "camchain.yaml").write_text("cam0:\n  camera_model: pinhole\n")
            raise UntrustedResult("rotation about z not observable")
    s = dataset.read_sensor_yaml(str(out / "mav0/cam0/sensor.yaml"))
    assert s.comment.startswith(untrusted_note(["rotation about z not observable"]))
    truth = dataset.read_sensor_yaml(str(iseq / "truth/mav0/cam0/sensor.yaml"))
    assert np.allclose(s.T_BS, truth.T_BS) and s.intrinsics == truth.intrinsics
    assert (out / "camchain.yaml").read_text().startswith("# UNTRUSTED RESULT (eurocalib): rotation about z")  # no header
    with staged_output(tmp_path / "ok") as stage:
        (stage / "camchain.yaml").write_text("cam0: {}\n")
    assert not (tmp_path / "ok" / "camchain.yaml").read_text().startswith("#")
