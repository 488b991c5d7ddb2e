"""The file formats jarfix reads, told apart: a document's format detected, a file read in the format given
(refused where it plainly is the other) or detected (jarfix.api re-exports :func:`read` and :func:`detect_format`)."""

from __future__ import annotations

import os
from typing import Any

from jarfix.errors import InputError
from jarfix.tracks import AnnotationSet

FORMATS = ("posetrack", "coco")
# what only PoseTrack's files carry: its images' labelling fields, its annotations' head box, its head keypoints
POSETRACK_IMAGE_KEYS = ("is_labeled", "nframes")
POSETRACK_KEYPOINTS = ("head_bottom", "head_top")


def detect_format(document: Any) -> str | None:
    """The format of a parsed JSON document: ``"posetrack"``, ``"coco"`` or None (no keypoint annotation
    document: a results list, whose format is its ground truth's, a file of boxes only, any other JSON).

    A document is PoseTrack's where its images carry ``is_labeled`` or ``nframes``, its annotations
    ``bbox_head``, or its keypoints ``head_bottom``/``head_top``; any other object with ``images`` and
    keypoints (in ``categories`` or ``annotations``: a results list's ground truth too) is COCO-style.

    Examples
    --------
    >>> person = {"id": 1, "name": "person", "keypoints": ["head", "left_shoulder", "right_shoulder"]}
    >>> detect_format({"images": [{"id": 1, "video_id": 3, "frame_id": 0}], "annotations": [], "categories": [person]})
    'coco'
    >>> detect_format({"images": [{"id": 1, "vid_id": "3", "nframes": 9}], "annotations": [], "categories": [person]})
    'posetrack'
    """
    if not isinstance(document, dict) or not isinstance(document.get("images"), list):
        return None

    def dicts(key):
        value = document.get(key)
        return (d for d in value if isinstance(d, dict)) if isinstance(value, list) else iter(())

    if not any("keypoints" in d for key in ("categories", "annotations") for d in dicts(key)):
        return None  # boxes only: nothing to refine, in either format
    if (
        any(k in image for image in dicts("images") for k in POSETRACK_IMAGE_KEYS)
        or any("bbox_head" in a for a in dicts("annotations"))
        or any(
            isinstance(c.get("keypoints"), list) and any(n in c["keypoints"] for n in POSETRACK_KEYPOINTS)
            for c in dicts("categories")
        )
    ):
        return "posetrack"
    return "coco"


_NAMES = {"posetrack": "a PoseTrack file", "coco": "a COCO-style file"}


def read(
    path: str | os.PathLike,
    format: str | None = None,
    *,
    images: str | os.PathLike | None = None,
    annotations_only: bool = False,
    large: bool = False,
) -> AnnotationSet:
    """Read an annotation file.

    Parameters
    ----------
    path : str or path-like
        A PoseTrack18/21 file, a COCO-style keypoint file, or a COCO results list.
    format : {"posetrack", "coco"}, optional
        Read it as this format; a file that is plainly the other format is refused. Default: detected
        (:func:`detect_format`; a results list follows its ground truth, ``images``).
    images : str or path-like, optional
        The ground truth giving a results list's frames and keypoint layout.
    annotations_only : bool, default False
        Refuse a JSON file that is no annotation file (else it is read with no tracks, to be copied).
    large : bool, default False
        A file of LARGE_READ_BYTES or more (jarfix.settings) is read without its parsed document
        (jarfix.adapters.jsonlarge): the AnnotationSet's document then holds no images or annotations
        (what the command's write needs, not a report's).

    Returns
    -------
    AnnotationSet
        The parsed document (kept for byte-exact writing) and its tracks, one per person and video.

    Raises
    ------
    jarfix.errors.InputError
        One line naming the file (and the JSON path) and what is wrong.

    Examples
    --------
    >>> doc = read("examples/walk_posetrack18.json")
    >>> doc.format, len(doc.tracks), doc.num_poses
    ('posetrack', 2, 92)
    """
    from jarfix.adapters import jsonlarge
    from jarfix.adapters.jsonio import load_json
    from jarfix.settings import LARGE_READ_BYTES

    if format is not None and format not in FORMATS:
        raise InputError(f"unknown format {format!r} (posetrack or coco)")
    try:
        large = large and os.path.getsize(path) >= LARGE_READ_BYTES
    except OSError:
        large = False  # the read says why
    if large:
        try:
            annset = _read(path, format, images, annotations_only, jsonlarge.load)
        except jsonlarge.Fallback:
            pass
        else:
            annset.style.pop("keypoints")  # in the tracks now
            for track in annset.tracks:  # their copies as read, now that the file's array is let go
                track.original = track.original.copy()
            if isinstance(annset.document, dict):
                annset.document["images"] = annset.document["annotations"] = []  # what reading used
            return annset
    return _read(path, format, images, annotations_only, load_json)


def _read(path, format: str | None, images, annotations_only: bool, load) -> AnnotationSet:
    from jarfix.adapters import adapter_for, cocolike
    from jarfix.adapters.jsonio import load_json

    document, style = load(path)
    found = detect_format(document)
    if found is None and format is None and isinstance(document, list) and images is not None:
        found = detect_format(load_json(images)[0])
    if format is not None and found is not None and found != format:
        raise InputError(f"{_NAMES[found]}, not {_NAMES[format]}: use jarfix {found}", str(path))
    fmt = format or found or "coco"
    annset = cocolike.read_document(str(path), fmt, document, style, adapter_for(fmt).CONVENTIONS, images)
    if annotations_only and not annset.tracks and annset.notes and annset.notes[-1].endswith("copied unchanged"):
        raise InputError(annset.notes[-1].removesuffix(": copied unchanged") + ": nothing to refine", str(path))
    return annset


def detect_file(path: str | os.PathLike, images: str | os.PathLike | None = None) -> str | None:
    """The format of a file, or of a folder's first annotation file (None if none tells)."""
    from pathlib import Path

    from jarfix.adapters.jsonio import load_json
    from jarfix.batch import files

    src = Path(path)
    for candidate in files.json_files(src).files if src.is_dir() else [src]:
        try:
            doc = load_json(candidate)[0]
            found = detect_format(doc)
            if found is None and isinstance(doc, list) and images is not None:
                found = detect_format(load_json(images)[0])
        except (InputError, OSError):
            continue  # the read that follows says what is wrong with it
        if found is not None:
            return found
    return None
