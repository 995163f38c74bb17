"""calibrate-cameras' stated uncertainties against corners from another generator than ours
(mrcal.synthesize_board_observations, tests/heldout_mrcal.py), and compare's verdict on such a
calibration against its truth. bench/accuracy_camera_uncertainty_heldout.py runs the same over
more seeds and prints every ratio."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("mrcal")

# real / stated, the median over the cameras of a few seeds: the bar of the stated uncertainty
# (a factor 2 either way; one camera's ratio over the imager is a chi of about 8 degrees of freedom,
# so single runs scatter by +-0.35)
MIN_RATIO, MAX_RATIO = 0.5, 2.0
SEEDS = (101, 102, 103)
# The fitted difference takes the best rotation over the imager, the frame-tied map the rotation
# the frames leave uncertain: a proxy biased low (median 0.51 over 20 cameras in the bench), so
# only held to this lower bound.
MIN_FITTED_RATIO = 0.25


def _calibrate(seed, **kw):
    from heldout_mrcal import synthesize

    from eurocalib import cameras as cc

    obs, target, truth = synthesize(seed, **kw)
    r = cc.calibrate(obs, target)
    assert r.usable, r.problems
    return obs, target, truth, r


def test_stated_uncertainties_match_the_errors_of_held_out_calibrations():
    """Intrinsics only: the raw projection error of the estimated intrinsics against the true lens
    (nothing fitted) against projection_uncertainty_intrinsics_only; frame-tied: the error of a
    point tied to the frames against projection_uncertainty, each within 0.5-2x (median over
    cameras and seeds); the fitted-rotation difference from the truth against the frame-tied map
    at infinity within MIN_FITTED_RATIO-2x. The intrinsics-only figure is the larger one (a
    principal-point error counts in full)."""
    from heldout_mrcal import honesty

    ratios = {"intrinsics_only": [], "frames_tied": [], "fitted": []}
    io_over_tied = []
    for seed in SEEDS:
        _, _, truth, r = _calibrate(seed)
        for i, (cam, h) in enumerate(honesty(r, truth).items()):
            for k in ratios:
                ratios[k].append(h[k]["ratio_rms"])
            io_over_tied.append(r.projection_uncertainty_intrinsics_only(i)["median"]
                                / r.projection_uncertainty_infinity(i)["median"])
            print(seed, cam, {k: round(h[k]["ratio_rms"], 2) for k in ratios},
                  "intrinsics-only / frame-tied at infinity", round(io_over_tied[-1], 2))
    for k, v in ratios.items():
        m = float(np.median(v))
        assert (MIN_FITTED_RATIO if k == "fitted" else MIN_RATIO) < m < MAX_RATIO, (k, m, v)
    assert np.median(io_over_tied) > 1.5, io_over_tied


def test_compare_of_a_held_out_calibration_with_its_truth_agrees(tmp_path):
    """calibrate-cameras through the CLI on mrcal's corners (noise typical of our detector on
    rendered frames), then compare with the truth: the intrinsics-only difference is under
    0.1 px (p95), the cameras agree, whatever their sigma count, which is reported beside."""
    from conftest import run_cli
    from heldout_mrcal import synthesize, write_truth_dataset

    obs, _, truth = synthesize(104, frames=120, sigma_px=0.05)
    ds, det, target = write_truth_dataset(tmp_path / "truth", obs, truth)
    run_cli("calibrate-cameras", ds, "--target", target, "--detections", det, "-o", tmp_path / "cal", "--no-plots",
            check=0)
    cal = json.loads((tmp_path / "cal" / "report.json").read_text())
    for _n, c in cal["cameras"].items():
        assert c["projection_uncertainty_intrinsics_only_px"]["comparison"] == "intrinsics_only"
        assert c["projection_uncertainty_at_infinity_px"]["comparison"] == "fitted"
        cov = np.asarray(c["intrinsics_covariance"])
        assert np.allclose(np.sqrt(np.diag(cov)), c["intrinsics_std"], rtol=1e-9)
    run_cli("compare", tmp_path / "cal", ds, "-o", tmp_path / "cmp", check=0)
    r = json.loads((tmp_path / "cmp" / "report.json").read_text())
    v = r["verdict"]
    for n in obs:
        e = r["cameras"][n]
        print(n, e["projection_diff_px"]["intrinsics_only"]["p95"], e["parameters_joint"])
        assert e["projection_diff_px"]["intrinsics_only"]["p95"] < 0.1
        assert e["practical_agreement"]["agree"]
        assert e["parameters_joint"]["covariance"]["candidate"] == "full"
        assert any(c["subject"] == n and c["key"] == "intrinsics_joint" for c in v["checks"])
    assert v["status"] == "agree", v["reasons"]


def test_cross_validation_widens_the_uncertainty_by_the_model_error():
    """A lens radtan-4 cannot describe (mrcal's rational LENSMODEL_OPENCV8, k3 = -0.012, about a
    pixel of model error at the image corners): the noise-only intrinsics-only uncertainty is
    several times short of the raw error against the true lens; the cross-validation's halves
    reveal it, and the widened uncertainty brings every camera's real / stated ratio closer to 1
    and the median over cameras within 0.5-2. (Nothing is widened on a radtan lens:
    tests/test_calibrate_cameras_synth.py, rendered images.)"""
    from heldout_mrcal import honesty

    from eurocalib import cameras as cc

    before, after = [], []
    for seed in (105, 107):
        obs, target, truth, r = _calibrate(seed, lensmodel="LENSMODEL_OPENCV8", extra_distortion=(-0.012, 0, 0, 0))
        cv = cc.cross_validate(obs, target)
        widening = {n: cv["cameras"][n]["widening"]["factor"] for n in obs}
        noise_only, widened = honesty(r, truth), honesty(r, truth, widening)
        for n in obs:
            w = cv["cameras"][n]["widening"]
            before.append(noise_only[n]["intrinsics_only"]["ratio_rms"])
            after.append(widened[n]["intrinsics_only"]["ratio_rms"])
            print(seed, n, w, "real / stated, noise only", before[-1], "widened", after[-1])
            assert w["widened"] and w["factor"] > w["threshold_ratio"], w
            assert before[-1] > MAX_RATIO
            assert abs(np.log(after[-1])) < abs(np.log(before[-1]))
    assert MIN_RATIO < np.median(after) < MAX_RATIO, after
