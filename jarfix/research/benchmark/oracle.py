"""The ceiling of JAR's replacement: the corrupted keypoints known, put where fix mode would put an
outlier (jarfix.decide.outliers: trajectory_replacement, through_skeleton), with no detection and no acceptance
test. Beside the
protocol's oracle (jarfix.filters.oracle: linear interpolation of each keypoint's own
trajectory), it shows how much of what JAR misses is the replacement, not the detection."""

from __future__ import annotations

import numpy as np

from jarfix.angles.skeleton import build_tree
from jarfix.decide.outliers import through_skeleton, trajectory_replacement
from jarfix.decide.persistent import persistent_evidence
from jarfix.filters import oracle
from jarfix.numerics.trajectory import frame_grid
from jarfix.refine.analysis import analyse_many, local_predictions


def replacement_oracle(tracks, corrupted: list[np.ndarray], settings) -> list[np.ndarray]:
    """(T, K, 2) per track: its ``corrupted`` (T, K) keypoints replaced as fix mode replaces an
    outlier, the refiner's pass left out of them as it is for pass-2 suspects; tracks shorter than
    ``settings.min_poses`` (which fix mode leaves alone) get the protocol's oracle."""
    outs: list[np.ndarray | None] = [None] * len(tracks)
    items, which = [], []
    for i, (t, bad) in enumerate(zip(tracks, corrupted)):
        if len(t) < settings.min_poses:
            outs[i] = oracle(t.xy, t.mask, t.frames, bad)
            continue
        xy, mask, rows = frame_grid(t.xy, t.mask, t.frames)
        gaps = np.zeros(mask.shape, bool)
        gaps[rows] = bad & t.mask
        items.append((xy, mask, build_tree(t.layout, root=settings.root, annotated=t.mask), gaps))
        which.append((i, rows))
    for (xy, mask, tree, gaps), a, (i, rows) in zip(items, analyse_many(items, settings), which):
        pred, _ = local_predictions(xy, mask, a)
        evidence = persistent_evidence(xy, mask, tree)
        base = evidence.centre(xy, mask & ~gaps, a.base) if tree.virtual else None
        placed = through_skeleton(
            xy,
            mask,
            gaps,
            trajectory_replacement(xy, mask, gaps, pred, base, evidence.typical_positions(xy)),
            tree,
            settings,
        )
        t = tracks[i]
        outs[i] = np.where((t.mask & corrupted[i])[..., None], placed[rows], t.xy)
    return outs
