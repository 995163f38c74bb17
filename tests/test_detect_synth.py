"""Detection accuracy against the exact truth of `eurocalib synth` (motion blur, optical blur, noise).

The bar: recall of fully visible tags at least 15 px wide >= 99 %, no corner more than
1 px from its true position for its id (zero wrong ids), median corner error <= 0.05 px and
99th percentile <= 0.2 px. Truth: OUT/truth/mav0/<cam>/corners.csv, the noise-free mid-exposure
projections of the corners of tags wholly in view (4 px margin), in the detections.csv format.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np
import pytest

MARGIN_PX = 4.0  # the generator's truth margin and the detector's default border_margin_px


def _by_frame(t_ns, corner_id, uv) -> dict:
    out = defaultdict(dict)
    for t, i, p in zip(t_ns, corner_id, np.asarray(uv).reshape(-1, 2)):
        out[int(t)][int(i)] = p
    return out


def evaluate(out, cameras=("cam0", "cam1")) -> dict:
    from eurocalib import _core, detection

    target = detection.read_target(out / "target.yaml")
    april = target.type == _core.TargetConfig.Type.aprilgrid
    expected = found = wrong = unverified = at_margin = 0
    errors = []
    for cam in cameras:
        r = detection.detect_camera(out / "mav0" / cam, target, detection.make_options(jobs=2))
        tr = _core.read_detections_csv(str(out / "truth" / "mav0" / cam / "corners.csv"))
        truth = _by_frame(tr["t_ns"], tr["corner_id"], tr["uv"])
        det = _by_frame(r["t_ns"], r["corner_id"], r["uv"])
        for t, tc in truth.items():
            dc = det.get(t, {})
            if april:  # every tag wholly in view and at least 15 px wide must be found
                for k in range(target.num_tags()):
                    ids = target.tag_corner_ids(k)
                    if not all(i in tc for i in ids):
                        continue
                    pts = np.array([tc[i] for i in ids])
                    if np.mean(np.linalg.norm(pts - np.roll(pts, 1, axis=0), axis=1)) < 15:
                        continue
                    expected += 1
                    found += any(i in dc for i in ids)
            elif len(tc) == target.num_points():  # a whole board in view must be found
                expected += 1
                found += bool(dc)
        w, h = _core.read_sensor_yaml(str(out / "truth" / "mav0" / cam / "sensor.yaml")).resolution
        units = ([target.tag_corner_ids(k) for k in range(target.num_tags())] if april
                 else [list(range(target.num_points()))])
        for t, dc in det.items():
            tc = truth.get(t, {})
            for ids in units:
                got = [i for i in ids if i in dc]
                missing = [i for i in got if i not in tc]
                if missing:
                    # The truth lists only tags whose true corners are all MARGIN_PX inside the
                    # image; the detector applies the same margin to its refined corners. A tag
                    # with a corner within a pixel of that line can fall on either side of it.
                    pts = np.array([dc[i] for i in got])
                    room = np.min(np.minimum(np.minimum(pts[:, 0], w - 1 - pts[:, 0]),
                                             np.minimum(pts[:, 1], h - 1 - pts[:, 1])))
                    if room < MARGIN_PX + 1.0:
                        at_margin += len(missing)
                    else:
                        unverified += len(missing)
                for i in got:
                    if i in tc:
                        e = float(np.linalg.norm(dc[i] - tc[i]))
                        wrong += e > 1.0
                        errors.append(e)
    e = np.array(errors)
    return {"expected": expected, "recall": found / max(expected, 1), "wrong": wrong, "unverified": unverified,
            "at_margin": at_margin, "corners": len(e), "median": float(np.median(e)),
            "p99": float(np.percentile(e, 99))}


@pytest.mark.parametrize("scenario,duration,seed", [("cam_april", 1.5, 3), ("cam_checkerboard", 2.0, 4)])
def test_accuracy_against_synthetic_truth(tmp_path, scenario, duration, seed):
    from eurocalib import synthetic

    out = tmp_path / scenario
    synthetic.generate(out, scenario, seed=seed, duration=duration)
    s = evaluate(out)
    print(scenario, s)
    assert s["expected"] >= (500 if scenario == "cam_april" else 10), s
    assert s["recall"] >= 0.99, s
    assert s["wrong"] == 0, s
    assert s["unverified"] == 0, s  # no corner where the truth has none (cut tags, other ids)
    assert s["median"] <= 0.05, s
    assert s["p99"] <= 0.2, s
