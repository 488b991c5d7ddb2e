"""The bounds every correction keeps, whatever the method, mode and profile (applied by
jarfix.pipeline to each method's proposals, before the moves are counted):

- the image: a coordinate inside its frame's image (``0 <= x <= width``, ``0 <= y <= height``, where
  the file gives the image's size) stays inside it; one outside it in the input (a joint annotated
  beyond the frame's edge) is bounded by the pose alone;
- the pose: a keypoint is not moved further than ``POSE_MARGIN`` times the person's size outside
  the box of the trusted keypoints of its pose and of the ``NEIGHBOURS`` poses either side of it in
  the track (annotated, and at or above the confidence floor where the file has detector
  confidences; all annotated keypoints of a pose where none is trusted). The neighbours keep a
  pose whose keypoints all collapsed onto one point (every joint of a Penn Action frame at 0, 0)
  correctable;
- weak evidence: a keypoint below the confidence floor before its keypoint's first or after its last
  trusted sample in the track keeps its input position (nothing there to interpolate between).

A keypoint already outside the pose's bound in the input is never moved further out (the bound is
widened to its own input position). Measurements behind ``POSE_MARGIN``: docs/detector.md.
"""

from __future__ import annotations

import numpy as np

# fraction of the person's size: the triangulated reference of real detector output (pose2sim_multi)
# lies at most 0.51 of it outside the box of the detections' trusted keypoints (99.9th percentile 0.24)
POSE_MARGIN = 1.0
NEIGHBOURS = 2  # poses either side whose trusted keypoints also make a pose's box


def trusted(mask: np.ndarray, confidence: np.ndarray | None, floor: float) -> np.ndarray:
    """(T, K): annotated keypoints at or above the confidence ``floor`` (all annotated ones without
    confidences or a floor)."""
    if confidence is None or floor <= 0:
        return mask.copy()
    return mask & (np.nan_to_num(confidence) >= floor)


def pose_boxes(
    xy: np.ndarray, mask: np.ndarray, good: np.ndarray, margin: float, neighbours: int = NEIGHBOURS
) -> tuple[np.ndarray, np.ndarray]:
    """(T, 2) low and high corners of the box around the ``good`` keypoints (the annotated ones of a
    pose without any) of each pose and the ``neighbours`` rows either side, grown by ``margin``
    pixels; NaN where none of them has anything annotated."""
    use = np.where(good.any(axis=1, keepdims=True), good, mask)
    pts = np.where(use[..., None], xy, np.nan)
    lo, hi = np.fmin.reduce(pts, axis=1), np.fmax.reduce(pts, axis=1)
    lo_all, hi_all = lo.copy(), hi.copy()
    for step in range(1, neighbours + 1):
        lo_all[step:] = np.fmin(lo_all[step:], lo[:-step])
        lo_all[:-step] = np.fmin(lo_all[:-step], lo[step:])
        hi_all[step:] = np.fmax(hi_all[step:], hi[:-step])
        hi_all[:-step] = np.fmax(hi_all[:-step], hi[step:])
    return lo_all - margin, hi_all + margin


def image_bounds(start: np.ndarray, image_size: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """(T, K, 2) low and high image bounds of each coordinate: 0 and the image's width or height for
    a coordinate inside the image in ``start``, -inf and inf for one outside it or of unknown size."""
    if image_size is None:
        return np.full(start.shape, -np.inf), np.full(start.shape, np.inf)
    size = image_size[:, None, :]
    inside = (start >= 0) & (start <= size)
    return np.where(inside, 0.0, -np.inf), np.where(inside, size, np.inf)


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


def bounded(
    xy: np.ndarray,
    start: np.ndarray,
    mask: np.ndarray,
    size: float,
    confidence: np.ndarray | None = None,
    floor: float = 0.0,
    image_size: np.ndarray | None = None,
    margin: float = POSE_MARGIN,
) -> np.ndarray:
    """(T, K, 2): the proposed ``xy`` kept within the bounds of the module docstring, for a track whose
    input keypoints are ``start`` (annotated where ``mask``) and whose person's size is ``size``."""
    good = trusted(mask, confidence, floor)
    weak = mask & ~good if confidence is not None and floor > 0 else None
    if weak is not None and weak.any():
        xy = np.where((weak & beyond_trusted(good))[..., None], start, xy)
    lo, hi = pose_boxes(start, mask, good, margin * size)
    out = _clipped(xy, lo[:, None], hi[:, None], start)
    low, high = image_bounds(start, image_size)
    return np.clip(out, low, high)
