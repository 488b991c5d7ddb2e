"""Savitzky-Golay smoothing as a cached linear operator: the same output as
``scipy.signal.savgol_filter(x, window, polyorder, axis=0)`` (its default ``mode="interp"``).

Why not scipy's own: it refits the edge polynomials on every call (a millisecond each, and the
pipeline calls it for every track twice) and importing scipy.signal costs a third of a second at
start-up. Each output is a fixed linear combination of a window of inputs: the least-squares
polynomial fit of the window, evaluated at the window's centre (or, for the first and last
``window // 2`` samples, at their positions in the first or last window), so the operator is
computed once per (window, polyorder). ``tests/test_savgol.py`` checks it against scipy.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view


@lru_cache(maxsize=64)
def _projection(window: int, polyorder: int) -> np.ndarray:
    """(W, W): row j maps a window of samples to the fitted polynomial's value at position j."""
    positions = np.arange(window, dtype=float) - window // 2
    vander = np.vander(positions, polyorder + 1, increasing=True)
    return vander @ np.linalg.pinv(vander)


def savgol_filter(x: np.ndarray, window: int, polyorder: int) -> np.ndarray:
    """Smooth ``x`` (T, ...) along axis 0; ``window`` odd, polyorder < window <= T."""
    x = np.asarray(x, dtype=float)
    t = len(x)
    if window % 2 == 0 or not polyorder < window <= t:
        raise ValueError(f"need an odd window with polyorder < window <= length, got {window}, {polyorder}, {t}")
    proj = _projection(window, polyorder)
    half = window // 2
    flat = x.reshape(t, -1)
    out = np.empty_like(flat)
    # interior: the centre row of the projection over every full window (T - W + 1, C)
    out[half : t - half] = sliding_window_view(flat, window, axis=0) @ proj[half]
    out[:half] = proj[:half] @ flat[:window]
    out[t - half :] = proj[half + 1 :] @ flat[t - window :]
    return out.reshape(x.shape)
