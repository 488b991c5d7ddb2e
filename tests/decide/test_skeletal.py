import numpy as np

from jarfix.angles.skeleton import KinematicTree


def _chain() -> KinematicTree:
    """root (0) -> elbow (1) -> wrist (2)."""
    return KinematicTree(
        names=("shoulder", "elbow", "wrist"),
        num_keypoints=3,
        root=0,
        parent=np.array([-1, 0, 1]),
        limbs=np.array([[0, 1], [1, 2]]),
    )


def _arm(g: int = 20) -> np.ndarray:
    """(G, 3, 2): the shoulder still, the elbow moving on a curve, the wrist a fixed forearm below it."""
    t = np.arange(g, dtype=float)
    xy = np.zeros((g, 3, 2))
    xy[:, 1] = np.stack([10 + 0.1 * t**2, 20 + 3 * np.sin(t / 3)], axis=-1)
    xy[:, 2] = xy[:, 1] + [0.0, 15.0]
    return xy


def test_gap_spans():
    from jarfix.decide.skeletal import gap_spans

    good = np.ones((10, 1), bool)
    good[[0, 4, 5, 9], 0] = False
    assert gap_spans(good)[:, 0].tolist() == [np.inf, 0, 0, 0, 3, 3, 0, 0, 0, np.inf]


def test_wrist_follows_its_elbow_beyond_its_last_good_sample():
    from jarfix.decide.skeletal import skeleton_bridged

    truth = _arm()
    xy = truth.copy()
    xy[-4:, 2] += [40.0, -30.0]  # the wrist wrong in the track's last 4 frames
    mask = np.ones(xy.shape[:2], bool)
    gaps = np.zeros_like(mask)
    gaps[-4:, 2] = True
    held = np.where(gaps[..., None], xy[-5, 2], xy)  # what the own trajectory can do: hold it
    out = skeleton_bridged(xy, mask, gaps, held, _chain(), where=gaps)
    np.testing.assert_allclose(out[-4:, 2], truth[-4:, 2])
    np.testing.assert_array_equal(out[~gaps], held[~gaps])  # only the gaps change
    # not selected: the replacement stays
    np.testing.assert_array_equal(skeleton_bridged(xy, mask, gaps, held, _chain(), where=~gaps), held)


def test_wrist_follows_a_replaced_elbow_and_root_limbs_keep_the_trajectory():
    from jarfix.decide.skeletal import skeleton_bridged

    truth = _arm()
    xy = truth.copy()
    xy[8:13, 1:] += [25.0, 25.0]  # elbow and wrist wrong together in the middle
    mask = np.ones(xy.shape[:2], bool)
    gaps = np.zeros_like(mask)
    gaps[8:13, 1:] = True
    replacement = np.where(gaps[..., None], truth + [1.0, -1.0], xy)  # the elbow's replacement, off by (1, -1)
    out = skeleton_bridged(xy, mask, gaps, replacement, _chain(), where=gaps)
    np.testing.assert_array_equal(out[:, 1], replacement[:, 1])  # the root's limb: left to the trajectory
    np.testing.assert_allclose(out[8:13, 2], truth[8:13, 2] + [1.0, -1.0])  # on the replaced elbow
    unannotated = mask.copy()
    unannotated[10, 1] = False  # no elbow in frame 10: nothing to hang the wrist from there
    out = skeleton_bridged(xy, unannotated, gaps & unannotated, replacement, _chain(), where=gaps)
    np.testing.assert_array_equal(out[10, 2], replacement[10, 2])


def test_replace_rebuilds_track_ends_through_the_skeleton_only_when_enabled():
    from jarfix.decide.outliers import replace
    from jarfix.settings import Settings

    truth = _arm(30)
    xy = truth.copy()
    xy[-4:, 2] += [40.0, -30.0]
    mask = np.ones(xy.shape[:2], bool)
    outliers = np.zeros_like(mask)
    outliers[-4:, 2] = True
    none = np.zeros_like(mask)
    out, kept = replace(xy, mask, outliers, truth, 100.0, Settings(), none, tree=_chain())
    assert kept[-4:, 2].all()
    np.testing.assert_allclose(out[-4:, 2], truth[-4:, 2])
    out, _ = replace(xy, mask, outliers, truth, 100.0, Settings(skeleton_gap=0), none, tree=_chain())
    np.testing.assert_allclose(out[-4:, 2], np.broadcast_to(xy[-5, 2], (4, 2)))  # held: the trajectory alone
