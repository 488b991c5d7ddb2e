"""Write the small PoseTrack18-style example that the project ships (examples/walk_posetrack18.json).

Two synthetic people walk across a 640x360 frame for 90 frames at 30 fps: smooth joint angles, human-like
annotation jitter (about 2 px), a few wrong keypoints and a left/right swap of one leg, PoseTrack's sparse
labelling (a dense block in the middle, every 4th frame elsewhere) and no ears, as in PoseTrack18.
Written by scripts/make_example.py; the tests use it too.
"""

from __future__ import annotations

import numpy as np

from jarfix.tracks import COCO17, COCO_SKELETON

# PoseTrack18's slots (head_bottom and head_top for COCO's eyes) and COCO's skeleton, 1-based as in the file
NAMES = ["nose", "head_bottom", "head_top", *COCO17[3:]]
SKELETON = [[a + 1, b + 1] for a, b in COCO_SKELETON]


def walking_person(frames: np.ndarray, x0: float, speed: float, height: float, phase: float) -> np.ndarray:
    """(T, 17, 2) keypoints of a person walking to the right, in pixels."""
    t = frames / 30.0
    w = 2 * np.pi * 0.9 * t + phase  # about 0.9 gait cycles per second
    u = height / 170.0  # pixels per cm
    hip = np.stack([x0 + speed * t, 200 + 0 * t - 2 * u * np.cos(2 * w)], -1)
    pts = np.zeros((len(t), 17, 2))

    def limb(start, angle_deg, length):
        a = np.deg2rad(angle_deg)
        return start + length * u * np.stack([np.sin(a), np.cos(a)], -1)

    for side, sgn in ((0, 1), (1, -1)):
        h = hip + np.array([0, 0]) + sgn * np.array([3 * u, 0])
        thigh = 25 * np.sin(w + side * np.pi)
        knee = limb(h, thigh, 45)
        ankle = limb(knee, thigh - 30 * np.clip(np.sin(w + side * np.pi - 1.2), 0, None), 43)
        shoulder = h + np.array([0, -50 * u])
        arm = -20 * np.sin(w + side * np.pi)
        elbow = limb(shoulder, arm, 30)
        wrist = limb(elbow, arm + 15 + 10 * np.sin(w), 26)
        base = 11 + side  # left/right hip
        pts[:, base], pts[:, base + 2], pts[:, base + 4] = h, knee, ankle
        pts[:, 5 + side], pts[:, 7 + side], pts[:, 9 + side] = shoulder, elbow, wrist
    neck = (pts[:, 5] + pts[:, 6]) / 2
    pts[:, 1] = neck + np.array([0, -8 * u])
    pts[:, 0] = neck + np.array([4 * u, -18 * u])
    pts[:, 2] = neck + np.array([0, -32 * u])
    return pts


def make_document(seed: int = 0, num_frames: int = 90, sparse: bool = True, errors: bool = True) -> dict:
    rng = np.random.default_rng(seed)
    frames = np.arange(num_frames)
    labelled = (frames % 4 == 0) | ((frames >= 30) & (frames < 60)) if sparse else frames >= 0
    vid = "000000"
    images = [
        {
            "is_labeled": bool(labelled[f]),
            "file_name": f"images/example/{vid}/{f:06d}.jpg",
            "nframes": num_frames,
            "frame_id": 10000000000 + f,
            "vid_id": vid,
            "id": 10000000000 + f,
            "ignore_regions_x": [],
            "ignore_regions_y": [],
        }
        for f in frames.tolist()
    ]
    annotations = []
    people = [walking_person(frames, 60, 140, 250, 0.0), walking_person(frames, 200, 100, 220, 1.9)]
    for track_id, pts in enumerate(people):
        pts = pts + rng.normal(0, 2.0, pts.shape)  # annotation jitter
        vis = np.ones(pts.shape[:2], dtype=int)
        vis[:, 3:5] = 0  # PoseTrack18 never annotates the ears
        bad = rng.choice(frames[labelled], size=min(3, int(labelled.sum())), replace=False)
        f = int(frames[labelled][len(frames[labelled]) // 2])
        if errors:
            for b in bad.tolist():  # a wrong keypoint: a wrist far off
                pts[b, 9] += rng.normal(0, 1, 2) / np.sqrt(2) * 60
            pts[f, [13, 14, 15, 16]] = pts[f, [14, 13, 16, 15]]  # left/right leg swap
        for f in frames[labelled].tolist():
            kp = np.concatenate([np.round(pts[f], 3), vis[f, :, None]], -1)
            kp[vis[f] == 0] = 0
            xy = pts[f][vis[f] > 0]
            lo, hi = xy.min(0), xy.max(0)
            annotations.append(
                {
                    "bbox_head": [round(float(pts[f, 2, 0] - 15), 2), round(float(pts[f, 2, 1]), 2), 30.0, 35.0],
                    "keypoints": [float(v) if i % 3 < 2 else int(v) for i, v in enumerate(kp.ravel())],
                    "track_id": track_id,
                    "image_id": 10000000000 + int(f),
                    "bbox": [
                        round(float(v), 2) for v in (lo[0] - 10, lo[1] - 10, hi[0] - lo[0] + 20, hi[1] - lo[1] + 20)
                    ],
                    "scores": [],
                    "category_id": 1,
                    "id": 10000000000 * 100 + int(f) * 100 + track_id,
                }
            )
    categories = [{"supercategory": "person", "id": 1, "name": "person", "keypoints": NAMES, "skeleton": SKELETON}]
    return {"images": images, "annotations": annotations, "categories": categories}
