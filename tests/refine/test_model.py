from dataclasses import asdict

import numpy as np
import pytest
import torch
from scipy.signal import savgol_filter

from jarfix.refine import model as jm
from jarfix.research.training import synth

RAD2 = (180 / np.pi) ** 2


def _predict(model, x, obs):
    with torch.inference_mode():
        return model(torch.from_numpy(x), torch.from_numpy(obs.astype(np.float32))).numpy()


def test_forward_shapes_and_any_length():
    m = jm.AngleRefiner(jm.RefinerConfig(hidden=8, heads=2)).eval()
    for w in (100, 37):
        x = torch.randn(3, w)
        assert m(x, torch.ones(3, w)).shape == (3, w)


def test_shipped_weights_load_and_are_small():
    path = jm.default_weights_path()
    assert path.is_file() and path.stat().st_size < 5e6
    m = jm.load_default()
    assert isinstance(m, jm.AngleRefiner) and not m.training
    card = jm.model_card()
    assert card["config"] == asdict(m.config)


def test_invariant_to_absolute_angle():
    m = jm.load_default()
    x, obs, _ = synth.generate(0, 64)
    y0 = _predict(m, x, obs)
    y1 = _predict(m, x + np.float32(4 * np.pi + 0.7), obs)
    np.testing.assert_allclose(y1 - np.float32(4 * np.pi + 0.7), y0, atol=2e-4)


def test_model_beats_savgol_by_a_wide_margin():
    m = jm.load_default()
    for cfg in (synth.SynthConfig.paper(), synth.SynthConfig()):
        x, obs, clean = synth.generate(12345, 600, cfg)
        model_mse = np.mean((_predict(m, x, obs) - clean) ** 2) * RAD2
        sg_mse = min(np.mean((savgol_filter(x, w, 2, axis=-1) - clean) ** 2) for w in (7, 11, 15, 21)) * RAD2
        noisy_mse = np.mean((x - clean) ** 2) * RAD2
        assert model_mse < 0.6 * sg_mse < 0.6 * noisy_mse, (model_mse, sg_mse, noisy_mse)


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(jm.WeightsError, match="not found") as e:
        jm.load(tmp_path / "nope.pt")
    assert "nope.pt" in str(e.value)


def test_garbage_file_is_a_clear_error(tmp_path):
    p = tmp_path / "bad.pt"
    p.write_bytes(b"not a torch file")
    with pytest.raises(jm.WeightsError, match="bad.pt: cannot read"):
        jm.load(p)


def test_shape_mismatch_is_a_clear_error(tmp_path):
    small = jm.AngleRefiner(jm.RefinerConfig(hidden=8, heads=2))
    blob = {"config": asdict(jm.RefinerConfig(hidden=16, heads=2)), "state_dict": small.state_dict()}
    p = tmp_path / "mismatch.pt"
    torch.save(blob, p)
    with pytest.raises(jm.WeightsError, match="do not match config.*shape"):
        jm.load(p)


def test_wrong_keys_are_a_clear_error(tmp_path):
    m = jm.AngleRefiner(jm.RefinerConfig(hidden=8, heads=2))
    sd = m.state_dict()
    sd["extra.weight"] = sd.pop("head.0.weight")
    p = tmp_path / "keys.pt"
    torch.save({"config": asdict(m.config), "state_dict": sd}, p)
    with pytest.raises(jm.WeightsError, match="missing keys.*head.0.weight"):
        jm.load(p)
    torch.save({"state_dict": sd}, p)
    with pytest.raises(jm.WeightsError, match="expected keys"):
        jm.load(p)
    torch.save({"config": {"hidden": 8, "colour": 1}, "state_dict": sd}, p)
    with pytest.raises(jm.WeightsError, match="bad config"):
        jm.load(p)


def test_save_load_roundtrip(tmp_path):
    m = jm.AngleRefiner(jm.RefinerConfig(hidden=8, heads=2)).eval()
    jm.save(m, tmp_path / "w.pt")
    m2 = jm.load(tmp_path / "w.pt")
    x = torch.randn(2, 100)
    torch.testing.assert_close(m(x, torch.ones(2, 100)), m2(x, torch.ones(2, 100)))
