"""Limb lengths (eq. 6) and base point smoothing (eq. 4-5)."""

import numpy as np
import pytest
import scipy
from trf_reference import solve_trf  # tests/angles/trf_reference.py

from jarfix.angles.basepoint import smooth_base, window_length
from jarfix.angles.decomposition import decompose
from jarfix.angles.limbs import estimate_lengths
from jarfix.angles.skeleton import build_tree
from jarfix.tracks import COCO17, Layout

TREE = build_tree(Layout(("nose",) + COCO17[5:]))


def generated_track(rng, t=200, noise=1.0):
    """A walking-like track: smooth angles, limbs foreshortened by up to 20 %, the person coming closer."""
    n_limbs = TREE.num_limbs
    frames = np.arange(t)
    period = rng.uniform(60, 150, n_limbs)
    foreshortening = 0.8 + 0.2 * np.cos(2 * np.pi * frames[:, None] / period + rng.uniform(0, 2 * np.pi, n_limbs))
    lengths = rng.uniform(30, 70, n_limbs) * foreshortening * (1 + 0.3 * frames / t)[:, None]
    angles = rng.uniform(-np.pi, np.pi, n_limbs) + 0.8 * np.sin(
        2 * np.pi * frames[:, None] / rng.uniform(30, 90, n_limbs) + rng.uniform(0, 2 * np.pi, n_limbs)
    )
    pos = np.zeros((t, TREE.num_nodes, 2))
    pos[:, TREE.root] = np.stack([200 + 50 * np.sin(frames / 40), 200 + 0.2 * frames], axis=-1)
    for l, (p, c) in enumerate(TREE.limbs):
        pos[:, c] = pos[:, p] + lengths[:, l, None] * np.stack([np.cos(angles[:, l]), np.sin(angles[:, l])], -1)
    return pos + rng.normal(0, noise, pos.shape), lengths


def corrupt(rng, xy, fraction=0.05):
    """One keypoint moved by 20-60 px (about one limb length) in ``fraction`` of the frames."""
    xy = xy.copy()
    for f in rng.choice(len(xy), int(round(fraction * len(xy))), replace=False):
        direction = rng.uniform(0, 2 * np.pi)
        xy[f, rng.integers(xy.shape[1])] += rng.uniform(20, 60) * np.array([np.cos(direction), np.sin(direction)])
    return xy


def lengths_of(xy, mask=None, **kwargs):
    mask = np.ones(xy.shape[:2], dtype=bool) if mask is None else mask
    dec = decompose(xy, mask, TREE)
    return estimate_lengths(dec.lengths, dec.length_mask, **kwargs), dec


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_one_wrong_keypoint_in_5_percent_of_frames_moves_lengths_less_than_5_percent(seed):
    rng = np.random.default_rng(seed)
    clean, _ = generated_track(rng)
    bad = corrupt(rng, clean)
    from_clean, dec_clean = lengths_of(clean)
    from_bad, dec_bad = lengths_of(bad)
    raw_change = np.abs(dec_bad.lengths - dec_clean.lengths) / dec_clean.lengths
    assert raw_change.max() > 0.5  # the corruption is large in the raw lengths
    assert (np.abs(from_bad - from_clean) / from_clean).max() < 0.05


def test_foreshortening_is_followed_not_flattened():
    # The forearm turns toward the camera: its 2D length halves over 3 seconds, the rest stays.
    rng = np.random.default_rng(5)
    t, n_limbs = 90, TREE.num_limbs
    true = np.tile(rng.uniform(30, 70, n_limbs), (t, 1))
    fore = TREE.limb_of[TREE.names.index("left_wrist")]
    true[:, fore] *= np.linspace(1.0, 0.5, t)
    observed = true * np.exp(rng.normal(0, 0.02, true.shape))
    est = estimate_lengths(observed)
    assert (np.abs(est - true) / true).max() < 0.08
    assert est[-5:, fore].mean() < 0.6 * est[:5, fore].mean()


def test_gaps_and_missing_observations():
    rng = np.random.default_rng(6)
    clean, _ = generated_track(rng, t=120)
    mask = np.ones(clean.shape[:2], dtype=bool)
    mask[40:50, TREE.names.index("left_ankle")] = False
    est, dec = lengths_of(clean, mask)
    ankle_limb = TREE.limb_of[TREE.names.index("left_ankle")]
    assert np.isfinite(est).all()
    assert not dec.length_mask[40:50, ankle_limb].any()
    # The gap is bridged between its neighbours' lengths.
    lo, hi = sorted([est[39, ankle_limb], est[50, ankle_limb]])
    assert (est[40:50, ankle_limb] > 0.9 * lo).all() and (est[40:50, ankle_limb] < 1.1 * hi).all()

    # Frames with gaps (PoseTrack val style: every 4th frame), and a limb that is never observed.
    frames = np.r_[np.arange(0, 60, 4), np.arange(60, 90)]
    observed = dec.lengths[frames].copy()
    observed[:, 0] = np.nan
    est = estimate_lengths(observed, frames=frames)
    assert est.shape == observed.shape
    assert np.isnan(est[:, 0]).all() and np.isfinite(est[:, 1:]).all()
    with pytest.raises(ValueError):
        estimate_lengths(observed, frames=frames[::-1])


def test_tiny_tracks():
    assert np.isnan(estimate_lengths(np.full((4, 3), np.nan))).all()
    np.testing.assert_allclose(estimate_lengths(np.array([[10.0, 20.0]])), [[10.0, 20.0]])
    assert estimate_lengths(np.zeros((0, 3))).shape == (0, 3)


# Base point smoothing.


def test_window_follows_the_frame_rate_and_the_track_length():
    assert window_length(30) == 51  # the paper's 50 frames, made odd
    assert window_length(25) == 43 and window_length(60) == 101
    assert window_length(30, max_frames=20) == 19
    assert window_length(30, max_frames=5) == 5
    assert window_length(30, max_frames=4) == 0  # too short for a quadratic fit: left alone


def test_smoothing_removes_jitter_and_keeps_quadratic_motion():
    t = np.arange(120)
    path = np.stack([0.02 * t**2 - t, 3.0 * t + 5], axis=-1)
    np.testing.assert_allclose(smooth_base(path), path, atol=1e-8)  # exact on a quadratic
    rng = np.random.default_rng(0)
    noisy = path + rng.normal(0, 3, path.shape)
    assert np.abs(smooth_base(noisy) - path).mean() < 0.5 * np.abs(noisy - path).mean()


def test_sparse_frames_and_long_gaps():
    frames = np.r_[np.arange(0, 40, 4), np.arange(40, 70), np.arange(200, 260)]
    line = np.stack([2.0 * frames, -frames + 7.0], axis=-1)
    np.testing.assert_allclose(smooth_base(line, frames=frames), line, atol=1e-8)
    # A long gap separates segments: neither is pulled toward the other.
    steps = np.where(frames[:, None] < 100, 0.0, 100.0) * np.ones((1, 2))
    np.testing.assert_allclose(smooth_base(steps, frames=frames), steps, atol=1e-8)
    with pytest.raises(ValueError):
        smooth_base(line, frames=frames[::-1])


def test_batches_missing_rows_and_short_tracks():
    rng = np.random.default_rng(1)
    base = rng.normal(0, 1, (3, 40, 2))
    base[1, 5] = np.nan  # a frame with no keypoint: filled from its neighbours
    base[0, -3:] = np.nan  # trailing ones: outside any segment, left as they are
    valid = np.ones((3, 40), dtype=bool)
    valid[2, 10:15] = False  # estimated base points, not used for the fit
    out = smooth_base(base, valid=valid, fps=25)
    assert out.shape == base.shape
    assert np.isfinite(out[1]).all()
    assert np.isnan(out[0, -3:]).all() and np.isfinite(out[0, :-3]).all()
    np.testing.assert_allclose(out[2], smooth_base(base[2], valid=valid[2], fps=25))
    moved = base[2].copy()
    moved[10:15] += 1000  # invalid rows do not count
    np.testing.assert_allclose(out[2], smooth_base(moved, valid=valid[2], fps=25))
    short = rng.normal(0, 1, (3, 2))
    np.testing.assert_array_equal(smooth_base(short), short)


def test_a_limb_turning_fast_for_a_quarter_second_is_followed():
    # A pitch: the forearm's 2D length goes x2.5 within 2 frames for 8 frames (0.27 s at 30 fps).
    rng = np.random.default_rng(8)
    xy, _ = generated_track(rng, t=120)
    elbow, wrist = TREE.names.index("left_elbow"), TREE.names.index("left_wrist")
    factor = np.ones(len(xy))
    factor[60:62], factor[62:70], factor[70:72] = (1.5, 2.0), 2.5, (2.0, 1.5)
    xy[:, wrist] = xy[:, elbow] + (xy[:, wrist] - xy[:, elbow]) * factor[:, None]
    est, dec = lengths_of(xy)
    fore = TREE.limb_of[wrist]
    assert (np.abs(est[62:70, fore] - dec.lengths[62:70, fore]) / dec.lengths[62:70, fore]).max() < 0.15


# the reference needs scipy 1.16's least_squares: with 1.13-1.15 its trf (lsmr steps, this per-row loss)
# stopped at 4.18 where the Newton solver reached 0.82 on the "default" track, so the two could not be compared
OLD_TRF = tuple(int(p) for p in scipy.__version__.split(".")[:2]) < (1, 16)


@pytest.mark.skipif(
    OLD_TRF, reason=f"the trf reference stops short of the minimum with scipy {scipy.__version__} (< 1.16)"
)
@pytest.mark.parametrize(
    "case", ["default", "gaps", "plain_smooth", "no_spikes", "long"]
)  # huber, cauchy: trf takes 10 s
def test_the_newton_solver_reaches_the_trust_region_minimum(case, monkeypatch):
    import jarfix.angles.limbs as limbs

    rng = np.random.default_rng(7 if case == "long" else 11)
    xy, _ = generated_track(rng, t=400 if case == "long" else 80)
    mask = np.ones(xy.shape[:2], dtype=bool)
    if case != "long":
        mask[rng.random(mask.shape) < 0.1] = False
    dec = decompose(corrupt(rng, xy) if case == "long" else corrupt(rng, xy, 0.1), mask, TREE)
    kwargs = {
        "gaps": {"frames": np.r_[np.arange(0, 120, 4), np.arange(120, 170)]},
        "huber": {"loss": "huber"},
        "cauchy": {"loss": "cauchy"},
        "plain_smooth": {"smooth_scale": None},
        "no_spikes": {"spike_threshold": None},
    }.get(case, {})
    lengths = dec.lengths[: len(kwargs["frames"])] if "frames" in kwargs else dec.lengths
    length_mask = dec.length_mask[: len(lengths)]
    calls = []
    solve_newton = limbs._solve_newton
    monkeypatch.setattr(limbs, "_solve_newton", lambda *a, **k: calls.append((a, k)) or solve_newton(*a, **k))
    newton = estimate_lengths(lengths, length_mask, **kwargs)
    assert len(calls) == 1  # one solve per track
    (u_newton, cost_newton), (u_trf, cost_trf) = (
        solve_newton(*calls[0][0], **calls[0][1]),
        solve_trf(*calls[0][0], **calls[0][1]),
    )
    assert cost_newton <= cost_trf * 1.001  # the same minimum (or lower)
    np.testing.assert_allclose(newton[:, np.isfinite(newton).all(0)], np.exp(u_newton))
    change = np.abs(np.exp(u_newton) - np.exp(u_trf)) / np.exp(u_trf)
    assert np.nanmedian(change) < 0.001
    if case != "cauchy":  # cauchy is not convex: two local minima may differ in places
        assert np.nanmax(change) < (0.005 if case == "long" else 0.01)


def test_unknown_loss():
    with pytest.raises(ValueError):
        estimate_lengths(np.ones((5, 3)), loss="l2")
