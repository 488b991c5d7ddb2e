"""BiGRU-Attention angle refiner (paper Fig. 3(b)) and loading of the shipped weights.

The module takes windows of angles in radians (batch, window) with an ``observed`` flag (1/0) and
returns the refined angles, same shape and unit.  It subtracts the median of the observed samples
of each window first (so the absolute angle does not matter) and predicts a residual correction.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields
from importlib import resources
from pathlib import Path

import torch
from torch import nn
from torch.nn import functional as F

WEIGHTS_FILE = "refiner.pt"
CARD_FILE = "model_card.json"


class WeightsError(RuntimeError):
    """The shipped (or given) weights file is missing, unreadable or does not match the config."""

    def __init__(self, path, problem: str):
        super().__init__(f"{path}: {problem}")
        self.path, self.problem = str(path), problem


@dataclass
class RefinerConfig:
    window: int = 100  # frames per window (the model accepts any length, trained on this)
    hidden: int = 32  # GRU hidden size per direction (the shipped refiner's; docs/model.md)
    layers: int = 2  # stacked bidirectional GRU layers (paper: 2)
    heads: int = 2  # self-attention heads over the 2*hidden GRU features
    dropout: float = 0.0

    @classmethod
    def from_dict(cls, d: dict) -> RefinerConfig:
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown config keys {sorted(unknown)}")
        return cls(**d)


class AngleRefiner(nn.Module):
    """Two BiGRU layers -> multi-head self-attention with residual + LayerNorm -> MLP head."""

    def __init__(self, config: RefinerConfig | None = None):
        super().__init__()
        self.config = cfg = config or RefinerConfig()
        d = 2 * cfg.hidden
        self.gru = nn.GRU(
            3,
            cfg.hidden,
            num_layers=cfg.layers,
            batch_first=True,
            bidirectional=True,
            dropout=cfg.dropout if cfg.layers > 1 else 0.0,
        )
        self.attn = nn.MultiheadAttention(d, cfg.heads, dropout=cfg.dropout, batch_first=True)
        self.norm = nn.LayerNorm(d)
        self.head = nn.Sequential(nn.Linear(d, cfg.hidden), nn.GELU(), nn.Linear(cfg.hidden, 1))

    def forward(self, angles: torch.Tensor, observed: torch.Tensor) -> torch.Tensor:
        """angles (B, W) radians, unobserved samples already filled; observed (B, W) 0/1."""
        obs = observed.to(angles.dtype)
        masked = torch.where(obs > 0, angles, torch.full_like(angles, float("nan")))
        centre = torch.nanmedian(masked, dim=1, keepdim=True).values
        centre = torch.nan_to_num(centre)
        x = angles - centre
        feats = torch.stack([x, obs, x * obs], dim=-1)
        h, _ = self.gru(feats)
        h = self.norm(h + self._self_attention(h))
        return angles + self.head(h).squeeze(-1)

    def _self_attention(self, h: torch.Tensor) -> torch.Tensor:
        """``self.attn(h, h, h)`` by scaled_dot_product_attention: the same weights and result (to
        float rounding), twice as fast on CPU as nn.MultiheadAttention's own kernel."""
        mha = self.attn
        b, t, d = h.shape
        heads = mha.num_heads
        qkv = F.linear(h, mha.in_proj_weight, mha.in_proj_bias).view(b, t, 3, heads, d // heads).permute(2, 0, 3, 1, 4)
        out = F.scaled_dot_product_attention(qkv[0], qkv[1], qkv[2], dropout_p=mha.dropout if self.training else 0.0)
        return mha.out_proj(out.transpose(1, 2).reshape(b, t, d))


def save(model: AngleRefiner, path: str | Path, extra: dict | None = None) -> None:
    """Write the weights to ``path`` (torch) and the same weights for jarfix.refine.npmodel next to it (.npz)."""
    torch.save({"config": asdict(model.config), "state_dict": model.state_dict(), "extra": extra or {}}, path)
    export_numpy(model, Path(path).with_suffix(".npz"))


def export_numpy(model: AngleRefiner, path: str | Path) -> None:
    """The weights as float32 arrays plus the config (JSON), for jarfix.refine.npmodel (inference without torch)."""
    import numpy as np

    arrays = {k: v.detach().cpu().float().numpy() for k, v in model.state_dict().items()}
    np.savez(path, config=np.array(json.dumps(asdict(model.config))), **arrays)


def load(path: str | Path, device: str = "cpu") -> AngleRefiner:
    """Load weights saved by :func:`save`; raises :class:`WeightsError` naming the file and problem."""
    path = Path(path)
    if not path.is_file():
        raise WeightsError(path, "weights file not found (reinstall jarfix or run scripts/train.py)")
    try:
        blob = torch.load(path, map_location=device, weights_only=True)
    except Exception as exc:  # truncated / not a torch file
        raise WeightsError(path, f"cannot read weights: {exc}") from exc
    if not isinstance(blob, dict) or "config" not in blob or "state_dict" not in blob:
        raise WeightsError(path, "not a jarfix refiner file (expected keys 'config' and 'state_dict')")
    try:
        config = RefinerConfig.from_dict(dict(blob["config"]))
    except (TypeError, ValueError) as exc:
        raise WeightsError(path, f"bad config: {exc}") from exc
    model = AngleRefiner(config)
    want, got = model.state_dict(), blob["state_dict"]
    missing, unexpected = sorted(set(want) - set(got)), sorted(set(got) - set(want))
    if missing or unexpected:
        raise WeightsError(
            path, f"weights do not match config: missing keys {missing[:5]}, unexpected keys {unexpected[:5]}"
        )
    for k, v in want.items():
        if tuple(got[k].shape) != tuple(v.shape):
            raise WeightsError(
                path,
                f"weights do not match config: {k} has shape "
                f"{tuple(got[k].shape)}, config {config} needs {tuple(v.shape)}",
            )
    model.load_state_dict(got)
    return model.to(device).eval()


def default_weights_path() -> Path:
    return Path(str(resources.files("jarfix").joinpath("weights", WEIGHTS_FILE)))


_DEFAULT: dict[tuple[str, str], AngleRefiner] = {}


def load_default(device: str = "cpu", name: str = Path(WEIGHTS_FILE).stem) -> AngleRefiner:
    """A refiner shipped in jarfix/weights/ (<name>.pt; default refiner.pt, no network access);
    cached per device."""
    if (device, name) not in _DEFAULT:
        with resources.as_file(resources.files("jarfix").joinpath("weights", name + ".pt")) as p:
            _DEFAULT[device, name] = load(p, device)
    return _DEFAULT[device, name]


def model_card() -> dict:
    """The shipped model card (training data, sizes, measured errors)."""
    return json.loads(resources.files("jarfix").joinpath("weights", CARD_FILE).read_text())
