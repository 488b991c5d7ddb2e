import numpy as np
import pytest

from jarfix.filters import FILTERS, interpolate_columns, jump_outliers, oracle

SIZE = 400.0
FPS = 30.0
SMOOTHING = [n for n in FILTERS if n not in ("none", "anipose", "dlc")]  # those two only reject outliers


def smooth_motion(frames, K=5, fps=FPS):
    t = np.asarray(frames, float)[:, None] / fps
    phase = np.arange(K)[None, :]
    return np.stack(
        [200 + 80 * np.sin(2 * np.pi * 0.8 * t + phase), 300 + 60 * np.cos(2 * np.pi * 0.6 * t + phase)], axis=-1
    )


def linear_motion(frames, K=4):
    t = np.asarray(frames, float)[:, None]
    return np.stack([100 + 2.0 * t + 10 * np.arange(K), 50 - 1.5 * t + 5 * np.arange(K)], axis=-1)


def acceleration(xy):
    return np.linalg.norm(np.diff(xy, 2, axis=0), axis=-1).mean()


@pytest.mark.parametrize("name", list(FILTERS))
def test_shape_and_masked_nans_do_not_leak(name):
    frames = np.r_[np.arange(40), np.arange(44, 120, 4)]
    xy = smooth_motion(frames)
    mask = np.ones(xy.shape[:2], bool)
    mask[5:9, 1] = False
    mask[:, 3] = False  # never annotated
    xy[~mask] = np.nan
    out = FILTERS[name](xy, mask, frames, SIZE, FPS)
    assert out.shape == xy.shape
    assert np.isfinite(out[mask]).all()


@pytest.mark.parametrize("name", SMOOTHING)
def test_filter_reduces_jitter_of_noisy_smooth_signal(name):
    frames = np.arange(200)
    clean = smooth_motion(frames)
    noisy = clean + np.random.default_rng(1).normal(0, 0.01 * SIZE, clean.shape)
    out = FILTERS[name](noisy, np.ones(clean.shape[:2], bool), frames, SIZE, FPS)
    assert acceleration(out) < 0.5 * acceleration(noisy)


@pytest.mark.parametrize("name", ["anipose", "dlc"])
def test_outlier_rejection_reduces_jitter_a_little(name):
    frames = np.arange(200)
    clean = smooth_motion(frames)
    noisy = clean + np.random.default_rng(1).normal(0, 0.03 * SIZE, clean.shape)
    out = FILTERS[name](noisy, np.ones(clean.shape[:2], bool), frames, SIZE, FPS)
    assert acceleration(out) < acceleration(noisy)


@pytest.mark.parametrize("name", ["anipose", "dlc", "hampel", "anipose_savgol"])
def test_spike_is_refilled(name):
    frames = np.arange(60)
    clean = linear_motion(frames)
    xy = clean.copy()
    xy[30, 2] += [150.0, -120.0]  # a 0.5-size outlier
    out = FILTERS[name](xy, np.ones(xy.shape[:2], bool), frames, SIZE, FPS)
    np.testing.assert_allclose(out[30, 2], clean[30, 2], atol=1.0)
    if name in ("anipose", "dlc"):  # pure outlier rejection: good points untouched
        keep = np.ones(xy.shape[:2], bool)
        keep[30, 2] = False
        np.testing.assert_array_equal(out[keep], xy[keep])


def test_dlc_refills_a_block_of_frames():
    frames = np.arange(60)
    clean = smooth_motion(frames, fps=60)
    xy = clean.copy()
    xy[20:24, 1] += [0.3 * SIZE, 0.0]
    bad = jump_outliers(xy, np.ones(xy.shape[:2], bool), frames, SIZE)
    assert bad[20:24, 1].all() and bad.sum() == 4
    out = FILTERS["dlc"](xy, np.ones(xy.shape[:2], bool), frames, SIZE, 60.0)
    np.testing.assert_allclose(out[20:24, 1], clean[20:24, 1], atol=2.0)


@pytest.mark.parametrize("name", ["none", "savgol", "hampel", "anipose", "anipose_savgol", "dlc", "kalman"])
def test_linear_motion_is_kept_across_gaps(name):
    frames = np.r_[np.arange(30), np.arange(32, 100, 4)]  # dense block, then every 4th frame
    xy = linear_motion(frames)
    out = FILTERS[name](xy, np.ones(xy.shape[:2], bool), frames, SIZE, FPS)
    np.testing.assert_allclose(out, xy, atol=0.1 if name == "kalman" else 1e-6)  # kalman: v0 prior


@pytest.mark.parametrize("name", ["gaussian", "median"])
def test_linear_motion_is_kept_in_the_interior(name):
    frames = np.r_[np.arange(40), np.arange(44, 160, 4)]
    xy = linear_motion(frames)
    out = FILTERS[name](xy, np.ones(xy.shape[:2], bool), frames, SIZE, FPS)
    inner = (frames > 20) & (frames < 140)
    np.testing.assert_allclose(out[inner], xy[inner], atol=1e-6)


def test_oneeuro_is_causal_and_keeps_a_still_point():
    frames = np.arange(50)
    xy = np.full((50, 2, 2), 123.0)
    xy[30:, 0] += 50.0  # a step: the past must not see it
    out = FILTERS["oneeuro"](xy, np.ones((50, 2), bool), frames, SIZE, FPS)
    np.testing.assert_allclose(out[:30], 123.0)
    np.testing.assert_allclose(out[:, 1], 123.0)
    assert 123.0 < out[30, 0, 0] < 173.0 and abs(out[-1, 0, 0] - 173.0) < 1.0


def test_short_track_shorter_than_window():
    frames = np.arange(4)
    xy = linear_motion(frames)
    for fn in FILTERS.values():
        out = fn(xy, np.ones(xy.shape[:2], bool), frames, SIZE, FPS)
        assert np.isfinite(out).all()


def test_oracle_restores_exactly_interpolable_corruptions():
    frames = np.r_[np.arange(20), np.arange(24, 60, 4)]
    clean = linear_motion(frames)
    mask = np.ones(clean.shape[:2], bool)
    mask[3, 0] = False
    corrupted = np.zeros_like(mask)
    corrupted[[5, 6, 7], 1] = True
    corrupted[20, 2] = True  # first sparse row: frame 24 between frames 19 and 28
    corrupted[4, 0] = True  # next to an unannotated point
    xy = clean.copy()
    xy[corrupted] += 77.0
    xy[~mask] = np.nan
    out = oracle(xy, mask, frames, corrupted)
    np.testing.assert_allclose(out[mask], clean[mask], atol=1e-9)


def test_interpolate_columns_uses_times_and_holds_ends():
    t = np.array([0.0, 1.0, 4.0, 5.0])
    values = np.array([[0.0, 7.0], [9.0, 9.0], [4.0, 9.0], [9.0, 3.0]])
    valid = np.array([[True, False], [False, False], [True, True], [False, False]])
    out = interpolate_columns(t, values, valid)
    np.testing.assert_allclose(out[:, 0], [0.0, 1.0, 4.0, 4.0])
    np.testing.assert_allclose(out[:, 1], [9.0, 9.0, 9.0, 9.0])
