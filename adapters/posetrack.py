"""PoseTrack18 / PoseTrack21 per-video JSON: ``images`` with ``vid_id`` and ``frame_id``,
``annotations`` with ``track_id`` (PoseTrack21 adds ``person_id``), 17 keypoint slots.
A results list (``[{image_id, keypoints, ...}]``) reads with ``images`` naming the ground truth."""

from __future__ import annotations

import os

from jarfix.adapters import cocolike, writeback
from jarfix.adapters.jsonio import load_json
from jarfix.tracks import AnnotationSet

CONVENTIONS = cocolike.Conventions(
    video_keys=("vid_id", "video_id"),
    frame_keys=("frame_id", "frame_index"),
    track_keys=("track_id",),
    require_video=True,
)


def read(path: str | os.PathLike, images: str | os.PathLike | None = None) -> AnnotationSet:
    doc, style = load_json(path)
    return cocolike.read_document(str(path), "posetrack", doc, style, CONVENTIONS, images)


write = writeback.write_set
