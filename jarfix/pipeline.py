"""The refinement pipeline: tracks -> method -> corrected tracks, with a reason for every change.

Every method goes through the same steps so that comparisons are like for like: tracks too short
to judge are left alone, the method proposes new coordinates for the annotated keypoints only, and
the track's ``keypoints`` and ``reason`` are updated (unannotated keypoints never move).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from jarfix import filters
from jarfix.decide import bounds, fix
from jarfix.settings import DEFAULT_WINDOW, GRID_FRAMES_PER_POSE, Settings
from jarfix.tracks import OUTLIER, SMOOTHED, SWAP, UNCHANGED, Outcome, Track, TrackStatus, track_size

CLASSIC = tuple(filters.FILTERS)
METHODS = ("jar",) + CLASSIC
MODES = ("fix", "smooth", "flag")


@dataclass
class Counts:
    """What refinement did to a file, an archive or a run: the tracks and poses read, the keypoints
    changed (none in flag mode) and of those moved (or, in flag mode, to be moved) the ones corrected
    as outliers or swaps and the ones moved by the smoothing only."""

    tracks: int = 0
    poses: int = 0
    keypoints_changed: int = 0
    corrected: int = 0
    smoothed: int = 0

    def add(self, other: Counts) -> None:
        """Add ``other``'s counts to these."""
        for f in fields(self):
            setattr(self, f.name, getattr(self, f.name) + getattr(other, f.name))

    def __add__(self, other: Counts) -> Counts:
        total = Counts(**{f.name: getattr(self, f.name) for f in fields(self)})
        total.add(other)
        return total


@dataclass
class TrackResult:
    video: object
    track_id: object
    poses: int
    status: TrackStatus
    keypoints_changed: int = 0
    outliers: int = 0
    swaps: int = 0
    suggestions: int = 0  # keypoints whose correction was below the confidence threshold: listed, not applied

    @property
    def left_unchanged(self) -> bool:
        return self.status.outcome is Outcome.UNCHANGED


def segment_bounds(frames: np.ndarray, gap: int, per_pose: int = GRID_FRAMES_PER_POSE) -> np.ndarray:
    """The first index of each segment of a track labelled at ``frames`` (increasing): split at gaps
    of at least ``gap`` frames, then every segment whose frame grid would exceed ``per_pose`` frames
    per pose at its widest gaps, again and again, until none does. The grid of every segment, and so
    the memory and time of its refinement, is at most ``per_pose`` times its poses."""
    steps = np.diff(np.asarray(frames, dtype=np.int64))
    cut = np.zeros(len(frames), bool)
    cut[0] = True
    cut[1:] = steps >= gap
    todo = _segments(cut)
    while todo:
        a, b = todo.pop()
        if frames[b - 1] - frames[a] + 1 <= per_pose * (b - a):
            continue
        inner = steps[a : b - 1]
        cut[a + 1 : b] = inner == inner.max()
        todo.extend(_segments(cut[a:b], a))
    return np.flatnonzero(cut)


def _segments(cut: np.ndarray, offset: int = 0) -> list[tuple[int, int]]:
    starts = np.flatnonzero(cut)
    return list(zip((starts + offset).tolist(), (np.r_[starts[1:], len(cut)] + offset).tolist()))


def split_at_gaps(track: Track, gap: int) -> list[Track]:
    """The track's segments (:func:`segment_bounds`; the track itself if it is one)."""
    starts = segment_bounds(track.frames, gap)
    if len(starts) == 1:
        return [track]
    return [
        Track(
            track.video,
            track.track_id,
            track.frames[a:b],
            track.keypoints[a:b].copy(),
            track.annotations[a:b],
            track.layout,
            track.linked,
            original=track.original[a:b].copy(),
            confidence=None if track.confidence is None else track.confidence[a:b],
            image_size=None if track.image_size is None else track.image_size[a:b],
        )
        for a, b in zip(starts, np.r_[starts[1:], len(track)])
    ]


def refine_tracks(tracks: list[Track], settings: Settings) -> list[TrackResult]:
    """Refine ``tracks`` in place: ``keypoints`` get the corrected coordinates, ``reason`` why.
    A track is refined in segments split at gaps no refiner window bridges, so that its cost
    depends on its poses, not on its frame numbers (docs/pipeline.md)."""
    if settings.method not in METHODS:
        raise ValueError(f"unknown method {settings.method!r}; choose from {', '.join(METHODS)}")
    gap = settings.window or DEFAULT_WINDOW
    segments = [split_at_gaps(t, gap) for t in tracks]
    if all(len(s) == 1 for s in segments):
        return _refine_segments(tracks, settings)
    flat = _refine_segments([s for parts in segments for s in parts], settings)
    results = []
    for track, parts in zip(tracks, segments):
        mine, flat = flat[: len(parts)], flat[len(parts) :]
        if len(parts) > 1:
            track.keypoints = np.concatenate([s.keypoints for s in parts])
            track.reason = np.concatenate([s.reason for s in parts])
            if any(s.trust is not None for s in parts):  # a segment left unchanged suggests nothing
                track.suggested = np.concatenate([_or(s.suggested, np.nan, s.keypoints[..., :2].shape) for s in parts])
                track.suggested_reason = np.concatenate(
                    [_or(s.suggested_reason, UNCHANGED, s.reason.shape) for s in parts]
                ).astype(np.int8)
                track.trust = np.concatenate([_or(s.trust, np.nan, s.reason.shape) for s in parts])
        results.append(_merged(track, mine))
    return results


def _or(values: np.ndarray | None, fill, shape) -> np.ndarray:
    return np.full(shape, fill) if values is None else values


def _merged(track: Track, parts: list[TrackResult]) -> TrackResult:
    if len(parts) == 1:
        return parts[0]
    done = [p for p in parts if not p.left_unchanged]
    return TrackResult(
        track.video,
        track.track_id,
        len(track),
        done[0].status if done else parts[0].status,
        keypoints_changed=sum(p.keypoints_changed for p in parts),
        outliers=sum(p.outliers for p in parts),
        swaps=sum(p.swaps for p in parts),
        suggestions=sum(p.suggestions for p in parts),
    )


def _refine_segments(tracks: list[Track], settings: Settings) -> list[TrackResult]:
    results: list[TrackResult | None] = [None] * len(tracks)
    todo = []
    for i, t in enumerate(tracks):
        why = _why_unchanged(t, settings)
        if why:
            results[i] = TrackResult(t.video, t.track_id, len(t), TrackStatus(Outcome.UNCHANGED, why))
        else:
            todo.append(i)
    if settings.method == "jar":
        proposals = fix.propose([tracks[i] for i in todo], settings)
    else:
        proposals = [_classic(tracks[i], settings) for i in todo]
    for i, (xy, reason, *suggestions) in zip(todo, proposals):
        results[i] = _apply(tracks[i], xy, reason, settings, *suggestions)
    return results


def _why_unchanged(track: Track, settings: Settings) -> str | None:
    if settings.method == "none":
        return "--method none"
    if settings.method == "jar" and track.layout.num_keypoints < 2:
        return "one keypoint per pose: no limb for the joint angles"
    annotated = int(track.mask.any(axis=1).sum())
    if annotated < settings.min_poses:
        return f"too short to judge ({annotated} annotated poses, fewer than {settings.min_poses})"
    return None


def _classic(track: Track, settings: Settings) -> tuple[np.ndarray, np.ndarray]:
    fn = filters.FILTERS[settings.method]
    xy = fn(track.xy, track.mask, track.frames, track_size(track), settings.frame_rate)
    return xy, np.full(track.mask.shape, SMOOTHED, dtype=np.int8)


def _bounded(track: Track, xy: np.ndarray, settings: Settings) -> np.ndarray:
    return bounds.bounded(
        xy, track.xy, track.mask, track_size(track), track.confidence, settings.confidence_floor, track.image_size
    )


def _apply(
    track: Track,
    xy: np.ndarray,
    reason: np.ndarray,
    settings: Settings,
    suggested: np.ndarray | None = None,
    suggested_reason: np.ndarray | None = None,
    trust: np.ndarray | None = None,
) -> TrackResult:
    xy = _bounded(track, xy, settings)  # every method's proposals keep the bounds (jarfix.decide.bounds)
    if suggested is not None:  # and so do the suggestions, which apply writes where they are accepted
        has = np.isfinite(suggested)
        suggested = np.where(has, _bounded(track, np.where(has, suggested, track.xy), settings), np.nan)
    proposed = track.moved_coordinates(xy)  # the keypoints' moves: an x or a y of its own
    moved = proposed.any(axis=-1)
    reason = np.where(moved, reason, UNCHANGED).astype(np.int8)
    if settings.mode != "flag":
        track.keypoints[..., :2] = np.where(proposed, xy, track.xy)
    track.reason = reason
    track.suggested, track.suggested_reason, track.trust = suggested, suggested_reason, trust
    suggestions = 0 if suggested is None else int((track.mask & np.isfinite(suggested[..., 0])).sum())
    swaps = int((reason == SWAP).any(axis=1).sum())
    return TrackResult(
        track.video,
        track.track_id,
        len(track),
        TrackStatus(Outcome.REFINED if settings.mode != "flag" else Outcome.FLAGGED),
        keypoints_changed=int(moved.sum()) if settings.mode != "flag" else 0,
        outliers=int((reason == OUTLIER).sum()),
        swaps=swaps,
        suggestions=suggestions,
    )
