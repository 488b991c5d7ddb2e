"""The Python API: read a file, fix it, write it back; or refine keypoints held in numpy arrays.

The ``jarfix`` command is built on these functions (its per-file reading, profile choice, refinement and
writing are :func:`read`, :func:`fix_all` and :func:`write`), so the two give the same output.

Examples
--------
>>> import jarfix
>>> doc = jarfix.read("examples/walk_posetrack18.json")          # doctest: +SKIP
>>> fixed = jarfix.fix(doc, smooth=False)                        # doctest: +SKIP
>>> [(c.keypoint, c.reason, c.confidence) for c in fixed.changes][:2]  # doctest: +SKIP
>>> jarfix.write(fixed, "fixed.json")                            # doctest: +SKIP
"""

from __future__ import annotations

import copy
import functools
import os
from collections.abc import Hashable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from jarfix import profiles
from jarfix.adapters.formats import FORMATS, detect_format, read
from jarfix.errors import InputError
from jarfix.settings import DEFAULT_FPS, Settings
from jarfix.tracks import (
    COCO17,
    COCO_SKELETON,
    COORD_DECIMALS,
    OUTLIER,
    REASONS,
    SMOOTHED,
    SWAP,
    AnnotationSet,
    Layout,
    Track,
)

__all__ = [
    "FORMATS",
    "LAYOUTS",
    "Change",
    "Fixed",
    "Refined",
    "detect_format",
    "fix",
    "fix_all",
    "read",
    "refine_arrays",
    "write",
]

POSETRACK18 = ("nose", "head_bottom", "head_top", *COCO17[3:])
PENN13 = ("head", *COCO17[5:])  # Penn Action: one head point, then COCO's body
LAYOUTS = {  # the skeleton layouts refine_arrays knows by name (0-based edges)
    "coco17": Layout(COCO17, COCO_SKELETON),
    "posetrack18": Layout(POSETRACK18, COCO_SKELETON),
    "penn13": Layout(
        PENN13,
        (
            (0, 1),
            (0, 2),
            (1, 3),
            (3, 5),
            (2, 4),
            (4, 6),
            (1, 7),
            (2, 8),
            (7, 8),
            (7, 9),
            (9, 11),
            (8, 10),
            (10, 12),
            (1, 2),
        ),
    ),
}


def write(
    data: AnnotationSet | Fixed, path: str | os.PathLike, *, recompute_bbox: bool = False, apply: bool = True
) -> int:
    """Write a document back with its tracks' corrected keypoints, every other byte as it was read.

    Parameters
    ----------
    data : AnnotationSet or Fixed
        What :func:`read` or :func:`fix` returned.
    path : str or path-like
        The output file (written atomically).
    recompute_bbox : bool, default False
        Move and scale ``bbox``/``area`` with the changed keypoints.
    apply : bool, default True
        False: write the input's bytes unchanged (the command's ``--mode flag``).

    Returns
    -------
    int
        The number of keypoints changed.
    """
    from jarfix.adapters import writeback

    annset = data.annotations if isinstance(data, Fixed) else data
    return writeback.write_set(annset, path, recompute_bbox=recompute_bbox, apply=apply)


@dataclass(frozen=True)
class Change:
    """One keypoint that fix moved.

    Attributes
    ----------
    video, track : hashable
        The video and the track (person) id, as the file has them (a linked track's id is jarfix's).
    frame : int
        The frame number within the video.
    annotation : int
        Index of the annotation in the document's ``annotations`` (or in the results list).
    keypoint : str
        The keypoint's name.
    reason : {"outlier", "swap", "smoothed"}
        Why it moved: a wrong keypoint put back, a left/right swap undone, or jitter smoothing.
    before, after : tuple of float
        (x, y) as read and as written.
    confidence : float or None
        For an outlier or a swap, the confidence of its correction (0 to 1: how much it smooths the
        trajectory, as ``jarfix review`` shows it); None for smoothing.
    """

    video: Hashable
    track: Hashable
    frame: int
    annotation: int
    keypoint: str
    reason: str
    before: tuple[float, float]
    after: tuple[float, float]
    confidence: float | None


@dataclass
class Fixed:
    """A document after :func:`fix`: pass it to :func:`write`, or read its changes.

    Attributes
    ----------
    annotations : AnnotationSet
        The document read, its tracks holding the corrected keypoints (``keypoints``), the keypoints as
        read (``original``) and why each moved (``reason``, codes of ``jarfix.tracks.REASONS``).
    profile, profile_reason : str
        The profile that ran ("annotations" or "detector") and why it was chosen.
    results : list of jarfix.pipeline.TrackResult
        Per track: poses, keypoints changed, outliers and swaps, or why it was left unchanged.
    """

    annotations: AnnotationSet
    profile: str
    profile_reason: str
    results: list = field(default_factory=list)
    recompute_bbox: bool = False

    @functools.cached_property
    def changes(self) -> list[Change]:
        """Every moved keypoint, track by track, frame by frame (a list of :class:`Change`)."""
        from jarfix.review.proposals import find_proposals

        tracks = self.annotations.tracks
        confidence = [np.full(t.reason.shape, np.nan) for t in tracks]
        for p in find_proposals([tracks]):
            c = confidence[p.track][p.rows]
            confidence[p.track][p.rows] = np.where(p.changed, p.confidence, c)
        out = []
        for t, conf in zip(tracks, confidence):
            after = np.round(t.keypoints[..., :2], COORD_DECIMALS)
            for r, k in zip(*np.nonzero(t.reason)):
                out.append(
                    Change(
                        _plain(t.video),
                        _plain(t.track_id),
                        int(t.frames[r]),
                        int(t.annotations[r]),
                        t.layout.names[k],
                        REASONS[t.reason[r, k]],
                        tuple(map(float, t.original[r, k, :2])),
                        tuple(map(float, after[r, k])),
                        None if np.isnan(conf[r, k]) else round(float(conf[r, k]), 3),
                    )
                )
        return out

    @property
    def corrected(self) -> int:
        """Keypoints moved as outliers or swaps."""
        return sum(int(np.isin(t.reason, (OUTLIER, SWAP)).sum()) for t in self.annotations.tracks)

    @property
    def smoothed(self) -> int:
        """Keypoints moved by the smoothing only."""
        return sum(int((t.reason == SMOOTHED).sum()) for t in self.annotations.tracks)

    @property
    def document(self) -> Any:
        """The corrected JSON document (a copy: the one read is left as it was), as :func:`write` writes it."""
        from jarfix.adapters import writeback

        doc = copy.deepcopy(self.annotations.document)
        writeback.apply_tracks(
            doc if isinstance(doc, list) else doc.get("annotations", []), self.annotations.tracks, self.recompute_bbox
        )
        return doc


def _plain(v):
    return v.item() if isinstance(v, np.generic) else v


NO_SMOOTHING = {"smooth_cap": 0.0, "final_smoothing": 0}  # the fix options of smooth=False (--no-smooth)


def _options(smooth: bool, options: dict) -> dict:
    if not smooth:
        options = {**options, **NO_SMOOTHING}
    return options


def fix_all(
    documents: Sequence[AnnotationSet],
    profile: str = profiles.AUTO,
    *,
    settings: Settings | None = None,
    smooth: bool = True,
    pool=None,
    workers: int = 1,
    progress: bool = False,
    **options,
) -> list[Fixed]:
    """:func:`fix` for several documents at once.

    Their tracks go through the refiner together (faster than one by one), each document with its own
    profile. The documents' tracks are refined in place.

    Parameters
    ----------
    documents : sequence of AnnotationSet
    profile, smooth, **options
        As for :func:`fix`.
    settings : jarfix.settings.Settings, optional
        The run's settings before the profile (method, mode, fps, window, ...); default ``Settings()``.
    pool, workers, progress
        Worker processes sharing out a large batch, and a progress bar (as the command uses them).

    Returns
    -------
    list of Fixed
    """
    from jarfix.batch import runner

    if profile not in profiles.CHOICES:
        raise InputError(f"unknown profile {profile!r}; choose from {', '.join(profiles.CHOICES)}")
    base = settings if settings is not None else Settings()
    explicit = _options(smooth, options)
    for name in profiles.PROFILES:  # the options are checked before anything is refined
        try:
            profiles.settings_for(base, name, explicit)
        except ValueError as e:
            raise InputError(str(e)) from None
    done = runner.refine_files(list(documents), base, profile, tuple(explicit.items()), pool, workers, progress)
    return [Fixed(annset, p, why, results) for annset, (p, why, results) in zip(documents, done)]


def fix(
    document: AnnotationSet | str | os.PathLike,
    profile: str = profiles.AUTO,
    *,
    smooth: bool = True,
    method: str = "jar",
    mode: str = "fix",
    fps: float | None = None,
    window: int | None = None,
    stride: int | None = None,
    images: str | os.PathLike | None = None,
    **options,
) -> Fixed:
    """Fix a whole document: wrong keypoints and left/right swaps put back, jitter smoothed.

    Parameters
    ----------
    document : AnnotationSet, str or path-like
        What :func:`read` returned (its tracks are refined in place: each keeps the keypoints as read in
        ``original``), or a file to read (its format detected).
    profile : {"auto", "annotations", "detector"}, default "auto"
        "annotations": change only wrong keypoints, smooth the rest by at most 3 % of the person's size;
        "detector": pose-estimator output, confidences used, every keypoint smoothed; "auto": detector
        for a results list or a file with per-keypoint confidences.
    smooth : bool, default True
        False: fix the errors only, smooth nothing (the command's ``--no-smooth``).
    method, mode : str
        As the command's ``--method`` (default "jar") and ``--mode`` ("fix", "smooth" or "flag").
    fps, window, stride : optional
        The refiner's settings (default 30 fps, the shipped window of 100 frames, stride 50).
    images : str or path-like, optional
        The ground truth of a results list, where ``document`` is a path.
    **options
        Fix settings over the profile's values, by their names in ``jarfix.settings.Settings``
        (``outlier_threshold=0.1``, ``smooth_cap=0.02``, ...).

    Returns
    -------
    Fixed
        The corrected document (``.document``, or :func:`write` it), its ``changes`` with their reasons and
        confidences, and the profile chosen.

    Examples
    --------
    >>> fixed = fix(read("examples/walk_posetrack18.json"), smooth=False)
    >>> fixed.profile, fixed.corrected, fixed.smoothed
    ('annotations', 12, 0)
    >>> sorted({c.reason for c in fixed.changes})
    ['outlier', 'swap']
    """
    if not isinstance(document, AnnotationSet):
        document = read(document, images=images)
    settings = Settings(method=method, mode="fix" if mode == "flag" else mode, fps=fps, window=window, stride=stride)
    return fix_all([document], profile, settings=settings, smooth=smooth, **options)[0]


@dataclass
class Refined:
    """What :func:`refine_arrays` returns.

    Attributes
    ----------
    keypoints : numpy.ndarray
        (frames, K, 2) the corrected coordinates (unannotated keypoints as given).
    reason : numpy.ndarray
        (frames, K) why each keypoint moved: "unchanged", "smoothed", "outlier" or "swap".
    profile : str
        The profile that ran.
    """

    keypoints: np.ndarray
    reason: np.ndarray
    profile: str

    @property
    def moved(self) -> np.ndarray:
        """(frames, K) True where the keypoint moved."""
        return self.reason != "unchanged"


def refine_arrays(
    keypoints: np.ndarray,
    mask: np.ndarray | None = None,
    confidence: np.ndarray | None = None,
    layout: str | Layout | Sequence[str] = "coco17",
    fps: float = DEFAULT_FPS,
    frames: np.ndarray | None = None,
    profile: str | None = None,
    *,
    smooth: bool = True,
    **options,
) -> Refined:
    """Refine one person's keypoints held in numpy (MMPose, sleap-io, DeepLabCut, ...).

    Parameters
    ----------
    keypoints : array_like
        (frames, K, 2) x, y in pixels, or (frames, K, 3) with a visibility or a confidence third; NaN where
        a keypoint is missing.
    mask : array_like of bool, optional
        (frames, K) True where the keypoint is annotated (default: finite and, with a third column, > 0).
    confidence : array_like, optional
        (frames, K) detector confidences in [0, 1]: the detector profile then weighs by them.
    layout : {"coco17", "posetrack18", "penn13"}, Layout or sequence of str, default "coco17"
        The keypoints' names (left/right by name) and skeleton; a sequence of names gives no skeleton.
    fps : float, default 30
        The frame rate.
    frames : array_like of int, optional
        Each row's frame number (increasing; gaps where the person is missing); default 0, 1, 2, ...
    profile : {"annotations", "detector"}, optional
        Default: "detector" with ``confidence``, else "annotations".
    smooth : bool, default True
        False: fix the errors only, smooth nothing.
    **options
        Fix settings over the profile's values (as for :func:`fix`).

    Returns
    -------
    Refined
        ``keypoints`` (frames, K, 2), ``reason`` (frames, K) and the profile.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.arange(60.0)
    >>> xy = np.stack([np.stack([100 + 2 * t + 10 * k, 200 + np.sin(t / 5) * 5 + 30 * k], -1)
    ...                for k in range(13)], 1)
    >>> xy[30, 5] += 80                                    # a wrong left wrist
    >>> out = refine_arrays(xy, layout="penn13", smooth=False)
    >>> str(out.reason[30, 5]), int(out.moved.sum())
    ('outlier', 1)
    """
    from jarfix import pipeline

    kp = np.asarray(keypoints, dtype=float)
    if kp.ndim != 3 or kp.shape[-1] not in (2, 3):
        raise InputError(f"keypoints must be (frames, K, 2) or (frames, K, 3), got shape {kp.shape}")
    lay = _layout(layout)
    if kp.shape[1] != lay.num_keypoints:
        raise InputError(f"keypoints have {kp.shape[1]} keypoints per frame, the layout {lay.num_keypoints}")
    observed = np.isfinite(kp[..., :2]).all(axis=-1)
    if mask is not None:
        observed &= _shaped(mask, kp.shape[:2], "mask").astype(bool)
    elif kp.shape[-1] == 3:
        observed &= np.nan_to_num(kp[..., 2]) > 0
    conf = None if confidence is None else np.nan_to_num(_shaped(confidence, kp.shape[:2], "confidence"))
    rows = np.arange(len(kp)) if frames is None else _shaped(frames, kp.shape[:1], "frames").astype(np.int64)
    if len(rows) > 1 and np.any(np.diff(rows) <= 0):
        raise InputError("frames must increase")
    data = np.zeros(kp.shape[:2] + (3,))
    data[..., :2] = np.where(observed[..., None], kp[..., :2], 0.0)
    data[..., 2] = np.where(observed, 2.0, 0.0)
    track = Track(0, 0, rows, data, np.arange(len(kp)), lay, confidence=conf)
    name = profile or ("detector" if conf is not None else "annotations")
    if name not in profiles.PROFILES:
        raise InputError(f"unknown profile {name!r}; choose from {', '.join(profiles.PROFILES)}")
    try:
        settings = profiles.settings_for(Settings(fps=fps), name, _options(smooth, options))
    except ValueError as e:
        raise InputError(str(e)) from None
    pipeline.refine_tracks([track], settings)
    out = np.where(observed[..., None], track.keypoints[..., :2], kp[..., :2])
    return Refined(out, np.asarray(REASONS, dtype=object)[track.reason].astype(str), name)


def _layout(layout) -> Layout:
    if isinstance(layout, Layout):
        return layout
    if isinstance(layout, str):
        if layout not in LAYOUTS:
            raise InputError(f"unknown layout {layout!r}; give a Layout, keypoint names or one of {', '.join(LAYOUTS)}")
        return LAYOUTS[layout]
    return Layout(tuple(str(n) for n in layout))


def _shaped(value, shape: tuple, what: str) -> np.ndarray:
    arr = np.asarray(value)
    if arr.shape != shape:
        raise InputError(f"{what} must have shape {shape}, got {arr.shape}")
    return arr
