"""The refinement pipeline: tracks -> method -> corrected tracks, with a reason for every change.

Every method goes through the same steps so that comparisons are like for like: tracks too short
to judge are left alone, the method proposes new coordinates for the annotated keypoints only, and
the track's ``keypoints`` and ``reason`` are updated (unannotated keypoints never move).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from jarfix import filters
from jarfix.tracks import OUTLIER, SMOOTHED, SWAP, UNCHANGED, Track

CLASSIC = tuple(filters.FILTERS)
METHODS = ("jar",) + CLASSIC
MODES = ("fix", "smooth", "flag")
DEFAULT_FPS = 30.0  # PoseTrack and Penn Action videos are about 25-30 fps
REFINER_WINDOW = 100  # frames: the refiner's window (jarfix/weights/model_card.json); also where tracks split


@dataclass
class Settings:
    method: str = "jar"
    mode: str = "fix"
    fps: float | None = None
    window: int | None = None
    stride: int | None = None
    device: str = "cpu"
    backend: str = "numpy"  # the refiner on CPU: "numpy" (jarfix.npmodel, no torch import) or "torch"
    threads: int | None = None  # torch threads of the refiner; None: the cores not already busy
    angle_kind: str = "absolute"  # or "relative" (to the parent limb): measured in docs/PIPELINE.md
    refiner: str = "bigru-attention"  # or "smoothnet": the SmoothNet-architecture baseline (benchmarks)
    root: str | None = None  # base point of the kinematic tree; None: the nose where annotated, else the torso
    min_poses: int = 8  # shorter tracks are left unchanged: too little motion to judge
    outlier_threshold: float = 0.08  # fraction of person size (see docs/PIPELINE.md)
    outlier_threshold_alone: float = 0.2  # this far from its prediction, trajectory evidence is not needed
    temporal_threshold: float = 0.05  # ... and this far from its own running median (both must hold)
    temporal_window: int = 13  # frames of that running median
    temporal_threshold_alone: float = 0.12  # this far from its running median, the joint-angle model is not needed
    accept_ratio: float = 0.3  # a correction must make the trajectory this much less rough
    swap_accept_ratio: float = 1.0  # a swap back must not make the two trajectories rougher
    adaptive: float = 4.0  # thresholds rise to this many times a keypoint's median distance in the track
    swap_margin: float = 0.04  # fraction of person size a swap must explain better
    smooth_cap: float = 0.03  # fix mode moves good keypoints at most this fraction of person size


@dataclass
class TrackResult:
    video: object
    track_id: object
    poses: int
    status: str  # "refined", or "unchanged: <why>"
    keypoints_changed: int = 0
    outliers: int = 0
    swaps: int = 0

    @property
    def left_unchanged(self) -> bool:
        return self.status.startswith("unchanged")


def track_size(track: Track) -> float:
    """One size for the track: the median over frames of max(w, h) of its annotated keypoints."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        size = float(np.nanmedian(track.person_size()))
    return size if np.isfinite(size) and size > 0 else 1.0


def split_at_gaps(track: Track, gap: int) -> list[Track]:
    """The track's segments between gaps of at least ``gap`` frames (the track itself if none)."""
    cuts = np.flatnonzero(np.diff(track.frames) >= gap) + 1
    if not cuts.size:
        return [track]
    return [Track(track.video, track.track_id, track.frames[a:b], track.keypoints[a:b].copy(), track.annotations[a:b],
                  track.layout, track.linked, original=track.original[a:b].copy())
            for a, b in zip(np.r_[0, cuts], np.r_[cuts, len(track)])]


def refine_tracks(tracks: list[Track], settings: Settings) -> list[TrackResult]:
    """Refine ``tracks`` in place: ``keypoints`` get the corrected coordinates, ``reason`` why.
    A track is refined in segments split at gaps no refiner window bridges, so that its cost
    depends on its poses, not on its frame numbers (docs/PIPELINE.md)."""
    if settings.method not in METHODS:
        raise ValueError(f"unknown method {settings.method!r}; choose from {', '.join(METHODS)}")
    gap = settings.window or REFINER_WINDOW
    segments = [split_at_gaps(t, gap) for t in tracks]
    if all(len(s) == 1 for s in segments):
        return _refine_segments(tracks, settings)
    flat = _refine_segments([s for parts in segments for s in parts], settings)
    results = []
    for track, parts in zip(tracks, segments):
        mine, flat = flat[:len(parts)], flat[len(parts):]
        if len(parts) > 1:
            track.keypoints = np.concatenate([s.keypoints for s in parts])
            track.reason = np.concatenate([s.reason for s in parts])
        results.append(_merged(track, mine))
    return results


def _merged(track: Track, parts: list[TrackResult]) -> TrackResult:
    if len(parts) == 1:
        return parts[0]
    done = [p for p in parts if not p.left_unchanged]
    return TrackResult(track.video, track.track_id, len(track), done[0].status if done else parts[0].status,
                       keypoints_changed=sum(p.keypoints_changed for p in parts),
                       outliers=sum(p.outliers for p in parts), swaps=sum(p.swaps for p in parts))


def _refine_segments(tracks: list[Track], settings: Settings) -> list[TrackResult]:
    results: list[TrackResult | None] = [None] * len(tracks)
    todo = []
    for i, t in enumerate(tracks):
        why = _why_unchanged(t, settings)
        if why:
            results[i] = TrackResult(t.video, t.track_id, len(t), f"unchanged: {why}")
        else:
            todo.append(i)
    if settings.method == "jar":
        from jarfix import jar

        proposals = jar.propose([tracks[i] for i in todo], settings)
    else:
        proposals = [_classic(tracks[i], settings) for i in todo]
    for i, (xy, reason) in zip(todo, proposals):
        results[i] = _apply(tracks[i], xy, reason, settings)
    return results


def _why_unchanged(track: Track, settings: Settings) -> str | None:
    if settings.method == "none":
        return "--method none"
    annotated = int(track.mask.any(axis=1).sum())
    if annotated < settings.min_poses:
        return f"too short to judge ({annotated} annotated poses, fewer than {settings.min_poses})"
    return None


def _classic(track: Track, settings: Settings) -> tuple[np.ndarray, np.ndarray]:
    fn = filters.FILTERS[settings.method]
    xy = fn(track.xy, track.mask, track.frames, track_size(track), settings.fps or DEFAULT_FPS)
    return xy, np.full(track.mask.shape, SMOOTHED, dtype=np.int8)


def _apply(track: Track, xy: np.ndarray, reason: np.ndarray, settings: Settings) -> TrackResult:
    moved = track.moved(xy)
    reason = np.where(moved, reason, UNCHANGED).astype(np.int8)
    if settings.mode != "flag":
        track.keypoints[..., :2] = np.where(moved[..., None], xy, track.xy)
    track.reason = reason
    swaps = int((reason == SWAP).any(axis=1).sum())
    return TrackResult(track.video, track.track_id, len(track), "refined" if settings.mode != "flag" else "flagged",
                       keypoints_changed=int(moved.sum()) if settings.mode != "flag" else 0,
                       outliers=int((reason == OUTLIER).sum()), swaps=swaps)
