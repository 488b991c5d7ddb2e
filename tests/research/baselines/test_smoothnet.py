"""Fast checks of the compared architectures (jarfix.research.baselines.smoothnet) and the shipped SmoothNet weights."""

from importlib import resources

import numpy as np
import pytest
import torch

from jarfix.research.baselines import smoothnet as B


@pytest.fixture(autouse=True)
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.mark.parametrize("name", B.ARCHITECTURES)
def test_architecture_builds_and_runs(name):
    torch.manual_seed(0)
    m = B.build(name).eval()
    assert 40_000 <= B.n_params(m) <= 110_000
    x = torch.randn(4, 100) + 3.0
    obs = torch.ones(4, 100)
    obs[1, 10:30] = 0
    with torch.inference_mode():
        y = m(x, obs)
    assert y.shape == (4, 100) and torch.isfinite(y).all()


def test_unknown_architecture():
    with pytest.raises(KeyError):
        B.build("Transformer-XL")


def test_mamba2_dual_form_is_causal():
    torch.manual_seed(0)
    blk = B.Mamba2Block(16, d_state=4, headdim=8).eval()
    u = torch.randn(1, 20, 16)
    u2 = u.clone()
    u2[:, 12:] += 5.0
    with torch.inference_mode():
        a, b = blk(u), blk(u2)
    assert torch.allclose(a[:, :12], b[:, :12], atol=1e-5)
    assert not torch.allclose(a[:, 12:], b[:, 12:])


def _has_weights():
    return resources.files("jarfix").joinpath("weights", B.SMOOTHNET_FILE).is_file()


@pytest.mark.skipif(not _has_weights(), reason="smoothnet.pt not trained yet")
def test_smoothnet_weights_refine_noisy_sine():
    m = B.load_smoothnet()
    assert m.config.window == 32
    rng = np.random.default_rng(1)
    t = np.arange(200)
    clean = np.stack([0.6 * np.sin(2 * np.pi * t / 60) + 1.0, 0.3 * np.sin(2 * np.pi * t / 40) - 2.0])
    noisy = clean + rng.normal(0, np.deg2rad(4), clean.shape)
    out = B.smoothnet_refine_angles(noisy, np.ones_like(noisy, bool), model=m)
    assert out.shape == noisy.shape
    assert np.mean((out - clean) ** 2) < 0.5 * np.mean((noisy - clean) ** 2)
    # default model, missing samples, a short track and a 1-D track
    obs = np.ones_like(noisy, bool)
    obs[0, 50:60] = False
    noisy_nan = noisy.copy()
    noisy_nan[0, 50:60] = np.nan
    out2 = B.smoothnet_refine_angles(noisy_nan, obs)
    assert np.isfinite(out2).all()
    short = B.smoothnet_refine_angles(noisy[0, :20])
    assert short.shape == (20,) and np.isfinite(short).all()
    assert np.isnan(B.smoothnet_refine_angles(np.full((1, 40), np.nan))).all()
