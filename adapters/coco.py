"""COCO-style keypoint JSON for video, and the COCO results list.

Documents: ``images`` carrying ``video_id``/``vid_id`` and ``frame_id``/``frame_index`` (else the
frames are ordered by file name, and the images of one folder form one video), ``annotations``
carrying ``track_id`` or ``instance_id`` (else people are linked across frames), any keypoint layout
declared in ``categories``. Results: ``[{image_id, category_id, keypoints, score}, ...]``, with the
frames and the layout taken from the ground-truth document named by ``images``.
"""

from __future__ import annotations

import os

from jarfix.adapters import cocolike, writeback
from jarfix.adapters.jsonio import load_json
from jarfix.tracks import AnnotationSet

CONVENTIONS = cocolike.Conventions(
    video_keys=("video_id", "vid_id"),
    frame_keys=("frame_id", "frame_index"),
    track_keys=("track_id", "instance_id"),
)


def read(path: str | os.PathLike, images: str | os.PathLike | None = None) -> AnnotationSet:
    doc, style = load_json(path)
    return cocolike.read_document(str(path), "coco", doc, style, CONVENTIONS, images)


write = writeback.write_set
