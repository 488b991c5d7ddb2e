"""The bounds of every correction (jarfix.decide.bounds), as properties of random tracks for every
method, mode and profile, and on the real detector output that broke them."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given
from hypothesis import settings as hyp_settings
from hypothesis import strategies as st

from jarfix import pipeline, profiles
from jarfix.decide import bounds, detector
from jarfix.settings import Settings
from jarfix.tracks import COCO17, Layout, Track, track_size

LAYOUT = Layout(
    COCO17,
    (
        (0, 1),
        (0, 2),
        (1, 3),
        (2, 4),
        (5, 7),
        (7, 9),
        (6, 8),
        (8, 10),
        (5, 6),
        (5, 11),
        (6, 12),
        (11, 12),
        (11, 13),
        (13, 15),
        (12, 14),
        (14, 16),
    ),
)
K = len(COCO17)
MAX_EXAMPLES = {"jar": 12}  # the refiner is slower than the filters: fewer examples, a few seconds each


@st.composite
def tracks(draw):
    """1-3 people of random length (1-60 poses), gaps, sizes, motion, outliers, confidences, image sizes."""
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    people = []
    for p in range(draw(st.integers(1, 3))):
        n = draw(st.integers(1, 60))
        frames = np.sort(rng.choice(n * draw(st.integers(1, 3)) + 5, n, replace=False))
        size = draw(st.sampled_from([20.0, 80.0, 400.0]))
        image = np.array(draw(st.sampled_from([(640.0, 360.0), (1088.0, 1920.0), (np.nan, np.nan)])))
        t = frames[:, None, None].astype(float)
        centre = rng.uniform(0, 1, 2) * np.nan_to_num(image, nan=800.0) + rng.normal(0, 2, 2) * t
        pose = rng.normal(0, 0.3 * size, (1, K, 2))
        xy = centre + pose + 0.05 * size * np.sin(0.2 * t + rng.uniform(0, 6, (1, K, 1)))
        xy += rng.normal(0, draw(st.sampled_from([0.0, 0.01, 0.05])) * size, xy.shape)
        far = rng.random((n, K)) < draw(st.sampled_from([0.0, 0.05, 0.2]))  # outliers, some far off the person
        xy = np.where(far[..., None], xy + rng.normal(0, 2 * size, xy.shape), xy)
        vis = np.where(rng.random((n, K)) < draw(st.sampled_from([0.0, 0.2, 0.6])), 0.0, 2.0)
        conf = rng.choice([0.02, 0.08, 0.3, 0.9], (n, K), p=rng.dirichlet(np.ones(4)))
        run = rng.integers(0, n + 1, 2)  # a run of weak keypoints, possibly at an end
        conf[min(run) : max(run), rng.integers(0, K)] = 0.05
        kp = np.concatenate([np.where(vis[..., None] > 0, xy, 0.0), vis[..., None]], axis=-1)
        people.append(
            Track("v", p, frames, kp, np.arange(n), LAYOUT, confidence=conf, image_size=np.tile(image, (n, 1)))
        )
    return people


def check_bounds(before: Track, after: Track, floor: float) -> None:
    start, new, mask = before.xy, after.xy, before.mask
    np.testing.assert_array_equal(new[~mask], start[~mask])  # an unannotated keypoint never moves
    size = track_size(before)
    pts = []  # each pose's trusted keypoints (its annotated ones where none is trusted)
    for r in range(len(before)):
        good = mask[r] & (before.confidence[r] >= floor) if floor > 0 else mask[r]
        pts.append(start[r][good if good.any() else mask[r]])
    for r in range(len(before)):
        m = mask[r]
        near = np.concatenate(pts[max(0, r - bounds.NEIGHBOURS) : r + bounds.NEIGHBOURS + 1])
        if not m.any():
            continue
        lo = near.min(axis=0) - bounds.POSE_MARGIN * size - 1e-6
        hi = near.max(axis=0) + bounds.POSE_MARGIN * size + 1e-6
        further = ((new[r] < lo) & (new[r] < start[r])) | ((new[r] > hi) & (new[r] > start[r]))
        assert not (further.any(-1) & m).any(), f"beyond the pose's extent in row {r}"
        w = before.image_size[r]
        inside = (start[r] >= 0) & (start[r] <= w)
        off = inside & ((new[r] < 0) | (new[r] > w))
        assert not (off.any(-1) & m).any(), f"moved out of the image in row {r}"
    if floor > 0:
        trusted = mask & (before.confidence >= floor)
        for k in range(K):
            rows = np.flatnonzero(trusted[:, k])
            outside = (
                np.ones(len(before), bool)
                if not rows.size
                else (np.arange(len(before)) < rows[0]) | (np.arange(len(before)) > rows[-1])
            )
            weak = outside & mask[:, k] & ~trusted[:, k]
            np.testing.assert_array_equal(new[weak, k], start[weak, k], err_msg=f"weak keypoint {k} extrapolated")


def _copy(t: Track) -> Track:
    return Track(
        t.video,
        t.track_id,
        t.frames.copy(),
        t.keypoints.copy(),
        t.annotations,
        t.layout,
        confidence=t.confidence,
        image_size=t.image_size,
    )


# flag mode and the method "none" move nothing (tests/test_pipeline.py)
@pytest.mark.parametrize("mode", [m for m in pipeline.MODES if m != "flag"])
@pytest.mark.parametrize("method", [m for m in pipeline.METHODS if m != "none"])
def test_every_method_and_mode_keeps_the_bounds(method, mode):
    @hyp_settings(
        max_examples=MAX_EXAMPLES.get(method, 25),
        deadline=None,
        derandomize=True,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )
    @given(people=tracks(), profile=st.sampled_from(sorted(profiles.PROFILES)))
    def check(people, profile):
        s = profiles.settings_for(Settings(method=method, mode=mode), profile)
        work = [_copy(t) for t in people]
        pipeline.refine_tracks(work, s)
        for before, after in zip(people, work):
            check_bounds(before, after, s.confidence_floor)

    check()


def test_bounded_clips_to_the_image_and_the_pose_but_not_past_the_input():
    start = np.array([[[10.0, 10.0], [20.0, 20.0], [-5.0, 15.0]]])  # the third keypoint starts outside the image
    mask = np.ones((1, 3), bool)
    proposed = np.array([[[-50.0, 10.0], [20.0, 500.0], [-8.0, 15.0]]])
    out = bounds.bounded(proposed, start, mask, size=10.0, image_size=np.array([[100.0, 100.0]]))
    # x -50 stops at the image's edge, y 500 at the pose's box (-5..20) grown by one size, x -8 is free
    np.testing.assert_allclose(out, [[[0.0, 10.0], [20.0, 30.0], [-8.0, 15.0]]])


def test_a_collapsed_pose_is_bounded_by_its_neighbours():
    # the last pose has every keypoint at 0, 0: its correction back to the body is not blocked
    start = np.array([[[100.0, 100.0], [200.0, 300.0]]] * 3 + [[[0.0, 0.0], [0.0, 0.0]]])
    mask = np.ones((4, 2), bool)
    proposed = start.copy()
    proposed[3] = start[2]
    out = bounds.bounded(proposed, start, mask, size=50.0)
    np.testing.assert_allclose(out, proposed)


def test_final_smoothing_does_not_extrapolate_samples_without_weight():
    # a keypoint weighted for 30 frames of steady acceleration, then 50 frames of weak evidence
    g = 80
    t = np.arange(g, dtype=float)
    xy = np.stack([500 + 0.2 * t**2 * (t < 30), 300 + 0 * t], axis=-1)[:, None, :]
    rng = np.random.default_rng(0)
    xy[:30] += rng.normal(0, 1.0, (30, 1, 2))
    weight = np.zeros((g, 1))
    weight[:30] = 1.0
    weight[[10, 12]] = 0.0  # two samples without weight between weighted ones
    mask = np.ones((g, 1), bool)
    out = detector.final_smoothing(xy, mask, weight, size=200.0, strength=4e-4)
    np.testing.assert_array_equal(out[30:], xy[30:])  # beyond the last weighted sample: as they were
    # between weighted ones: interpolated, near the line between its neighbours (noise 1 px)
    np.testing.assert_allclose(out[10], (out[9] + out[11]) / 2, atol=0.5)


def test_results_list_keypoints_stay_on_the_image(shared_data, tmp_path):
    """The ear of a pose2sim_multi detection, weak for the last 60 frames, ended 2,088 px off its
    1,088 px wide image (the detector profile's smoother extrapolated its polynomial)."""
    from jarfix.adapters import coco

    folder = shared_data / "pose2sim_multi" / "detections"
    annset = coco.read(folder / "cam01.json", folder / "cam01_images.json")
    before = [_copy(t) for t in annset.tracks]
    s = profiles.settings_for(Settings(), "detector")
    pipeline.refine_tracks(annset.tracks, s)
    for b, a in zip(before, annset.tracks):
        check_bounds(b, a, s.confidence_floor)
        moved = np.linalg.norm(a.xy - b.xy, axis=-1)[b.mask]
        assert moved.max(initial=0.0) <= track_size(b)
