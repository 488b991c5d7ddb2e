"""The BiGRU-Attention refiner's forward pass in numpy, for inference on CPU.

jarfix.refine.model (torch) defines, trains and saves the refiner; this module runs the same network on
the weights exported next to it (``weights/refiner.npz``, written by :func:`jarfix.refine.model.save`).
Why a second implementation: importing torch takes about 1.2 s, a quarter of a typical run of the
command, and on this network's shapes (hidden 48, windows of 100) torch's CPU GRU is slower than
this one, which keeps the hidden state features-major so that every gate is one contiguous block
(docs/model.md). ``tests/refine/test_npmodel.py`` checks it against the torch model to 1e-5 rad.
Run under a BLAS thread limit (jarfix.batch.runner does): OpenBLAS threads on these many small matrix
products made them 30x slower on a busy 2-core machine.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from jarfix.numerics.scipy_kernels import erf

WEIGHTS_FILE = "refiner.npz"
GRU_COLUMNS = 256  # windows whose GRU steps run together (more made each step slower: cache)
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
            b_in[:, : 2 * h] += b_hh[:, : 2 * h]  # the r and z gates add both biases; n keeps b_hn apart
            self._gru.append((w_ih, w_hh, b_in[..., None], np.ascontiguousarray(b_hh[:, 2 * h :, None])))
        self._attn = (
            w["attn.in_proj_weight"].T.copy(),
            w["attn.in_proj_bias"],
            w["attn.out_proj.weight"].T.copy(),
            w["attn.out_proj.bias"],
        )
        self._norm = (w["norm.weight"], w["norm.bias"])
        self._head = (w["head.0.weight"].T.copy(), w["head.0.bias"], w["head.2.weight"].T.copy(), w["head.2.bias"])

    def __call__(self, angles: np.ndarray, observed: np.ndarray) -> np.ndarray:
        return self.run_many([(angles, observed)])[0]

    def run_many(self, batches: list[tuple[np.ndarray, np.ndarray]]) -> list[np.ndarray]:
        """Refine several (B_i, W_i) batches of windows, each with its own window length W_i, in one
        go: their GRUs step together (a batch drops out after its last frame), so a dozen small
        batches cost about what one does. Each batch's matrix products are its own (a BLAS product's
        last bits depend on the number of columns), so every result is the same as alone."""
        inputs = []
        for angles, observed in batches:
            angles = np.asarray(angles, np.float32)
            obs = np.asarray(observed, np.float32)
            x = angles - _lower_median(np.where(obs > 0, angles, np.nan))[:, None]
            inputs.append((angles, np.stack([x, obs, x * obs])))  # (3, B, W)
        out: list[np.ndarray | None] = [None] * len(batches)
        chunk, columns = [], 0
        for i in sorted(range(len(batches)), key=lambda i: -inputs[i][0].shape[1]) + [None]:  # longest first
            width = 0 if i is None else inputs[i][0].shape[0]
            if chunk and (i is None or columns + width > GRU_COLUMNS):
                for j, h in zip(chunk, self._bigru_layers([inputs[j][1] for j in chunk])):
                    out[j] = self._after_gru(h, inputs[j][0])
                chunk, columns = [], 0
            if i is not None:
                chunk.append(i)
                columns += width
        return out

    def _bigru_layers(self, seqs: list[np.ndarray]) -> list[np.ndarray]:
        """The GRU layers over (3, B_i, W_i) inputs (longest first), side by side as columns of one
        (T, features, columns) array; each input's (B_i, W_i, 2H) output."""
        spans, c0 = [], 0
        for q in seqs:
            spans.append((q.shape[2], c0, c0 + q.shape[1]))
            c0 += q.shape[1]
        seq = np.zeros((spans[0][0], 3, c0), np.float32)  # time, features, windows
        for q, (t, c0, c1) in zip(seqs, spans):
            seq[:t, :, c0:c1] = q.transpose(2, 0, 1)
        for layer in self._gru:
            seq = self._bigru(seq, spans, *layer)
        # copied once, contiguous: a matrix product on the transposed view would copy every window
        return [np.ascontiguousarray(seq[:t, :, c0:c1].transpose(2, 0, 1)) for t, c0, c1 in spans]

    def _after_gru(self, h: np.ndarray, angles: np.ndarray) -> np.ndarray:
        # in place where it can be: a new array per step costs as much as the matrix product itself
        y = self._self_attention(h)
        y += h
        centred = y - y.mean(-1, keepdims=True)
        var = np.square(centred).mean(-1, keepdims=True)
        var += 1e-5
        centred /= np.sqrt(var, out=var)
        centred *= self._norm[0]
        centred += self._norm[1]
        w1, b1, w2, b2 = self._head
        z = centred @ w1
        z += b1
        g = erf()(z * np.float32(2**-0.5))  # GELU (exact, torch's default)
        g += 1
        g *= z
        g *= 0.5
        out = g @ w2
        out += b2
        return angles + out[..., 0]

    def _bigru(self, x, spans, w_ih, w_hh, b_in, b_hn):
        """One bidirectional GRU layer (torch's equations), (T, I, C) -> (T, 2H, C), over batches of
        windows side by side: ``spans`` (length, first column, end column), longest first. Both
        directions step together: the backward one reads each window reversed."""
        t_len, i_size, columns = x.shape
        h_size = w_hh.shape[-1]
        gates_in = np.empty((t_len, 2, 3 * h_size, columns), np.float32)
        w_both = w_ih.reshape(6 * h_size, i_size)  # both directions' input weights, stacked
        # each batch's input gates as one product over all its frames (one per frame cost 30 % of the
        # layer), the backward direction's then read reversed
        for t, c0, c1 in spans:
            w = c1 - c0
            xs = np.ascontiguousarray(x[:t, :, c0:c1].transpose(1, 0, 2)).reshape(i_size, t * w)
            r = (w_both @ xs).reshape(2, 3 * h_size, t, w)
            r += b_in[..., None]
            gates_in[:t, 0, :, c0:c1] = r[0].transpose(1, 0, 2)
            gates_in[:t, 1, :, c0:c1] = r[1].transpose(1, 0, 2)[::-1]
        out = np.empty((t_len, 2, h_size, columns), np.float32)
        h = np.zeros((2, h_size, columns), np.float32)
        gates = np.empty((2, 3 * h_size, columns), np.float32)
        running = len(spans)
        # exp(-a) of a very negative a overflows to inf, and the sigmoid is 0, as it should be
        with np.errstate(over="ignore"):
            for t in range(t_len):
                while spans[running - 1][0] <= t:
                    running -= 1
                active = spans[running - 1][2]  # the columns of the batches still running
                for _, c0, c1 in spans[:running]:
                    np.matmul(w_hh, h[..., c0:c1], out=gates[..., c0:c1])
                g = gates_in[t, ..., :active]
                rz = gates[:, : 2 * h_size, :active]
                rz += g[:, : 2 * h_size]
                np.negative(rz, out=rz)  # sigmoid(a) = 1 / (1 + exp(-a)): numpy's exp is cheaper than its tanh
                np.exp(rz, out=rz)
                rz += 1
                np.reciprocal(rz, out=rz)
                n = gates[:, 2 * h_size :, :active]
                n += b_hn
                n *= rz[:, :h_size]
                n += g[:, 2 * h_size :]
                np.tanh(n, out=n)
                new = out[t, ..., :active]  # h' = n + z * (h - n)
                np.subtract(h[..., :active], n, out=new)
                new *= rz[:, h_size:]
                new += n
                h = out[t]
        result = np.zeros((t_len, 2 * h_size, columns), np.float32)
        for t, c0, c1 in spans:
            result[:t, :h_size, c0:c1] = out[:t, 0, :, c0:c1]
            result[:t, h_size:, c0:c1] = out[t - 1 :: -1, 1, :, c0:c1]
        return result

    def _self_attention(self, h):
        """Multi-head self-attention over (B, T, D), a few windows at a time: the (heads, T, T)
        scores of a whole batch are tens of MB, page-faulted in and freed again on every call."""
        w_in, b_in, w_out, b_out = self._attn
        b, t, d = h.shape
        heads = self.config.heads
        qkv = h @ w_in
        qkv += b_in
        qkv = qkv.reshape(b, t, 3, heads, d // heads).transpose(2, 0, 3, 1, 4)  # (3, B, heads, T, dh)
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
        y = out.transpose(0, 2, 1, 3).reshape(b, t, d) @ w_out
        y += b_out
        return y


def _lower_median(values: np.ndarray) -> np.ndarray:
    """torch.nanmedian along axis 1: the lower of the two middle values, NaN ignored; 0 for all-NaN rows."""
    s = np.sort(values, axis=1)  # NaN sorts last
    n = np.sum(~np.isnan(values), axis=1)
    return np.nan_to_num(np.take_along_axis(s, np.maximum((n - 1) // 2, 0)[:, None], axis=1)[:, 0])


def load(path: str | Path) -> NumpyRefiner:
    with np.load(path) as blob:
        config = json.loads(str(blob["config"]))
        return NumpyRefiner({k: blob[k] for k in blob.files if k != "config"}, config)


_DEFAULT: dict[str, NumpyRefiner] = {}


def load_default(name: str = Path(WEIGHTS_FILE).stem) -> NumpyRefiner:
    """A shipped refiner (jarfix/weights/<name>.npz; default refiner.npz), cached."""
    if name not in _DEFAULT:
        with resources.as_file(resources.files("jarfix").joinpath("weights", name + ".npz")) as p:
            _DEFAULT[name] = load(p)
    return _DEFAULT[name]
