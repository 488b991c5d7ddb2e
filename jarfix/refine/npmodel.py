"""The BiGRU-Attention refiner's forward pass in numpy, for inference on CPU.

jarfix.refine.model (torch) defines, trains and saves the refiner; this module runs the same network on
the weights exported next to it (``weights/refiner.npz``, written by :func:`jarfix.refine.model.save`).
Why a second implementation: importing torch takes about 1.2 s, a quarter of a typical run of the
command, and on this network's shapes (hidden 48, windows of 100) torch's CPU GRU is slower than
this one, which keeps the hidden state features-major so that every gate is one contiguous block
(docs/BENCHMARKS.md). ``tests/refine/test_npmodel.py`` checks it against the torch model to 1e-5 rad.
Run under a BLAS thread limit (jarfix.runner does): OpenBLAS threads on these many small matrix
products made them 30x slower on a busy 2-core machine.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
from scipy.special import erf

WEIGHTS_FILE = "refiner.npz"
ATTENTION_WINDOWS = 16  # windows whose attention scores are held at once (2.5 MB at 100 frames)


@dataclass(frozen=True)
class NumpyConfig:
    window: int
    hidden: int
    layers: int
    heads: int


class NumpyRefiner:
    """Same call as jarfix.refine.model.AngleRefiner, on numpy arrays: (B, W) angles in radians (unobserved
    samples filled) and (B, W) observed flags -> (B, W) refined angles, float32."""

    def __init__(self, weights: dict[str, np.ndarray], config: dict):
        self.config = NumpyConfig(**{k: int(config[k]) for k in ("window", "hidden", "layers", "heads")})
        w = {k: np.asarray(v, np.float32) for k, v in weights.items()}
        h = self.config.hidden
        self._gru = []
        for layer in range(self.config.layers):
            names = [f"gru.{{}}_l{layer}", f"gru.{{}}_l{layer}_reverse"]  # forward, backward direction
            w_ih = np.stack([w[n.format("weight_ih")] for n in names])  # (2, 3H, I), gates r, z, n
            w_hh = np.stack([w[n.format("weight_hh")] for n in names])  # (2, 3H, H)
            b_ih = np.stack([w[n.format("bias_ih")] for n in names])
            b_hh = np.stack([w[n.format("bias_hh")] for n in names])
            b_in = b_ih.copy()
            b_in[:, :2 * h] += b_hh[:, :2 * h]  # the r and z gates add both biases; n keeps b_hn apart
            self._gru.append((w_ih, w_hh, b_in[..., None], np.ascontiguousarray(b_hh[:, 2 * h:, None])))
        self._attn = (w["attn.in_proj_weight"].T.copy(), w["attn.in_proj_bias"], w["attn.out_proj.weight"].T.copy(),
                      w["attn.out_proj.bias"])
        self._norm = (w["norm.weight"], w["norm.bias"])
        self._head = (w["head.0.weight"].T.copy(), w["head.0.bias"], w["head.2.weight"].T.copy(), w["head.2.bias"])

    def __call__(self, angles: np.ndarray, observed: np.ndarray) -> np.ndarray:
        angles = np.asarray(angles, np.float32)
        obs = np.asarray(observed, np.float32)
        x = angles - _lower_median(np.where(obs > 0, angles, np.nan))[:, None]
        seq = np.stack([x, obs, x * obs])  # (3, B, W)
        seq = np.ascontiguousarray(seq.transpose(2, 0, 1))  # (W, 3, B): time, features, batch
        for layer in self._gru:
            seq = self._bigru(seq, *layer)
        h = seq.transpose(2, 0, 1)  # (B, W, 2H)
        y = h + self._self_attention(h)
        mean = y.mean(-1, keepdims=True)
        y = (y - mean) / np.sqrt(((y - mean) ** 2).mean(-1, keepdims=True) + 1e-5) * self._norm[0] + self._norm[1]
        w1, b1, w2, b2 = self._head
        z = y @ w1 + b1
        z = 0.5 * z * (1 + erf(z * np.float32(2 ** -0.5)))  # GELU (exact, torch's default)
        return angles + (z @ w2 + b2)[..., 0]

    def _bigru(self, x, w_ih, w_hh, b_in, b_hn):
        """One bidirectional GRU layer (torch's equations), (T, I, B) -> (T, 2H, B). Both directions
        step together: the backward one reads the sequence reversed."""
        t_len, _, batch = x.shape
        h_size = w_hh.shape[-1]
        gates_in = np.empty((t_len, 2, 3 * h_size, batch), np.float32)
        np.matmul(w_ih[0], x, out=gates_in[:, 0])
        np.matmul(w_ih[1], x[::-1], out=gates_in[:, 1])
        gates_in += b_in
        out = np.empty((t_len, 2, h_size, batch), np.float32)
        h = np.zeros((2, h_size, batch), np.float32)
        gates = np.empty((2, 3 * h_size, batch), np.float32)
        for t in range(t_len):
            np.matmul(w_hh, h, out=gates)
            g = gates_in[t]
            rz = gates[:, :2 * h_size]
            rz += g[:, :2 * h_size]
            rz *= 0.5  # sigmoid(a) = (1 + tanh(a / 2)) / 2
            np.tanh(rz, out=rz)
            rz += 1
            rz *= 0.5
            n = gates[:, 2 * h_size:]
            n += b_hn
            n *= rz[:, :h_size]
            n += g[:, 2 * h_size:]
            np.tanh(n, out=n)
            new = out[t]  # h' = n + z * (h - n)
            np.subtract(h, n, out=new)
            new *= rz[:, h_size:]
            new += n
            h = new
        result = np.empty((t_len, 2 * h_size, batch), np.float32)
        result[:, :h_size] = out[:, 0]
        result[:, h_size:] = out[::-1, 1]
        return result

    def _self_attention(self, h):
        """Multi-head self-attention over (B, T, D), a few windows at a time: the (heads, T, T)
        scores of a whole batch are tens of MB, page-faulted in and freed again on every call."""
        w_in, b_in, w_out, b_out = self._attn
        b, t, d = h.shape
        heads = self.config.heads
        qkv = (h @ w_in + b_in).reshape(b, t, 3, heads, d // heads).transpose(2, 0, 3, 1, 4)  # (3, B, heads, T, dh)
        out = np.empty((b, heads, t, d // heads), np.float32)
        scale = np.float32((d // heads) ** -0.5)
        for i in range(0, b, ATTENTION_WINDOWS):
            part = slice(i, i + ATTENTION_WINDOWS)
            scores = qkv[0, part] @ qkv[1, part].transpose(0, 1, 3, 2)
            scores *= scale
            scores -= scores.max(-1, keepdims=True)
            np.exp(scores, out=scores)
            scores /= scores.sum(-1, keepdims=True)
            np.matmul(scores, qkv[2, part], out=out[part])
        return out.transpose(0, 2, 1, 3).reshape(b, t, d) @ w_out + b_out


def _lower_median(values: np.ndarray) -> np.ndarray:
    """torch.nanmedian along axis 1: the lower of the two middle values, NaN ignored; 0 for all-NaN rows."""
    s = np.sort(values, axis=1)  # NaN sorts last
    n = np.sum(~np.isnan(values), axis=1)
    return np.nan_to_num(np.take_along_axis(s, np.maximum((n - 1) // 2, 0)[:, None], axis=1)[:, 0])


def load(path: str | Path) -> NumpyRefiner:
    with np.load(path) as blob:
        config = json.loads(str(blob["config"]))
        return NumpyRefiner({k: blob[k] for k in blob.files if k != "config"}, config)


_DEFAULT: list[NumpyRefiner] = []


def load_default() -> NumpyRefiner:
    """The shipped refiner (jarfix/weights/refiner.npz), cached."""
    if not _DEFAULT:
        with resources.as_file(resources.files("jarfix").joinpath("weights", WEIGHTS_FILE)) as p:
            _DEFAULT.append(load(p))
    return _DEFAULT[0]
