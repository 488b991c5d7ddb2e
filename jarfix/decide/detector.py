"""What the ``detector`` profile (jarfix.profiles) adds to fix mode for pose-estimator output.

- Confidence: a keypoint the detector scores below ``confidence_floor`` is weak evidence, left out
  for the refiner from the first pass on (as an unobserved sample) and judged an outlier on its
  joint-angle prediction alone (:func:`weak_evidence`, :func:`weak_outliers`).
- Predictions (off in the profile: measured in docs/pipeline.md): each keypoint can first be
  pulled towards its joint-angle prediction (:func:`with_predictions`, ``prediction_weight``).
- Final smoothing: every keypoint, not only the ones judged wrong, goes through a Whittaker
  smoother (penalised least squares on the third differences, weights = confidences, 0 for the
  outliers found) whose strength follows each keypoint's own noise level in the track, estimated
  from its second differences (:func:`final_smoothing`). A heavily jittered hip is smoothed more
  than a steady nose; a low-confidence sample counts less. A sample without weight is interpolated
  between weighted ones, never extrapolated past them (:func:`within_weighted`). Measurements:
  docs/pipeline.md, docs/detector.md.
"""

from __future__ import annotations

import warnings

import numpy as np

from jarfix.numerics.scipy_kernels import banded_cholesky_solve
from jarfix.numerics.trajectory import vector_length, zero_nans

ORDER = 3  # penalised differences: 3 (jerk) kept fast motion better than 2 and 4 (docs/pipeline.md)
MIN_NOISE = 1e-3  # fraction of the person's size: the noise estimate's floor (keeps the solve regular)


def grid_confidence(confidence: np.ndarray | None, g: int, rows: np.ndarray) -> np.ndarray | None:
    """(G, K) confidences on a track's frame grid (0 in frames without a pose), or None."""
    if confidence is None:
        return None
    out = np.zeros((g, confidence.shape[1]))
    out[rows] = confidence
    return out


def weak_evidence(confidence: np.ndarray | None, mask: np.ndarray, floor: float) -> np.ndarray:
    """(G, K): annotated keypoints whose detector confidence is below ``floor``."""
    if confidence is None or floor <= 0:
        return np.zeros(mask.shape, bool)
    return mask & (np.nan_to_num(confidence) < floor)


def weak_outliers(weak: np.ndarray, fixed: np.ndarray, pred: np.ndarray, threshold: float) -> np.ndarray:
    """(G, K): weak keypoints further than ``threshold`` (pixels) from their joint-angle prediction."""
    return weak & (zero_nans(vector_length(fixed - pred)) > threshold)


def sample_weights(confidence: np.ndarray | None, mask: np.ndarray, exclude: np.ndarray) -> np.ndarray:
    """(G, K) weights of the final smoother: the confidence (1 without one), 0 where not annotated
    or in ``exclude`` (outliers, weak evidence)."""
    w = np.ones(mask.shape) if confidence is None else np.clip(np.nan_to_num(confidence), 0.0, 1.0)
    return np.where(mask & ~exclude, w, 0.0)


def with_predictions(
    xy: np.ndarray, weight: np.ndarray, pred: np.ndarray, pred_weight: float
) -> tuple[np.ndarray, np.ndarray]:
    """Each weighted keypoint pulled towards its joint-angle prediction (its parent plus the refined
    angle times the limb's length): the weighted mean of the two, with the weights added. The
    prediction carries the refiner's and the skeleton's evidence into the smoothing."""
    if pred_weight <= 0:
        return xy, weight
    ok = (weight > 0) & np.isfinite(pred[..., 0])
    mean = (weight[..., None] * xy + pred_weight * np.nan_to_num(pred)) / (weight + pred_weight)[..., None]
    return np.where(ok[..., None], mean, xy), np.where(ok, weight + pred_weight, weight)


def noise_level(xy: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """(K,) robust jitter of each keypoint (pixels, per coordinate): the scaled median absolute
    deviation of its second differences over frames with three weighted samples, / sqrt(6)."""
    d2 = xy[2:] - 2 * xy[1:-1] + xy[:-2]  # (G-2, K, 2)
    ok = (weight[2:] > 0) & (weight[1:-1] > 0) & (weight[:-2] > 0)
    d2 = np.where(ok[..., None], d2, np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # keypoints without three weighted samples in a row
        mad = np.nanmedian(np.abs(d2 - np.nanmedian(d2, axis=0)), axis=0)  # (K, 2)
        return np.sqrt(np.nanmean(mad**2, axis=-1)) * 1.4826 / np.sqrt(6)


def difference_penalty(length: int, order: int = ORDER) -> np.ndarray:
    """D'D of the ``order``-th difference operator on ``length`` samples, in the upper banded form
    of scipy.linalg.solveh_banded: (order + 1, length)."""
    coef = np.diff(np.eye(order + 1), order, axis=0)[0]  # e.g. [-1, 3, -3, 1]
    band = np.zeros((order + 1, length))
    rows = length - order
    for u in range(order + 1):  # entry (i, i + u) sums coef[a] * coef[a + u] over the rows covering both
        for a in range(order + 1 - u):
            band[order - u, a + u : a + u + rows] += coef[a] * coef[a + u]
    return band


def whittaker(xy: np.ndarray, weight: np.ndarray, lam: np.ndarray, order: int = ORDER) -> np.ndarray:
    """(G, K, 2): argmin_y sum w (y - x)^2 + lam_k sum (D^order y)^2 per keypoint k (both coordinates
    alike). Keypoints with fewer than ``order + 1`` weighted samples are returned as they are."""
    g, k, _ = xy.shape
    out = xy.copy()
    if g <= order + 1:
        return out
    penalty = difference_penalty(g, order)
    solve = banded_cholesky_solve()  # the LAPACK call of scipy.linalg.solveh_banded, without importing scipy.linalg
    for j in range(k):
        w = weight[:, j]
        if np.count_nonzero(w) <= order or not np.isfinite(lam[j]):
            continue
        band = lam[j] * penalty
        band[order] += w
        _, out[:, j], info = solve(band, w[:, None] * np.nan_to_num(xy[:, j]), lower=0)
        if info != 0:
            raise np.linalg.LinAlgError(f"dpbsv failed: {info}")
    return out


def within_weighted(out: np.ndarray, xy: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """(G, K, 2): ``out`` from the first to the last weighted sample of each keypoint (the samples
    without weight between them interpolated by the smoother), ``xy`` before and after (a smoother's
    polynomial carried beyond its data goes anywhere: a weak ear 50 frames past its last weighted
    sample ended 2,000 px off a 1,088 px image). Linear interpolation between the weighted
    neighbours instead restored fewer outliers on motion capture (docs/detector.md)."""
    have = weight > 0
    rows = np.arange(len(xy))[:, None]
    first = np.where(have.any(axis=0), have.argmax(axis=0), len(xy))
    last = len(xy) - 1 - have[::-1].argmax(axis=0)
    inside = (rows >= first) & (rows <= last)
    return np.where(inside[..., None], out, xy)


def final_smoothing(xy: np.ndarray, mask: np.ndarray, weight: np.ndarray, size: float, strength: float) -> np.ndarray:
    """Every annotated keypoint smoothed by :func:`whittaker` with lam = (noise / (strength x size))^2:
    ``strength`` is the third difference per frame, as a fraction of the person's size, that the
    smoother lets through as motion at the keypoint's own noise level. The samples without weight
    (outliers, weak evidence) are interpolated between their weighted neighbours, never extrapolated
    (:func:`within_weighted`)."""
    noise = np.maximum(np.nan_to_num(noise_level(np.nan_to_num(xy), weight)), MIN_NOISE * size)
    out = within_weighted(whittaker(xy, weight, (noise / (strength * size)) ** 2), xy, weight)
    return np.where(mask[..., None], out, xy)
