"""Jitter: the keypoints judged right move towards a light Savitzky-Golay smoothing of the corrected
track, each by at most a cap; samples of sparsely labelled stretches (no labelled frame of the
keypoint next to them) stay as labelled: on the two independent labellings of one video the smoothing
brings dense labels closer to the other labelling, labels 4 frames apart not reliably (docs/precision.md)."""

from __future__ import annotations

import numpy as np

from jarfix.numerics.savgol import savgol_filter
from jarfix.numerics.trajectory import filled_grid, vector_length

JITTER_WINDOW_S = 0.37  # Savitzky-Golay window of the jitter step, seconds (order 2): 11 frames at 30 fps


def dense_samples(mask: np.ndarray) -> np.ndarray:
    """(G, K): the labelled samples with a labelled sample of the same keypoint in the frame before or after."""
    near = np.zeros_like(mask)
    near[1:] |= mask[:-1]
    near[:-1] |= mask[1:]
    return mask & near


def smooth_jitter(xy: np.ndarray, mask: np.ndarray, fps: float, cap: float) -> np.ndarray:
    """Light Savitzky-Golay smoothing on the grid (gaps interpolated), each move capped at ``cap`` px; only
    the :func:`dense_samples` move."""
    g = len(xy)
    window = int(round(JITTER_WINDOW_S * fps)) | 1
    window = min(window, g if g % 2 else g - 1)
    if window < 5:
        return xy.copy()
    smooth = savgol_filter(filled_grid(xy, mask), window, 2)
    step = smooth - xy
    dist = vector_length(step)[..., None]
    scale = np.minimum(1.0, cap / np.maximum(dist, 1e-12))
    return np.where(dense_samples(mask)[..., None], xy + step * scale, xy)
