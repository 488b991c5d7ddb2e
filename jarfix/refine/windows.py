"""Refinement of whole angle tracks with the BiGRU-Attention model (paper Section IV-B).

Each sequence is cut into windows (stride configurable), every window is refined by the model
(all windows of all sequences in one batched pass), and the window outputs are merged per frame with
the paper's inverse-distance weights w_k = 1 / (d_k + eps) (eq. 9-10), d_k = distance of the frame
from the centre of window k, normalised to sum to one.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from jarfix.refine import npmodel
from jarfix.trajectory import fill_missing

EPS = 1e-3


class Refined(NamedTuple):
    angles: np.ndarray    # (N, T) refined angles, radians (NaN for sequences with nothing observed)
    residual: np.ndarray  # (N, T) |input - refined| in radians where observed, NaN elsewhere


def window_starts(length: int, window: int, stride: int) -> np.ndarray:
    """Start frames of the windows: every ``stride`` frames, plus one flush with the end."""
    last = length - window
    starts = np.arange(0, last + 1, stride)
    return starts if starts[-1] == last else np.append(starts, last)


def window_weights(window: int, eps: float = EPS) -> np.ndarray:
    """Eq. (9): weight of each frame of a window, 1 / (distance to the window centre + eps)."""
    return 1.0 / (np.abs(np.arange(window) - (window - 1) / 2.0) + eps)


def _run(model, x, obs, device, batch_size):
    out = np.empty_like(x)
    if isinstance(model, npmodel.NumpyRefiner):
        for i in range(0, len(x), batch_size):
            out[i:i + batch_size] = model(x[i:i + batch_size], obs[i:i + batch_size])
        return out
    import torch

    with torch.inference_mode():
        for i in range(0, len(x), batch_size):
            xb = torch.from_numpy(x[i:i + batch_size]).to(device)
            ob = torch.from_numpy(obs[i:i + batch_size]).to(device)
            out[i:i + batch_size] = model(xb, ob).float().cpu().numpy()
    return out


def default_model(device: str = "cpu", name: str = "refiner"):
    """A shipped refiner (jarfix/weights/<name>.*): jarfix.refine.npmodel on CPU (no torch import),
    the torch module elsewhere."""
    if device == "cpu":
        return npmodel.load_default(name)
    from jarfix.refine.model import load_default

    return load_default(device, name)


def refine_angles(angles, observed=None, model=None, window: int | None = None,
                  stride: int = 25, device: str = "cpu", batch_size: int = 1024,
                  short: str = "shorter") -> Refined:
    """Refine (N, T) angle sequences in radians; ``observed`` (N, T) bool (NaN angles = unobserved).
    ``model``: a jarfix.refine.model.AngleRefiner (torch) or jarfix.refine.npmodel.NumpyRefiner; default: the shipped one.

    Unobserved samples are filled by linear interpolation and flagged 0 for the model; their refined
    value is returned too (the caller decides whether to use it).  Sequences shorter than the window
    are refined as one shorter window (``short="shorter"``, default, better on synthetic data, see
    docs/MODEL.md) or reflection-padded to the window (``short="reflect"``).
    """
    x = np.asarray(angles, np.float64)
    if x.ndim == 1:
        r = refine_angles(x[None], None if observed is None else np.asarray(observed)[None], model,
                          window, stride, device, batch_size, short)
        return Refined(r.angles[0], r.residual[0])
    obs = np.isfinite(x) if observed is None else np.asarray(observed, bool) & np.isfinite(x)
    n, t = x.shape
    if n == 0 or t == 0:
        return Refined(x.copy(), np.full_like(x, np.nan))
    model = model or default_model(device)
    window = window or model.config.window
    stride = max(1, int(stride))
    filled = fill_missing(x, obs).astype(np.float32)
    obs32 = obs.astype(np.float32)

    if t < window and short == "reflect":
        pad = window - t
        left = pad // 2
        mode = "reflect" if t > 1 else "edge"
        xf = np.pad(filled, ((0, 0), (left, pad - left)), mode=mode)
        of = np.pad(obs32, ((0, 0), (left, pad - left)), mode=mode)
        while xf.shape[1] < window:  # reflection of very short tracks needs several passes
            xf = np.pad(xf, ((0, 0), (0, window - xf.shape[1])), mode="symmetric")
            of = np.pad(of, ((0, 0), (0, window - of.shape[1])), mode="symmetric")
        out = _run(model, np.ascontiguousarray(xf[:, :window]), np.ascontiguousarray(of[:, :window]),
                   device, batch_size)[:, left:left + t]
    elif t <= window:
        out = _run(model, filled, obs32, device, batch_size)
    else:
        starts = window_starts(t, window, stride)
        xw = sliding_window_view(filled, window, axis=1)[:, starts]  # (N, S, W) views, no copy
        ow = sliding_window_view(obs32, window, axis=1)[:, starts]
        s = len(starts)
        res = _run(model, np.ascontiguousarray(xw.reshape(n * s, window)),
                   np.ascontiguousarray(ow.reshape(n * s, window)), device, batch_size)
        res = res.reshape(n, s, window).astype(np.float64)
        w = window_weights(window)
        frame = (starts[:, None] + np.arange(window)[None]).ravel()  # (S*W,) frame of each output
        num = np.zeros((n, t))
        np.add.at(num.T, frame, (res * w).reshape(n, s * window).T)
        den = np.bincount(frame, weights=np.tile(w, s), minlength=t)
        out = num / den
    out = out.astype(np.float64)
    out[~obs.any(1)] = np.nan
    residual = np.where(obs, np.abs(np.nan_to_num(x) - out), np.nan)
    return Refined(out, residual)
