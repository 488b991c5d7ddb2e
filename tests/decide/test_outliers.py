import numpy as np
import pytest


def test_near_ends_and_bridged():
    from jarfix.decide.outliers import bridged, near_ends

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


def test_coincident_keypoints():
    from jarfix.decide.outliers import coincident

    xy = np.zeros((5, 3, 2))
    xy[:, 1] = [10.0, 0.0]
    xy[:, 2] = [20.0, 0.0]
    xy[2, 2] = [10.0, 0.5]  # keypoint 2 on keypoint 1 in frame 2
    mask = np.ones((5, 3), bool)
    hit = coincident(xy, mask, close=1.0, apart=5.0)
    assert hit[2].tolist() == [False, True, True] and not hit[[0, 1, 3, 4]].any()
    mask[2, 1] = False  # one of them not annotated: nothing to say
    assert not coincident(xy, mask, close=1.0, apart=5.0).any()


@pytest.mark.parametrize("persistent", [True, False])
def test_replace_judges_a_persistent_run_at_a_tracks_end_less_strictly(persistent):
    # a keypoint moving 1 px a frame, its last 2 samples 0.9 px off: held at its last good sample,
    # the run's roughness falls to 0.55 of what it was: enough for a persistent candidate at a
    # track's end (PERSIST_ACCEPT_AT_END), not for the others (settings.accept_ratio)
    from jarfix import pipeline
    from jarfix.decide.outliers import replace

    g = 20
    xy = np.zeros((g, 1, 2))
    xy[:, 0, 0] = np.arange(g, dtype=float)
    xy[-2:, 0, 0] += 0.9
    mask = np.ones((g, 1), bool)
    outliers = np.zeros((g, 1), bool)
    outliers[-2:] = True
    out, replaced = replace(xy, mask, outliers, xy.copy(), 10.0, pipeline.Settings(), outliers & persistent)
    assert replaced[-2:, 0].tolist() == [persistent] * 2
    np.testing.assert_allclose(out[-2:, 0, 0], [17.0, 17.0] if persistent else [18.9, 19.9])
