"""The refinement pipeline: tracks -> method -> corrected tracks, with a record of what changed."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from jarfix.tracks import AnnotationSet, Track

METHODS = ("none",)
MODES = ("fix", "smooth", "flag")


@dataclass
class Settings:
    method: str = "none"
    mode: str = "fix"
    fps: float | None = None
    window: int | None = None
    stride: int | None = None
    device: str = "cpu"
    seed: int = 0


@dataclass
class TrackResult:
    video: object
    track_id: object
    poses: int
    status: str  # "refined", "unchanged: <why>"
    keypoints_changed: int = 0
    swaps_fixed: int = 0
    outliers_fixed: int = 0
    reasons: np.ndarray | None = field(default=None, repr=False)  # frames x K reason codes


def refine_set(annset: AnnotationSet, settings: Settings) -> list[TrackResult]:
    """Refine every track of ``annset`` in place (its document is untouched until written)."""
    results = []
    for track in annset.tracks:
        results.append(refine_track(track, settings))
    return results


def refine_track(track: Track, settings: Settings) -> TrackResult:
    if settings.method == "none":
        return TrackResult(track.video, track.track_id, len(track), "unchanged: --method none")
    raise ValueError(f"unknown method {settings.method!r}")
