"""Left/right swaps: groups an annotator may swap together, swapped back where the swapped assignment
is closer to a reference by a margin, kept only where they do not make the trajectories rougher."""

from __future__ import annotations

import functools
import warnings

import numpy as np

from jarfix.decide.persistent import JUMP_RUN  # a longer stretch of the rarer assignment is left alone
from jarfix.numerics.trajectory import (
    column_runs,
    nanmedian,
    numbered_runs,
    roughness,
    run_spans,
    span_totals,
    vector_length,
    zero_nans,
)
from jarfix.tracks import Layout

SWAP_CHAINS = (("shoulder", "elbow", "wrist"), ("hip", "knee", "ankle"), ("elbow", "wrist"), ("knee", "ankle"))
JUMP_RATIO = 0.35  # a pair crosses between two labelled samples when crossing over moves them this much less
JUMP_APART = 0.1  # ... and the two are this far apart (fraction of size) on both samples
BRACKET_SIDE = 2  # swapped samples either side of a run, left by a lagging reconstruction (1 found fewer, 3 the same)


# once per layout (the three below): the decisions ask for them many times per track
@functools.lru_cache(maxsize=64)
def swap_groups(layout: Layout) -> tuple[np.ndarray, ...]:
    """Groups of (left, right) keypoint pairs that an annotator may swap together, (n, 2) each (read-only)."""
    mirror = layout.mirror()
    pairs = {}
    for i, name in enumerate(layout.names):
        if name.startswith("left_") and mirror[i] != i:
            pairs[name[5:]] = (i, int(mirror[i]))
    groups = [np.array([p]) for p in pairs.values()]
    for chain in SWAP_CHAINS:
        if all(part in pairs for part in chain):
            groups.append(np.array([pairs[part] for part in chain]))
    for g in groups:
        g.setflags(write=False)
    return tuple(groups)


@functools.lru_cache(maxsize=64)
def mirror_pairs(layout: Layout) -> tuple[tuple[int, int], ...]:
    """The (left, right) keypoint pairs of a layout."""
    return tuple((int(g[0, 0]), int(g[0, 1])) for g in swap_groups(layout) if len(g) == 1)


@functools.lru_cache(maxsize=64)
def pair_columns(layout: Layout) -> tuple[np.ndarray, np.ndarray]:
    """The left and the right keypoints of :func:`mirror_pairs`, as two (read-only) index arrays."""
    pairs = np.array(mirror_pairs(layout), int).reshape(-1, 2)
    left, right = pairs[:, 0].copy(), pairs[:, 1].copy()
    left.setflags(write=False)
    right.setflags(write=False)
    return left, right


def fix_swaps(
    xy: np.ndarray,
    mask: np.ndarray,
    reference: np.ndarray,
    groups,
    margin: float,
    rounds: int = 3,
    exclude: np.ndarray | None = None,
) -> np.ndarray:
    """Swap back, frame by frame, the left/right groups whose swap brings the keypoints closest to
    ``reference``: in each round the group with the largest total gain, if it gains more than
    ``margin`` (pixels) per pair; keypoints in ``exclude`` are not touched. Modifies ``xy``; returns
    the (G, K) mask of swapped keypoints."""
    swapped = np.zeros(mask.shape, bool) if exclude is None else exclude.copy()
    if not groups:
        return swapped
    ref_ok = np.isfinite(reference[..., 0])
    left, right, member = _padded_groups(groups)  # (groups, longest) each
    mirror = np.arange(mask.shape[1])
    mirror[left[member]], mirror[right[member]] = right[member], left[member]
    need = margin * member.sum(axis=1)
    frames = np.arange(len(mask))
    for _ in range(rounds):
        now = vector_length(xy - reference)  # (G, K): each keypoint from its reference
        alt = vector_length(xy[:, mirror] - reference)  # ... its counterpart from it
        free = mask & ref_ok & ~swapped
        ok = (free[:, left] & free[:, right] | ~member).all(axis=2)  # (G, groups)
        gain = np.where(member, now[:, left] + now[:, right] - alt[:, left] - alt[:, right], 0.0).sum(axis=2)
        gains = np.where(ok & (gain > need), gain, -np.inf)
        best = np.argmax(gains, axis=1)
        do = np.flatnonzero(np.isfinite(gains[frames, best]))
        if not len(do):
            break
        which = member[best[do]]  # (swaps, longest)
        rows = np.broadcast_to(do[:, None], which.shape)[which]
        lefts, rights = left[best[do]][which], right[best[do]][which]
        xy[rows, lefts], xy[rows, rights] = xy[rows, rights], xy[rows, lefts]
        swapped[rows, lefts] = swapped[rows, rights] = True
    return swapped if exclude is None else swapped & ~exclude


def _padded_groups(groups) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The groups' left and right keypoints as (groups, longest) arrays (padded with 0) and which
    entries are the groups' pairs."""
    longest = max(len(g) for g in groups)
    left, right = np.zeros((2, len(groups), longest), int)
    member = np.arange(longest) < np.array([len(g) for g in groups])[:, None]
    left[member], right[member] = np.concatenate(groups)[:, 0], np.concatenate(groups)[:, 1]
    return left, right, member


def aligned(reference: np.ndarray, xy: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The reconstruction moved, per frame, by the median offset to the keypoints (drift of the chain)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        offset = nanmedian(np.where(mask[..., None], xy - reference, np.nan), axis=1)
    return reference + zero_nans(offset)[:, None, :]


def crossed_pairs(
    xy: np.ndarray, mask: np.ndarray, pred: np.ndarray, outliers: np.ndarray, swapped: np.ndarray, layout: Layout
) -> np.ndarray:
    """(G, K): left/right pairs with an outlier on either side whose predictions each lie within half
    their distance of the other side's keypoint (or one of them within a quarter): the annotator
    swapped them. The swap must still pass the roughness test."""
    crossed = np.zeros(mask.shape, bool)
    if not outliers.any():
        return crossed
    left, right = pair_columns(layout)
    apart = vector_length(xy[:, left] - xy[:, right])  # (G, pairs)
    to_right = vector_length(pred[:, left] - xy[:, right])
    to_left = vector_length(pred[:, right] - xy[:, left])
    near = ((to_right < apart / 2) & (to_left < apart / 2)) | (np.minimum(to_right, to_left) < apart / 4)
    pair = (
        mask[:, left]
        & mask[:, right]
        & (outliers[:, left] | outliers[:, right])
        & ~swapped[:, left]
        & ~swapped[:, right]
        & near
    )
    crossed[:, left] |= pair
    crossed[:, right] |= pair
    return crossed


def keep_smoother_swaps(
    fixed: np.ndarray, xy: np.ndarray, mask: np.ndarray, swapped: np.ndarray, layout: Layout, ratio: float
) -> np.ndarray:
    """Undo, pair by pair, the runs of swaps that do not make the two trajectories ``ratio`` times less rough."""
    keep = swapped.copy()
    if not swapped.any():
        return keep
    left, right = pair_columns(layout)
    pair = swapped[:, left] & swapped[:, right]  # (G, pairs)
    if not pair.any():
        return keep
    new, old = roughness(fixed, mask), roughness(xy, mask)
    spans = run_spans(pair, observed=mask[:, left] & mask[:, right])
    undo = pair & (
        span_totals(new[:, left] + new[:, right], spans, pair)
        >= ratio * span_totals(old[:, left] + old[:, right], spans, pair)
    )
    rows, which = np.nonzero(undo)
    lefts, rights = left[which], right[which]
    fixed[rows, lefts], fixed[rows, rights] = xy[rows, lefts], xy[rows, rights]
    keep[rows, lefts] = keep[rows, rights] = False
    return keep


def jump_swaps(
    xy: np.ndarray,
    mask: np.ndarray,
    layout: Layout,
    size: float,
    ratio: float = JUMP_RATIO,
    apart: float = JUMP_APART,
    longest: int = JUMP_RUN,
) -> np.ndarray:
    """(G, K): left/right pairs swapped over a run of labelled samples, found by the jumps that begin
    and end it, however long it is: between two labelled samples both keypoints jump onto where the
    other one was (crossing over moves them less than ``ratio`` times staying, while they are
    ``apart`` of ``size`` apart). The jumps cut the pair's samples into stretches of alternating
    assignment; the stretches of the assignment the track holds least often are the swapped ones
    (at a track's end one jump is enough). The swaps must still pass the roughness test."""
    out = np.zeros(mask.shape, bool)
    for left, right in mirror_pairs(layout):
        rows = np.flatnonzero(mask[:, left] & mask[:, right])
        if len(rows) < 3:
            continue
        a, b = xy[rows, left], xy[rows, right]
        stay = vector_length(a[1:] - a[:-1]) + vector_length(b[1:] - b[:-1])
        cross = vector_length(a[1:] - b[:-1]) + vector_length(b[1:] - a[:-1])
        sep = vector_length(a - b)
        flips = (cross < ratio * stay) & (np.minimum(sep[1:], sep[:-1]) > apart * size)
        if not flips.any():
            continue
        parity = np.concatenate([[0], np.cumsum(flips) % 2])
        odd = int(parity.sum())
        if 2 * odd == len(parity):
            continue  # as often one way as the other: no telling which is wrong
        wrong = parity == (1 if 2 * odd < len(parity) else 0)
        stretch, n = numbered_runs(wrong)
        short = np.bincount(stretch, minlength=n + 1) <= longest
        wrong &= short[stretch]
        out[rows[wrong], left] = out[rows[wrong], right] = True
    return out


def overshooting_swaps(found: np.ndarray, swapped: np.ndarray, mask: np.ndarray, layout: Layout) -> np.ndarray:
    """(G, K): what to swap in the keypoints as they stand (with the ``swapped`` ones swapped) so that
    the pairs ``found`` wrong in the labels (:func:`jump_swaps` of the labels) are swapped back, and
    the earlier swaps of a pair that run on from such a stretch are undone: a reconstruction that
    follows a run of swapped samples crosses over on the next good samples as well."""
    toggle = np.zeros(mask.shape, bool)
    for left, right in mirror_pairs(layout):
        rows = np.flatnonzero(mask[:, left] & mask[:, right])
        wrong = found[rows, left] & found[rows, right]
        if not wrong.any():
            continue
        done = swapped[rows, left] & swapped[rows, right]
        runs, _ = numbered_runs(done)
        stretches = column_runs(wrong[:, None])  # (start, 0, stop): each stretch is rows[start:stop]
        beside = np.array([i for start, _, stop in stretches for i in (start - 1, stop)], int)  # either side of each
        beside = runs[beside[(beside >= 0) & (beside < len(rows))]]
        undo = np.isin(runs, beside[beside > 0]) & ~wrong
        flip = (wrong & ~done) | undo
        toggle[rows[flip], left] = toggle[rows[flip], right] = True
    return toggle


def bracketing_swaps(
    swapped: np.ndarray, mask: np.ndarray, layout: Layout, longest: int = JUMP_RUN, side: int = BRACKET_SIDE
) -> np.ndarray:
    """(G, K): for each left/right pair, the short runs of ``swapped`` samples (at most ``side``) on
    both sides of a stretch of at most ``longest`` unswapped samples, and that stretch: swapping
    them all undoes the runs and swaps the stretch. A reconstruction that follows a swapped run
    lags it, and crosses over on the good samples either side of it instead of on the run."""
    toggle = np.zeros(mask.shape, bool)
    for left, right in mirror_pairs(layout):
        rows = np.flatnonzero(mask[:, left] & mask[:, right])
        done = swapped[rows, left] & swapped[rows, right]
        if np.count_nonzero(done) < 2:
            continue
        runs = column_runs(done[:, None])  # (start, 0, stop): each run is rows[start:stop]
        for (start, _, stop), (after, _, end) in zip(runs, runs[1:]):
            if after - stop <= longest and stop - start <= side and end - after <= side:
                flip = rows[start:end]
                toggle[flip, left] = toggle[flip, right] = True
    return toggle
