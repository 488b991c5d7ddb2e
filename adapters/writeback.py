"""Writing a document back: the tracks' changed coordinates into its annotations, then the file,
every byte but the changed numbers as it was read (jarfix.adapters.jsonsplice for files json.dumps would lay
out otherwise)."""

from __future__ import annotations

import hashlib
import os
from typing import Any

import numpy as np

from jarfix.adapters.cocolike import is_number
from jarfix.adapters.jsonio import dump_json, load_json, serialize, write_text_atomic
from jarfix.adapters.jsonsplice import member_spans, spliced
from jarfix.errors import InputError
from jarfix.tracks import COORD_DECIMALS, AnnotationSet, Track


def apply_tracks(
    annotations: list, tracks: list[Track], recompute_bbox: bool = False, moves: list | None = None
) -> int:
    """Write the tracks' coordinates into the annotations where they moved (an x or a y of its own:
    the other keeps its value and spelling; ``moves``: each track's Track.moved_coordinates, if known).
    Returns the keypoints changed."""
    changed_total = 0
    for n, track in enumerate(tracks):
        if len(track) == 0:
            continue
        old = track.original
        coordinates = track.moved_coordinates() if moves is None else moves[n]
        written = np.where(coordinates, np.round(track.keypoints[..., :2], COORD_DECIMALS), old[..., :2])
        changed = coordinates.any(axis=-1)
        changed_total += int(changed.sum())
        _write_changed(annotations, track.annotations, written, coordinates)
        if recompute_bbox:
            annotated = old[..., 2] > 0
            for r in np.flatnonzero(changed.any(axis=1)).tolist():
                _rescale_box(annotations[track.annotations[r]], old[r, annotated[r], :2], written[r, annotated[r]])
    return changed_total


def _write_changed(annotations: list, rows_of: np.ndarray, new_xy: np.ndarray, changed: np.ndarray) -> None:
    """The ``changed`` (T, K, 2) coordinates of ``new_xy`` (T, K, 2) into the annotations (row t of the
    track: ``annotations[rows_of[t]]``), as Python floats. A pose whose coordinates all changed (the
    usual case: smoothing moves them all) takes two slice assignments, not two per keypoint."""
    k = changed.shape[1]
    rest = changed.copy()  # what is written coordinate by coordinate
    every = np.flatnonzero(changed.all(axis=(1, 2)))
    for r, x, y in zip(every.tolist(), new_xy[every, :, 0].tolist(), new_xy[every, :, 1].tolist()):
        kp = annotations[rows_of[r]]["keypoints"]
        if len(kp) == 3 * k:
            kp[0::3], kp[1::3] = x, y
            rest[r] = False
    rows, cols, axes = np.nonzero(rest)
    for r, j, c, v in zip(rows.tolist(), cols.tolist(), axes.tolist(), new_xy[rows, cols, axes].tolist()):
        annotations[rows_of[r]]["keypoints"][3 * j + c] = v


BOX_DECIMALS = 2  # a rescaled bbox and area are written with this many decimals


def _rescale_box(ann: dict, old_xy: np.ndarray, new_xy: np.ndarray) -> None:
    """Move and scale the box as the keypoints' extent moved, keeping the annotator's margin. A value that
    moves less than the written precision keeps its value and spelling (a box whose keypoints' extent
    did not move stays as it was), and a box beyond a float's range is left alone."""
    box, area = ann.get("bbox"), ann.get("area")
    if not (isinstance(box, list) and len(box) == 4 and all(is_number(v) for v in box)) or len(old_xy) < 2:
        return
    lo0, hi0 = old_xy.min(0), old_xy.max(0)
    lo1, hi1 = new_xy.min(0), new_xy.max(0)
    if (lo0 == lo1).all() and (hi0 == hi1).all():
        return
    try:
        x, y, w, h = (float(v) for v in box)
        area_before = float(area) if is_number(area) else None
    except OverflowError:  # an integer beyond a float
        return
    with np.errstate(over="ignore", invalid="ignore"):
        scale = np.where(hi0 - lo0 > 0, (hi1 - lo1) / np.maximum(hi0 - lo0, 1e-9), 1.0)
        rescaled = [lo1[0] + (x - lo0[0]) * scale[0], lo1[1] + (y - lo0[1]) * scale[1], w * scale[0], h * scale[1]]
        area_after = None if area_before is None else area_before * scale[0] * scale[1]
    if not np.isfinite(rescaled).all() or (area_after is not None and not np.isfinite(area_after)):
        return
    ann["bbox"] = [_written(before, after) for before, after in zip(box, rescaled)]
    if area_after is not None:
        ann["area"] = _written(area, area_after)


def _written(before, after: float):
    """``after`` as written (BOX_DECIMALS), or ``before`` itself where that would not show."""
    return before if abs(after - float(before)) < 0.5 * 10.0**-BOX_DECIMALS else round(float(after), BOX_DECIMALS)


WRITTEN_MEMBERS = ("keypoints", "bbox", "area")  # what the write-back can change in an annotation


def write_set(annset: AnnotationSet, path: str | os.PathLike, recompute_bbox: bool = False, apply: bool = True) -> int:
    """Write ``annset`` back with its tracks' keypoints; returns the number of keypoints changed.
    With ``apply=False``, or where nothing changed, the file's own bytes are written. A file that
    json.dumps writes as it was read is written by it; any other (jarfix.adapters.jsonsplice) gets the changed
    numbers written into its own bytes, every other byte as read."""
    moves = [t.moved_coordinates() for t in annset.tracks]
    changed = sum(int(m.any(axis=-1).sum()) for m in moves)
    if "large" in annset.style:  # read without its document (jarfix.adapters.jsonlarge)
        from jarfix.adapters import jsonlarge

        try:
            jsonlarge.write(annset, path, moves, apply)
            return changed
        except jsonlarge.Fallback:  # the whole document, then written as any other
            source = annset.style["large"]
            annset.document, annset.style = load_json(source["path"])
            if hashlib.sha256(annset.style["raw"]).digest() != source["sha256"]:
                raise InputError(jsonlarge.CHANGED, source["path"]) from None
    doc, raw = annset.document, annset.style.get("raw")
    annotations = doc if isinstance(doc, list) else doc.get("annotations", [])
    if raw is not None and (not apply or changed == 0):
        write_text_atomic(path, raw)
        return changed
    if not apply:
        dump_json(doc, path, annset.style)
        return changed
    try:
        as_read = raw is None or serialize(doc, annset.style) == raw
    except InputError:  # json.dumps cannot write it (1e999, a lone surrogate): the bytes can still be kept
        as_read = False
    before = None if as_read else _members_before(annotations, annset.tracks, moves)
    apply_tracks(annotations, annset.tracks, recompute_bbox, moves)
    out = None if as_read else _with_changed_members(raw, doc, annotations, before)
    if out is None:
        if not as_read:  # the splice could not be checked against the document (not seen in testing): said
            annset.notes.append(
                "written in json.dumps' layout: the changed numbers could not be placed in the file's own bytes"
            )
        dump_json(doc, path, annset.style)
    else:
        write_text_atomic(path, out)
    return changed


def _members_before(annotations: list, tracks: list[Track], moves: list) -> dict[int, dict]:
    """The WRITTEN_MEMBERS of each annotation whose keypoints are about to change (``moves``: each
    track's Track.moved_coordinates), as they are now."""
    before = {}
    for track, moved in zip(tracks, moves):
        if len(track):
            for i in track.annotations[moved.any(axis=(1, 2))].tolist():
                ann = annotations[i]
                before[i] = {
                    m: list(v) if isinstance(v, list) else v for m in WRITTEN_MEMBERS if (v := ann.get(m)) is not None
                }
    return before


def _with_changed_members(raw: bytes, doc: Any, annotations: list, before: dict[int, dict]) -> bytes | None:
    """``raw`` with the changed members of the annotations written in (jarfix.adapters.jsonsplice); None where
    the bytes do not hold the annotations as the document does."""
    spans = member_spans(raw, None if isinstance(doc, list) else "annotations", WRITTEN_MEMBERS)
    if spans is None or len(spans) != len(annotations):
        return None
    edits = []
    for i, members in before.items():
        where = spans[i]
        for m, old in members.items():
            new = annotations[i].get(m)
            if new != old:
                if where is None or m not in where:
                    return None
                edits.append((*where[m], old, new))
    return spliced(raw, edits)
