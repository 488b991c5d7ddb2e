"""The confidence of fix mode's corrections (jarfix.decide.confidence): fast coherent motion is not
an error; corrections below Settings.apply_threshold are kept as suggestions, not applied. (Video
000001 against its independent labelling: tests/benchmark/test_precision.py.)"""

import dataclasses
import json

import numpy as np

from jarfix import pipeline
from jarfix.adapters import posetrack
from jarfix.angles.skeleton import build_tree
from jarfix.decide import confidence
from jarfix.research.benchmark import example
from jarfix.settings import Settings
from jarfix.tracks import OUTLIER, SWAP, UNCHANGED


def _example_tracks(tmp_path):
    path = tmp_path / "v.json"
    path.write_text(json.dumps(example.make_document(seed=1)))
    return posetrack.read(path).tracks


def test_a_limb_moving_together_is_less_likely_an_error_than_one_keypoint_jumping_away_and_back():
    g, k = 30, 3  # keypoints: shoulder 0, elbow 1, wrist 2
    from jarfix.tracks import Layout

    layout = Layout(("right_shoulder", "right_elbow", "right_wrist"), ((0, 1), (1, 2)))
    tree = build_tree(layout, root="right_shoulder")
    t = np.arange(g, dtype=float)
    angle = 0.1 * t  # a fast swing: the wrist 11 px a frame on a person 160 px tall
    xy = np.zeros((g, k, 2))
    xy[:, 0] = [100.0, 100.0]
    xy[:, 1] = xy[:, 0] + 60 * np.c_[np.cos(angle), np.sin(angle)]
    xy[:, 2] = xy[:, 1] + 50 * np.c_[np.cos(angle), np.sin(angle)]
    mask = np.ones((g, k), bool)
    changed = np.zeros((g, k), bool)
    changed[15, 2] = True
    pred = xy.copy()
    # the same correction of the wrist at frame 15: onto its neighbours' straight line
    fixed = xy.copy()
    fixed[15, 2] = (xy[14, 2] + xy[16, 2]) / 2
    coherent = confidence.probability(
        confidence.run_features(xy, mask, fixed, changed, 160.0, tree, pred)[1], "outlier"
    )
    jumped = xy.copy()
    jumped[15, 2] += [0.0, 50.0]  # the wrist alone, away and back
    fixed2 = jumped.copy()
    fixed2[15, 2] = xy[15, 2]
    alone = confidence.probability(
        confidence.run_features(jumped, mask, fixed2, changed, 160.0, tree, pred)[1], "outlier"
    )
    assert alone[0] > 0.5 > coherent[0]


def test_corrections_below_the_threshold_are_suggestions_left_as_labelled(tmp_path):
    runs = {}
    for threshold in (0.0, 1.0):
        tracks = _example_tracks(tmp_path)
        pipeline.refine_tracks(tracks, dataclasses.replace(Settings(), apply_threshold=threshold))
        runs[threshold] = tracks
    every, none = runs[0.0], runs[1.0]
    assert any(((t.reason == OUTLIER) | (t.reason == SWAP)).any() for t in every)
    for a, b in zip(every, none):
        corrected = (a.reason == OUTLIER) | (a.reason == SWAP)
        assert not ((b.reason == OUTLIER) | (b.reason == SWAP)).any()  # nothing applied at threshold 1
        suggested = np.isfinite(b.suggested[..., 0])
        assert np.array_equal(suggested, corrected)  # ... and every correction suggested
        np.testing.assert_allclose(b.suggested[suggested], a.xy[corrected])
        np.testing.assert_array_equal(b.xy[suggested], b.original[..., :2][suggested])  # left as labelled
        assert np.array_equal(b.suggested_reason[suggested], a.reason[corrected])
        assert (b.suggested_reason[~suggested] == UNCHANGED).all()
        assert np.isfinite(a.trust[corrected]).all() and ((0 <= a.trust[corrected]) & (a.trust[corrected] <= 1)).all()
