"""Replacing wrong keypoints through the skeleton where their own trajectory is weak evidence
(docs/pipeline.md).

Beyond a keypoint's first or last good sample its own trajectory can only be held constant, and
across a long gap (a sparsely labelled track: three wrong labelled frames are 16 frames of video)
it is a straight line through the motion. The limb to its parent changes less: a wrist whose elbow
is seen goes on with the elbow. So there the keypoint is rebuilt as its parent (as annotated, or as
replaced already: limbs are taken from the root outwards) plus the limb vector, interpolated
linearly between the limb's nearest good samples (held beyond the first or last). The root's own
limbs (a shoulder or hip from the torso centre, a shoulder from Penn Action's head) are left to the
trajectory: measured with the true corrupted mask, rebuilding them from the smoothed base point
lost on every set.
"""

from __future__ import annotations

import numpy as np

from jarfix.angles.skeleton import KinematicTree
from jarfix.numerics.trajectory import interpolate_columns, nearest_valid


def gap_spans(good: np.ndarray) -> np.ndarray:
    """(G, K) for every sample, the number of frames between the nearest good samples of its keypoint
    before and after it: 0 on good samples, inf beyond the first or last good sample."""
    g = len(good)
    prev, nxt = nearest_valid(good)
    span = np.where((prev >= 0) & (nxt < g), (nxt - prev).astype(float), np.inf)
    return np.where(good, 0.0, span)


def skeleton_bridged(
    xy: np.ndarray, mask: np.ndarray, gaps: np.ndarray, replacement: np.ndarray, tree: KinematicTree, where: np.ndarray
) -> np.ndarray:
    """``replacement`` (G, K, 2) of the ``gaps`` (G, K), except where ``where`` (G, K) selects a gap
    of a keypoint whose parent is not the root: there the keypoint is its parent (annotated or
    replaced) plus the limb vector interpolated over frames between the limb's good samples (both
    ends annotated and not in ``gaps``; held beyond the first/last). A gap whose parent is not
    annotated, or whose limb has no good sample, keeps ``replacement``."""
    out = np.where(gaps[..., None], replacement, xy)
    good = mask & ~gaps
    t = np.arange(len(xy), dtype=float)
    for p, c in tree.limbs:
        if p == tree.root or c >= tree.num_keypoints:
            continue
        todo = gaps[:, c] & where[:, c] & mask[:, p]
        samples = good[:, c] & good[:, p]
        if not todo.any() or not samples.any():
            continue
        vec = np.where(samples[:, None], xy[:, c] - xy[:, p], 0.0)
        limb = interpolate_columns(t, vec, np.repeat(samples[:, None], 2, axis=1))
        out[todo, c] = out[todo, p] + limb[todo]
    return np.where(gaps[..., None], out, replacement)
