"""Jitter: the keypoints judged right move towards a light Savitzky-Golay smoothing of the corrected
track, each by at most a cap."""
from __future__ import annotations

import numpy as np

from jarfix.numerics.savgol import savgol_filter
from jarfix.numerics.trajectory import filled_grid, vector_length

JITTER_WINDOW_S = 0.37  # Savitzky-Golay window of the jitter step, seconds (order 2): 11 frames at 30 fps


def smooth_jitter(xy: np.ndarray, mask: np.ndarray, fps: float, cap: float) -> np.ndarray:
    """Light Savitzky-Golay smoothing on the grid (gaps interpolated), each move capped at ``cap`` px."""
    g = len(xy)
    window = int(round(JITTER_WINDOW_S * fps)) | 1
    window = min(window, g if g % 2 else g - 1)
    if window < 5:
        return xy.copy()
    smooth = savgol_filter(filled_grid(xy, mask), window, 2)
    step = smooth - xy
    dist = vector_length(step)[..., None]
    scale = np.minimum(1.0, cap / np.maximum(dist, 1e-12))
    return np.where(mask[..., None], xy + step * scale, xy)
