"""Linking detections into tracks when a file carries no track ids (detector output)."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Hashable, Sequence

import numpy as np

MIN_SIMILARITY = 0.3  # below this OKS-like similarity two poses are not the same person
MAX_GAP = 10  # frames a track may go unseen before a new detection starts a new track
KAPPA = 0.1  # per-keypoint falloff as a fraction of the person's size (close to COCO's sigmas x 2)


def pose_similarity(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """OKS-like similarity between poses a (N,K,3) and b (M,K,3): (N,M) in [0, 1]."""
    va, vb = a[:, None, :, 2] > 0, b[None, :, :, 2] > 0
    both = va & vb
    d2 = np.sum((a[:, None, :, :2] - b[None, :, :, :2]) ** 2, axis=-1)
    size = np.maximum(_size(a)[:, None], _size(b)[None, :])
    e = np.exp(-d2 / (2 * (KAPPA * size[..., None]) ** 2 + 1e-9))
    n = both.sum(-1)
    return np.where(n > 0, np.sum(e * both, -1) / np.maximum(n, 1), 0.0)


def _size(p: np.ndarray) -> np.ndarray:
    """max(width, height) of each pose's annotated keypoints; 1 where there are fewer than two."""
    vis = p[..., 2:3] > 0
    lo = np.where(vis, p[..., :2], np.inf).min(1)
    hi = np.where(vis, p[..., :2], -np.inf).max(1)
    ext = (hi - lo).max(-1)
    return np.where(np.isfinite(ext) & (ext > 0), ext, 1.0)


def link_poses(videos: Sequence[Hashable], frames: np.ndarray, poses: np.ndarray) -> list[int]:
    """Track id for each pose: Hungarian assignment on pose similarity between frames of each video."""
    from scipy.optimize import linear_sum_assignment  # here: scipy.optimize is slow to import

    ids = np.full(len(frames), -1, dtype=np.int64)
    next_id = 0
    by_video: dict[Hashable, list[int]] = defaultdict(list)
    for i, v in enumerate(videos):
        by_video[v].append(i)
    for members in by_video.values():
        members = np.asarray(members)
        active: list[tuple[int, int, int]] = []  # (track id, last frame, pose row)
        for f in np.unique(frames[members]):
            now = members[frames[members] == f]
            active = [t for t in active if f - t[1] <= MAX_GAP]
            taken = set()
            if active and len(now):
                sim = pose_similarity(poses[[t[2] for t in active]], poses[now])
                r, c = linear_sum_assignment(-sim)
                for ri, ci in zip(r, c):
                    if sim[ri, ci] >= MIN_SIMILARITY:
                        ids[now[ci]] = active[ri][0]
                        active[ri] = (active[ri][0], int(f), int(now[ci]))
                        taken.add(ci)
            for ci, row in enumerate(now):
                if ci not in taken:
                    ids[row] = next_id
                    active.append((next_id, int(f), int(row)))
                    next_id += 1
    return ids.tolist()
