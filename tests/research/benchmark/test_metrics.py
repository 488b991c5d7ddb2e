import copy

import numpy as np
import pytest

from jarfix.research.benchmark import metrics as m
from jarfix.tracks import COCO17


def test_restored_damage_errors_on_known_values():
    orig = np.zeros((4, 3, 2))
    size = np.array([100.0, 100.0, 200.0, 100.0])
    corrupted = np.zeros((4, 3), bool)
    corrupted[0, 0] = corrupted[1, [0, 1]] = corrupted[2, 2] = True
    out = orig.copy()
    out[0, 0] = [9.0, 0.0]  # 9 % of size: restored
    out[1, 0] = [0.0, 5.0]  # restored ...
    out[1, 1] = [11.0, 0.0]  # ... but not this one: row 1 is not restored
    out[2, 2] = [0.0, 19.0]  # 9.5 % of 200: restored
    out[3, 1] = [6.0, 0.0]  # a good point moved by 6 %: damage
    out[2, 0] = [4.0, 0.0]  # 2 % of 200: no damage
    rows = m.restored_frames(orig, out, corrupted, size)
    np.testing.assert_array_equal(rows, [True, False, True, False])
    assert m.restored_share(orig, out, corrupted, size) == pytest.approx(2 / 3)
    lost = np.ones((4, 3), bool)
    lost[0, 0] = False  # a keypoint the output dropped is not restored
    assert m.restored_share(orig, out, corrupted, size, output_mask=lost) == pytest.approx(1 / 3)
    good = ~corrupted
    assert m.damage(orig, out, good, size) == pytest.approx(1 / 8)
    assert m.mean_error(orig, out, good, size) == pytest.approx((6 + 2) / 8)
    assert m.mean_error(orig, out, corrupted, size) == pytest.approx((9 + 5 + 11 + 9.5) / 4)
    assert np.isnan(m.restored_share(orig, out, np.zeros((4, 3), bool), size))


def test_lost_keypoints():
    a = np.array([[True, True], [False, True]])
    b = np.array([[True, False], [True, False]])
    assert m.lost_keypoints(a, b) == 2


def test_acceleration_skips_gaps_and_masked_points():
    frames = np.array([0, 1, 2, 3, 7, 8, 9])
    x = np.array([0.0, 1.0, 4.0, 9.0, 100.0, 0.0, 100.0])  # accelerations 2, 2, then across gap
    xy = np.stack([x, np.zeros_like(x)], axis=-1)[:, None, :]
    mask = np.ones((7, 1), bool)
    assert m.mean_acceleration(xy, mask, frames) == pytest.approx((2 + 2 + 200) / 3)
    mask[5] = False  # frame 8 unannotated: the 7-8-9 triple goes too
    assert m.mean_acceleration(xy, mask, frames) == pytest.approx(2.0)
    smooth = xy.copy()
    smooth[:, 0, 0] = frames * 3.0  # constant velocity: no acceleration
    assert m.jitter_ratio(xy, smooth, np.ones((7, 1), bool), frames) == 0.0


def test_mocap_figures():
    gt = np.zeros((5, 2, 2))
    pred = gt.copy()
    pred[:, 0, 0] = 3.0  # constant offset: no acceleration error
    pred[2, 1, 1] = 4.0  # a spike: second differences 4, -8, 4 at rows 1..3
    frames = np.arange(5)
    assert m.mpjpe(pred, gt) == pytest.approx((5 * 3 + 4) / 10)
    assert m.pck(pred, gt, 100.0, 0.05) == pytest.approx(1.0)
    assert m.pck(pred, gt, 100.0, 0.035) == pytest.approx(9 / 10)
    assert m.acceleration_error(pred, gt, frames) == pytest.approx((4 + 8 + 4) / 6)


def _doc(points, area=10000.0):
    images = [{"id": i + 1, "file_name": f"{i}.jpg"} for i in range(len(points))]
    anns = [
        {
            "id": i + 1,
            "image_id": i + 1,
            "category_id": 1,
            "track_id": 0,
            "keypoints": np.c_[p, np.full(17, 2.0)].ravel().tolist(),
            "area": area,
            "bbox": [0, 0, 100, 100],
        }
        for i, p in enumerate(points)
    ]
    anns.append({"id": 99, "image_id": 1, "category_id": 1, "keypoints": [0.0] * 51})  # no point
    cats = [{"id": 1, "name": "person", "keypoints": list(COCO17), "skeleton": []}]
    return {"images": images, "annotations": anns, "categories": cats}


def test_oks_ap_identity_and_known_oks():
    rng = np.random.default_rng(0)
    points = rng.uniform(0, 100, (3, 17, 2))
    gt = _doc(points)
    assert m.oks_ap(gt, copy.deepcopy(gt))["AP"] == pytest.approx(1.0)
    # move every keypoint so that its OKS term is exp(-e) = 0.72: AP at thresholds 0.50-0.70
    sig = m.oks_sigmas(COCO17)
    d = np.sqrt(-np.log(0.72) * 2 * 10000.0 * (2 * sig) ** 2)
    moved = _doc(points + np.stack([d, np.zeros(17)], axis=-1))
    res = m.oks_ap(gt, moved)
    assert res["AP50"] == pytest.approx(1.0) and res["AP75"] == pytest.approx(0.0)
    assert res["AP"] == pytest.approx(0.5)
    # a results list works too
    assert m.oks_ap(gt, moved["annotations"])["AP"] == pytest.approx(0.5)


def test_oks_sigmas_by_name():
    s = m.oks_sigmas(["nose", "head_top", "head", "left_hip", "tail"])
    np.testing.assert_allclose(s, [0.026, 0.025, 0.026, 0.107, 0.08])
