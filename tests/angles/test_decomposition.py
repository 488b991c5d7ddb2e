import importlib.util
from pathlib import Path

import numpy as np
import pytest

from jarfix.angles.decomposition import decompose, reconstruct, unwrap, wrap
from jarfix.angles.skeleton import build_tree
from jarfix.tracks import COCO17, Layout

TOL = 1e-6  # px


def random_tree(rng, k):
    """A random tree over k keypoints with unknown names, rooted at a random keypoint."""
    order = rng.permutation(k)
    edges = tuple((int(order[i]), int(order[rng.integers(i)])) for i in range(1, k))
    return build_tree(Layout(tuple(f"k{i}" for i in range(k)), edges), root=int(rng.integers(k)))


def random_poses(rng, shape, k, missing):
    xy = rng.uniform(-300, 900, shape + (k, 2))
    mask = rng.random(shape + (k,)) >= missing
    xy[~mask] = rng.choice([0.0, np.nan])  # unannotated slots hold junk: zeros or NaN
    return xy, mask


def assert_exact(xy, mask, tree, kind):
    dec = decompose(xy, mask, tree, kind=kind)
    out, out_mask = reconstruct(dec, tree)
    assert out.shape == xy.shape
    np.testing.assert_array_equal(out_mask, mask)
    assert np.isnan(out[~mask]).all(), "reconstruct invented an unannotated keypoint"
    err = np.abs(out - xy)[mask]
    assert err.size == 0 or err.max() < TOL
    return dec


@pytest.mark.parametrize("kind", ["absolute", "relative"])
@pytest.mark.parametrize("missing", [0.0, 0.15, 0.6])
def test_random_skeletons_reconstruct_exactly(kind, missing):
    rng = np.random.default_rng(int(missing * 100) + len(kind))
    for _ in range(6):
        k = int(rng.integers(2, 20))
        tree = random_tree(rng, k)
        xy, mask = random_poses(rng, (3, 40), k, missing)  # a batch of 3 tracks of 40 frames
        dec = assert_exact(xy, mask, tree, kind)
        assert dec.angles.shape == dec.lengths.shape == (3, 40, k - 1)
        assert dec.base.shape == (3, 40, 2) and dec.offsets.shape == (3, 40, k - 1, 2)


@pytest.mark.parametrize("root", [None, "torso", "mid_shoulder", "left_knee"])
@pytest.mark.parametrize("kind", ["absolute", "relative"])
def test_coco_with_every_root_reconstructs_exactly(root, kind):
    rng = np.random.default_rng(7)
    tree = build_tree(Layout(COCO17), root=root)
    xy, mask = random_poses(rng, (2, 3, 25), 17, 0.3)  # two batch axes
    mask[0, 0, :5] = False  # whole frames without a keypoint
    assert_exact(xy, mask, tree, kind)


def test_missing_ends_give_no_angle_and_no_length():
    tree = build_tree(Layout(("nose",) + COCO17[5:]))
    rng = np.random.default_rng(3)
    xy, mask = random_poses(rng, (30,), 13, 0.0)
    elbow, wrist = tree.names.index("left_elbow"), tree.names.index("left_wrist")
    mask[4, elbow] = False
    dec = decompose(xy, mask, tree)
    upper = tree.limb_of[elbow]
    fore = tree.limb_of[wrist]
    for l in (upper, fore):
        assert not dec.angle_mask[4, l] and not dec.length_mask[4, l]
        assert np.isnan(dec.angles[4, l]) and np.isnan(dec.lengths[4, l])
    # The wrist hangs from the shoulder in that frame.
    shoulder = tree.names.index("left_shoulder")
    assert dec.anchor[4, fore] == shoulder
    np.testing.assert_allclose(dec.offsets[4, fore], xy[4, wrist] - xy[4, shoulder])
    assert (dec.anchor[np.arange(30) != 4] == -1).all()
    # Lengths are the distances, absolute angles the image-plane directions.
    np.testing.assert_allclose(dec.lengths[5, fore], np.linalg.norm(xy[5, wrist] - xy[5, elbow]))
    d = xy[5, wrist] - xy[5, elbow]
    np.testing.assert_allclose(wrap(dec.angles[5, fore]), np.arctan2(d[1], d[0]))


def test_relative_angles_are_joint_angles():
    tree = build_tree(Layout(("nose",) + COCO17[5:]))
    rng = np.random.default_rng(4)
    xy, mask = random_poses(rng, (20,), 13, 0.1)
    absolute = decompose(xy, mask, tree, kind="absolute")
    relative = decompose(xy, mask, tree, kind="relative")
    for l, pl in enumerate(tree.parent_limb):
        if pl < 0:  # limbs from the root keep their image-plane angle
            np.testing.assert_allclose(relative.angles[:, l], absolute.angles[:, l])
            continue
        both = absolute.angle_mask[:, l] & absolute.angle_mask[:, pl]
        np.testing.assert_array_equal(relative.angle_mask[:, l], both)
        diff = absolute.angles[both, l] - absolute.angles[both, pl]
        np.testing.assert_allclose(wrap(relative.angles[both, l] - diff), 0, atol=1e-9)


def test_bending_a_relative_angle_moves_the_subtree_rigidly():
    tree = build_tree(Layout(("nose",) + COCO17[5:]))
    rng = np.random.default_rng(5)
    xy, mask = random_poses(rng, (10,), 13, 0.0)
    dec = decompose(xy, mask, tree, kind="relative")
    shoulder, elbow = tree.names.index("left_shoulder"), tree.names.index("left_elbow")
    wrist = tree.names.index("left_wrist")
    angles = dec.angles.copy()
    angles[:, tree.limb_of[elbow]] += 0.5
    out, _ = reconstruct(dec.replace(angles=angles), tree)
    moved = [i for i in range(13) if np.abs(out[:, i] - xy[:, i]).max() > 1e-9]
    assert moved == sorted([elbow, wrist])
    # The elbow-wrist distance is unchanged, and so is the elbow angle.
    np.testing.assert_allclose(
        np.linalg.norm(out[:, wrist] - out[:, elbow], axis=1), np.linalg.norm(xy[:, wrist] - xy[:, elbow], axis=1)
    )
    np.testing.assert_allclose(
        np.linalg.norm(out[:, elbow] - out[:, shoulder], axis=1), np.linalg.norm(xy[:, elbow] - xy[:, shoulder], axis=1)
    )


def test_moving_the_base_point_translates_the_pose():
    tree = build_tree(Layout(COCO17), root="torso")
    rng = np.random.default_rng(6)
    xy, mask = random_poses(rng, (15,), 17, 0.2)
    dec = decompose(xy, mask, tree)
    shift = np.array([12.5, -3.0])
    out, out_mask = reconstruct(dec.replace(base=dec.base + shift), tree)
    np.testing.assert_array_equal(out_mask, mask)
    np.testing.assert_allclose(out[mask], (xy + shift)[mask], atol=TOL)


def test_angles_are_unwrapped_over_time_and_gaps():
    # One limb spinning three full turns, with frames missing, including the first ones.
    t = np.arange(200)
    turn = 6 * np.pi * t / 199
    xy = np.zeros((200, 2, 2))
    xy[:, 1] = 50 * np.stack([np.cos(turn), np.sin(turn)], axis=-1)
    mask = np.ones((200, 2), dtype=bool)
    mask[:7, 1] = False
    mask[60:64, 1] = False
    tree = build_tree(Layout(("a", "b"), ((0, 1),)), root=0)
    for kind in ("absolute", "relative"):
        dec = decompose(xy, mask, tree, kind=kind)
        a = dec.angles[:, 0]
        assert np.isnan(a[:7]).all() and np.isnan(a[60:64]).all()
        ok = mask[:, 1]
        np.testing.assert_allclose(a[ok] - a[ok][0], turn[ok] - turn[ok][0], atol=1e-9)


def test_unwrap_matches_numpy_on_the_valid_entries():
    rng = np.random.default_rng(8)
    angles = wrap(np.cumsum(rng.normal(0, 1.2, (4, 5, 60)), axis=-1))
    valid = rng.random(angles.shape) > 0.3
    valid[0, 0] = False  # a series with no valid entry
    out = unwrap(angles, valid, axis=-1)
    assert np.isnan(out[~valid]).all()
    for i in range(4):
        for j in range(5):
            v = valid[i, j]
            np.testing.assert_allclose(out[i, j, v], np.unwrap(angles[i, j, v]))
    # Any axis; NaN counts as missing.
    moved = unwrap(np.moveaxis(np.where(valid, angles, np.nan), -1, 1), axis=1)
    np.testing.assert_allclose(np.moveaxis(moved, 1, -1), out)


def test_base_point_where_the_root_is_missing_is_estimated():
    tree = build_tree(Layout(("nose",) + COCO17[5:]))
    rng = np.random.default_rng(9)
    t = 50
    xy = np.repeat(rng.uniform(100, 400, (1, 13, 2)), t, axis=0) + np.linspace(0, 40, t)[:, None, None]
    mask = np.ones((t, 13), dtype=bool)
    mask[10:20, 0] = False  # the nose, turned away
    dec = decompose(xy, mask, tree)
    assert not dec.base_mask[10:20].any() and dec.base_mask[:10].all()
    np.testing.assert_allclose(dec.base[10:20], xy[10:20, 0], atol=1e-6)  # a rigid pose: exact
    out, out_mask = reconstruct(dec, tree)
    np.testing.assert_array_equal(out_mask, mask)
    assert np.isnan(out[10:20, 0]).all()


def test_bad_input_is_refused():
    tree = build_tree(Layout(COCO17))
    with pytest.raises(ValueError):
        decompose(np.zeros((5, 13, 2)), np.ones((5, 13), bool), tree)
    with pytest.raises(ValueError):
        decompose(np.zeros((5, 17, 2)), np.ones((5, 16), bool), tree)
    with pytest.raises(ValueError):
        decompose(np.zeros((5, 17, 2)), np.ones((5, 17), bool), tree, kind="polar")


def _check_script():
    path = Path(__file__).resolve().parents[2] / "scripts" / "check_angles_real.py"
    spec = importlib.util.spec_from_file_location("check_angles_real", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_real_tracks_reconstruct_exactly(shared_data):
    script = _check_script()
    results = script.check(shared_data, limit=4)  # the first 4 files of each set; the script does all
    for name, stats in results.items():
        assert stats["tracks"] > 0, name
        assert stats["max_absolute"] < TOL and stats["max_relative"] < TOL, (name, stats)
    assert results["bonn_posetrack18/dense"]["roots"] == {"torso": results["bonn_posetrack18/dense"]["tracks"]}
    assert set(results["penn_action/dev"]["roots"]) == {"head"}


@pytest.mark.parametrize("shape", [(0,), (1,), (3, 0), (0, 5)])
def test_empty_and_tiny_inputs(shape):
    tree = build_tree(Layout(COCO17))
    rng = np.random.default_rng(10)
    xy, mask = random_poses(rng, shape, 17, 0.5)
    for kind in ("absolute", "relative"):
        dec = decompose(xy, mask, tree, kind=kind)
        assert dec.angles.shape == shape + (16,)
        out, out_mask = reconstruct(dec, tree)
        assert out.shape == xy.shape and np.array_equal(out_mask, mask)
    nothing = decompose(xy, np.zeros_like(mask), tree)
    assert np.isnan(nothing.base).all() and not reconstruct(nothing, tree)[1].any()
    single = build_tree(Layout(("a",)))
    dec = decompose(np.ones(shape + (1, 2)), np.ones(shape + (1,), bool), single)
    assert dec.angles.shape == shape + (0,)
    np.testing.assert_array_equal(reconstruct(dec, single)[0], np.ones(shape + (1, 2)))
