"""The track data model: one person over the frames of one video.

Every adapter reads a file into an :class:`AnnotationSet` (the parsed document plus its tracks)
and writes one back; everything between reading and writing works on :class:`Track` arrays.
"""

from __future__ import annotations

import enum
import functools
from collections.abc import Hashable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from jarfix.numerics.trajectory import nanmedian

COCO17 = (
    "nose",
    "left_eye",
    "right_eye",
    "left_ear",
    "right_ear",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
)
# COCO's keypoint skeleton (person_keypoints category), 0-based
COCO_SKELETON = (
    (15, 13),
    (13, 11),
    (16, 14),
    (14, 12),
    (11, 12),
    (5, 11),
    (6, 12),
    (5, 6),
    (5, 7),
    (6, 8),
    (7, 9),
    (8, 10),
    (1, 2),
    (0, 1),
    (0, 2),
    (1, 3),
    (2, 4),
    (3, 5),
    (4, 6),
)


FLOAT_MAX = float(np.finfo(float).max)
COORD_DECIMALS = 3  # changed coordinates are written back with this many decimals
MOVE_TOLERANCE = 0.5 * 10.0**-COORD_DECIMALS  # px: a smaller move would not show in the file: unchanged

# Why a keypoint was changed: Track.reason holds one of these codes per frame and keypoint.
REASONS = ("unchanged", "smoothed", "outlier", "swap")
UNCHANGED, SMOOTHED, OUTLIER, SWAP = range(len(REASONS))


@dataclass(frozen=True)
class Layout:
    """Keypoint names and skeleton edges (0-based index pairs) of one category."""

    names: tuple[str, ...]
    skeleton: tuple[tuple[int, int], ...] = ()

    @property
    def num_keypoints(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int | None:
        try:
            return self.names.index(name)
        except ValueError:
            return None

    def mirror(self) -> np.ndarray:
        """For each keypoint, the index of its left/right counterpart (itself if it has none); read-only."""
        return _mirror(self)

    @classmethod
    def from_category(cls, category: dict) -> Layout:
        names = tuple(str(n) for n in category["keypoints"])
        edges = []
        for edge in category.get("skeleton") or []:
            a, b = int(edge[0]) - 1, int(edge[1]) - 1  # COCO skeletons are 1-based
            if 0 <= a < len(names) and 0 <= b < len(names) and a != b:
                edges.append((a, b))
        return cls(names, tuple(edges))


@functools.lru_cache(maxsize=64)
def _mirror(layout: Layout) -> np.ndarray:
    # once per layout: the decisions ask for it many times per track
    out = np.arange(layout.num_keypoints)
    for i, name in enumerate(layout.names):
        for a, b in (("left", "right"), ("right", "left")):
            if name.startswith(a):
                j = layout.index(b + name[len(a) :])
                if j is not None:
                    out[i] = j
    out.setflags(write=False)
    return out


@dataclass
class Track:
    """One person in one video.

    ``keypoints`` is frames x K x 3 (x, y, visibility) in the order of ``frames`` (the frame index of
    each row within the video, increasing, with gaps where the person was not annotated).
    ``annotations`` holds, for each row, the index of the source annotation in the document;
    ``original`` the keypoints as they were read (refinement changes ``keypoints`` only).
    Keypoints with visibility 0 were never annotated: they are masked and never invented.
    """

    video: Hashable
    track_id: Hashable
    frames: np.ndarray
    keypoints: np.ndarray
    annotations: np.ndarray
    layout: Layout
    linked: bool = False  # track identity was inferred by jarfix, not read from the file
    original: np.ndarray | None = field(default=None, repr=False)  # keypoints as read, for write-back
    reason: np.ndarray | None = field(default=None, repr=False)  # frames x K codes from REASONS
    confidence: np.ndarray | None = field(default=None, repr=False)  # frames x K detector scores, if the file has them
    image_size: np.ndarray | None = field(
        default=None, repr=False
    )  # frames x 2: each frame's image width, height (NaN: unknown)
    # after fix mode: frames x K x 2 the corrections left as suggestions (below Settings.apply_threshold;
    # NaN where none) with their reason codes (frames x K, UNCHANGED where none), and frames x K each
    # correction's confidence, applied or not (NaN where none; jarfix.decide.confidence)
    suggested: np.ndarray | None = field(default=None, repr=False)
    suggested_reason: np.ndarray | None = field(default=None, repr=False)
    trust: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self):
        if self.original is None:
            self.original = self.keypoints.copy()
        if self.reason is None:
            self.reason = np.zeros(self.keypoints.shape[:2], dtype=np.int8)

    @property
    def mask(self) -> np.ndarray:
        """frames x K, True where the keypoint was annotated."""
        return self.keypoints[..., 2] > 0

    @property
    def xy(self) -> np.ndarray:
        return self.keypoints[..., :2]

    def __len__(self) -> int:
        return len(self.frames)

    def moved(self, xy: np.ndarray | None = None) -> np.ndarray:
        """frames x K: annotated keypoints whose coordinates differ from ``original`` (or from ``xy``)
        by enough to show in the written file."""
        return self.moved_coordinates(xy).any(axis=-1)

    def moved_coordinates(self, xy: np.ndarray | None = None) -> np.ndarray:
        """frames x K x 2: the x and y of :meth:`moved`, each on its own (a keypoint whose x moved keeps
        its y as it was)."""
        reference = self.original[..., :2] if xy is None else xy
        return self.mask[..., None] & (np.abs(self.keypoints[..., :2] - reference) >= MOVE_TOLERANCE)

    def person_size(self) -> np.ndarray:
        """Per frame, max(width, height) of the box around the annotated keypoints (NaN if none)."""
        xy = np.where(self.mask[..., None], self.xy, np.nan)
        # np.nanmax and np.nanmin are these reductions plus an all-NaN warning (all-NaN frames give NaN)
        extent = np.fmax.reduce(xy, axis=1) - np.fmin.reduce(xy, axis=1)
        return np.fmax.reduce(extent, axis=1)


@dataclass
class AnnotationSet:
    """A parsed annotation file: the original document (kept for lossless write-back) and its tracks."""

    source: str
    format: str
    document: Any
    layout: Layout
    tracks: list[Track]
    style: dict = field(default_factory=dict)  # how the file was formatted, for writing back alike
    notes: list[str] = field(default_factory=list)
    confidences: str | None = None  # where per-keypoint detector confidences came from, if any
    images: list | None = None  # the images where they are in another file (a results list's ground truth)

    @property
    def num_poses(self) -> int:
        return sum(len(t) for t in self.tracks)


def image_sizes(images: list) -> np.ndarray:
    """(len(images), 2): each COCO/PoseTrack image's ``width`` and ``height`` where both are positive
    finite numbers, else NaN (unknown: no image bound, jarfix.decide.bounds)."""
    out = np.full((len(images), 2), np.nan)
    for i, img in enumerate(images):
        w, h = img.get("width"), img.get("height")
        if type(w) in (int, float) and type(h) in (int, float) and 0 < w <= FLOAT_MAX and 0 < h <= FLOAT_MAX:
            out[i] = w, h
    return out


def track_size(track: Track) -> float:
    """One size for the track: the median over frames of max(w, h) of its annotated keypoints."""
    size = float(nanmedian(track.person_size(), axis=0))
    return size if np.isfinite(size) and size > 0 else 1.0


class Outcome(enum.Enum):
    """What the pipeline did with a track."""

    REFINED = "refined"
    FLAGGED = "flagged"  # --mode flag: judged, nothing changed
    UNCHANGED = "unchanged"  # left alone (too short, --method none)


@dataclass(frozen=True)
class TrackStatus:
    outcome: Outcome
    why: str = ""  # why a track was left unchanged

    def __str__(self) -> str:  # as the report's tables show it
        return f"{self.outcome.value}: {self.why}" if self.outcome is Outcome.UNCHANGED else self.outcome.value
