"""The bounds every correction keeps, whatever the method, mode and profile (applied by
jarfix.pipeline to each method's proposals, before the moves are counted):

- the image: a keypoint is not moved outside its frame's image (``0 <= x <= width``,
  ``0 <= y <= height``) where the file gives the image's size;
- the pose: a keypoint is not moved further than ``POSE_MARGIN`` times the person's size outside
  the box of its pose's trusted keypoints (annotated, and at or above the confidence floor where the
  file has detector confidences; all annotated keypoints of the pose where none is trusted);
- weak evidence: a keypoint below the confidence floor before its keypoint's first or after its last
  trusted sample in the track keeps its input position (nothing there to interpolate between).

A keypoint already outside a bound in the input is never moved further out (each bound is widened to
its own input position). Measurements behind ``POSE_MARGIN``: docs/detector.md.
"""
from __future__ import annotations

import numpy as np

# fraction of the person's size: the triangulated reference of real detector output (pose2sim_multi)
# lies at most 0.51 of it outside the box of the detections' trusted keypoints (99.9th percentile 0.24)
POSE_MARGIN = 1.0


def trusted(mask: np.ndarray, confidence: np.ndarray | None, floor: float) -> np.ndarray:
    """(T, K): annotated keypoints at or above the confidence ``floor`` (all annotated ones without
    confidences or a floor)."""
    if confidence is None or floor <= 0:
        return mask.copy()
    return mask & (np.nan_to_num(confidence) >= floor)


def pose_boxes(xy: np.ndarray, mask: np.ndarray, good: np.ndarray, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """(T, 2) low and high corners of each pose's box around its ``good`` keypoints (its annotated ones
    in a pose without any), grown by ``margin`` pixels; NaN for a pose with nothing annotated."""
    use = np.where(good.any(axis=1, keepdims=True), good, mask)
    pts = np.where(use[..., None], xy, np.nan)
    lo = np.fmin.reduce(pts, axis=1) - margin
    hi = np.fmax.reduce(pts, axis=1) + margin
    return lo, hi


def _clipped(xy: np.ndarray, lo: np.ndarray, hi: np.ndarray, start: np.ndarray) -> np.ndarray:
    """``xy`` clipped to [lo, hi] widened to ``start`` (a NaN bound: none)."""
    lo = np.where(np.isnan(lo), -np.inf, np.minimum(lo, start))
    hi = np.where(np.isnan(hi), np.inf, np.maximum(hi, start))
    return np.clip(xy, lo, hi)


def beyond_trusted(good: np.ndarray) -> np.ndarray:
    """(T, K): rows before the first or after the last ``good`` row of each keypoint (all rows of a
    keypoint with none)."""
    rows = np.arange(len(good))[:, None]
    first = np.where(good.any(axis=0), good.argmax(axis=0), len(good))
    last = np.where(good.any(axis=0), len(good) - 1 - good[::-1].argmax(axis=0), -1)
    return (rows < first) | (rows > last)


def bounded(xy: np.ndarray, start: np.ndarray, mask: np.ndarray, size: float, confidence: np.ndarray | None = None,
            floor: float = 0.0, image_size: np.ndarray | None = None, margin: float = POSE_MARGIN) -> np.ndarray:
    """(T, K, 2): the proposed ``xy`` kept within the bounds of the module docstring, for a track whose
    input keypoints are ``start`` (annotated where ``mask``) and whose person's size is ``size``."""
    good = trusted(mask, confidence, floor)
    weak = mask & ~good if confidence is not None and floor > 0 else None
    if weak is not None and weak.any():
        xy = np.where((weak & beyond_trusted(good))[..., None], start, xy)
    lo, hi = pose_boxes(start, mask, good, margin * size)
    out = _clipped(xy, lo[:, None], hi[:, None], start)
    if image_size is not None:
        out = _clipped(out, np.where(np.isnan(image_size), np.nan, 0.0)[:, None], image_size[:, None], start)
    return out
