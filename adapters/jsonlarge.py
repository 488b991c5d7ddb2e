"""A large annotation document read without its parsed document, and written back from the file's bytes.

:func:`load` finds the structure of the file (its strings and brackets, by numpy over the bytes: no
byte of a string is taken for structure), parses each image and annotation alone (orjson) and keeps
of each only the members the tracks are built from (jarfix.adapters.cocolike.build_set reads them as it
reads any document, with the same checks and messages), and the keypoints in one array; the
annotations are parsed from the file read again in pieces, once its bytes are let go (and checked to be
the bytes read). The file's bytes are not kept: :func:`write` reads them again, in pieces, and writes
the changed numbers into them (checking that the file is still the one read). Whatever this reading is
not sure to read as the whole-document path does (escapes, a results list, bad keypoints, invalid JSON) raises
:class:`Fallback`: that path then reads the file, and says what is wrong with it.
"""

from __future__ import annotations

import hashlib
import os
import re
from itertools import chain
from pathlib import Path

import numpy as np
import orjson

from jarfix.adapters.jsonio import _DIGITS_AS_ZERO, atomic_target, collector_paused
from jarfix.adapters.jsonsplice import spliced
from jarfix.errors import InputError

CHANGED = "the file changed while it was being refined: not written"
CHUNK = 16 << 20  # bytes of the file looked at (or copied) at a time
BATCH = 4096  # annotations whose keypoints are made one array at a time
MAX_DEPTH = 512  # deeper nesting is left to the whole-document path (which reads 1,024 levels)
# the members of an image and of an annotation that reading uses (jarfix.adapters.cocolike, .formats)
VIDEO_KEYS, FRAME_KEYS = ("vid_id", "video_id"), ("frame_id", "frame_index")
IMAGE_MEMBERS = ("id", *VIDEO_KEYS, *FRAME_KEYS, "width", "height")
ANNOTATION_MEMBERS = ("id", "image_id", "category_id", "track_id", "instance_id", "keypoint_scores", "scores", "score")
MARKERS = {"images": ("is_labeled", "nframes"), "annotations": ("bbox_head",)}  # formats.detect_format's
_BRACKETS = np.zeros(256, np.int8)
_BRACKETS[[ord("["), ord("{")]] = 1
_BRACKETS[[ord("]"), ord("}")]] = -1
_WHITESPACE = b" \t\r\n"
_WHITESPACE_RE = re.compile(rb"[ \t\r\n]")
_LEADING_WHITESPACE = re.compile(rb"[ \t\r\n]*")


class Fallback(Exception):
    """The file is read as a whole document instead."""


def _structure(data: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The quotes, the brackets outside strings and the nesting after each bracket, of a file without
    backslashes (so that every quote opens or closes a string)."""
    quotes, brackets = [], []
    for a in range(0, len(data), CHUNK):
        chunk = data[a : a + CHUNK]
        quotes.append(np.flatnonzero(chunk == ord('"')) + a)
        brackets.append(np.flatnonzero(_BRACKETS[chunk]) + a)
    quotes, brackets = np.concatenate(quotes), np.concatenate(brackets)
    brackets = brackets[np.searchsorted(quotes, brackets) % 2 == 0]
    return quotes, brackets, np.cumsum(_BRACKETS[data[brackets]], dtype=np.int64)


def _keyed(data: np.ndarray, quotes: np.ndarray, at: np.ndarray, key: bytes) -> np.ndarray:
    """Whether the object member whose value opens at each of ``at`` is ``key`` (the string just before it)."""
    k = np.searchsorted(quotes, at)
    start, end = quotes[k - 2] + 1, quotes[k - 1]
    same = end - start == len(key)
    for n, byte in enumerate(key):
        same[same] = data[start[same] + n] == byte
    return same


def _elements(raw: bytes, data, brackets, depth, i: int) -> tuple[np.ndarray, np.ndarray, int]:
    """The objects of the top-level list whose bracket is brackets[i]: their starts and ends, and the
    index of the list's closing bracket. Anything else in the list (a number, a string, a list) raises
    Fallback (the whole-document path says what is wrong with it)."""
    closing = np.flatnonzero(depth[i + 1 :] == 1)
    if len(closing) == 0:
        raise Fallback  # the list is not closed
    j = i + 1 + int(closing[0])
    d, inner = depth[i + 1 : j], brackets[i + 1 : j]
    starts, ends = inner[(d == 3) & (_BRACKETS[data[inner]] == 1)], inner[d == 2] + 1
    if len(starts) != len(ends) or (data[starts] != ord("{")).any():
        raise Fallback
    gaps = zip(np.r_[brackets[i] + 1, ends].tolist(), np.r_[starts, brackets[j]].tolist())
    for n, (a, b) in enumerate(gaps):
        if raw[a:b].strip(_WHITESPACE) != (b"" if n in (0, len(starts)) else b","):
            raise Fallback  # not an object, or not only objects
    return starts, ends, j


def _member_values(data, quotes, brackets, depth, i: int, j: int, key: bytes, starts: np.ndarray) -> np.ndarray:
    """(len(starts), 2): the span of each element's list member ``key`` (-1 where it has none)."""
    d, inner = depth[i + 1 : j], brackets[i + 1 : j]
    opens, closes = inner[(d == 4) & (_BRACKETS[data[inner]] == 1)], inner[(d == 3) & (_BRACKETS[data[inner]] == -1)]
    if len(opens) != len(closes):
        raise Fallback
    mine = np.flatnonzero(_keyed(data, quotes, opens, key))
    owner = np.searchsorted(starts, opens[mine], side="right") - 1
    if len(np.unique(owner)) != len(owner) or (data[opens[mine]] != ord("[")).any():
        raise Fallback  # a duplicate key, or an object
    spans = np.full((len(starts), 2), -1, dtype=np.int64)
    spans[owner, 0], spans[owner, 1] = opens[mine], closes[mine] + 1
    return spans


def _first(d: dict, keys: tuple) -> object:
    return next((d[k] for k in keys if k in d), None)


def _slim_image(d: dict, markers: set) -> dict:
    out = {k: d[k] for k in IMAGE_MEMBERS if k in d}
    if out.get("vid_id") is None or out.get("frame_id") is None or "video_id" in out:  # else none is None
        if None in (_first(d, VIDEO_KEYS), _first(d, VIDEO_KEYS[::-1]), _first(d, FRAME_KEYS)):
            if "file_name" in d:  # the video or the frames come from the file names
                out["file_name"] = d["file_name"]
    for k in MARKERS["images"]:
        if k in d and k not in markers:  # formats.detect_format asks whether any image has one
            markers.add(k)
            out[k] = d[k]
    return out


def _annotations(texts, count: int, booleans: bool) -> tuple[list[dict], np.ndarray | None]:
    """Each annotation's members that reading uses (its keypoints replaced by True), and the keypoints
    of all in one (annotations, numbers) float array (zeros where an annotation has none), from the
    ``count`` annotations' ``texts``."""
    loads = orjson.loads
    slim, batch, rows, markers = [], [], [], set()
    keypoints = None
    for n, text in enumerate(texts):
        d = loads(text)
        if type(d) is not dict:
            raise Fallback  # read again from a file that changed meanwhile
        out = {k: d[k] for k in ANNOTATION_MEMBERS if k in d}
        if "scores" in out and out["scores"] == []:
            del out["scores"]  # no per-keypoint scores, as if absent (cocolike.keypoint_confidences)
        for k in MARKERS["annotations"]:
            if k in d and k not in markers:
                markers.add(k)
                out[k] = d[k]
        if "keypoints" in d:
            out["keypoints"] = True
            batch.append(d["keypoints"])
            rows.append(n)
        slim.append(out)
        if len(batch) == BATCH or (n == count - 1 and batch):
            if keypoints is None:
                keypoints = np.zeros((count, len(batch[0]) if isinstance(batch[0], list) else 0))
            keypoints[rows] = _numbers(batch, keypoints.shape[1], booleans)
            batch, rows = [], []
    return slim, keypoints


def _texts_again(path, starts: np.ndarray, ends: np.ndarray, sha256: bytes):
    """Each annotation's text, read from the file again in pieces of about CHUNK bytes (its bytes as
    a whole are let go by then); Fallback where the file is no longer the one read (the whole-document
    path then reads it as it is)."""
    digest = hashlib.sha256()
    cuts = [0]
    while cuts[-1] < len(starts):  # pieces of whole annotations
        cuts.append(max(cuts[-1] + 1, int(np.searchsorted(ends, starts[cuts[-1]] + CHUNK, side="right"))))
    at, first = 0, int(starts[0]) if len(starts) else 0
    with open(path, "rb") as f:
        while at < first and (piece := f.read(min(CHUNK, first - at))):  # what comes before them
            digest.update(piece)
            at += len(piece)
        for a, b in zip(cuts[:-1], cuts[1:]):
            piece = f.read(int(ends[b - 1]) - at)
            digest.update(piece)
            view = memoryview(piece)
            yield from (view[s:e] for s, e in zip((starts[a:b] - at).tolist(), (ends[a:b] - at).tolist()))
            at = int(ends[b - 1])
        while piece := f.read(CHUNK):
            digest.update(piece)
    if digest.digest() != sha256:
        raise Fallback


def _numbers(lists: list, width: int, booleans: bool) -> np.ndarray:
    """The lists as a float array if they all are ``width`` numbers, else Fallback (cocolike.parse_keypoints
    then says what is wrong)."""
    if not all(type(kp) is list for kp in lists) or (
        booleans and not set(map(type, chain.from_iterable(lists))) <= {int, float}
    ):
        raise Fallback
    try:
        arr = np.array(lists)
    except (ValueError, TypeError, OverflowError):
        raise Fallback from None
    if arr.ndim != 2 or arr.shape[1] != width or width % 3 or arr.dtype.kind not in "if":
        raise Fallback
    return arr.astype(np.float64, copy=False)


def load(path: str | os.PathLike) -> tuple[dict, dict]:
    """(document, style) as jarfix.adapters.jsonio.load_json gives them, but for the images and the
    annotations, which hold only what reading uses; the style holds the keypoints (``keypoints``,
    for cocolike.parse_keypoints) and what :func:`write` needs (``large``) instead of the bytes."""
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except OSError as e:
        raise InputError(f"cannot read file ({e.strerror})", str(path)) from None
    start = 3 if raw.startswith(b"\xef\xbb\xbf") else 0
    if b"\\" in raw or any(
        raw[a : a + CHUNK + 18].translate(_DIGITS_AS_ZERO).find(b"0" * 19) >= 0 for a in range(0, len(raw), CHUNK)
    ):
        raise Fallback  # escapes; an integer orjson could read as a float
    first = _LEADING_WHITESPACE.match(raw, start).end()
    if raw[first : first + 1] != b"{":
        raise Fallback  # a results list, or no document
    data = np.frombuffer(raw, np.uint8)
    quotes, brackets, depth = _structure(data)
    if len(quotes) < 2 or len(brackets) == 0 or depth.max() > MAX_DEPTH:
        raise Fallback
    lists = {}
    tops = np.flatnonzero((depth == 2) & (_BRACKETS[data[brackets]] == 1))
    for key in (b"images", b"annotations"):
        found = tops[_keyed(data, quotes, brackets[tops], key)]
        if len(found) != 1 or data[brackets[found[0]]] != ord("["):
            raise Fallback  # none, a key given twice, or an object
        lists[key] = (int(found[0]), *_elements(raw, data, brackets, depth, int(found[0])))
    (i1, _, _, j1), (i2, _, _, j2) = sorted(lists.values())
    b = brackets
    try:
        doc = orjson.loads(raw[start : b[i1] + 1] + raw[b[j1] : b[i2] + 1] + raw[b[j2] :])
    except orjson.JSONDecodeError:
        raise Fallback from None
    if not isinstance(doc, dict) or doc.get("images") != [] or doc.get("annotations") != []:
        raise Fallback  # a key given twice
    i, a_starts, a_ends, j = lists[b"annotations"]
    spans = _member_values(data, quotes, brackets, depth, i, j, b"keypoints", a_starts)
    del quotes, brackets, depth, data
    booleans = raw.find(b"true") >= 0 or raw.find(b"false") >= 0
    _, i_starts, i_ends, _ = lists[b"images"]
    try:
        with collector_paused():
            view, markers, cache = memoryview(raw), set(), {}
            images = []
            for a, e in zip(i_starts.tolist(), i_ends.tolist()):
                image = _slim_image(orjson.loads(view[a:e]), markers)
                for k in VIDEO_KEYS:  # one string object per video, not per image
                    if type(image.get(k)) is str:
                        image[k] = cache.setdefault(image[k], image[k])
                images.append(image)
            # true/false in a keypoints list, which numpy would take for 1/0: their values' types are checked
            literals = booleans and any(
                raw.find(b"t", a, e) >= 0 or raw.find(b"f", a, e) >= 0 for a, e in spans.tolist() if a >= 0
            )
            source = {"path": str(path), "size": len(raw), "sha256": hashlib.sha256(raw).digest(), "spans": spans}
            # the annotations are read again in pieces: the file's bytes, their members and keypoints not all at once
            del view, raw
            texts = _texts_again(path, a_starts, a_ends, source["sha256"])
            annotations, keypoints = _annotations(texts, len(a_starts), literals)
    except orjson.JSONDecodeError:
        raise Fallback from None
    doc["images"], doc["annotations"] = images, annotations
    return doc, {"booleans": booleans, "keypoints": keypoints, "large": source}


def preparsed(keypoints: np.ndarray, rows: list[int], num: int, bound: float) -> np.ndarray:
    """(len(rows), num, 3): the rows of :func:`load`'s keypoints (a view where they are all of them);
    Fallback where they are not ``num`` keypoints or a coordinate lies beyond ``bound``."""
    if keypoints is None or keypoints.shape[1] != 3 * num:
        raise Fallback
    if len(rows) == len(keypoints) and rows[-1] == len(rows) - 1:
        kps = keypoints.reshape(len(rows), num, 3)
    else:
        kps = keypoints[rows].reshape(len(rows), num, 3)
    if (np.abs(kps[..., :2]) > bound).any():
        raise Fallback
    return kps


def _spliced_row(text: bytes, old: list, new: list, changed: list) -> bytes:
    """The keypoints list ``text`` (which reads as ``old``) with the numbers that changed in ``new``
    (where ``changed``) rewritten as json.dumps writes them, each keeping the spaces around it
    (jarfix.adapters.jsonsplice.spliced, but for a list laid out by json.dumps, whose numbers lie
    between its separators); Fallback where the text does not read as ``old``."""
    written = orjson.dumps(new)
    inner = text[1:-1]
    for sep in (b",", b", ") if b"e" not in written else ():  # json.dumps' spelling (no 1e-05 or 1e+16)
        parts = inner.split(sep)
        if len(parts) == len(old) and not _WHITESPACE_RE.search(inner.replace(sep, b",")):
            try:
                if orjson.loads(text) != old:
                    raise Fallback
            except orjson.JSONDecodeError:
                raise Fallback from None
            written = written[1:-1].split(b",")
            return b"[" + sep.join([w if c else p for p, w, c in zip(parts, written, changed)]) + b"]"
    out = spliced(text, [(0, len(text), old, new)])
    if out is None:
        raise Fallback
    return out


def write(annset, path: str | os.PathLike, moves: list, apply: bool) -> None:
    """The file :func:`load` read, written to ``path`` with the tracks' moved coordinates (``moves``:
    their Track.moved_coordinates) in its own bytes, in pieces. InputError where the file changed since
    it was read; Fallback where a keypoints list does not hold what was read (not seen in testing)."""
    from jarfix.tracks import COORD_DECIMALS

    source = annset.style["large"]
    which = [(n, np.flatnonzero(moved.any(axis=(1, 2)))) for n, moved in enumerate(moves if apply else ())]
    tracks = np.concatenate([np.full(len(rows), n) for n, rows in which] + [np.zeros(0, int)])
    rows = np.concatenate([rows for _, rows in which] + [np.zeros(0, int)])
    annotations = np.concatenate([annset.tracks[n].annotations[r] for n, r in which] + [np.zeros(0, int)])
    order = np.argsort(annotations, kind="stable")  # the file's order

    def edits():
        for a in range(0, len(order), BATCH):
            part = [
                (annset.tracks[n], moves[n], r)
                for n, r in zip(tracks[order[a : a + BATCH]], rows[order[a : a + BATCH]])
            ]
            old = np.array([t.original[r] for t, _, r in part])
            new = old.copy()
            xy = np.round(np.array([t.keypoints[r, :, :2] for t, _, r in part]), COORD_DECIMALS)
            new[..., :2] = np.where(np.array([m[r] for _, m, r in part]), xy, old[..., :2])
            if not np.isfinite(new).all():
                raise Fallback
            spans = source["spans"][annotations[order[a : a + BATCH]]].tolist()
            old, new = old.reshape(len(part), -1), new.reshape(len(part), -1)
            yield from zip(spans, old.tolist(), new.tolist(), (old != new).tolist())

    digest = hashlib.sha256()
    with open(source["path"], "rb") as src, atomic_target(Path(path)) as tmp, open(tmp, "wb") as out:

        def copy(count: int) -> None:
            while count > 0:
                piece = src.read(min(count, CHUNK))
                if not piece:
                    break
                digest.update(piece)
                out.write(piece)
                count -= len(piece)

        at = 0
        for (start, end), old, new, changed in edits():
            copy(start - at)
            text = src.read(end - start)
            digest.update(text)
            out.write(_spliced_row(text, old, new, changed))
            at = end
        copy(source["size"] - at)
        if src.read(1) or digest.digest() != source["sha256"]:
            raise InputError(CHANGED, source["path"])
