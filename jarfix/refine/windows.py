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

from jarfix.numerics.trajectory import fill_missing
from jarfix.refine import npmodel

EPS = 1e-3


class Refined(NamedTuple):
    angles: np.ndarray  # (N, T) refined angles, radians (NaN for sequences with nothing observed)
    residual: np.ndarray  # (N, T) |input - refined| in radians where observed, NaN elsewhere


def window_starts(length: int, window: int, stride: int) -> np.ndarray:
    """Start frames of the windows: every ``stride`` frames, plus one flush with the end."""
    last = length - window
    starts = np.arange(0, last + 1, stride)
    return starts if starts[-1] == last else np.append(starts, last)


def window_weights(window: int, eps: float = EPS) -> np.ndarray:
    """Eq. (9): weight of each frame of a window, 1 / (distance to the window centre + eps)."""
    return 1.0 / (np.abs(np.arange(window) - (window - 1) / 2.0) + eps)


def _run_many(model, inputs: list[tuple[np.ndarray, np.ndarray]], device, batch_size) -> list[np.ndarray]:
    """The model on each (N_i, W_i) input, ``batch_size`` windows at a time: the numpy refiner takes
    all the inputs' batches in one call (jarfix.refine.npmodel.NumpyRefiner.run_many), torch one
    batch after the other."""
    if isinstance(model, npmodel.NumpyRefiner):
        pieces = [(i, lo) for i, (x, _) in enumerate(inputs) for lo in range(0, len(x), batch_size)]
        done = model.run_many(
            [(inputs[i][0][lo : lo + batch_size], inputs[i][1][lo : lo + batch_size]) for i, lo in pieces]
        )
        out = [np.empty_like(x) for x, _ in inputs]
        for (i, lo), res in zip(pieces, done):
            out[i][lo : lo + batch_size] = res
        return out
    import torch

    outs = []
    with torch.inference_mode():
        for x, obs in inputs:
            out = np.empty_like(x)
            for i in range(0, len(x), batch_size):
                xb = torch.from_numpy(x[i : i + batch_size]).to(device)
                ob = torch.from_numpy(obs[i : i + batch_size]).to(device)
                out[i : i + batch_size] = model(xb, ob).float().cpu().numpy()
            outs.append(out)
    return outs


def default_model(device: str = "cpu", name: str = "refiner"):
    """A shipped refiner (jarfix/weights/<name>.*): jarfix.refine.npmodel on CPU (no torch import),
    the torch module elsewhere."""
    if device == "cpu":
        return npmodel.load_default(name)
    from jarfix.refine.model import load_default

    return load_default(device, name)


def refine_angles(
    angles,
    observed=None,
    model=None,
    window: int | None = None,
    stride: int = 25,
    device: str = "cpu",
    batch_size: int = 1024,
    short: str = "shorter",
) -> Refined:
    """Refine (N, T) angle sequences in radians; ``observed`` (N, T) bool (NaN angles = unobserved).
    ``model``: a jarfix.refine.model.AngleRefiner (torch) or jarfix.refine.npmodel.NumpyRefiner; default: the
    shipped one.

    Unobserved samples are filled by linear interpolation and flagged 0 for the model; their refined
    value is returned too (the caller decides whether to use it).  Sequences shorter than the window
    are refined as one shorter window (``short="shorter"``, default, better on synthetic data, see
    docs/model.md) or reflection-padded to the window (``short="reflect"``).
    """
    x = np.asarray(angles, np.float64)
    if x.ndim == 1:
        r = refine_angles(
            x[None],
            None if observed is None else np.asarray(observed)[None],
            model,
            window,
            stride,
            device,
            batch_size,
            short,
        )
        return Refined(r.angles[0], r.residual[0])
    return refine_angles_many([(x, observed)], model, window, stride, device, batch_size, short)[0]


def refine_angles_many(
    items: list[tuple[np.ndarray, np.ndarray | None]],
    model=None,
    window: int | None = None,
    stride: int = 25,
    device: str = "cpu",
    batch_size: int = 1024,
    short: str = "shorter",
) -> list[Refined]:
    """:func:`refine_angles` on several (N_i, T_i) arrays of angle sequences (each with its own
    length) with one pass of the model over all their windows; each result is the same as alone."""
    model = model or default_model(device)
    window = window or model.config.window
    stride = max(1, int(stride))
    prepared, inputs = [], []
    for angles, observed in items:
        x = np.asarray(angles, np.float64)
        obs = np.isfinite(x) if observed is None else np.asarray(observed, bool) & np.isfinite(x)
        if x.shape[0] == 0 or x.shape[1] == 0:
            prepared.append((x, obs, None))
            continue
        xin, oin, finish = _windows(
            fill_missing(x, obs).astype(np.float32), obs.astype(np.float32), window, stride, short
        )
        prepared.append((x, obs, finish))
        inputs.append((xin, oin))
    results = iter(_run_many(model, inputs, device, batch_size))
    out = []
    for x, obs, finish in prepared:
        if finish is None:
            out.append(Refined(x.copy(), np.full_like(x, np.nan)))
            continue
        refined = finish(next(results)).astype(np.float64)
        refined[~obs.any(1)] = np.nan
        out.append(Refined(refined, np.where(obs, np.abs(np.nan_to_num(x) - refined), np.nan)))
    return out


def _windows(filled: np.ndarray, obs32: np.ndarray, window: int, stride: int, short: str):
    """The model's input windows (M, W) for (N, T) filled angles and observed flags, and the function
    that turns the model's (M, W) output back into (N, T) refined angles (eq. 9-10 for long ones)."""
    n, t = filled.shape
    if t < window and short == "reflect":
        pad = window - t
        left = pad // 2
        mode = "reflect" if t > 1 else "edge"
        xf = np.pad(filled, ((0, 0), (left, pad - left)), mode=mode)
        of = np.pad(obs32, ((0, 0), (left, pad - left)), mode=mode)
        while xf.shape[1] < window:  # reflection of very short tracks needs several passes
            xf = np.pad(xf, ((0, 0), (0, window - xf.shape[1])), mode="symmetric")
            of = np.pad(of, ((0, 0), (0, window - of.shape[1])), mode="symmetric")
        return (
            np.ascontiguousarray(xf[:, :window]),
            np.ascontiguousarray(of[:, :window]),
            lambda res: res[:, left : left + t],
        )
    if t <= window:
        return filled, obs32, lambda res: res
    starts = window_starts(t, window, stride)
    xw = sliding_window_view(filled, window, axis=1)[:, starts]  # (N, S, W) views, no copy
    ow = sliding_window_view(obs32, window, axis=1)[:, starts]
    s = len(starts)

    def merge(res):
        res = res.reshape(n, s, window).astype(np.float64)
        w = window_weights(window)
        frame = (starts[:, None] + np.arange(window)[None]).ravel()  # (S*W,) frame of each output
        num = np.zeros((n, t))
        np.add.at(num.T, frame, (res * w).reshape(n, s * window).T)
        den = np.bincount(frame, weights=np.tile(w, s), minlength=t)
        return num / den

    return np.ascontiguousarray(xw.reshape(n * s, window)), np.ascontiguousarray(ow.reshape(n * s, window)), merge
