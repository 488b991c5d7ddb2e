import glob
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from jarfix.numerics.trajectory import fill_missing
from jarfix.refine import model as jm
from jarfix.refine.windows import refine_angles, window_starts, window_weights
from jarfix.research.training import synth

DATA = Path(__file__).resolve().parents[3] / "shared" / "data"
RAD2 = (180 / np.pi) ** 2


def _tracks(n, length, seed=0, cfg=None):
    """Clean and corrupted (n, length) tracks built from paper-style windows."""
    cfg = cfg or synth.SynthConfig(window=length, p_missing=0.0)
    rng = np.random.default_rng(seed)
    clean = synth.clean_windows(rng, n, cfg, synth.load_ranges())
    return clean, synth.corrupt(rng, clean, cfg)


def test_window_starts_cover_the_track():
    s = window_starts(250, 100, 40)
    assert s.tolist() == [0, 40, 80, 120, 150]
    assert window_starts(100, 100, 7).tolist() == [0]


def test_weights_are_inverse_distance():
    w = window_weights(100)
    assert w.shape == (100,) and np.argmax(w) in (49, 50)
    np.testing.assert_allclose(w[0], 1 / (49.5 + 1e-3))


def test_single_window_equals_model():
    m = jm.load_default()
    _, noisy = _tracks(4, 100)
    got = refine_angles(noisy, model=m).angles
    with torch.inference_mode():
        want = m(torch.from_numpy(noisy.astype(np.float32)), torch.ones(4, 100)).numpy()
    np.testing.assert_allclose(got, want, atol=1e-5)


def test_long_tracks_improve_and_strides_agree():
    clean, noisy = _tracks(16, 430, seed=1)
    mse_in = np.mean((noisy - clean) ** 2)
    outs = {s: refine_angles(noisy, stride=s).angles for s in (5, 25, 100)}
    for s, out in outs.items():
        assert out.shape == noisy.shape
        assert np.mean((out - clean) ** 2) < 0.4 * mse_in, s
    assert np.mean((outs[5] - outs[25]) ** 2) < 0.2 * np.mean((outs[25] - clean) ** 2)
    one = refine_angles(noisy[3], stride=25)  # 1-D input
    np.testing.assert_allclose(one.angles, outs[25][3], atol=1e-6)


def test_residual_flags_the_outlier():
    t = np.arange(300)
    x = 0.6 * np.sin(2 * np.pi * t / 70) + 1.0
    x[150] += 1.5
    r = refine_angles(x[None])
    assert np.nanargmax(r.residual[0]) == 150
    assert r.residual[0, 150] > 1.0 and np.nanmedian(r.residual) < 0.05
    assert abs(r.angles[0, 150] - (x[150] - 1.5)) < 0.2


def test_missing_samples_and_empty_rows():
    clean, noisy = _tracks(3, 200, seed=2)
    obs = np.ones_like(noisy, bool)
    obs[0, 50:80] = False
    noisy[1, ::3] = np.nan
    obs[2] = False
    r = refine_angles(noisy, obs)
    assert np.isfinite(r.angles[:2]).all() and np.isnan(r.angles[2]).all()
    assert np.isnan(r.residual[0, 50:80]).all() and np.isfinite(r.residual[0, :50]).all()
    assert np.isnan(r.residual[1, ::3]).all()


def test_a_gap_is_bridged_better_than_by_a_straight_line():
    model, line = [], []
    for seed in range(10):  # one track bridges well or badly by chance: the mean over ten
        clean, noisy = _tracks(3, 200, seed=seed)
        obs = np.ones_like(noisy, bool)
        obs[0, 50:80] = False
        model.append(np.mean((refine_angles(noisy, obs).angles[0, 50:80] - clean[0, 50:80]) ** 2))
        line.append(np.mean((fill_missing(noisy[0], obs[0])[50:80] - clean[0, 50:80]) ** 2))
    assert np.mean(model) < 0.6 * np.mean(line)  # measured: 0.37x (hidden 48), 0.48x (hidden 32)


@pytest.mark.parametrize("short", ["shorter", "reflect"])
def test_short_tracks(short):
    for length in (1, 2, 17, 60):
        clean, noisy = _tracks(5, length, seed=length)
        r = refine_angles(noisy, short=short)
        assert r.angles.shape == (5, length) and np.isfinite(r.angles).all()
        if length >= 17:
            assert np.mean((r.angles - clean) ** 2) < np.mean((noisy - clean) ** 2)


def _penn_tracks(length=60):
    out = []
    for f in sorted(glob.glob(str(DATA / "penn_action" / "dev" / "*.json")))[::2]:
        doc = json.loads(Path(f).read_text())
        kp = np.array([a["keypoints"] for a in sorted(doc["annotations"], key=lambda a: a["image_id"])], float).reshape(
            -1, 13, 3
        )
        for a, b in ((7, 9), (9, 11), (1, 3), (3, 5)):  # thigh, shank, upper arm, forearm (left)
            v = kp[:, b, :2] - kp[:, a, :2]
            if (kp[:, [a, b], 2] > 0).all() and len(kp) >= length:
                out.append(np.unwrap(np.arctan2(v[:, 1], v[:, 0]))[:length])
    return np.array(out)


@pytest.mark.skipif(not (DATA / "penn_action").exists(), reason="shared real data absent")
def test_real_penn_tracks_with_injected_outliers():
    from scipy.signal import savgol_filter

    ref = _penn_tracks()
    assert len(ref) > 100
    noisy = synth.corrupt(np.random.default_rng(0), ref, synth.SynthConfig())
    out = refine_angles(noisy).angles
    mse = lambda a: np.mean((a - ref) ** 2) * RAD2  # noqa: E731
    sg = savgol_filter(noisy, 11, 2, axis=-1)
    assert mse(out) < 0.7 * mse(sg) and mse(sg) < mse(noisy), (mse(noisy), mse(sg), mse(out))


def test_several_arrays_in_one_pass_give_each_ones_result():
    from jarfix.refine.windows import refine_angles_many

    rng = np.random.default_rng(3)
    items = [
        (rng.normal(size=(n, t)).cumsum(1) * 0.05, rng.random((n, t)) > 0.2)
        for n, t in [(2, 250), (5, 40), (1, 100), (3, 0)]
    ]
    together = refine_angles_many(items, stride=50)
    for (x, obs), got in zip(items, together):
        want = refine_angles(x, obs, stride=50)
        assert np.array_equal(want.angles, got.angles, equal_nan=True)
        assert np.array_equal(want.residual, got.residual, equal_nan=True)
