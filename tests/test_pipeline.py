import copy
import json

import numpy as np
import pytest
from conftest import make_example

from jarfix import pipeline
from jarfix.adapters import posetrack
from jarfix.cli import main
from jarfix.tracks import OUTLIER, SMOOTHED, SWAP, UNCHANGED


@pytest.fixture
def clean_and_corrupted(tmp_path):
    """A dense walking track without injected errors, and a copy with one displaced wrist run and
    one left/right knee+ankle swap run."""
    doc = make_example.make_document(seed=3, num_frames=80, sparse=False, errors=False)
    path = tmp_path / "clean.json"
    path.write_text(json.dumps(doc))
    clean = posetrack.read(path)
    bad = posetrack.read(path)
    t = bad.tracks[0]
    size = pipeline.track_size(t)
    t.keypoints[30:33, 9, :2] += [0.3 * size, 0.0]  # left wrist, 3 frames
    t.keypoints[50:53, [13, 14, 15, 16]] = t.keypoints[50:53, [14, 13, 16, 15]]  # leg swap, 3 frames
    for tr in bad.tracks:
        tr.original = tr.keypoints.copy()
    return clean, bad, size


def test_fix_mode_repairs_outliers_and_swaps_without_harm(clean_and_corrupted):
    clean, bad, size = clean_and_corrupted
    results = pipeline.refine_tracks(bad.tracks, pipeline.Settings())
    t, c = bad.tracks[0], clean.tracks[0]
    err = np.linalg.norm(t.xy - c.xy, axis=-1) / size
    assert (err[30:33, 9] < 0.1).all()  # the displaced wrist is back
    assert (err[50:53, 13:17] < 0.1).all()  # the swapped legs are back
    assert (t.reason[50:53, 15:17] == SWAP).all()  # the ankles; the knees are close together in this walk
    assert (t.reason[30:33, 9] == OUTLIER).all()
    good = c.mask.copy()
    good[30:33, 9] = False
    good[50:53, 13:17] = False
    assert (err[good] <= 0.05).mean() > 0.99  # good keypoints barely move
    assert results[0].swaps == 3 and results[0].outliers >= 3  # swaps: frames with a swap
    assert results[0].status == "refined"


def test_unannotated_keypoints_never_move_and_nothing_is_added(clean_and_corrupted):
    _, bad, _ = clean_and_corrupted
    before = [t.keypoints.copy() for t in bad.tracks]
    pipeline.refine_tracks(bad.tracks, pipeline.Settings())
    for t, b in zip(bad.tracks, before):
        hidden = b[..., 2] == 0
        assert np.array_equal(t.keypoints[hidden], b[hidden])
        assert np.array_equal(t.keypoints[..., 2], b[..., 2])
        assert (t.reason[hidden] == UNCHANGED).all()


def test_flag_mode_changes_nothing_but_says_what_fix_would(clean_and_corrupted):
    _, bad, _ = clean_and_corrupted
    before = bad.tracks[0].keypoints.copy()
    results = pipeline.refine_tracks(bad.tracks, pipeline.Settings(mode="flag"))
    assert np.array_equal(bad.tracks[0].keypoints, before)
    assert (bad.tracks[0].reason[50:53, 15:17] == SWAP).all()
    assert results[0].keypoints_changed == 0 and results[0].swaps == 3


def test_smooth_mode_rebuilds_every_annotated_keypoint(clean_and_corrupted):
    _, bad, _ = clean_and_corrupted
    pipeline.refine_tracks(bad.tracks, pipeline.Settings(mode="smooth"))
    t = bad.tracks[0]
    assert np.isin(t.reason[t.mask], (SMOOTHED, OUTLIER)).all()
    assert np.isfinite(t.xy[t.mask]).all()


def test_short_tracks_are_left_unchanged_and_say_why(clean_and_corrupted):
    _, bad, _ = clean_and_corrupted
    short = copy.deepcopy(bad.tracks[0])
    for name in ("frames", "keypoints", "annotations", "original", "reason"):
        setattr(short, name, getattr(short, name)[:5].copy())
    before = short.keypoints.copy()
    (result,) = pipeline.refine_tracks([short], pipeline.Settings())
    assert result.left_unchanged and "too short" in result.status
    assert np.array_equal(short.keypoints, before)


@pytest.mark.parametrize("method", pipeline.CLASSIC)
def test_classic_methods_share_the_pipeline(clean_and_corrupted, method):
    _, bad, _ = clean_and_corrupted
    results = pipeline.refine_tracks(bad.tracks, pipeline.Settings(method=method))
    assert len(results) == len(bad.tracks)
    for t in bad.tracks:
        assert np.isfinite(t.xy[t.mask]).all()


def test_sparse_labelling_keeps_every_annotation(tmp_path, capsys):
    doc = make_example.make_document(seed=4)  # PoseTrack-style: dense block + every 4th frame
    src = tmp_path / "in.json"
    src.write_text(json.dumps(doc))
    out = tmp_path / "out.json"
    assert main(["posetrack", str(src), str(out), "--quiet"]) == 0
    after = json.loads(out.read_text())
    assert len(after["annotations"]) == len(doc["annotations"])
    for a, b in zip(doc["annotations"], after["annotations"]):
        assert {k: v for k, v in a.items() if k != "keypoints"} == {k: v for k, v in b.items() if k != "keypoints"}
        ka, kb = np.reshape(a["keypoints"], (-1, 3)), np.reshape(b["keypoints"], (-1, 3))
        assert np.array_equal(ka[:, 2], kb[:, 2])
        assert np.array_equal(ka[ka[:, 2] == 0], kb[ka[:, 2] == 0])


def test_relative_angles_refine_too(clean_and_corrupted):
    _, bad, size = clean_and_corrupted
    before = bad.tracks[0].keypoints.copy()
    pipeline.refine_tracks(bad.tracks, pipeline.Settings(angle_kind="relative"))
    t = bad.tracks[0]
    assert np.isfinite(t.xy[t.mask]).all()
    moved = np.linalg.norm(t.xy - before[..., :2], axis=-1)[t.mask] / size
    assert 0 < moved.mean() < 0.03  # it smooths, and moves keypoints only a little on average


def test_a_wrong_keypoint_in_the_first_frame_is_fixed(clean_and_corrupted):
    clean, bad, size = clean_and_corrupted
    t, c = bad.tracks[0], clean.tracks[0]
    t.keypoints[0, 9, :2] += [0.0, 0.16 * size]  # left wrist, first frame only: no running median can tell
    t.original = t.keypoints.copy()
    pipeline.refine_tracks(bad.tracks, pipeline.Settings())
    assert np.linalg.norm(t.xy[0, 9] - c.xy[0, 9]) < 0.1 * size
    assert t.reason[0, 9] == OUTLIER


def test_near_ends_and_bridged():
    from jarfix.jar import bridged, near_ends

    mask = np.ones((8, 2), bool)
    mask[:3, 1] = False  # the second keypoint starts at row 3
    ends = near_ends(mask, 2)
    assert ends[:, 0].tolist() == [True, True, False, False, False, False, True, True]
    assert ends[:, 1].tolist() == [False, False, False, True, True, False, True, True]
    xy = np.stack([np.arange(8.0), np.zeros(8)], axis=-1)[:, None].repeat(2, axis=1)  # x = frame
    gaps = np.zeros((8, 2), bool)
    gaps[4:6, 0] = True
    xy_bad = xy.copy()
    xy_bad[4:6, 0] = 100.0
    fallback = np.full_like(xy, -1.0)
    out = bridged(xy_bad, mask, gaps, fallback)
    np.testing.assert_allclose(out[4:6, 0], xy[4:6, 0])  # the line through frames 3 and 6
    lonely = np.zeros((8, 2), bool)
    lonely[5, 1] = True
    assert (bridged(xy, lonely, lonely, fallback)[:, 1] == -1).all()  # no other sample: the fallback


def test_a_keypoint_put_on_another_joint_is_fixed(clean_and_corrupted):
    clean, bad, size = clean_and_corrupted
    t, c = bad.tracks[0], clean.tracks[0]
    names = t.layout.names
    knee, other = names.index("left_knee"), names.index("right_knee")
    rows = [62, 63]  # the knees are 0.11-0.15 of the size apart here: too close for the other rules
    t.keypoints[rows, knee, :2] = t.keypoints[rows, other, :2]  # the left knee clicked on the right one
    t.original = t.keypoints.copy()
    pipeline.refine_tracks(bad.tracks, pipeline.Settings())
    assert (np.linalg.norm(t.xy[rows, knee] - c.xy[rows, knee], axis=-1) < 0.1 * size).all()
    assert (np.linalg.norm(t.xy[rows, other] - c.xy[rows, other], axis=-1) < 0.05 * size).all()  # not the other


def test_coincident_keypoints():
    from jarfix.jar import coincident

    xy = np.zeros((5, 3, 2))
    xy[:, 1] = [10.0, 0.0]
    xy[:, 2] = [20.0, 0.0]
    xy[2, 2] = [10.0, 0.5]  # keypoint 2 on keypoint 1 in frame 2
    mask = np.ones((5, 3), bool)
    hit = coincident(xy, mask, close=1.0, apart=5.0)
    assert hit[2].tolist() == [False, True, True] and not hit[[0, 1, 3, 4]].any()
    mask[2, 1] = False  # one of them not annotated: nothing to say
    assert not coincident(xy, mask, close=1.0, apart=5.0).any()


def test_fix_swaps_swaps_back_against_a_reference_and_leaves_excluded_keypoints():
    from jarfix.jar import fix_swaps

    reference = np.zeros((4, 2, 2))
    reference[:, 1] = [10.0, 0.0]  # keypoint 0 at x=0, its mirror 1 at x=10
    xy = reference.copy()
    xy[1] = xy[1, ::-1]  # frame 1 swapped
    xy[2] = xy[2, ::-1]  # frame 2 swapped, but excluded
    mask = np.ones((4, 2), bool)
    exclude = np.zeros((4, 2), bool)
    exclude[2] = True
    groups = [np.array([[0, 1]])]
    got = fix_swaps(xy, mask, reference, groups, margin=1.0, exclude=exclude)
    assert got.tolist() == [[False, False], [True, True], [False, False], [False, False]]
    np.testing.assert_array_equal(xy[1], reference[1])
    np.testing.assert_array_equal(xy[2], reference[2, ::-1])  # untouched


@pytest.mark.parametrize("at_start", [False, True])
def test_a_wrong_keypoint_repeated_on_consecutive_labelled_frames_is_fixed(tmp_path, at_start):
    # PoseTrack-style labelling (every 4th frame outside a dense block): the same displaced wrist on 3
    # labelled frames in a row, 8+ frames of video, moves a 13-frame running median with it; at the
    # track's start (no nose, as in Bonn PoseTrack: the base point is the torso centre) the wrist
    # must move on with the person, not be held where it is first seen right
    doc = make_example.make_document(seed=5, num_frames=200, sparse=True, errors=False)
    for a in doc["annotations"]:
        a["keypoints"][:3] = [0, 0, 0]
    path = tmp_path / "clean.json"
    path.write_text(json.dumps(doc))
    clean, bad = posetrack.read(path), posetrack.read(path)
    t, c = bad.tracks[0], clean.tracks[0]
    first = 0 if at_start else int(np.flatnonzero(t.frames > 80)[0])
    rows = slice(first, first + 3)
    assert (np.diff(t.frames[first:first + 6]) == 4).all()  # sparse labelled frames
    size = pipeline.track_size(t)
    t.keypoints[rows, 9, :2] += [0.25 * size, 0.1 * size]
    t.original = t.keypoints.copy()
    pipeline.refine_tracks([t], pipeline.Settings())
    err = np.linalg.norm(t.xy - c.xy, axis=-1) / size
    assert (err[rows, 9] < 0.1).all()
    assert (t.reason[rows, 9] == OUTLIER).all()
    good = c.mask.copy()
    good[rows, 9] = False
    assert (err[good] <= 0.05).mean() > 0.99


def test_sample_running_median_ignores_a_run_of_8_and_the_gaps():
    from jarfix.jar import sample_running_median

    g = 120
    observed = np.zeros((g, 2), bool)
    observed[::4, 0] = True  # a sample every 4th frame
    observed[:, 1] = True
    values = np.where(observed, np.arange(g, dtype=float)[:, None] * 0.01, np.nan)
    values[[0, 4, 8, 12, 16, 20, 24, 28], 0] += 100.0  # 8 wrong samples in a row, at the start
    values[50:58, 1] += 100.0
    med = sample_running_median(values, observed, 17)
    assert np.isnan(med[~observed]).all()
    assert np.abs(med[observed[:, 0], 0]).max() < 3  # the shifted window at the start stays right
    assert np.abs(med[:, 1] - np.arange(g) * 0.01).max() < 0.1


def test_roughness_runs_are_counted_over_labelled_samples():
    from jarfix.jar import _run_totals

    observed = np.zeros(40, bool)
    observed[::4] = True
    selected = np.zeros(40, bool)
    selected[[12, 16, 20]] = True  # one run of 3 labelled samples, 8 frames apart at its ends
    values = np.ones(40)
    totals = _run_totals(values, selected, margin=1, observed=observed)
    # one run from the sample before (8) to the sample after (24): 17 frames
    assert (totals[[12, 16, 20]] == 17).all() and (totals[~selected] == 0).all()
    dense = _run_totals(values, selected, margin=1)  # without observed: three runs of one frame
    assert (dense[[12, 16, 20]] == 3).all()
