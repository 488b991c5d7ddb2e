"""Motion statistics of the report: velocity and acceleration over labelled frames (see jarfix.report.builder)."""

from __future__ import annotations

import warnings

import numpy as np


def motion(xy: np.ndarray, mask: np.ndarray, frames: np.ndarray, size: np.ndarray) -> dict[str, np.ndarray]:
    """Speed ((T-1) x K, px/frame) and |acceleration| ((T-2) x K, px/frame^2), NaN where undefined, and
    both in % of person size (see the module doc)."""
    gap = np.diff(frames).astype(float)
    speed = np.linalg.norm(np.diff(xy, axis=0), axis=-1) / gap[:, None]
    speed[~(mask[1:] & mask[:-1])] = np.nan
    acc = np.linalg.norm(xy[2:] - 2 * xy[1:-1] + xy[:-2], axis=-1)
    run = (gap[1:] == 1) & (gap[:-1] == 1)
    acc[~(mask[2:] & mask[1:-1] & mask[:-2] & run[:, None])] = np.nan
    return {
        "velocity_px": speed,
        "velocity_pct": 100 * speed / ((size[1:] + size[:-1]) / 2)[:, None],
        "acceleration_px": acc,
        "acceleration_pct": 100 * acc / size[1:-1, None],
    }


def stats(values: np.ndarray) -> dict:
    """mean, 95th percentile and max of the finite values (None when there are none)."""
    v = values[np.isfinite(values)]
    if v.size == 0:
        return {"mean": None, "p95": None, "max": None, "n": 0}
    return {
        "mean": round(float(v.mean()), 4),
        "p95": round(float(np.percentile(v, 95)), 4),
        "max": round(float(v.max()), 4),
        "n": int(v.size),
    }


def column_stats(a: np.ndarray) -> dict[str, np.ndarray]:
    """Per keypoint (columns of a (n x K) array with NaNs): mean, p95, max."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns give NaN
        if a.shape[0] == 0:
            nan = np.full(a.shape[1], np.nan)
            return {"mean": nan, "p95": nan, "max": nan}
        return {"mean": np.nanmean(a, 0), "p95": np.nanpercentile(a, 95, axis=0), "max": np.nanmax(a, 0)}


def plain(v):
    return v.item() if isinstance(v, np.generic) else v
