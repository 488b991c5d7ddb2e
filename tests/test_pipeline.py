import copy
import dataclasses
import json
import warnings

import numpy as np
import pytest
from conftest import make_example

from jarfix import pipeline
from jarfix.adapters import posetrack
from jarfix.cli import main
from jarfix.tracks import OUTLIER, SMOOTHED, SWAP, UNCHANGED, track_size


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
    size = track_size(t)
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
    assert str(results[0].status) == "refined"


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


def _poses(track, rows):
    """A copy of ``track`` with only the poses ``rows`` (an index array or a slice)."""
    short = copy.deepcopy(track)
    for name in ("frames", "keypoints", "annotations", "original", "reason", "confidence", "image_size"):
        if getattr(short, name) is not None:
            setattr(short, name, getattr(short, name)[rows].copy())
    return short


def test_short_tracks_are_left_unchanged_and_say_why(clean_and_corrupted):
    _, bad, _ = clean_and_corrupted
    short = _poses(bad.tracks[0], slice(pipeline.Settings().min_poses - 1))
    before = short.keypoints.copy()
    (result,) = pipeline.refine_tracks([short], pipeline.Settings())
    assert result.left_unchanged and "too short" in result.status.why
    assert np.array_equal(short.keypoints, before)


def test_a_short_sparse_track_is_judged_and_its_displaced_wrist_put_back(clean_and_corrupted):
    clean, _, _ = clean_and_corrupted
    short = _poses(clean.tracks[0], np.arange(20, 40, 4))  # 5 poses, a label every 4th frame: seen for 17 frames
    truth = short.xy.copy()
    size = track_size(short)
    short.keypoints[2, 9, :2] += [0.3 * size, 0.0]  # the left wrist of the middle pose
    short.original = short.keypoints.copy()
    (result,) = pipeline.refine_tracks([short], pipeline.Settings())
    assert str(result.status) == "refined"
    assert short.reason[2, 9] == OUTLIER
    assert np.linalg.norm(short.xy[2, 9] - truth[2, 9]) < 0.1 * size


@pytest.mark.parametrize("mode", pipeline.MODES)
def test_short_tracks_with_gaps_and_missing_keypoints_are_refined_without_warnings(clean_and_corrupted, mode):
    """Tracks of 4-7 poses (the fewest judged) at random frame gaps, with keypoints missing: no
    warning, no non-finite coordinate, unannotated keypoints untouched."""
    clean, _, _ = clean_and_corrupted
    rng = np.random.default_rng(0)
    for _ in range(12):
        rows = int(rng.integers(0, 20)) + np.r_[0, np.cumsum(rng.integers(1, 9, size=int(rng.integers(3, 7))))]
        short = _poses(clean.tracks[0], rows)
        short.keypoints[rng.random(short.keypoints.shape[:2]) < 0.3] = 0.0
        short.original = short.keypoints.copy()
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            (result,) = pipeline.refine_tracks([short], pipeline.Settings(mode=mode))
        annotated = short.original[..., 2] > 0
        assert np.isfinite(short.keypoints[annotated]).all()
        assert np.array_equal(short.keypoints[~annotated], short.original[~annotated])
        assert len(rows) < pipeline.Settings().min_poses or not result.left_unchanged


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
    # found, and applied or, with only the jump out of it to go by, suggested (jarfix.decide.confidence)
    corrected = t.xy[0, 9] if t.reason[0, 9] == OUTLIER else t.suggested[0, 9]
    assert np.linalg.norm(corrected - c.xy[0, 9]) < 0.1 * size


def test_a_keypoint_put_on_another_joint_is_fixed(clean_and_corrupted):
    clean, bad, size = clean_and_corrupted
    t, c = bad.tracks[0], clean.tracks[0]
    names = t.layout.names
    knee, other = names.index("left_knee"), names.index("right_knee")
    rows = [62, 63]  # the knees are 0.11-0.15 of the size apart here: too close for the other rules
    t.keypoints[rows, knee, :2] = t.keypoints[rows, other, :2]  # the left knee clicked on the right one
    t.original = t.keypoints.copy()
    # every correction applied: the rule that finds it (at the default threshold it may be a suggestion)
    pipeline.refine_tracks(bad.tracks, pipeline.Settings(apply_threshold=0.0))
    assert (np.linalg.norm(t.xy[rows, knee] - c.xy[rows, knee], axis=-1) < 0.1 * size).all()
    assert (np.linalg.norm(t.xy[rows, other] - c.xy[rows, other], axis=-1) < 0.05 * size).all()  # not the other


def _first_track_twice(tmp_path, doc):
    """The first track of ``doc`` read twice from one file: one to corrupt, one clean to compare with."""
    path = tmp_path / "clean.json"
    path.write_text(json.dumps(doc))
    return posetrack.read(path).tracks[0], posetrack.read(path).tracks[0]


def _refined_errors(t, c, size, rows, k):
    """Refine the corrupted track ``t`` (keypoint ``k`` wrong on ``rows``); each keypoint's error against
    the clean ``c`` as a fraction of ``size``, and the mask of the good keypoints."""
    t.original = t.keypoints.copy()
    pipeline.refine_tracks([t], pipeline.Settings())
    good = c.mask.copy()
    good[rows, k] = False
    return np.linalg.norm(t.xy - c.xy, axis=-1) / size, good


@pytest.mark.parametrize("at_start", [False, True])
def test_a_wrong_keypoint_repeated_on_consecutive_labelled_frames_is_fixed(tmp_path, at_start):
    # PoseTrack-style labelling (every 4th frame outside a dense block): the same displaced wrist on 3
    # labelled frames in a row, 8+ frames of video, moves a 13-frame running median with it; at the
    # track's start (no nose, as in Bonn PoseTrack: the base point is the torso centre) the wrist
    # must move on with the person, not be held where it is first seen right
    doc = make_example.make_document(seed=5, num_frames=200, sparse=True, errors=False)
    for a in doc["annotations"]:
        a["keypoints"][:3] = [0, 0, 0]
    t, c = _first_track_twice(tmp_path, doc)
    first = 0 if at_start else int(np.flatnonzero(t.frames > 80)[0])
    rows = slice(first, first + 3)
    assert (np.diff(t.frames[first : first + 6]) == 4).all()  # sparse labelled frames
    size = track_size(t)
    t.keypoints[rows, 9, :2] += [0.25 * size, 0.1 * size]
    err, good = _refined_errors(t, c, size, rows, 9)
    if at_start:  # only the jump out of it to go by: applied, or suggested (jarfix.decide.confidence)
        suggested = np.isfinite(t.suggested[rows, 9, 0])
        err[rows, 9] = np.where(
            suggested, np.linalg.norm(t.suggested[rows, 9] - c.xy[rows, 9], axis=-1) / size, err[rows, 9]
        )
        assert ((t.reason[rows, 9] == OUTLIER) | suggested).all()
    else:
        assert (t.reason[rows, 9] == OUTLIER).all()
    assert (err[rows, 9] < 0.1).all()
    assert (err[good] <= 0.05).mean() > 0.99


def test_detector_profile_smooths_jitter_and_still_fixes_outliers_and_swaps(clean_and_corrupted):
    from jarfix import profiles

    clean, bad, size = clean_and_corrupted
    t, c = bad.tracks[0], clean.tracks[0]
    rng = np.random.default_rng(0)
    jitter = rng.normal(0, 0.015 * size, t.xy.shape) * c.mask[..., None]
    t.keypoints[..., :2] += jitter
    t.confidence = np.full(t.mask.shape, 0.9)
    t.confidence[40, 5] = 0.05  # a low-confidence shoulder, far off: the first suspect
    t.keypoints[40, 5, :2] += [0.15 * size, 0.0]
    t.original = t.keypoints.copy()
    before = np.linalg.norm(t.xy - c.xy, axis=-1) / size
    rough = np.abs(np.diff(t.xy, 2, axis=0)).mean()
    pipeline.refine_tracks(bad.tracks, profiles.settings_for(pipeline.Settings(), "detector"))
    err = np.linalg.norm(t.xy - c.xy, axis=-1) / size
    good = c.mask.copy()
    good[30:33, 9] = good[50:53, 13:17] = good[40, 5] = False
    # every keypoint smoothed (the example's own track has some jitter too, so the error against
    # it falls less than the roughness)
    assert np.abs(np.diff(t.xy, 2, axis=0)).mean() < 0.2 * rough
    assert err[good].mean() < 0.8 * before[good].mean()
    assert (err[30:33, 9] < 0.1).all() and (err[50:53, 13:17] < 0.1).all() and err[40, 5] < 0.05
    assert (t.reason[51:53, 15:17] == SWAP).all()  # found, not smoothed over (in frame 50 the ankles are close)
    assert t.reason[40, 5] == OUTLIER


def test_a_wrong_keypoint_held_over_8_labelled_frames_is_fixed_and_its_neighbours_left_alone(tmp_path):
    # a run of 8 is longer than half the 13-frame running median: it moves the median with it, and
    # the good frames next to it then look wrong; the run's opposite entry and exit jumps
    # find it, and the running median that judges the other frames leaves it out
    doc = make_example.make_document(seed=4, num_frames=120, sparse=False, errors=False)
    t, c = _first_track_twice(tmp_path, doc)
    size = track_size(t)
    rows = slice(50, 58)
    drift = np.cumsum(np.full((8, 2), 0.01 * size), axis=0)  # the error drifts a little, as by hand
    t.keypoints[rows, 10, :2] += np.array([0.18 * size, -0.1 * size]) + drift
    labelled = t.keypoints.copy()
    err, good = _refined_errors(t, c, size, rows, 10)
    # the default leaves it as labelled (confidence 0.47: an 8-frame run of 20 % of size on a walk is
    # also what a fast limb does) and suggests the fix; with every correction applied it is fixed
    assert (t.suggested_reason[rows, 10] == OUTLIER).all() and (t.xy[rows, 10] == labelled[rows, 10, :2]).all()
    assert (np.linalg.norm(t.suggested[rows, 10] - c.xy[rows, 10], axis=-1) / size < 0.1).all()
    assert (err[good] <= 0.05).all()
    t.keypoints[:] = labelled
    t.original = t.keypoints.copy()
    pipeline.refine_tracks([t], dataclasses.replace(pipeline.Settings(), apply_threshold=0.0))
    err = np.linalg.norm(t.xy - c.xy, axis=-1) / size
    assert (err[rows, 10] < 0.1).all() and (t.reason[rows, 10] == OUTLIER).all() and (err[good] <= 0.05).all()


@pytest.mark.parametrize("pair, rows", [((15, 16), slice(0, 6)), ((9, 10), slice(74, 80)), ((15, 16), slice(72, 80))])
def test_a_swap_repeated_on_many_consecutive_frames_is_swapped_back(clean_and_corrupted, pair, rows):
    # left/right ankles over the first 6 frames, wrists over the last 6, ankles over the last 8:
    # a 13-frame running median cannot tell at a track's end or over a run longer than half of it;
    # the jumps that begin and end the run give it away. The default applies all three, the wrists too,
    # which swing across each other and are bounded by one jump at the track's end
    clean, bad, size = clean_and_corrupted
    c = clean.tracks[0]
    t = copy.deepcopy(bad.tracks[0])
    t.keypoints[:] = c.keypoints
    t.keypoints[rows, list(pair)] = c.keypoints[rows, list(pair[::-1])]
    t.original = t.keypoints.copy()
    pipeline.refine_tracks([t], pipeline.Settings())
    assert (t.reason[rows][:, list(pair)] == SWAP).all()
    assert (np.linalg.norm(t.xy[rows][:, list(pair)] - c.xy[rows][:, list(pair)], axis=-1) < 0.05 * size).all()


@pytest.mark.parametrize("seed, group, at_end", [(5, [(7, 8), (9, 10)], True), (0, [(13, 14), (15, 16)], False)])
def test_a_limb_swapped_over_a_sparse_tracks_first_or_last_labelled_frames_is_swapped_back(
    tmp_path, seed, group, at_end
):
    # a forearm labelled with the wrong side on the last 4 labelled frames of a PoseTrack-style track
    # (16 frames of video) without a nose, a lower leg on the first 4: the refiner and a running
    # median follow the run, and only one jump bounds it; each keypoint's typical place in the
    # pose over 17 labelled samples still tells (jarfix.decide.persistent.Persistent.typical_positions)
    doc = make_example.make_document(seed=seed, num_frames=200, sparse=True, errors=False)
    for a in doc["annotations"]:
        a["keypoints"][:3] = [0, 0, 0]
    size = track_size(_first_track_twice(tmp_path, doc)[0])
    for a in doc["annotations"]:  # seen at an angle: the right side a third of the size to the right
        for k in range(6, 17, 2):
            a["keypoints"][3 * k] += size / 3
    t, c = _first_track_twice(tmp_path, doc)
    rows = slice(len(t.frames) - 4, None) if at_end else slice(0, 4)
    assert (np.diff(t.frames[rows]) == 4).all()  # sparse labelled frames
    left, right = [p[0] for p in group], [p[1] for p in group]
    t.keypoints[rows, left + right] = c.keypoints[rows, right + left]
    t.original, c.original = t.keypoints.copy(), c.keypoints.copy()
    # every correction applied: the rule that finds it (at the default threshold, with one jump to go by,
    # it may be a suggestion: jarfix.decide.confidence)
    pipeline.refine_tracks([t, c], pipeline.Settings(apply_threshold=0.0))
    error = np.linalg.norm(t.xy[rows][:, left + right] - c.original[rows][:, left + right, :2], axis=-1)
    apart = np.linalg.norm(c.xy[rows][:, left] - c.xy[rows][:, right], axis=-1) > 0.1 * size
    # where the swap shows, it is undone; elsewhere the pair is less than 0.1 of the size apart (a sparse
    # stretch is not smoothed, so a pair left swapped there stays that far off)
    assert (error[np.tile(apart, 2)] < 0.05 * size).all() and (error < 0.1 * size).all()
    assert (t.reason[rows][:, left][apart] == SWAP).all()  # where the swap shows, it is one
    others = c.mask.copy()
    others[rows, left + right] = False
    assert (np.linalg.norm(t.xy - c.xy, axis=-1)[others] < 0.05 * size).all()  # the rest as without the swap
