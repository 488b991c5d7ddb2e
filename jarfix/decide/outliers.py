"""Wrong keypoints: candidates by the joint-angle prediction, the keypoint's own running median (with
the keypoints found by evidence that does not depend on an error being brief left out of it) and
the evidence against errors that persist (jarfix.decide.persistent), replaced by their trajectory
bridged across them where that makes the trajectory less rough (through the skeleton where the
trajectory is weak: jarfix.decide.skeletal)."""

from __future__ import annotations

import functools
import warnings

import numpy as np

from jarfix.angles.skeleton import KinematicTree
from jarfix.decide.persistent import (
    JUMP,
    PERSIST_ACCEPT,
    PERSIST_ACCEPT_AT_END,
    PERSIST_BODY,
    PERSIST_LIMB,
    Persistent,
    held_to_base,
    paired_jumps,
    towards_typical_place,
)
from jarfix.decide.skeletal import gap_spans, skeleton_bridged
from jarfix.numerics.trajectory import (
    filled_grid,
    nanmedian,
    roughness,
    run_spans,
    span_totals,
    trajectory_median,
    vector_length,
    zero_nans,
)
from jarfix.refine.analysis import Analysis, local_predictions

END_FRAMES = 2  # a keypoint's first and last annotated frames: the joint-angle model alone judges them ...
END_THRESHOLD = 0.12  # ... at this fraction of the person's size
COINCIDENT = 0.02  # a keypoint this close (fraction of size) to another, usually apart, is a candidate outlier


def near_ends(mask: np.ndarray, n: int) -> np.ndarray:
    """(G, K): the first and last ``n`` annotated samples of each keypoint."""
    count = np.cumsum(mask, axis=0)
    return mask & ((count <= n) | (count > count[-1] - n))


def bridged(xy: np.ndarray, mask: np.ndarray, gaps: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """(G, K, 2): each trajectory interpolated linearly over its ``gaps`` from its other annotated
    samples (constant beyond the first/last); ``fallback`` for keypoints with no other sample."""
    keep = mask & ~gaps
    return np.where(keep.any(axis=0)[:, None], filled_grid(xy, keep), fallback)


def coincident(xy: np.ndarray, mask: np.ndarray, close: float, apart: float) -> np.ndarray:
    """(G, K): keypoints within ``close`` (pixels) of another keypoint of the same pose that is
    usually (the track's median) more than ``apart`` away: one joint clicked twice."""
    g, k = mask.shape
    first, second = _keypoint_pairs(k)  # each pair once: the distances are symmetric
    dist = vector_length(np.take(xy, first, axis=1) - np.take(xy, second, axis=1))  # (G, pairs)
    dist = np.where(mask[:, first] & mask[:, second], dist, np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        typical = nanmedian(dist, axis=0)  # (pairs,)
    hit = (dist < close) & (typical > apart)
    on_another = np.zeros((g, k, k), bool)
    on_another[:, first, second] = on_another[:, second, first] = hit
    return on_another.any(axis=2)


@functools.lru_cache(maxsize=16)
def _keypoint_pairs(k: int) -> tuple[np.ndarray, np.ndarray]:
    """The first and second keypoints of every pair of ``k`` keypoints (np.triu_indices, once per ``k``)."""
    return np.triu_indices(k, 1)


def deviation(xy: np.ndarray, mask: np.ndarray, median: np.ndarray) -> np.ndarray:
    """(G, K) distance of each keypoint from its running median (jarfix.numerics.trajectory.trajectory_median):
    large for
    a keypoint that jumps away and back, small for smooth fast motion; 0 where not annotated."""
    return np.where(mask, vector_length(xy - median), 0.0)


def _beyond(dist: np.ndarray, mask: np.ndarray, threshold: float, adaptive: float) -> np.ndarray:
    """dist > threshold, the threshold raised per keypoint to ``adaptive`` times the keypoint's median
    distance over the track: a fast wrist misses its prediction by more than a slow hip does."""
    return _beyond_each(dist, mask, adaptive, threshold)[0]


def _beyond_each(dist: np.ndarray, mask: np.ndarray, adaptive: float, *thresholds: float) -> tuple[np.ndarray, ...]:
    """:func:`_beyond` for each of ``thresholds``, the keypoints' median distance computed once."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        typical = nanmedian(np.where(mask, dist, np.nan), axis=0)
    raised, dist = adaptive * zero_nans(typical), zero_nans(dist)
    return tuple(dist > np.maximum(t, raised) for t in thresholds)


def _run_roughness(
    candidate: np.ndarray, current: np.ndarray, mask: np.ndarray, changed: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(G, K) twice: for each changed keypoint, the roughness of its run of changes (widened by two
    labelled samples) with the ``candidate`` and with the ``current`` coordinates; 0 elsewhere. A
    wrong keypoint's replacement removes jumps; a good one's in fast motion does not."""
    if not changed.any():
        return np.zeros(changed.shape), np.zeros(changed.shape)
    spans = run_spans(changed, observed=mask)
    return (
        span_totals(roughness(candidate, mask), spans, changed),
        span_totals(roughness(current, mask), spans, changed),
    )


def persistent_candidates(evidence: Persistent, mask: np.ndarray, size: float, settings) -> np.ndarray:
    """(G, K): keypoints whose limbs and place in the pose both moved away from their running medians
    over labelled samples (jarfix.decide.persistent), by ``PERSIST_LIMB`` and ``PERSIST_BODY``. The
    other evidence against runs, the paired jumps, is :func:`jump_candidates`."""
    return _beyond(evidence.off_limb, mask, PERSIST_LIMB * size, settings.adaptive) & _beyond(
        evidence.off_place, mask, PERSIST_BODY * size, settings.adaptive
    )


def jump_candidates(evidence: Persistent, mask: np.ndarray, size: float, settings) -> np.ndarray:
    """(G, K): keypoints whose place in the pose enters and leaves a run with opposite jumps over
    ``JUMP`` (jarfix.decide.persistent.paired_jumps)."""
    if evidence.place is None or JUMP <= 0:
        return np.zeros(mask.shape, bool)
    return paired_jumps(evidence.place, mask, JUMP * size, settings.adaptive)


def candidates(
    fixed: np.ndarray, mask: np.ndarray, a: Analysis, median: np.ndarray, size: float, settings, evidence: Persistent
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(G, K) candidate outliers (see the module docstring), the (G, K, 2) predictions, and which of
    the candidates are judged as found by evidence that does not depend on an error being brief (the
    evidence against persistent errors, :func:`persistent_candidates`, and a keypoint on another,
    :func:`coincident`; the paired jumps only where the keypoint is also far from its prediction).
    ``median``: the keypoints' trajectory_median."""
    pred, dist = local_predictions(fixed, mask, a)
    on_another = coincident(fixed, mask, COINCIDENT * size, settings.outlier_threshold * size)
    # like the persistent evidence, one joint clicked twice does not depend on the run being brief
    skeleton = mask & (persistent_candidates(evidence, mask, size, settings) | on_another)
    persistent = skeleton | (mask & jump_candidates(evidence, mask, size, settings))
    if persistent.any():  # a run of them moves the running median: judge the rest without them
        median = trajectory_median(fixed, mask & ~persistent, settings.temporal_window, median, persistent.any(axis=0))
    off_median = deviation(fixed, mask, median)
    jumpy, very_jumpy = _beyond_each(
        off_median,
        mask,
        settings.adaptive,
        settings.temporal_threshold * size,
        settings.temporal_threshold_alone * size,
    )
    far, very_far, far_at_end = _beyond_each(
        dist,
        mask,
        settings.adaptive,
        settings.outlier_threshold * size,
        settings.outlier_threshold_alone * size,
        END_THRESHOLD * size,
    )
    far_at_end &= near_ends(mask, END_FRAMES)
    found = mask & ((far & jumpy) | very_far | very_jumpy | far_at_end | persistent)
    # paired jumps where the joint-angle model puts the keypoint where it is are judged as strictly as
    # the others: with the lenient test they moved good keypoints (docs/pipeline.md)
    return found, pred, persistent & (skeleton | far)


def trajectory_replacement(
    fixed: np.ndarray,
    mask: np.ndarray,
    outliers: np.ndarray,
    pred: np.ndarray,
    base: np.ndarray | None = None,
    typical: np.ndarray | None = None,
) -> np.ndarray:
    """(G, K, 2): the ``outliers`` on their own trajectory bridged across them (the prediction where a
    keypoint has nothing else); beyond its first or last good sample held at its offset from ``base``
    (jarfix.decide.persistent.held_to_base), and moved part of the way from there to its ``typical``
    place in the pose (jarfix.decide.persistent.towards_typical_place)."""
    replacement = bridged(fixed, mask, outliers, pred)
    if base is not None:
        replacement = held_to_base(fixed, mask, outliers, replacement, base)
    return replacement if typical is None else towards_typical_place(mask, outliers, replacement, typical)


def through_skeleton(
    fixed: np.ndarray, mask: np.ndarray, outliers: np.ndarray, replacement: np.ndarray, tree: KinematicTree, settings
) -> np.ndarray:
    """``replacement`` of the ``outliers``, except those with no good sample of their own within
    ``settings.skeleton_gap`` frames (or none beyond them, at a track's ends): their parent plus their
    limb there (jarfix.decide.skeletal)."""
    if not settings.skeleton_gap or not outliers.any():
        return replacement
    far = gap_spans(mask & ~outliers) > settings.skeleton_gap
    return skeleton_bridged(fixed, mask, outliers, replacement, tree, far)


def replace(
    fixed: np.ndarray,
    mask: np.ndarray,
    outliers: np.ndarray,
    pred: np.ndarray,
    size: float,
    settings,
    persistent: np.ndarray,
    base: np.ndarray | None = None,
    tree: KinematicTree | None = None,
    typical: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Replace the outliers by their :func:`trajectory_replacement` where that moves them and makes the
    trajectory less rough (by ``settings.accept_ratio``, or ``PERSIST_ACCEPT`` for the ``persistent``
    ones: the skeleton's evidence against them does not depend on the run being brief; in a
    keypoint's first or last ``END_FRAMES`` annotated frames, ``PERSIST_ACCEPT_AT_END``: a run at a
    track's end has only the jump into it to remove, and its replacement is held, not bridged); with the
    kinematic ``tree``, the outliers so decided are then placed :func:`through_skeleton` where their
    trajectory is weak. The test is on the trajectory: a held or straight line is never rougher than
    a limb that moves with its parent, so judged on the skeleton's placement the outliers where it
    helps most were rejected (docs/pipeline.md). ``typical``: each keypoint at its typical place in
    the pose, for :func:`trajectory_replacement` beyond a keypoint's good samples."""
    replacement = trajectory_replacement(fixed, mask, outliers, pred, base, typical)
    outliers = outliers & (vector_length(replacement - fixed) > settings.outlier_threshold * size)
    candidate = np.where(outliers[..., None], replacement, fixed)
    rough_after, rough_before = _run_roughness(candidate, fixed, mask, outliers)
    lenient = np.where(near_ends(mask, END_FRAMES), max(PERSIST_ACCEPT, PERSIST_ACCEPT_AT_END), PERSIST_ACCEPT)
    ratio = np.maximum(settings.accept_ratio, np.where(persistent, lenient, 0.0))  # the most lenient test that applies
    outliers = outliers & (rough_after < ratio * rough_before)
    if tree is not None:
        replacement = through_skeleton(fixed, mask, outliers, replacement, tree, settings)
    return np.where(outliers[..., None], replacement, fixed), outliers
