import numpy as np
import pytest
import torch

from jarfix.refine import npmodel
from jarfix.refine.model import AngleRefiner, RefinerConfig, export_numpy, load_default


def _inputs(batch, length, seed=0):
    rng = np.random.default_rng(seed)
    x = (rng.normal(size=(batch, length)) * 0.3 + rng.normal(size=(batch, 1)) * 3).astype(np.float32)
    obs = (rng.random((batch, length)) > 0.3).astype(np.float32)
    obs[0] = 0  # nothing observed
    obs[1, :-1] = 0  # one sample observed
    return x, obs


@pytest.mark.parametrize("length", [1, 2, 17, 100])
def test_shipped_weights_give_the_torch_models_output(length):
    x, obs = _inputs(6, length)
    with torch.inference_mode():
        want = load_default("cpu")(torch.from_numpy(x), torch.from_numpy(obs)).numpy()
    np.testing.assert_allclose(npmodel.load_default()(x, obs), want, rtol=0, atol=1e-5)


def test_shipped_npz_holds_the_shipped_pt_weights():
    model, numpy_model = load_default("cpu"), npmodel.load_default()
    assert numpy_model.config.window == model.config.window and numpy_model.config.hidden == model.config.hidden
    with np.load(npmodel.resources.files("jarfix").joinpath("weights", npmodel.WEIGHTS_FILE)) as blob:
        for name, tensor in model.state_dict().items():
            np.testing.assert_array_equal(blob[name], tensor.numpy())


def test_export_of_another_configuration(tmp_path):
    torch.manual_seed(0)
    model = AngleRefiner(RefinerConfig(window=40, hidden=8, layers=3, heads=2)).eval()
    export_numpy(model, tmp_path / "m.npz")
    x, obs = _inputs(4, 40, seed=1)
    with torch.inference_mode():
        want = model(torch.from_numpy(x), torch.from_numpy(obs)).numpy()
    np.testing.assert_allclose(npmodel.load(tmp_path / "m.npz")(x, obs), want, rtol=0, atol=1e-5)


def test_batches_of_different_lengths_together_give_each_ones_result_to_the_bit():
    model = npmodel.load_default()
    batches = [
        _inputs(b, t, seed=t) for b, t in [(40, 100), (3, 22), (2, 64), (17, 100), (300, 8), (300, 30)]
    ]  # over GRU_COLUMNS: two passes
    alone = [model(x, obs) for x, obs in batches]
    together = model.run_many(batches)
    for a, b in zip(alone, together):
        assert a.dtype == b.dtype and np.array_equal(a, b)
