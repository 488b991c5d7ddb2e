"""What PoseTrack and COCO-video documents share: images, annotations, categories with keypoints.

Reading validates the document, groups annotations into per-person tracks and keeps the document
itself (and its bytes) for the write-back (jarfix.adapters.writeback).
"""

from __future__ import annotations

import os
import sys
from collections import defaultdict
from collections.abc import Hashable, Sequence
from dataclasses import dataclass
from itertools import chain
from typing import Any

import numpy as np

from jarfix.adapters.jsonio import collector_paused, load_json
from jarfix.adapters.linking import link_poses
from jarfix.errors import InputError, ResultsNeedImages
from jarfix.tracks import AnnotationSet, Layout, Track, image_sizes


@dataclass(frozen=True)
class Conventions:
    """Where a format keeps the video, the frame and the track of each annotation."""

    video_keys: tuple[str, ...]
    frame_keys: tuple[str, ...]
    track_keys: tuple[str, ...]
    require_video: bool = False


MAX_FRAME = 2**53  # frame numbers from this on (or from minus this down) do not all survive a float: refused
MAX_FLOAT = sys.float_info.max
MAX_COORDINATE = 1e7  # px: a keypoint further out is no image position (and would overflow the geometry)


def is_number(v: Any) -> bool:
    return type(v) in (int, float)


ID_TYPES = frozenset((int, float, str))  # what an id or key (image, annotation, category, video, track) may be


def bad_id(value: Any, source: str, path: str) -> InputError:
    return InputError(f"must be a number or a string, got {_json_type(value)}", source, path)


def _json_type(value: Any) -> str:
    return {dict: "an object", list: "a list", bool: "true/false", type(None): "null"}.get(type(value), repr(value))


def require_list(doc: dict, key: str, source: str) -> list:
    if key not in doc:
        raise InputError(f"missing '{key}'", source)
    value = doc[key]
    if not isinstance(value, list):
        raise InputError(f"'{key}' must be a list, got {type(value).__name__}", source, key)
    return value


def _first_key(d: dict, keys: Sequence[str]) -> Any:
    for k in keys:
        if k in d:
            return d[k]
    return None


def read_layouts(categories: list, source: str) -> dict[Hashable, Layout]:
    layouts = {}
    for i, cat in enumerate(categories):
        if not isinstance(cat, dict):
            raise InputError("must be an object", source, f"categories[{i}]")
        if "keypoints" not in cat:
            continue
        names = cat["keypoints"]
        if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
            raise InputError("must be a non-empty list of keypoint names", source, f"categories[{i}].keypoints")
        skeleton = cat.get("skeleton") or []
        if not isinstance(skeleton, list) or not all(
            isinstance(e, list) and len(e) == 2 and all(type(v) is int for v in e) for e in skeleton
        ):
            raise InputError("must be a list of [a, b] keypoint numbers", source, f"categories[{i}].skeleton")
        if "id" in cat and type(cat["id"]) not in ID_TYPES:
            raise bad_id(cat["id"], source, f"categories[{i}].id")
        if cat.get("id") in layouts:
            raise InputError(f"duplicate id {cat.get('id')!r}", source, f"categories[{i}].id")
        layouts[cat.get("id")] = Layout.from_category(cat)
    if not layouts:
        raise InputError("no category declares 'keypoints'", source, "categories")
    return layouts


def index_images(images: list, source: str) -> dict[Hashable, int]:
    by_id: dict[Hashable, int] = {}
    for i, img in enumerate(images):
        if not isinstance(img, dict):
            raise InputError("must be an object", source, f"images[{i}]")
        if "id" not in img:
            raise InputError("missing 'id'", source, f"images[{i}]")
        iid = img["id"]
        if type(iid) not in ID_TYPES:
            raise bad_id(iid, source, f"images[{i}].id")
        if iid in by_id:
            raise InputError(f"duplicate id {iid!r} (also images[{by_id[iid]}])", source, f"images[{i}].id")
        by_id[iid] = i
    return by_id


def _frame_number(img: dict, value: Any, conv: Conventions, source: str, i: int) -> int:
    """An image's frame number where its video has them: an integer (5.0 counts as 5)."""
    key = next((k for k in conv.frame_keys if k in img), conv.frame_keys[0])
    if value is None:
        what = f"'{key}' is null" if key in img else f"missing '{key}'"
        raise InputError(
            f"{what} (other images of the video have a frame number)",
            source,
            f"images[{i}].{key}" if key in img else f"images[{i}]",
        )
    if type(value) is float and value.is_integer():
        return int(value)
    if type(value) is not int:
        raise InputError(f"a frame number must be an integer, got {value!r}", source, f"images[{i}].{key}")
    return value


def frame_positions(images: list, conv: Conventions, source: str) -> tuple[list, np.ndarray]:
    """The video of each image and its frame index within that video (gaps kept)."""
    videos: list = []
    for i, img in enumerate(images):
        video = _first_key(img, conv.video_keys)
        if video is None:
            if conv.require_video:
                raise InputError(f"missing '{conv.video_keys[0]}'", source, f"images[{i}]")
            video = os.path.dirname(str(img.get("file_name", "")))
        elif type(video) not in ID_TYPES:
            raise bad_id(video, source, f"images[{i}].{next(k for k in conv.video_keys if k in img)}")
        videos.append(video)
    frames = np.zeros(len(images), dtype=np.int64)
    members: dict[Hashable, list[int]] = defaultdict(list)
    for i, v in enumerate(videos):
        members[v].append(i)
    for idx in members.values():
        raw = [_first_key(images[i], conv.frame_keys) for i in idx]
        if any(r is not None for r in raw):  # frame numbers, then every image of the video has an integer one
            raw = [_frame_number(images[i], r, conv, source, i) for i, r in zip(idx, raw)]
        if all(type(r) is int for r in raw):
            far = next((i for i, r in zip(idx, raw) if abs(r) >= MAX_FRAME), None)
            if far is not None:
                key = next(k for k in conv.frame_keys if k in images[far])
                raise InputError(
                    f"frame number {images[far][key]} is out of range (must be below 2^53)",
                    source,
                    f"images[{far}].{key}",
                )
            frames[idx] = np.asarray(raw, dtype=np.int64) - min(raw)
        else:  # no usable frame numbers: the order of the file names is the order of the frames
            order = sorted(idx, key=lambda i: (str(images[i].get("file_name", "")), i))
            frames[order] = np.arange(len(order))
    return videos, frames


def parse_keypoints(
    annotations: list, rows: list[int], num: int, source: str, prefix: str, booleans: bool = True
) -> np.ndarray:
    """(len(rows), num, 3) float array; validated: right length, numbers only, finite. ``booleans``:
    whether the document can hold true/false (jarfix.adapters.jsonio's style says; without any, numpy's
    array of the values is checked, not each value's type: 0.1 s on a 100,000-pose file)."""
    lists = [annotations[i]["keypoints"] for i in rows]
    try:
        # true/false would pass as 1/0 and ints beyond 64 bits as objects: numbers only
        ok = all(type(kp) is list for kp in lists) and (
            not booleans or set(map(type, chain.from_iterable(lists))) <= {int, float}
        )
        arr = np.array(lists) if ok else None
        ok = ok and arr.ndim == 2 and arr.shape[1] == 3 * num and arr.dtype.kind in "if"
    except (ValueError, TypeError, OverflowError):
        ok = False
    if not ok:
        for i, kp in zip(rows, lists):
            path = f"{prefix}[{i}].keypoints"
            if not isinstance(kp, list):
                raise InputError(f"must be a list, got {type(kp).__name__}", source, path)
            if len(kp) != 3 * num:
                raise InputError(f"expected {3 * num} numbers ({num} keypoints x 3), got {len(kp)}", source, path)
            bad = next((j for j, v in enumerate(kp) if not is_number(v)), None)
            if bad is not None:
                raise InputError(f"value {bad} is {kp[bad]!r}, not a number", source, path)
            far = next((j for j, v in enumerate(kp) if j % 3 < 2 and abs(v) > MAX_COORDINATE), None)
            if far is not None:  # an integer beyond 64 bits, which numpy could not put in a number array
                raise InputError(
                    f"value {far} is {kp[far]!r}: a coordinate beyond {MAX_COORDINATE:.0e} px", source, path
                )
            huge = next((j for j, v in enumerate(kp) if type(v) is int and abs(v) >= 2**63), None)
            if huge is not None:  # a visibility flag as large
                raise InputError(f"value {huge} is {kp[huge]!r}: beyond a 64-bit number", source, path)
        raise InputError("keypoints are not numbers", source, prefix)
    arr = arr.astype(np.float64, copy=False).reshape(len(rows), num, 3)
    far = np.abs(arr[..., :2]) > MAX_COORDINATE
    if far.any():
        r, k, c = np.argwhere(far)[0]
        raise InputError(
            f"value {3 * k + c} is {lists[r][3 * k + c]!r}: a coordinate beyond {MAX_COORDINATE:.0e} px",
            source,
            f"{prefix}[{rows[r]}].keypoints",
        )
    return arr


def read_document(
    source: str, fmt: str, doc: Any, style: dict, conv: Conventions, images: str | os.PathLike | None = None
) -> AnnotationSet:
    """An annotation document (an object), or a results list whose frames come from ``images``."""
    with collector_paused():  # the tracks' new objects hold no cycles either (jarfix.adapters.jsonio.collector_paused)
        return _read_document(source, fmt, doc, style, conv, images)


def _read_document(
    source: str, fmt: str, doc: Any, style: dict, conv: Conventions, images: str | os.PathLike | None
) -> AnnotationSet:
    if isinstance(doc, list):
        return _read_results(source, fmt, doc, style, conv, images)
    if not isinstance(doc, dict):
        raise InputError(
            f"top level must be an object with 'images' and 'annotations', got {type(doc).__name__}", source
        )
    if not any(key in doc for key in ("images", "annotations", "categories")):  # a dataset's metadata, splits, ...
        return passed_through(
            source, fmt, doc, style, "not an annotation file (no 'images', 'annotations' or 'categories')"
        )
    image_list = require_list(doc, "images", source)
    annotations = require_list(doc, "annotations", source)
    categories = require_list(doc, "categories", source)
    if not any(isinstance(c, dict) and "keypoints" in c for c in categories) and not any(
        isinstance(a, dict) and "keypoints" in a for a in annotations
    ):
        return passed_through(source, fmt, doc, style, "no keypoints in this file (boxes only?)")
    return build_set(source, fmt, doc, style, image_list, annotations, categories, conv)


def passed_through(source: str, fmt: str, doc: Any, style: dict, why: str) -> AnnotationSet:
    """A JSON file with nothing to refine: no tracks, so it is written back as it was read, and says why."""
    return AnnotationSet(source, fmt, doc, Layout(()), [], style, [f"{why}: copied unchanged"])


def _read_results(
    source: str, fmt: str, results: list, style: dict, conv: Conventions, images: str | os.PathLike | None
) -> AnnotationSet:
    if not any(isinstance(r, dict) for r in results):  # a list of names, numbers, ... (a split file, say)
        return passed_through(source, fmt, results, style, "not an annotation file (a list that holds no objects)")
    bad = next((i for i, r in enumerate(results) if not isinstance(r, dict)), None)
    if bad is not None:
        raise InputError(f"a results list must hold objects, got {type(results[bad]).__name__}", source, f"[{bad}]")
    if not any("keypoints" in r for r in results):  # box detections: nothing to refine
        return passed_through(source, fmt, results, style, "no keypoints in this results list")
    if images is None:
        raise ResultsNeedImages("a results list needs --images GT.json to know its frames and keypoint layout", source)
    gt, _ = load_json(images)
    if not isinstance(gt, dict):
        raise InputError("top level must be an object with 'images' and 'categories'", str(images))
    image_list = require_list(gt, "images", str(images))
    categories = require_list(gt, "categories", str(images))
    annset = build_set(
        source,
        fmt,
        results,
        style,
        image_list,
        results,
        categories,
        conv,
        prefix="",
        ids_required=False,
        images_source=str(images),
    )
    annset.images = image_list
    return annset


def build_set(
    source: str,
    fmt: str,
    document: Any,
    style: dict,
    images: list,
    annotations: list,
    categories: list,
    conv: Conventions,
    prefix: str = "annotations",
    ids_required: bool = True,
    images_source: str | None = None,
) -> AnnotationSet:
    """The AnnotationSet of ``annotations`` over ``images`` and ``categories``; ``images_source``: the file
    that holds those two where it is not ``source`` (a results list's ground truth), for the messages."""
    where = images_source or source
    layouts = read_layouts(categories, where)
    image_index = index_images(images, where)
    videos, frames = frame_positions(images, conv, where)
    default_cat = next(iter(layouts)) if len(layouts) == 1 else None

    rows_by_cat: dict[Hashable, list[int]] = defaultdict(list)
    ann_ids: dict[Hashable, int] = {}
    for i, ann in enumerate(annotations):
        path = f"{prefix}[{i}]"
        if not isinstance(ann, dict):
            raise InputError("must be an object", source, path)
        if ids_required or "id" in ann:
            if "id" not in ann:
                raise InputError("missing 'id'", source, path)
            aid = ann["id"]
            if type(aid) not in ID_TYPES:
                raise bad_id(aid, source, f"{path}.id")
            if aid in ann_ids:
                raise InputError(f"duplicate id {aid!r} (also {prefix}[{ann_ids[aid]}])", source, f"{path}.id")
            ann_ids[aid] = i
        if "image_id" not in ann:
            raise InputError("missing 'image_id'", source, path)
        if type(ann["image_id"]) not in ID_TYPES:
            raise bad_id(ann["image_id"], source, f"{path}.image_id")
        if ann["image_id"] not in image_index:
            raise InputError(f"image_id {ann['image_id']!r} is not in 'images'", source, f"{path}.image_id")
        cat = ann.get("category_id", default_cat)
        if type(cat) not in ID_TYPES and "category_id" in ann:
            raise bad_id(cat, source, f"{path}.category_id")
        if cat not in layouts:
            if "keypoints" in ann:
                raise InputError(f"category_id {cat!r} declares no keypoints", source, f"{path}.category_id")
            continue  # an annotation of another kind (a box, a crowd region): not ours to change
        if "keypoints" not in ann:
            raise InputError("missing 'keypoints'", source, path)
        rows_by_cat[cat].append(i)

    tracks: list[Track] = []
    notes: list[str] = []
    confidences = None
    for cat, rows in rows_by_cat.items():
        layout = layouts[cat]
        if style.get("keypoints") is None:
            kps = parse_keypoints(annotations, rows, layout.num_keypoints, source, prefix, style.get("booleans", True))
        else:  # read with the document (jarfix.adapters.jsonlarge)
            from jarfix.adapters.jsonlarge import preparsed

            kps = preparsed(style["keypoints"], rows, layout.num_keypoints, MAX_COORDINATE)
        img_rows = np.array([image_index[annotations[i]["image_id"]] for i in rows], dtype=np.int64)
        video = [videos[j] for j in img_rows]
        frame = frames[img_rows]
        track_ids = [_first_key(annotations[i], conv.track_keys) for i in rows]
        bad = next((i for i, t in zip(rows, track_ids) if t is not None and type(t) not in ID_TYPES), None)
        if bad is not None:
            key = next(k for k in conv.track_keys if k in annotations[bad])
            raise bad_id(annotations[bad][key], source, f"{prefix}[{bad}].{key}")
        have = [t is not None for t in track_ids]
        linked = not any(have)
        if linked:
            track_ids = link_poses(video, frame, kps)
            notes.append(
                f"{len(rows)} annotations carry no track id: linked into {len(set(zip(video, track_ids)))} "
                "tracks by keypoint similarity (OKS) with Hungarian assignment"
            )
        elif not all(have):
            i = rows[have.index(False)]
            raise InputError(
                f"missing '{conv.track_keys[0]}' while other annotations have one", source, f"{prefix}[{i}]"
            )
        scores, found = keypoint_confidences(annotations, rows, kps, source, prefix)
        confidences = confidences or found
        tracks.extend(
            _group_tracks(
                rows,
                video,
                frame,
                track_ids,
                kps,
                scores,
                layout,
                linked,
                source,
                prefix,
                image_sizes(images)[img_rows],
                style.get("keypoints") is not None,
            )
        )
    return AnnotationSet(source, fmt, document, next(iter(layouts.values())), tracks, style, notes, confidences)


def keypoint_confidences(
    annotations: list, rows: list[int], kps: np.ndarray, source: str, prefix: str
) -> tuple[np.ndarray | None, str | None]:
    """Per-keypoint detector confidences (len(rows), K) and where they came from: the annotations'
    ``keypoint_scores`` (all of them must have K numbers), else PoseTrack's ``scores`` where every
    annotation has K numbers there (its ground truth holds empty lists), else the visibility values
    where they are not the annotation flags 0/1/2 (a results list), else None. Annotations only with
    a pose ``score`` give no per-keypoint confidences (they still mark the file as detector output)."""
    num = kps.shape[1]
    if any("keypoint_scores" in annotations[i] for i in rows):
        for i in rows:
            if "keypoint_scores" not in annotations[i]:
                raise InputError("missing 'keypoint_scores' (other annotations have them)", source, f"{prefix}[{i}]")
            if not _numbers(annotations[i]["keypoint_scores"], num):
                raise InputError(
                    f"expected {num} numbers in 'keypoint_scores'", source, f"{prefix}[{i}].keypoint_scores"
                )
        return _confidences(annotations, rows, "keypoint_scores", source, prefix), "keypoint_scores"
    if rows and all(_numbers(annotations[i].get("scores"), num) for i in rows):
        return _confidences(annotations, rows, "scores", source, prefix), "per-keypoint 'scores'"
    v = kps[..., 2]
    if np.any((v != 0) & (v != 1) & (v != 2)):
        return np.clip(v, 0.0, None), "visibility values (detector confidences)"
    if any("score" in annotations[i] for i in rows):
        return None, "pose scores"
    return None, None


def _numbers(value: Any, count: int) -> bool:
    """Whether ``value`` is a list of ``count`` numbers."""
    return isinstance(value, list) and len(value) == count and all(is_number(v) for v in value)


def _confidences(annotations: list, rows: list[int], key: str, source: str, prefix: str) -> np.ndarray:
    """The (len(rows), K) numbers of each annotation's ``key`` (the caller checked that there are K), all finite."""
    lists = [annotations[i][key] for i in rows]
    try:
        scores = np.array(lists, float)
    except OverflowError:  # an integer beyond a float's range
        scores = np.array([[v if abs(v) <= MAX_FLOAT else np.inf for v in one] for one in lists], float)
    far = ~np.isfinite(scores)
    if far.any():
        r, k = np.argwhere(far)[0]
        raise InputError(f"value {k} is beyond what a 64-bit float holds", source, f"{prefix}[{rows[r]}].{key}")
    return scores


def _group_tracks(
    rows, video, frame, track_ids, kps, scores, layout, linked, source, prefix, sizes, copies_later=False
) -> list[Track]:
    """The tracks of the rows; ``copies_later``: each track's ``original`` is its ``keypoints`` (the
    caller copies it once ``kps`` is let go: jarfix.adapters.formats.read)."""
    groups: dict[tuple, list[int]] = defaultdict(list)
    for r, key in enumerate(zip(video, track_ids)):
        groups[key].append(r)
    out = []
    for (vid, tid), members in groups.items():
        members = np.asarray(members)
        order = members[np.argsort(frame[members], kind="stable")]
        f = frame[order]
        dup = np.flatnonzero(np.diff(f) == 0)
        if dup.size:
            a, b = rows[order[dup[0]]], rows[order[dup[0] + 1]]
            raise InputError(
                f"track {tid!r} has two annotations in one frame (also {prefix}[{a}])", source, f"{prefix}[{b}]"
            )
        keypoints = kps[order]
        out.append(
            Track(
                vid,
                tid,
                f,
                keypoints,
                np.asarray([rows[o] for o in order]),
                layout,
                linked,
                original=keypoints if copies_later else None,
                confidence=None if scores is None else scores[order],
                image_size=sizes[order],
            )
        )
    return out
