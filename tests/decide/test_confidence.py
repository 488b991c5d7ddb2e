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


# a person about 180 px tall (Penn Action's 13 keypoints) drifting right and swaying, 60 frames at 30 fps
POSE = np.array(
    [[0, -85], [-22, -60], [22, -60], [-30, -30], [30, -30], [-32, 0], [32, 0]]
    + [[-15, 0], [15, 0], [-16, 45], [16, 45], [-17, 90], [17, 90]],
    float,
)
RIGHT_ELBOW, RIGHT_WRIST = 4, 6


def _person(g=60):
    t = np.arange(g)[:, None]
    return POSE[None] + [400.0, 300.0] + np.c_[2.0 * t, 3 * np.sin(0.2 * t)][:, None]


def _spike():
    """One clear error: the right wrist 70 px off on one frame of a smooth track."""
    xy = _person()
    xy[30, RIGHT_WRIST] += [0.0, -70.0]
    return xy


def _punch():
    """Fast motion: the right elbow and wrist punch out and back together over 7 frames (the wrist
    up to 83 px from where it was, 30 px a frame)."""
    xy = _person()
    reach = np.array([0, 0.35, 0.8, 1.0, 0.6, 0.2, 0])
    xy[27:34, RIGHT_ELBOW] += reach[:, None] * [25.0, -20.0]
    xy[27:34, RIGHT_WRIST] += reach[:, None] * [70.0, -45.0]
    return xy


def _fixed(xy, threshold):
    from jarfix.api import LAYOUTS
    from jarfix.tracks import Track

    kp = np.concatenate([xy, np.full(xy.shape[:2] + (1,), 2.0)], axis=-1)
    t = Track("v", 1, np.arange(len(xy)), kp, np.arange(len(xy)), LAYOUTS["penn13"])
    pipeline.refine_tracks([t], dataclasses.replace(Settings(), apply_threshold=threshold))
    return t


def test_an_isolated_wrist_spike_is_applied_and_a_fast_coherent_punch_is_not():
    # with every correction applied both are corrected: only the confidence tells them apart
    spike, punch = (_fixed(f(), 0.0) for f in (_spike, _punch))
    assert spike.reason[30, RIGHT_WRIST] == OUTLIER and (punch.reason[:, RIGHT_WRIST] == OUTLIER).any()
    p_spike = spike.trust[30, RIGHT_WRIST]
    p_punch = np.nanmax(punch.trust[:, RIGHT_WRIST])
    assert p_spike >= Settings().apply_threshold > p_punch  # both orderings: a constant model fails one
    default = Settings().apply_threshold
    spike, punch = _fixed(_spike(), default), _fixed(_punch(), default)
    np.testing.assert_allclose(spike.xy[30, RIGHT_WRIST], _person()[30, RIGHT_WRIST], atol=10.0)  # put back
    assert (punch.reason != OUTLIER).all() and (punch.reason != SWAP).all()
    off = np.linalg.norm(punch.xy[:, RIGHT_WRIST] - punch.original[:, RIGHT_WRIST, :2], axis=-1)
    assert off.max() < Settings().smooth_cap * 180  # left as labelled, but for the light smoothing


def test_the_model_loads_and_runs_without_torch():
    import subprocess
    import sys

    code = (
        "import sys; sys.modules['torch'] = None\n"
        "import numpy as np\n"
        "from jarfix.decide import confidence\n"
        "x = np.random.default_rng(0).normal(size=(200, len(confidence.FEATURES))) * 3\n"
        "for kind in ('outlier', 'swap'):\n"
        "    p = confidence.probability(x, kind)\n"
        "    assert p.shape == (200,) and ((0 <= p) & (p <= 1)).all() and p.std() > 0.01, kind\n"
        "    q = confidence.in_track(p, np.full(200, kind == 'swap'), np.arange(200) % 7)\n"
        "    assert q.shape == (200,) and ((0 <= q) & (q <= 1)).all() and q.std() > 0.01, kind\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


def test_a_keypoint_put_onto_another_joint_lies_on_it_only_on_the_run():
    from jarfix.tracks import Layout

    layout = Layout(("right_shoulder", "right_elbow", "right_wrist"), ((0, 1), (1, 2)))
    tree = build_tree(layout, root="right_shoulder")
    g = 20
    xy = np.zeros((g, 3, 2))
    xy[:, 1] = [60.0, 0.0]
    xy[:, 2] = [110.0, 0.0]
    xy[8:11, 2] = xy[8:11, 1] + 0.5  # the wrist clicked on the elbow for 3 frames
    mask = np.ones((g, 3), bool)
    changed = np.zeros((g, 3), bool)
    changed[8:11, 2] = True
    fixed = xy.copy()
    fixed[8:11, 2] = [110.0, 0.0]
    f = confidence.run_features(xy, mask, fixed, changed, 160.0, tree, xy)[1][0]
    names = list(confidence.FEATURES)
    nearest, beside = f[names.index("nearest")], f[names.index("nearest_beside")]
    assert np.isclose(nearest, np.log(np.hypot(0.5, 0.5) / 160 + 0.01))
    assert np.isclose(beside, np.log((np.hypot(0.5, 0.5) / 160 + 0.01) / (50 / 160 + 0.01)))
    mask[:, :2] = False  # no other keypoint labelled: nothing to lie on
    f = confidence.run_features(xy, mask, fixed, changed, 160.0, tree, xy)[1][0]
    assert f[names.index("nearest")] == np.log(1.01) and f[names.index("nearest_beside")] == 0.0


def test_a_jump_is_judged_against_the_tracks_usual_step_per_frame_whatever_the_labelling():
    from jarfix.tracks import Layout

    layout = Layout(("right_shoulder", "right_elbow", "right_wrist"), ((0, 1), (1, 2)))
    tree = build_tree(layout, root="right_shoulder")
    g, v, size = 90, 2.0, 160.0  # every joint drifts right by 2 px a frame
    xy = np.zeros((g, 3, 2))
    xy[..., 0] = v * np.arange(g)[:, None]
    xy[:, 1, 1], xy[:, 2, 1] = 60.0, 110.0
    mask = np.zeros((g, 3), bool)
    mask[:30] = True  # labelled densely, then every 4th frame: steps of 2 and 8 px
    mask[30::4] = True
    xy[15, 2, 1] += 40.0  # the wrist off by 40 px on one densely labelled frame
    changed = np.zeros((g, 3), bool)
    changed[15, 2] = True
    fixed = xy.copy()
    fixed[15, 2, 1] -= 40.0
    pred = fixed.copy()
    f = confidence.run_features(xy, mask, fixed, changed, size, tree, pred)[1][0]
    names = list(confidence.FEATURES)
    jump = np.hypot(v, 40.0) / size  # into and out of the run, one frame each
    assert np.isclose(f[names.index("track_jump")], np.log((jump + confidence.TINY) / (v / size + 0.01)))
    # the residual on the run against the wrist's median residual over the track (0: the model fits it)
    assert np.isclose(f[names.index("track_residual")], np.log((40.0 / size + 0.01) / 0.01))


def test_swapping_a_whole_arm_keeps_its_forearm_and_tears_the_upper_arm():
    from jarfix.tracks import Layout

    names = ("left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist")
    layout = Layout(names, ((0, 1), (0, 2), (1, 3), (2, 4), (3, 5)))
    tree = build_tree(layout, root="left_shoulder")
    g, size = 20, 200.0
    xy = np.zeros((g, 6, 2))
    xy[:, 1, 0] = 80.0  # shoulders 80 px apart, upper arms 50 px down, forearms 40 px further
    xy[:, 2], xy[:, 3] = xy[:, 0] + [0.0, 50.0], xy[:, 1] + [0.0, 50.0]
    xy[:, 4], xy[:, 5] = xy[:, 2] + [0.0, 40.0], xy[:, 3] + [0.0, 40.0]
    mask = np.ones((g, 6), bool)
    changed = np.zeros((g, 6), bool)
    changed[5:8, 2:] = True
    fixed = xy.copy()
    fixed[5:8, 2:] = xy[5:8, [3, 2, 5, 4]]  # both elbows and wrists swapped: a good pose torn
    runs, f = confidence.run_features(xy, mask, fixed, changed, size, tree, xy)
    column = list(confidence.FEATURES).index("pose_limb")
    torn = 2 * (np.hypot(80.0, 50.0) - 50.0) / size  # each upper arm as long as the diagonal
    assert np.allclose(f[:, column], -torn)
    assert np.allclose(f[[k for k, _ in runs].index(4), list(confidence.FEATURES).index("limb")], 0.0)
    # the labels swapped instead, and the correction puts them back: the same amount, the other way
    runs, f = confidence.run_features(fixed, mask, xy, changed, size, tree, xy)
    assert np.allclose(f[:, column], torn)


def test_the_tracks_context_counts_the_other_runs_of_the_same_track_only():
    prob = np.array([0.5, 0.9, 0.2, 0.7])
    x = confidence.track_context(prob, np.array([0, 0, 0, 1]))
    assert np.allclose(x[:, 0], np.log(prob / (1 - prob)))
    assert np.allclose(x[:, 1], np.log1p([1.1, 0.7, 1.4, 0.0]))
    assert np.allclose(x[:, 2], np.log1p([2, 2, 2, 0])) and (x[:, 3] == 1).all()
    assert np.allclose(confidence.track_context(prob)[:, 2], np.log1p(3))  # default: one track


def test_a_correction_is_more_likely_real_among_likely_errors_and_less_among_many_unlikely_ones():
    for swap in (False, True):
        alone = confidence.in_track(np.array([0.4]), np.array([swap]))[0]
        among_errors = confidence.in_track(np.array([0.4, 0.95, 0.95]), np.full(3, swap))[0]
        among_doubts = confidence.in_track(np.r_[0.4, np.full(12, 0.03)], np.full(13, swap))[0]
        assert among_doubts < alone < among_errors, swap


def test_the_runs_of_one_swapped_limb_share_one_probability_and_other_runs_keep_theirs():
    from jarfix.tracks import Layout

    names = ("left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle", "left_wrist")
    layout = Layout(names, ((0, 1), (0, 2), (1, 3), (2, 4), (3, 5)))
    tree = build_tree(layout, root="left_hip")
    rows = np.arange(5, 9)
    runs = [(2, rows), (3, rows), (4, rows[1:]), (5, rows[1:]), (6, rows), (2, np.arange(20, 22)), (0, rows)]
    swap = np.array([True, True, True, True, True, True, False])
    prob = np.array([0.9, 0.8, 0.3, 0.2, 0.1, 0.7, 0.6])
    out = confidence.joined_swaps(runs, prob, swap, tree, layout.mirror())
    # a lower leg swapped: both knees and both ankles over the same poses, one event
    assert np.allclose(out[:4], 0.55)
    # a wrist is no skeleton neighbour of a leg; the knee's later run shares no pose; an outlier stays apart
    assert np.allclose(out[4:], prob[4:])


def test_a_lower_leg_swapped_is_applied_or_left_whole(tmp_path):
    for rows in (slice(20, 23), slice(34, 36)):  # of the 46 rows of the example's first track
        t = _example_tracks(tmp_path)[0]
        names = list(t.layout.names)
        leg = [names.index(n) for n in ("left_knee", "right_knee", "left_ankle", "right_ankle")]
        t.keypoints[rows, leg] = t.keypoints[rows, [leg[1], leg[0], leg[3], leg[2]]]
        t.original = t.keypoints.copy()
        pipeline.refine_tracks([t], Settings())
        assert np.isfinite(t.trust[rows][:, leg]).all(), rows  # all four proposed
        # one confidence for the four, so both sides of the knee and the ankle go together
        assert np.allclose(t.trust[rows][:, leg], t.trust[rows][:, leg][0, 0])
        applied = t.reason[rows][:, leg] == SWAP
        assert applied.all() or not applied.any()
