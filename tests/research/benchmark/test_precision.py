"""jarfix.research.benchmark.precision on synthetic tracks, and video 000001 against its independent labelling."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from jarfix.research.benchmark import precision
from jarfix.research.benchmark.mocap import COCO_LAYOUT
from jarfix.tracks import OUTLIER, SMOOTHED, SWAP, Track
from tests.conftest import ROOT

sys.path.insert(0, str(ROOT / "scripts"))
import bench_precision  # noqa: E402


def track(xy, frames=None, video="002_05/cam0", mask=None) -> Track:
    """A COCO-17 track of (T, 17, 2) coordinates, annotated where ``mask`` (everywhere)."""
    xy = np.asarray(xy, float)
    vis = np.full(xy.shape[:2], 2.0) if mask is None else np.where(mask, 2.0, 0.0)
    kp = np.concatenate([np.where(vis[..., None] > 0, xy, 0.0), vis[..., None]], axis=-1)
    frames = np.arange(len(xy)) if frames is None else np.asarray(frames)
    return Track(video, 1, frames, kp, np.full(len(xy), -1), COCO_LAYOUT)


def standing(T=40, height=100.0, velocity=(0.0, 0.0)):
    """A person ``height`` px tall (keypoints spread evenly from head to foot), moving at ``velocity`` px per row."""
    pose = np.stack([np.linspace(0, 20, 17), np.linspace(0, height, 17)], axis=-1)
    return pose[None] + np.arange(T)[:, None, None] * np.asarray(velocity)[None, None]


def test_click_noise_has_the_asked_spread_and_leaves_the_rest():
    mask = np.ones((3000, 17), bool)
    mask[:, 3] = False
    t = track(standing(3000), mask=mask)
    before = t.keypoints.copy()
    (noisy,) = precision.click_noise([t], 0.02, seed=1)
    step = noisy.xy - t.xy
    assert np.array_equal(t.keypoints, before)  # the input is not modified
    assert np.all(step[:, 3] == 0) and np.array_equal(noisy.keypoints[..., 2], t.keypoints[..., 2])
    assert step[mask].std() == pytest.approx(2.0, rel=0.05)  # 2 % of the 100 px size
    assert np.array_equal(noisy.original, noisy.keypoints)  # it is what the annotator gave
    (again,) = precision.click_noise([t], 0.02, seed=1)
    assert np.array_equal(again.keypoints, noisy.keypoints)


def test_labelled_mocap_halves_the_rate_labels_every_4th_frame_and_measures_speed_on_every_frame():
    tracks = [track(standing(80, velocity=(1.0, 0.0)), video=f"{v}/cam0") for v in ("002_05", "005_05", "009_01")]
    lab = precision.labelled_mocap(
        tracks, 0.0, seed=0, sparse_step=4, groups={"punch": ("002_05",), "dance": ("005_05",)}
    )
    assert lab.group == ["punch", "dance", "other"]
    for i, t in enumerate(lab.truth):
        assert np.array_equal(t.frames, np.arange(i % 4, 40, 4))  # 30 fps frames, track i on frames i mod 4
        assert np.array_equal(t.xy, standing(80, velocity=(1.0, 0.0))[2 * t.frames])
        # 2 px per 30 fps frame on a 100 px person: 2 % of size per frame, every keypoint
        assert np.allclose(lab.speed[i], 2.0)
        assert np.array_equal(lab.labels[i].xy, t.xy)  # no click noise asked
    dense = precision.labelled_mocap(tracks, 0.0, seed=0)
    assert np.array_equal(dense.truth[1].frames, np.arange(40))


def test_local_speed_is_per_frame_across_gaps():
    t = track(standing(5, velocity=(3.0, 4.0)), frames=[0, 2, 4, 6, 8])  # 5 px per row, 2 frames apart
    assert np.allclose(precision.local_speed(t), 2.5)


def test_outcomes_count_proposals_moves_and_restored_keypoints():
    clean = standing(10)
    given = clean.copy()
    given[4, 9] += [30.0, 0.0]  # a drawn error of 30 % of size
    corrupted = np.zeros((10, 17), bool)
    corrupted[4, 9] = True
    out = clean.copy()
    out[4, 9] += [2.0, 0.0]  # restored (2 % off)
    out[7, 2] += [15.0, 0.0]  # a good keypoint moved 15 %: a false correction
    out[1, 5] += [3.0, 0.0]  # smoothing
    reason = np.zeros((10, 17), np.int8)
    reason[4, 9], reason[7, 2], reason[1, 5], reason[8, 3] = OUTLIER, OUTLIER, SMOOTHED, SWAP
    mask = np.ones((10, 17), bool)
    mask[0, 0] = False
    o = precision.keypoint_outcomes(clean, given, out, reason, mask, np.full(10, 100.0), corrupted)
    counts = precision.tally(o)
    assert counts == {
        "keypoints": 169,
        "corrupted": 1,
        "proposed": 3,
        "proposed_true": 1,
        "swapped": 1,
        "swapped_true": 0,
        "moved": 2,
        "moved_true": 1,
        "restored": 1,
    }
    r = precision.rates(counts)
    assert r["false_proposed_per_1000"] == pytest.approx(2000 / 169)
    assert r["false_moved_per_1000"] == pytest.approx(1000 / 169)
    assert r["of_them_swapped_per_1000"] == pytest.approx(1000 / 169)
    assert r["precision_proposed_%"] == pytest.approx(100 / 3) and r["precision_moved_%"] == 50.0
    assert r["recall_%"] == 100.0
    assert precision.tally(o, np.arange(10)[:, None] < 5)["proposed"] == 1
    assert precision.add(counts, counts)["moved"] == 4
    assert np.isnan(precision.rates(precision.tally(o, np.zeros((10, 17), bool)))["precision_moved_%"])


def test_speed_terciles_split_the_annotated_keypoints_in_three():
    speeds = [np.arange(6.0).reshape(3, 2), np.array([[np.nan, 100.0]])]
    masks = [np.ones((3, 2), bool), np.array([[True, False]])]
    edges, tercile = precision.speed_terciles(speeds, masks)
    assert np.allclose(edges, np.quantile(np.arange(6.0), [1 / 3, 2 / 3]))
    assert tercile[0].ravel().tolist() == [0, 0, 1, 1, 2, 2] and tercile[1].tolist() == [[-1, 2]]


def test_a_proposal_is_real_when_half_of_its_keypoints_carry_a_drawn_error():
    changed = np.zeros((2, 17), bool)
    changed[:, [7, 8]] = True
    corrupted = np.zeros((2, 17), bool)
    corrupted[0, [7, 8]] = True
    assert precision.proposal_is_real(changed, corrupted)
    corrupted[0, 8] = False
    assert not precision.proposal_is_real(changed, corrupted)
    assert not precision.proposal_is_real(np.zeros((2, 17), bool), corrupted)


def test_calibration_bins_close_the_last_bin():
    rows = precision.calibration(
        [0.0, 0.05, 0.3, 0.95, 1.0, 1.0], [False, True, True, True, True, False], edges=(0.0, 0.1, 0.5, 1.0)
    )
    assert [(r["proposals"], r["real"]) for r in rows] == [(2, 1), (1, 1), (3, 2)]
    assert rows[2]["real_%"] == pytest.approx(200 / 3)
    assert np.isnan(precision.calibration([], [], edges=(0.0, 1.0))[0]["real_%"])


def test_independent_check_judges_each_correction_against_the_nearest_other_person():
    mine = track(standing(6))
    near = track(standing(6) + [2.0, 0.0])  # the same person in the other labelling
    far = track(standing(6) + [300.0, 0.0])  # another person there
    gap = np.ones((6, 17), bool)
    gap[:, 10] = False
    near_gap = track(standing(6) + [2.0, 0.0], frames=[0, 1, 2, 3, 4, 5], mask=gap)
    mine.keypoints[2, 9, :2] += [40.0, 0.0]  # moved away from the other labelling
    mine.keypoints[3, 9, :2] += [1.0, 0.0]  # moved towards it
    mine.keypoints[4, 10, :2] += [40.0, 0.0]  # a keypoint the other labelling left out
    mine.reason[2, 9], mine.reason[3, 9], mine.reason[4, 10] = OUTLIER, SWAP, OUTLIER
    mine.reason[1, 4] = SMOOTHED  # not a correction
    rows = precision.independent_check([mine], [far, near_gap], {(0, 2, 9): 0.7})
    assert [(r["frame"], r["keypoint"], r["kind"], r["farther"]) for r in rows] == [
        (2, "left_wrist", "outlier", True),
        (3, "left_wrist", "swap", False),
    ]
    assert rows[0]["before_px"] == pytest.approx(2.0) and rows[0]["after_px"] == pytest.approx(38.0)
    assert rows[0]["confidence"] == 0.7 and np.isnan(rows[1]["confidence"])
    assert precision.independent_check([mine], [track(standing(2), frames=[10, 11])]) == []
    assert len(precision.independent_check([mine], [near])) == 3


def test_no_correction_on_000001_moves_a_keypoint_away_from_the_other_labelling(shared_data):
    rows = bench_precision.check_000001(shared_data)
    farther = [(r["labelling"], r["frame"], r["keypoint"]) for r in rows if r["farther"]]
    assert farther == []


def test_the_headline_takes_the_worst_group_and_pools_the_confident_proposals():
    rows = [
        {
            "method": "jar",
            "noise_%": "2.5",
            "labelled": "dense",
            "errors_per_100_poses": "0",
            "group": g,
            "false_moved_per_1000": v,
            "false_proposed_per_1000": 2 * v,
        }
        for g, v in (("walk", 0.1), ("dance", 0.9), ("all", 0.4))
    ]
    calib = bench_precision.calibration_rows(
        {
            "jar": [
                (0.2, False, "real"),
                (0.6, True, "real"),
                (0.95, False, "real as published"),
                (0.99, True, "mocap dense 2.5 %"),
            ]
        }
    )
    lines = {
        r["figure"]: r["value"]
        for r in bench_precision.headline({"mocap by group": rows, "calibration": calib}, ["jar"], "validation")
    }
    assert lines["mocap, 2.5 % noise, dense, no error: false moves > 10 % per 1,000"] == "0.40 (worst: dance 0.90)"
    assert lines["calibration, real: proposals of confidence >= 0.5 that are drawn errors"] == "50.0 % of 2"
    # the proposal also made on the labels as published is left out of the second real row
    assert lines["calibration, real, not as published: proposals of confidence >= 0.5 that are drawn errors"] == (
        "100.0 % of 1"
    )
    assert lines["calibration, mocap dense: proposals of confidence >= 0.5 that are drawn errors"] == "100.0 % of 1"
    assert not any("mocap sparse" in figure for figure in lines)


def test_the_tuning_trials_are_grouped_by_their_description(tmp_path):
    folder = tmp_path / "mocap_cmu_bvh"
    folder.mkdir()
    for trial in ("002_02", "002_04", "005_09", "002_05"):
        (folder / f"{trial}.bvh").write_text("")
    (folder / "CMU_data.csv").write_text(
        '"Subject","Trial #","Motion Description"\n2,2,"walk"\n2,4,"jump, balance"\n5,9,"dance - glissade devant"\n'
        '2,5,"punch/strike"\n7,1,"walk"\n'
    )
    groups = bench_precision.trial_groups(tmp_path)
    assert groups["walk"] == ["002_01", "003_02", "002_02"] and groups["dance"][-1] == "005_09"
    assert groups["other"] == ["002_04"] and groups["punch"] == ["002_05"]  # a validation trial stays where it is


def test_a_proposal_also_made_on_the_labels_as_published_is_marked_so(tmp_path):
    import json

    from jarfix import pipeline
    from jarfix.adapters import posetrack
    from jarfix.research.benchmark import corruption, example

    path = tmp_path / "v.json"
    path.write_text(json.dumps(example.make_document(seed=1)))
    clean = posetrack.read(path).tracks
    published = bench_precision.proposed_keypoints(bench_precision.refine(clean, pipeline.Settings(), "jar")[0])
    assert any(p.any() for p in published)
    given, records = corruption.corrupt_tracks(clean, seed=3, rate=0.05)
    work = bench_precision.refine(given, pipeline.Settings(), "jar")[0]
    rows = bench_precision.proposal_rows(work, records, published)
    nothing = [np.zeros_like(p) for p in published]
    assert rows and all(len(r) == 3 for r in rows)
    assert [r[:2] for r in rows] == bench_precision.proposal_rows(work, records)  # the same (confidence, real)
    assert not any(r[2] for r in bench_precision.proposal_rows(work, records, nothing))
    # the proposals on keypoints the labels as published already have are marked, the drawn errors' are not
    marked = [r for r in rows if r[2]]
    assert marked and not any(real for _, real, _ in marked)
    assert any(real and not mark for _, real, mark in rows)
