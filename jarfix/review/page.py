"""review.html: one self-contained page (no network, no server) on which a person accepts or rejects
each proposal. The proposals and what the page draws are embedded as JSON; the script renders one
proposal at a time and loads only its frame image and its neighbours' (relative paths, so the page
and the images open from the file system)."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np
from jinja2 import Environment, PackageLoader, select_autoescape

from jarfix.batch import files
from jarfix.errors import shown
from jarfix.review.proposals import Proposal
from jarfix.tracks import AnnotationSet, Track

TRAJECTORY_ROWS = 8  # annotated poses shown either side of a run in its trajectory plot
TRAJECTORY_KEYPOINTS = 3  # at most this many changed keypoints are plotted (the most moved first)
DECIMALS = 1  # pixels: what the page draws needs no more


def _xy(a: np.ndarray, mask: np.ndarray) -> list:
    """(..., 2) coordinates as nested lists, None where not annotated."""
    rounded = np.round(a, DECIMALS).tolist()

    def walk(values, m):
        if m.ndim == 0:
            return values if m else None
        return [walk(v, mm) for v, mm in zip(values, m)]

    return walk(rounded, mask)


def _images(annset: AnnotationSet, track: Track, rows: np.ndarray, images_root, out_dir: Path) -> tuple[list, list]:
    """The rows' image file names, and their paths relative to ``out_dir`` (None where not found)."""
    doc = annset.document
    # a results list's images are its ground truth's (AnnotationSet.images)
    images, annotations = (
        (annset.images or [], doc) if isinstance(doc, list) else (doc.get("images", []), doc["annotations"])
    )
    file_names = {img.get("id"): img.get("file_name") for img in images if isinstance(img, dict)}
    names = [file_names.get(annotations[track.annotations[r]].get("image_id")) for r in rows]
    paths = []
    for name in names:
        path = files.below(images_root, name) if name and images_root is not None else None  # None: outside it
        paths.append(
            Path(os.path.relpath(path.resolve(), out_dir.resolve())).as_posix()
            if path is not None and path.is_file()
            else None
        )
    return [None if n is None else str(n) for n in names], paths


def outside_root(data: dict) -> list[str]:
    """The frame image names of :func:`page_data`'s views that would leave its ``images_root`` (not shown)."""
    if data["images_root"] is None:
        return []
    return [n for v in data["views"] for n in v["names"] if n and files.below(data["images_root"], n) is None]


def view(annset: AnnotationSet, p: Proposal, images_root, out_dir: Path) -> dict:
    """What the page draws for one proposal: the run's poses as read, their frame images and, for the
    most moved keypoints, their trajectories (as read) around the run."""
    track = annset.tracks[p.track]
    mask = track.original[..., 2] > 0
    after = track.keypoints[p.rows][..., :2]
    if not p.applied and track.suggested is not None:  # a suggestion: fix mode left the keypoints as read
        after = np.where(np.isfinite(track.suggested[p.rows]), track.suggested[p.rows], after)
    moved = np.linalg.norm(after - track.original[p.rows][..., :2], axis=-1)
    order = np.argsort(-np.where(p.changed, moved, 0).max(axis=0), kind="stable")
    plotted = [int(k) for k in order if p.changed[:, k].any()][:TRAJECTORY_KEYPOINTS]
    lo, hi = max(0, int(p.rows[0]) - TRAJECTORY_ROWS), min(len(track), int(p.rows[-1]) + TRAJECTORY_ROWS + 1)
    names, paths = _images(annset, track, p.rows, images_root, out_dir)
    return {
        "rows": [int(f) for f in track.frames[p.rows]],
        "names": names,
        "images": paths,
        "poses": _xy(track.original[p.rows][..., :2], mask[p.rows]),
        "trajectory": {
            "frames": [int(f) for f in track.frames[lo:hi]],
            "keypoints": plotted,
            "xy": _xy(track.original[lo:hi][:, plotted, :2], mask[lo:hi][:, plotted]),
        },
    }


def page_data(doc: dict, annsets: list[AnnotationSet], proposals: list[Proposal], images_root, out_dir: Path) -> dict:
    """What the page embeds: the decisions, one view per proposal, the keypoint layouts."""
    layouts = list(dict.fromkeys(a.layout for a in annsets))  # one entry per distinct keypoint layout
    views = []
    for p in proposals:
        v = view(annsets[p.file], p, images_root, out_dir)
        v["layout"] = layouts.index(annsets[p.file].layout)
        views.append(v)
    inputs = "".join(f["sha256"] for f in doc["input"]["files"])
    data = {
        "decisions": doc,
        "views": views,
        "layouts": [{"names": list(l.names), "skeleton": [list(e) for e in l.skeleton]} for l in layouts],
        "store_key": hashlib.sha256((inputs + json.dumps(doc["proposals"])).encode()).hexdigest(),
        "images_root": None if images_root is None else str(images_root),
    }
    return data


def render(data: dict) -> str:
    """review.html for :func:`page_data`'s ``data``."""
    env = Environment(loader=PackageLoader("jarfix.review", "templates"), autoescape=select_autoescape())
    env.filters["shown"] = shown  # names from the input in the page's text: control characters escaped
    doc = data["decisions"]
    return env.get_template("review.html").render(
        data_json=script_json(data), input=doc["input"], count=len(doc["proposals"])
    )


def script_json(data) -> str:
    """``data`` as JSON to embed in a <script> element: no field can end the element or open a comment in
    it (``</script>``, ``<!--<script>``), since <, > and & are written as \\u003c, \\u003e and \\u0026 (and
    every non-ASCII character escaped too); JSON.parse reads the same strings back."""
    text = json.dumps(data, separators=(",", ":"), allow_nan=False)
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")
