"""Evidence against errors that persist over several labelled frames (docs/pipeline.md).

A wrong keypoint repeated over several labelled frames moves a 13-frame running median with it, and
the refiner follows it; at a track's ends a running median cannot tell at all. The evidence here
does not depend on the error being brief: medians over ``PERSIST_WINDOW`` *labelled* samples,
whatever the gap in frame numbers (a run of up to 8 stays a minority), with windows shifted inside
the track at its ends (not padded with the end sample, which may be the error), of quantities that
stay put while the person moves: each limb vector (a displaced joint changes all of its limbs at
once) and each keypoint's place relative to the pose's centre; and the jumps of that place
between labelled samples: a run of wrong samples starts and ends with jumps of opposite direction,
however long it is (:func:`paired_jumps`). Thresholds are fractions of the person's size, chosen
with scripts/bench.py on corruption seeds 1-2 (docs/pipeline.md).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from jarfix.angles.skeleton import KinematicTree
from jarfix.numerics.trajectory import (
    filled_grid,
    nanmedian,
    observed_rows,
    running_median,
    take_rows,
    vector_length,
    zero_nans,
)

PERSIST_WINDOW = 17  # labelled samples of the running medians of persistent_evidence: a run of up to 8 stays a minority
PERSIST_LIMB = 0.15  # a keypoint whose every limb vector is this far (fraction of size) from its running median ...
PERSIST_BODY = 0.08  # ... and its place in the pose (from the pose's centre) this far from its own is a candidate
JUMP = 0.10  # paired_jumps: a run's entry and exit jumps of the place in the pose, fraction of size ...
JUMP_MATCH = 0.7  # ... opposite (their sum below this fraction of the smaller) ...
JUMP_QUIET = 0.5  # ... with no jump inside over this fraction of the smaller ...
JUMP_RUN = 8  # ... over at most this many labelled samples
PERSIST_ACCEPT = 0.45  # such candidates need a run to be only this much less rough (others: settings.accept_ratio)
PERSIST_ACCEPT_AT_END = 0.65  # ... and in a keypoint's first or last 2 annotated frames, only this much
PLACE_SWAP_MARGIN = 0.10  # a swap back towards the typical places must bring each pair this much closer (size) ...
PLACE_SWAP_ACCEPT = 0.7  # ... and make the pair's trajectories this much less rough (jarfix.decide.fix)
# beyond a keypoint's first or last good sample, its replacement goes this share of the way to its typical place
TYPICAL_SHARE = 0.25


def sample_running_median(values: np.ndarray, observed: np.ndarray, window: int) -> np.ndarray:
    """(G, C) running median of each column over its ``observed`` samples only, ``window`` samples
    wide (odd; shifted inside the column's samples at its ends; the median of all of them when there
    are fewer); NaN where not observed. Columns with the same observed rows are done together."""
    out = np.full(values.shape, np.nan)
    if (observed == observed[:, :1]).all():  # one pattern for all columns (the usual case)
        groups = [(observed[:, 0], np.arange(observed.shape[1]))]
    else:  # the columns grouped by their pattern (each column is in one group, so their order does not matter)
        by_pattern: dict[bytes, list[int]] = {}
        for c, packed in enumerate(np.packbits(observed, axis=0).T):
            by_pattern.setdefault(packed.tobytes(), []).append(c)
        groups = [(observed[:, cols[0]], np.array(cols)) for cols in by_pattern.values()]
    for pattern, cols in groups:
        rows = np.flatnonzero(pattern)
        n = len(rows)
        if n == 0:
            continue
        x = values[np.ix_(rows, cols)]
        if n <= window:
            out[np.ix_(rows, cols)] = np.median(x, axis=0)
            continue
        out[np.ix_(rows, cols)] = running_median(x, window, mode="inside")
    return out


@dataclass
class Persistent:
    """Evidence against errors that persist (:func:`persistent_evidence`), on the frame grid."""

    off_limb: np.ndarray  # (G, K) pixels
    off_place: np.ndarray  # (G, K) pixels
    place: np.ndarray | None = None  # (G, K, 2) pixels from the pose's centre (0 where not annotated)
    typical_place: np.ndarray | None = None  # (G, K, 2) the place's running median (NaN where not annotated)

    def typical_positions(self, xy: np.ndarray) -> np.ndarray:
        """(G, K, 2): each keypoint at its typical place in the pose, from this pose's centre."""
        return xy - self.place + self.typical_place

    def centre(self, xy: np.ndarray, good: np.ndarray, fallback: np.ndarray) -> np.ndarray:
        """(G, 2): the pose's centre where its ``good`` keypoints (G, K) put it, each at its typical
        place from it (the median over them); ``fallback`` (G, 2) in frames with none. Unlike a mean
        of the torso, a wrong keypoint does not move it."""
        centre = nanmedian(np.where(good[..., None], xy - self.typical_place, np.nan), axis=1)  # NaN: none good
        return np.where(np.isfinite(centre), centre, fallback)


def persistent_evidence(
    xy: np.ndarray, mask: np.ndarray, tree: KinematicTree, window: int = PERSIST_WINDOW
) -> Persistent:
    """How far (pixels) each keypoint's limb vectors are from their running medians over ``window``
    labelled samples (the smallest over the keypoint's limbs: a displaced joint moves all of them, a
    displaced neighbour only one), and how far its place relative to the pose's centre (the median
    of the annotated keypoints) is from its own; 0 where not annotated or without limbs."""
    g, k = mask.shape
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        centre = nanmedian(np.where(mask[..., None], xy, np.nan), axis=1)  # (G, 2)
    place = zero_nans(xy - centre[:, None])
    typical_place = sample_running_median(place.reshape(g, 2 * k), np.repeat(mask, 2, axis=1), window).reshape(g, k, 2)
    off_place = np.where(mask, vector_length(place - typical_place), 0.0)
    limbs = tree.limbs[(tree.limbs < k).all(axis=1)]
    if len(limbs) == 0:
        return Persistent(np.zeros((g, k)), off_place, place, typical_place)
    ok = mask[:, limbs[:, 0]] & mask[:, limbs[:, 1]]  # (G, L)
    vec = zero_nans(xy[:, limbs[:, 1]] - xy[:, limbs[:, 0]])
    typical = sample_running_median(vec.reshape(g, -1), np.repeat(ok, 2, axis=1), window).reshape(vec.shape)
    off_limb = np.where(ok, vector_length(vec - typical), np.inf)
    touches = (limbs[:, :, None] == np.arange(k)).any(axis=1)  # (L, K): the limb's ends
    least = np.fmin.reduce(np.where(touches, off_limb[:, :, None], np.inf), axis=1)
    return Persistent(np.where(mask & np.isfinite(least), least, 0.0), off_place, place, typical_place)


def labelled_samples(values: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each column's labelled samples in order: (S, K, ...) values (NaN beyond a column's last),
    (S, K) their rows on the grid and (S, K) which are samples; S is the most any column has."""
    count = mask.sum(axis=0)
    order = observed_rows(mask)[: max(int(count.max(initial=0)), 1)]
    valid = np.arange(len(order))[:, None] < count
    seq = take_rows(values, order).astype(float)
    seq[~valid] = np.nan
    return seq, order, valid


def paired_jumps(
    place: np.ndarray,
    mask: np.ndarray,
    threshold: float,
    adaptive: float = 0.0,
    max_run: int = JUMP_RUN,
    match: float = JUMP_MATCH,
    quiet: float = JUMP_QUIET,
) -> np.ndarray:
    """(G, K): the labelled samples of runs of up to ``max_run`` samples that a keypoint's place in
    the pose (:class:`Persistent`'s ``place``) enters with a jump over ``threshold``
    (pixels; raised per keypoint to ``adaptive`` times its median jump: a fast wrist jumps further
    than a slow hip) and leaves with the opposite jump (their sum below ``match`` times the
    larger: the error may drift over its run), with no jump inside over ``quiet`` times the
    smaller: a wrong keypoint held over several labelled frames, however long its run, where a
    running median follows it."""
    seq, order, valid = labelled_samples(place, mask)
    jump = seq[1:] - seq[:-1]  # (S - 1, K, 2): jump[i] from sample i to i + 1
    size = vector_length(jump)
    if adaptive > 0 and np.isfinite(size).any():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            threshold = np.maximum(threshold, adaptive * zero_nans(nanmedian(size, axis=0)))
    big = zero_nans(size) > threshold
    n = len(jump)
    starts = np.zeros((len(seq) + 1, seq.shape[1]), int)  # +1 at a run's first sample, -1 after its last
    inner = np.full((max(n - 1, 0), seq.shape[1]), -np.inf)  # the largest jump inside runs of the length so far
    for length in range(1, min(max_run, n - 1) + 1):
        entry, exit_ = slice(0, n - length), slice(length, n)
        smaller, larger = np.fmin(size[entry], size[exit_]), np.fmax(size[entry], size[exit_])
        found = big[entry] & big[exit_] & (vector_length(jump[entry] + jump[exit_]) < match * larger)
        if length > 1:
            inner = np.fmax(inner[: n - length], size[length - 1 : n - 1])
            found &= inner < quiet * smaller
        else:
            inner = inner[: n - length]
        starts[1 : n - length + 1] += found  # the run of entry i: samples i + 1 ... i + length
        starts[1 + length : n + 1] -= found
    inside = (np.cumsum(starts, axis=0)[:-1] > 0) & valid
    out = np.zeros(mask.shape, bool)
    rows, cols = np.nonzero(inside)
    out[order[rows, cols], cols] = True
    return out & mask


def beyond_good_samples(gaps: np.ndarray, good: np.ndarray) -> np.ndarray:
    """(G, K): the ``gaps`` before a keypoint's first or after its last ``good`` sample (of keypoints with one)."""
    seen = np.cumsum(good, axis=0)
    return gaps & ((seen == 0) | (seen == seen[-1:])) & good.any(axis=0)


def held_to_base(
    xy: np.ndarray, mask: np.ndarray, gaps: np.ndarray, replacement: np.ndarray, base: np.ndarray
) -> np.ndarray:
    """``replacement`` (G, K, 2), except for the ``gaps`` before a keypoint's first or after its last
    other annotated sample (a track's ends, where its own trajectory can only be held constant):
    there the keypoint keeps its offset from the base point (G, 2) at that nearest sample, so it
    moves on with the person. Frames where the base point is unknown (NaN) are left out."""
    keep = mask & ~gaps
    known = np.isfinite(base).all(axis=-1)[:, None]  # (G, 1): NaN in unlabelled frames of a sparse track
    beyond = beyond_good_samples(gaps, keep) & known
    if not beyond.any():
        return replacement
    offset = filled_grid(zero_nans(xy - base[:, None]), keep & known)
    return np.where(beyond[..., None], base[:, None] + offset, replacement)


def towards_typical_place(
    mask: np.ndarray, gaps: np.ndarray, replacement: np.ndarray, typical: np.ndarray, share: float = TYPICAL_SHARE
) -> np.ndarray:
    """``replacement`` (G, K, 2), except for the ``gaps`` before a keypoint's first or after its last
    other annotated sample: there moved ``share`` of the way to ``typical`` (G, K, 2), the keypoint
    at its typical place in the pose (:meth:`Persistent.typical_positions`; NaN: left as it is).
    What is held from the nearest good sample is the most recent evidence but goes stale over a run
    of up to 8 labelled samples; the typical place (a median over 17 of them) does not, but is an
    average pose (docs/pipeline.md)."""
    beyond = beyond_good_samples(gaps, mask & ~gaps) & np.isfinite(typical).all(axis=-1)
    if not beyond.any():
        return replacement
    return np.where(beyond[..., None], (1 - share) * replacement + share * np.nan_to_num(typical), replacement)
