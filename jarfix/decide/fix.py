"""Joint-angle-based refinement (JAR) of tracks: angles -> refiner -> rebuilt keypoints.

Per track, on the video's frame grid (unlabelled frames are unobserved samples, not jumps):
1. decompose the keypoints into a base point, one absolute angle per limb and limb lengths;
2. refine every angle sequence with the BiGRU-Attention refiner, estimate smooth limb lengths
   (robust eq. 6) and smooth the base point (Savitzky-Golay, eq. 4-5);
3. rebuild: ``smooth`` mode returns the full reconstruction (the paper's output); ``fix`` mode
   keeps each keypoint unless it is judged wrong:
   - swaps: a left/right group (a single joint, forearm, lower leg, whole limb) is swapped back in a
     frame where the swapped assignment is closer to the reconstruction by ``swap_margin`` per pair;
     then where it is closer to the keypoints' own running medians (a reconstruction can follow a
     short swap), if that does not make the pair's trajectories rougher; then over runs bounded by
     the jumps that begin and end them (in the keypoints as they stand, then in the labels, where
     an earlier swap that carries such a run on past its end is undone with it, and short swaps
     either side of an unswapped stretch are moved onto it); then where it is closer to the
     keypoints' typical places in the pose over 17 labelled samples (a run at a track's end has one
     jump), if that makes the pair's trajectories ``PLACE_SWAP_ACCEPT`` times less rough;
   - outliers: a keypoint further than ``outlier_threshold`` from its prediction (its parent plus
     the refined angle and the estimated length) and ``temporal_threshold`` from its own running
     median, or further than ``outlier_threshold_alone`` from its prediction, or further than
     ``temporal_threshold_alone`` from its running median, or (in its first or last ``END_FRAMES``
     annotated frames, where a running median cannot tell) further than ``END_THRESHOLD`` from its
     prediction, or on another keypoint (within ``COINCIDENT``) that is usually further away than
     ``outlier_threshold`` (one joint clicked twice), or whose limbs and place in the pose moved
     away from their running medians over labelled samples, or whose place in the pose enters and
     leaves a run of up to 8 labelled samples with opposite jumps (an error that persists,
     jarfix.decide.persistent; those of the skeleton evidence are also left out as evidence in the
     second refiner pass, and all of them, with those clicked twice, out of the running median that
     judges the others), is replaced by the linear interpolation of its own trajectory over the
     outliers (beyond its last good sample at a track's ends: its offset from a torso-centre base
     point, the centre where the good keypoints put it), unless that is within
     ``outlier_threshold`` of where it is; a replaced keypoint with no good sample of its own within
     ``skeleton_gap`` frames (or none beyond it) and a parent other than the root is placed at its
     parent plus its limb vector instead (jarfix.decide.skeletal);
   - crossed pairs: an outlier whose prediction lies on its left/right counterpart is swapped with it;
   - acceptance: a run of corrections is kept only if it makes the trajectory less rough;
   - confidence: each run of corrections gets its probability of repairing a real error
     (jarfix.decide.confidence); those below ``apply_threshold`` are left as labelled and returned
     as suggestions;
   - jitter: the other keypoints move towards a light Savitzky-Golay smoothing of the corrected
     track, by at most ``smooth_cap`` of the person's size.
Thresholds are fractions of the person's size; they were chosen with scripts/bench.py
(docs/pipeline.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jarfix.angles.skeleton import KinematicTree, build_tree
from jarfix.decide import confidence, detector
from jarfix.decide.jitter import smooth_jitter
from jarfix.decide.outliers import candidates, deviation, persistent_candidates, replace
from jarfix.decide.persistent import PLACE_SWAP_ACCEPT, PLACE_SWAP_MARGIN, Persistent, persistent_evidence
from jarfix.decide.swaps import (
    aligned,
    bracketing_swaps,
    crossed_pairs,
    fix_swaps,
    jump_swaps,
    keep_smoother_swaps,
    overshooting_swaps,
    swap_groups,
)
from jarfix.numerics.trajectory import frame_grid, trajectory_median, vector_length
from jarfix.refine.analysis import Analysis, analyse_many, local_predictions
from jarfix.tracks import OUTLIER, SMOOTHED, SWAP, UNCHANGED, Track, track_size


@dataclass
class _Job:
    track: Track
    size: float
    xy: np.ndarray
    mask: np.ndarray
    rows: np.ndarray
    tree: KinematicTree
    median: np.ndarray | None = None  # trajectory_median of xy, once computed
    confidence: np.ndarray | None = None  # (G, K) detector confidences on the grid, if any
    weak: np.ndarray | None = None  # (G, K) keypoints below the confidence floor (jarfix.decide.detector)
    evidence: Persistent | None = None  # persistent_evidence of xy, once computed


def propose(tracks: list[Track], settings) -> list[tuple[np.ndarray, ...]]:
    """New coordinates (T, K, 2) and reason codes (T, K) for each track, with the corrections left as
    suggestions (T, K, 2, NaN where none; None in smooth mode), their reason codes (T, K) and every
    correction's confidence (T, K, NaN where none); see the module docstring."""
    from threadpoolctl import threadpool_limits

    # one BLAS thread: the refiner's and the solvers' matrices are small, and BLAS threads waiting
    # on a busy core made the numpy refiner 30x slower on a 2-core machine (docs/speed.md)
    with threadpool_limits(limits=1, user_api="blas"):
        return _propose(tracks, settings)


def _propose(tracks: list[Track], settings) -> list[tuple[np.ndarray, ...]]:
    jobs = []
    for t in tracks:
        xy, mask, rows = frame_grid(t.xy, t.mask, t.frames)
        conf = detector.grid_confidence(t.confidence, len(xy), rows)
        jobs.append(
            _Job(
                t,
                track_size(t),
                xy,
                mask,
                rows,
                build_tree(t.layout, root=settings.root, annotated=t.mask),
                confidence=conf,
                weak=detector.weak_evidence(conf, mask, settings.confidence_floor),
            )
        )
    firsts = analyse_many([(j.xy, j.mask, j.tree, j.weak if j.weak.any() else None) for j in jobs], settings)
    if settings.mode == "smooth":
        return [_smooth_output(j, a, settings) for j, a in zip(jobs, firsts)]
    suspects = []
    for j, a in zip(jobs, firsts):
        _, dist = local_predictions(j.xy, j.mask, a)
        j.median = trajectory_median(j.xy, j.mask, settings.temporal_window)
        jumpy = deviation(j.xy, j.mask, j.median) > settings.temporal_threshold * j.size
        j.evidence = persistent_evidence(j.xy, j.mask, j.tree)
        # not the paired jumps: as suspects they cost 10 % of the run time for 0-0.8 points (docs/pipeline.md)
        persistent = persistent_candidates(j.evidence, j.mask, j.size, settings)
        suspects.append(j.mask & (((dist > settings.outlier_threshold * j.size) & jumpy) | persistent | j.weak))
    again = [i for i, sus in enumerate(suspects) if sus.any()]  # the rest keep their first analysis
    seconds = list(firsts)
    for i, a in zip(
        again,
        analyse_many(
            [(jobs[i].xy, jobs[i].mask, jobs[i].tree, suspects[i]) for i in again],
            settings,
            previous=[firsts[i] for i in again],
        ),
    ):
        seconds[i] = a
    return [_fix_output(j, a, settings) for j, a in zip(jobs, seconds)]


def _smooth_output(j: _Job, a: Analysis, settings) -> tuple[np.ndarray, ...]:
    out = np.where(j.mask[..., None] & np.isfinite(a.rebuilt), a.rebuilt, j.xy)
    reason = np.where(vector_length(out - j.xy) > settings.outlier_threshold * j.size, OUTLIER, SMOOTHED)
    return out[j.rows], reason[j.rows].astype(np.int8), None, None, None


def _mirrored(xy: np.ndarray, which: np.ndarray, layout) -> np.ndarray:
    """``xy`` with the ``which`` (G, K) keypoints taken from their left/right counterparts."""
    return np.where(which[..., None], xy[:, layout.mirror()], xy) if which.any() else xy


def _kept_swaps(
    trial: np.ndarray, fixed: np.ndarray, mask: np.ndarray, proposed: np.ndarray, layout, ratio: float
) -> tuple[np.ndarray, np.ndarray]:
    """``trial`` (``fixed`` with the ``proposed`` swaps made) where the swaps keep_smoother_swaps keeps
    are made, and those kept; ``fixed`` and nothing if none is."""
    if not proposed.any():
        return fixed, proposed
    kept = keep_smoother_swaps(trial, fixed, mask, proposed, layout, ratio)
    return (trial, kept) if kept.any() else (fixed, kept)


def _toggled(
    fixed: np.ndarray,
    mask: np.ndarray,
    toggle: np.ndarray,
    swapped: np.ndarray,
    median: np.ndarray,
    layout,
    window: int,
    ratio: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``fixed`` with the ``toggle`` (G, K) keypoints swapped with their counterparts where
    keep_smoother_swaps keeps that at ``ratio``; ``swapped`` (relative to the labels) and the running
    ``median`` updated to match."""
    fixed, kept = _kept_swaps(_mirrored(fixed, toggle, layout), fixed, mask, toggle, layout, ratio)
    if not kept.any():
        return fixed, swapped, median
    return fixed, swapped ^ kept, trajectory_median(fixed, mask, window, median, kept.any(axis=0))


def _swapped_towards(
    reference: np.ndarray,
    fixed: np.ndarray,
    mask: np.ndarray,
    groups,
    margin: float,
    swapped: np.ndarray,
    layout,
    ratio: float,
) -> tuple[np.ndarray, np.ndarray]:
    """``fixed`` with the left/right groups not yet ``swapped`` swapped back where that brings them
    closer to ``reference`` by ``margin`` (jarfix.decide.swaps.fix_swaps) and keeps them ``ratio``
    times less rough; and those swaps."""
    trial = fixed.copy()
    proposed = fix_swaps(trial, mask, reference, groups, margin, exclude=swapped | ~mask)
    return _kept_swaps(trial, fixed, mask, proposed, layout, ratio)


def _fix_output(j: _Job, a: Analysis, settings) -> tuple[np.ndarray, np.ndarray]:
    mask, size = j.mask, j.size
    fixed = j.xy.copy()
    layout, window, margin = j.track.layout, settings.temporal_window, settings.swap_margin * size
    groups = swap_groups(layout)
    swapped = fix_swaps(fixed, mask, aligned(a.rebuilt, j.xy, mask), groups, margin)
    swapped = keep_smoother_swaps(fixed, j.xy, mask, swapped, layout, settings.swap_accept_ratio)
    # swaps the reconstruction missed (it can follow a short swap): against each keypoint's own
    # running median, kept if they do not make the pair's trajectories rougher
    median = j.median if not swapped.any() else trajectory_median(fixed, mask, window, j.median, swapped.any(axis=0))
    fixed, more = _swapped_towards(median, fixed, mask, groups, margin, swapped, layout, settings.swap_accept_ratio)
    # swaps over runs too long for a running median: found by the jumps that begin and end them
    earlier = (swapped | more).any()
    jumps = jump_swaps(fixed, mask, layout, size) & ~(swapped | more)
    fixed, jumps = _kept_swaps(_mirrored(fixed, jumps, layout), fixed, mask, jumps, layout, settings.swap_accept_ratio)
    if (more | jumps).any():
        swapped |= more | jumps
        median = trajectory_median(fixed, mask, window, median, (more | jumps).any(axis=0))
    # the same jumps in the labels: the swaps above can carry a swapped run on past its end, where the
    # reconstruction that followed it still crosses over; those are undone with it, if that makes the
    # pair's trajectories PLACE_SWAP_ACCEPT times less rough (undoing a right swap beside a stretch
    # that only one jump bounds was the risk; docs/pipeline.md). Without earlier swaps the keypoints
    # above were the labels, and their jumps have been judged.
    if earlier:
        toggle = overshooting_swaps(jump_swaps(j.xy, mask, layout, size), swapped, mask, layout)
        fixed, swapped, median = _toggled(fixed, mask, toggle, swapped, median, layout, window, PLACE_SWAP_ACCEPT)
        # ... and short swaps either side of a run: a reconstruction that lags the run crosses over there
        toggle = bracketing_swaps(swapped, mask, layout)
        fixed, swapped, median = _toggled(
            fixed, mask, toggle, swapped, median, layout, window, settings.swap_accept_ratio
        )
    evidence = j.evidence if not swapped.any() else persistent_evidence(fixed, mask, j.tree)
    # swaps over runs that a running median follows and only one jump bounds (a track's ends): against
    # each keypoint's typical place in the pose over 17 labelled samples (a run of up to 8 stays a minority)
    fixed, placed = _swapped_towards(
        evidence.typical_positions(fixed),
        fixed,
        mask,
        groups,
        PLACE_SWAP_MARGIN * size,
        swapped,
        layout,
        PLACE_SWAP_ACCEPT,
    )
    if placed.any():
        swapped |= placed
        median = trajectory_median(fixed, mask, window, median, placed.any(axis=0))
        evidence = persistent_evidence(fixed, mask, j.tree)
    outliers, pred, persistent = candidates(fixed, mask, a, median, size, settings, evidence)
    outliers |= detector.weak_outliers(j.weak, fixed, pred, settings.outlier_threshold * size)
    outliers &= ~swapped
    crossed = crossed_pairs(fixed, mask, pred, outliers, swapped, layout)
    # wrong on one side, and each side is where the other should be: a swap
    fixed, kept = _kept_swaps(_mirrored(fixed, crossed, layout), fixed, mask, crossed, layout, settings.accept_ratio)
    swapped |= kept
    outliers &= ~kept
    # a torso-centre base point moves with the body (a head base point is smoothed over 50 frames and
    # lags at a track's ends), and put where the good keypoints say, a wrong torso keypoint does not
    # move it (measured: docs/pipeline.md)
    base = evidence.centre(fixed, mask & ~outliers, a.base) if a.tree.virtual else None
    fixed, outliers = replace(
        fixed, mask, outliers, pred, size, settings, persistent, base, a.tree, evidence.typical_positions(fixed)
    )
    # each correction's confidence (jarfix.decide.confidence): those below the threshold are left as
    # they were, suggested, not applied (a false correction is worse than a missed one)
    trust = confidence.trust(j.xy, mask, fixed, outliers, swapped, pred, size, j.tree, layout, key=id(j.track))
    doubt = (outliers | swapped) & ~(trust >= settings.apply_threshold)
    suggestion = np.where(doubt[..., None], fixed, np.nan)
    suggested_reason = np.where(doubt & swapped, SWAP, np.where(doubt, OUTLIER, UNCHANGED)).astype(np.int8)
    if doubt.any():
        fixed = np.where(doubt[..., None], j.xy, fixed)
        outliers, swapped = outliers & ~doubt, swapped & ~doubt
    if settings.final_smoothing:  # the detector profile: every keypoint is noisy
        weight = detector.sample_weights(j.confidence, mask, outliers | j.weak)
        data, weight = detector.with_predictions(fixed, weight, pred, settings.prediction_weight)
        out = detector.final_smoothing(data, mask, weight, size, settings.final_smoothing)
    else:
        out = smooth_jitter(fixed, mask, settings.frame_rate, settings.smooth_cap * size)
        # corrected points are not smoothed further, suggested ones stay as labelled
        out = np.where((outliers | swapped | doubt)[..., None], fixed, out)
    reason = np.full(mask.shape, SMOOTHED, dtype=np.int8)
    reason[outliers] = OUTLIER
    reason[swapped] = SWAP
    return out[j.rows], reason[j.rows], suggestion[j.rows], suggested_reason[j.rows], trust[j.rows]
