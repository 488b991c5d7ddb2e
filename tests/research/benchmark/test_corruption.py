import numpy as np
import pytest

from jarfix.research.benchmark.corruption import box_sizes, corrupt_tracks, limb_pairs
from jarfix.tracks import COCO17, Layout, Track

COCO_LAYOUT = Layout(COCO17, ((15, 13), (13, 11), (16, 14), (14, 12), (5, 7), (7, 9), (6, 8), (8, 10)))


def make_track(T=400, seed=0, frames=None, track_id=1):
    rng = np.random.default_rng(seed)
    frames = np.arange(T) if frames is None else frames
    T = len(frames)
    t = np.arange(T)[:, None, None]
    phase = rng.uniform(0, 2 * np.pi, (1, 17, 2))
    base = rng.uniform(0, 300, (1, 17, 2)) + 0.3 * t + 40 * np.sin(0.3 * t + phase)
    vis = np.where(rng.random((T, 17)) < 0.15, 0.0, 2.0)
    xy = np.where(vis[..., None] > 0, base, 0.0)
    kp = np.concatenate([xy, vis[..., None]], axis=-1)
    return Track("v", track_id, np.asarray(frames), kp, np.arange(T), COCO_LAYOUT)


def test_same_seed_same_corruption_and_input_untouched():
    tracks = [make_track(seed=s, track_id=s) for s in range(3)]
    before = [t.keypoints.copy() for t in tracks]
    a, ra = corrupt_tracks(tracks, seed=7)
    b, rb = corrupt_tracks(tracks, seed=7)
    c, _ = corrupt_tracks(tracks, seed=8)
    for t, k in zip(tracks, before):
        np.testing.assert_array_equal(t.keypoints, k)
    for x, y, rx, ry in zip(a, b, ra, rb):
        np.testing.assert_array_equal(x.keypoints, y.keypoints)
        np.testing.assert_array_equal(rx.corrupted, ry.corrupted)
        assert list(rx.kind) == list(ry.kind)
    assert any((x.keypoints != z.keypoints).any() for x, z in zip(a, c))
    # a track's corruption does not depend on the tracks before it
    alone, _ = corrupt_tracks([tracks[0]], seed=7)
    np.testing.assert_array_equal(alone[0].keypoints, a[0].keypoints)


def test_only_annotated_keypoints_change_and_the_mask_says_which():
    track = make_track()
    [out], [rec] = corrupt_tracks([track], seed=3)
    changed = (out.keypoints != track.keypoints).any(axis=-1)
    assert changed.any()
    np.testing.assert_array_equal(changed, rec.corrupted)  # the record is exact
    assert not (rec.corrupted & ~track.mask).any()
    np.testing.assert_array_equal(out.keypoints[..., 2], track.keypoints[..., 2])
    np.testing.assert_array_equal(rec.frames, rec.corrupted.any(axis=1))


def test_every_recorded_corruption_is_visible():
    # left and right 100 px apart in even rows, 5 px apart in odd rows: a swap carried over to
    # an odd neighbour row would change nothing visible, and must not be recorded there
    track = make_track(T=300, seed=9)
    mirror = COCO_LAYOUT.mirror()
    left = np.flatnonzero(mirror != np.arange(17))
    left = left[left < mirror[left]]
    kp = track.keypoints
    kp[:, left, 2] = kp[:, mirror[left], 2] = 2.0
    kp[:, mirror[left], :2] = kp[:, left, :2] + np.where(np.arange(300) % 2, 5.0, 100.0)[:, None, None]
    sizes = np.full(300, 300.0)
    [out], [rec] = corrupt_tracks([track], seed=4, sizes=[sizes], kinds=("swap",), rate=0.2)
    moved = np.linalg.norm(out.xy - track.xy, axis=-1).max(axis=1)
    assert rec.frames.sum() > 20
    assert (moved[rec.frames] >= 0.1 * sizes[rec.frames]).all()


def test_rate_neighbours_and_kinds_old_protocol():
    tracks = [make_track(T=1000, seed=s, track_id=s) for s in range(4)]
    _, recs = corrupt_tracks(tracks, seed=1, protocol="old")
    share = np.mean([r.frames.mean() for r in recs])
    # 5 % erroneous frames, plus on average E|N(0,2)| ~ 1.6 neighbours each
    assert 0.08 < share < 0.2
    kinds = {k for r in recs for k in r.kind if k}
    assert kinds == {"displace", "swap", "snap"}
    for r in recs:
        # runs of corrupted rows are at most 1 + 5 long unless two errors touch
        lengths = np.diff(np.flatnonzero(np.diff(np.r_[0, r.frames.astype(int), 0])))[::2]
        assert lengths.max() <= 12


@pytest.mark.parametrize("protocol", ["labelled", "old"])
def test_each_kind_does_what_it_says(protocol):
    track = make_track(T=600, seed=5)
    sizes = np.full(600, 250.0)
    mirror = COCO_LAYOUT.mirror()
    # the labelled protocol's displacements drift (at most 7 steps of 2 % per coordinate, 4 sigma)
    low, high = (0.15, 0.5) if protocol == "old" else (0.1, 0.5 + 4 * 0.02 * np.sqrt(14))
    for kind in ("displace", "swap", "snap"):
        [out], [rec] = corrupt_tracks([track], seed=2, kinds=(kind,), sizes=[sizes], protocol=protocol)
        rows = np.flatnonzero(rec.frames)
        assert len(rows) > 0
        for r in rows:
            ks = np.flatnonzero(rec.corrupted[r])
            old, new = track.xy[r], out.xy[r]
            if kind == "displace":
                assert len(ks) == 1
                d = np.linalg.norm(new[ks[0]] - old[ks[0]])
                assert low * sizes[r] - 1e-9 <= d <= high * sizes[r] + 1e-9
            elif kind == "swap":
                assert set(ks) == set(mirror[ks])  # both sides, nothing else
                np.testing.assert_array_equal(new[ks], old[mirror[ks]])
            else:
                assert len(ks) == 1
                assert any(np.array_equal(new[ks[0]], old[j]) for j in range(17) if j != ks[0])


def test_old_protocol_neighbours_stay_within_contiguous_runs():
    frames = np.arange(0, 800, 4)  # sparse labels only: no neighbouring frames
    track = make_track(frames=frames)
    [_], [rec] = corrupt_tracks([track], seed=0, rate=0.2, protocol="old")
    rows = rec.frames.astype(int)
    assert rows.sum() > 0
    assert rows.sum() <= round(0.2 * len(frames)) + 1


def test_labelled_protocol_runs_span_labelled_rows_whatever_the_gap():
    frames = np.arange(0, 1600, 4)  # a labelled frame every 4th frame
    tracks = [make_track(frames=frames, seed=s, track_id=s) for s in range(4)]
    _, recs = corrupt_tracks(tracks, seed=0)
    lengths = np.concatenate([r.run_length[r.frames] for r in recs])
    assert lengths.max() <= 8
    assert (lengths >= 3).mean() > 0.3  # many errors repeated on 3+ labelled frames
    for r in recs:
        for e in np.unique(r.event[r.event > 0]):
            rows = np.flatnonzero(r.event == e)
            assert len(set(r.kind[rows])) == 1
            assert len(rows) <= 8 and np.ptp(rows) < 8  # one run of neighbouring rows (gaps where not visible)
        np.testing.assert_array_equal(r.event > 0, r.frames)
        np.testing.assert_array_equal(
            r.at_track_end, np.isin(np.arange(len(frames)), [0, 1, len(frames) - 2, len(frames) - 1])
        )


def test_labelled_displacement_drifts_from_row_to_row():
    track = make_track(T=600, seed=5)
    sizes = np.full(600, 250.0)
    [out], [rec] = corrupt_tracks([track], seed=2, kinds=("displace",), sizes=[sizes])
    offsets = (out.xy - track.xy)[rec.corrupted]
    events = rec.event[rec.frames]  # one displaced keypoint per corrupted row, in row order
    steps = [np.linalg.norm(np.diff(offsets[events == e], axis=0), axis=-1) for e in np.unique(events)]
    steps = np.concatenate([s for s in steps if len(s)])
    assert len(steps) > 5
    assert 0 < np.median(steps) < 0.1 * 250  # a little drift, not a new error
    with pytest.raises(ValueError, match="protocol"):
        corrupt_tracks([track], seed=2, protocol="new")


def test_limb_pairs_and_box_sizes():
    groups = limb_pairs(COCO_LAYOUT)
    assert [(13, 14), (15, 16)] in groups and [(7, 8), (9, 10)] in groups
    assert [(1, 2)] in groups and len(groups) == 2 + 8
    track = make_track(T=3)
    anns = [{"bbox": [0, 0, 50, 80]}, {}, {"bbox": [0, 0, 0, 0]}]
    sizes = box_sizes(track, anns)
    assert sizes[0] == 80
    assert sizes[1] == pytest.approx(track.person_size()[1])
    assert sizes[2] == pytest.approx(track.person_size()[2])
