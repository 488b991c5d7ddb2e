"""Joint-angle-based refinement (JAR) of tracks: angles -> refiner -> rebuilt keypoints.

Per track, on the video's frame grid (unlabelled frames are unobserved samples, not jumps):
1. decompose the keypoints into a base point, one absolute angle per limb and limb lengths;
2. refine every angle sequence with the BiGRU-Attention refiner, estimate smooth limb lengths
   (robust eq. 6) and smooth the base point (Savitzky-Golay, eq. 4-5);
3. rebuild: ``smooth`` mode returns the full reconstruction (the paper's output); ``fix`` mode
   keeps each keypoint unless it is judged wrong:
   - swaps: a left/right group (a single joint, forearm, lower leg, whole limb) is swapped back in a
     frame where the swapped assignment is closer to the reconstruction by ``swap_margin`` per pair;
   - outliers: walking the tree from the root, a keypoint further than ``outlier_threshold`` from
     its prediction (its corrected parent plus the refined angle and the estimated length) is
     replaced by that prediction;
   - jitter: the other keypoints move towards a light Savitzky-Golay smoothing of the corrected
     track, by at most ``smooth_cap`` of the person's size.
Thresholds are fractions of the person's size; they were chosen with scripts/bench.py
(docs/PIPELINE.md).
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.signal import savgol_filter

from jarfix.angles import decompose, reconstruct
from jarfix.basepoint import smooth_base
from jarfix.limbs import estimate_lengths
from jarfix.skeleton import KinematicTree, build_tree
from jarfix.tracks import OUTLIER, SMOOTHED, SWAP, UNCHANGED, Layout, Track

SWAP_CHAINS = (("shoulder", "elbow", "wrist"), ("hip", "knee", "ankle"), ("elbow", "wrist"), ("knee", "ankle"))
JITTER_WINDOW_S = 0.25  # Savitzky-Golay window of the jitter step, seconds (order 2)


@lru_cache(maxsize=4)
def _model(device: str):
    import torch

    from jarfix.model import load_default

    # The refiner's GRUs are small: one thread is faster than two fighting over a busy machine.
    torch.set_num_threads(1)
    return load_default(device)


def swap_groups(layout: Layout) -> list[np.ndarray]:
    """Groups of (left, right) keypoint pairs that an annotator may swap together, (n, 2) each."""
    mirror = layout.mirror()
    pairs = {}
    for i, name in enumerate(layout.names):
        if name.startswith("left_") and mirror[i] != i:
            pairs[name[5:]] = (i, int(mirror[i]))
    groups = [np.array([p]) for p in pairs.values()]
    for chain in SWAP_CHAINS:
        if all(part in pairs for part in chain):
            groups.append(np.array([pairs[part] for part in chain]))
    return groups


def _grid(track: Track):
    rows = track.frames - track.frames[0]
    g = int(rows[-1]) + 1
    xy = np.full((g, track.layout.num_keypoints, 2), np.nan)
    mask = np.zeros((g, track.layout.num_keypoints), bool)
    xy[rows] = np.where(track.mask[..., None], track.xy, np.nan)
    mask[rows] = track.mask
    return xy, mask, rows


def _size(track: Track) -> float:
    from jarfix.pipeline import track_size

    return track_size(track)


def analyse(track: Track, settings) -> dict:
    """Decompose and refine one track on its frame grid; the pieces every mode builds from."""
    xy, mask, rows = _grid(track)
    tree = build_tree(track.layout, annotated=track.mask)
    dec = decompose(xy, mask, tree, kind="absolute")
    fps = settings.fps or 30.0
    from jarfix.refiner import refine_angles

    stride = settings.stride or 10
    refined = refine_angles(dec.angles.T, dec.angle_mask.T, model=_model(settings.device), window=settings.window,
                            stride=stride, device=settings.device).angles.T  # (G, L)
    lengths = estimate_lengths(dec.lengths, dec.length_mask)
    lengths = np.where(np.isfinite(lengths), lengths, np.nanmedian(dec.lengths, axis=0) if dec.length_mask.any()
                       else 0.0)
    base = smooth_base(dec.base, valid=dec.base_mask if dec.base_mask.any() else None, fps=fps)
    rebuilt_dec = dec.replace(angles=np.where(np.isfinite(refined), refined, dec.angles), lengths=lengths, base=base,
                              angle_mask=dec.angle_mask | np.isfinite(refined), length_mask=np.isfinite(lengths))
    rebuilt, _ = reconstruct(rebuilt_dec, tree)
    return {"xy": xy, "mask": mask, "rows": rows, "tree": tree, "refined": refined, "lengths": lengths,
            "base": base, "rebuilt": rebuilt, "fps": fps}


def fix_swaps(xy: np.ndarray, mask: np.ndarray, reference: np.ndarray, groups, margin: float) -> np.ndarray:
    """Swap back, frame by frame, the left/right group whose swap brings the keypoints closest to
    ``reference``, when it gains more than ``margin`` (pixels) per pair. Returns (T, K) swapped mask."""
    swapped = np.zeros(mask.shape, bool)
    gains = []
    for g in groups:
        left, right = g[:, 0], g[:, 1]
        ok = (mask[:, left] & mask[:, right] & np.isfinite(reference[:, left, 0])
              & np.isfinite(reference[:, right, 0])).all(axis=1)
        now = (np.linalg.norm(xy[:, left] - reference[:, left], axis=-1)
               + np.linalg.norm(xy[:, right] - reference[:, right], axis=-1)).sum(1)
        alt = (np.linalg.norm(xy[:, right] - reference[:, left], axis=-1)
               + np.linalg.norm(xy[:, left] - reference[:, right], axis=-1)).sum(1)
        gains.append(np.where(ok, (now - alt) / len(g), -np.inf))
    if not groups:
        return swapped
    gains = np.stack(gains, axis=1)  # (T, groups)
    best = np.argmax(gains, axis=1)
    do = gains[np.arange(len(best)), best] > margin
    for gi, g in enumerate(groups):
        rows = np.flatnonzero(do & (best == gi))
        if len(rows):
            left, right = g[:, 0], g[:, 1]
            xy[rows[:, None], left], xy[rows[:, None], right] = xy[rows[:, None], right].copy(), xy[rows[:, None], left].copy()
            swapped[rows[:, None], left] = True
            swapped[rows[:, None], right] = True
    return swapped


def fix_outliers(xy: np.ndarray, mask: np.ndarray, a: dict, threshold: float) -> np.ndarray:
    """Replace keypoints far from their prediction (corrected parent + refined angle x length), walking
    the tree from the root. Modifies ``xy``; returns the (G, K) outlier mask."""
    tree: KinematicTree = a["tree"]
    k = tree.num_keypoints
    nodes, node_mask = tree.nodes(xy, mask)
    nodes = nodes.copy()
    flagged = np.zeros(node_mask.shape, bool)
    root = tree.root
    base = a["base"]
    if tree.virtual:
        nodes[:, root] = base  # the torso centre is only known through its smoothed track
    else:
        far = node_mask[:, root] & (np.linalg.norm(nodes[:, root] - base, axis=-1) > threshold)
        nodes[far, root] = base[far]
        flagged[:, root] = far
    theta, lengths = a["refined"], a["lengths"]
    for l, (p, c) in enumerate(tree.limbs):
        if c >= k:
            continue
        direction = np.stack([np.cos(theta[:, l]), np.sin(theta[:, l])], axis=-1)
        pred = nodes[:, p] + lengths[:, l, None] * direction
        far = node_mask[:, c] & np.isfinite(pred[:, 0]) & (np.linalg.norm(nodes[:, c] - pred, axis=-1) > threshold)
        nodes[far, c] = pred[far]
        flagged[:, c] = far
    xy[:] = np.where(flagged[:, :k, None], nodes[:, :k], xy)
    return flagged[:, :k]


def smooth_jitter(xy: np.ndarray, mask: np.ndarray, fps: float, cap: float) -> np.ndarray:
    """Light Savitzky-Golay smoothing on the grid (gaps interpolated), each move capped at ``cap`` px."""
    from jarfix.filters import interpolate_columns

    g, k, _ = xy.shape
    window = int(round(JITTER_WINDOW_S * fps)) | 1
    window = min(window, g if g % 2 else g - 1)
    if window < 5:
        return xy.copy()
    valid = np.repeat(mask, 2, axis=1)
    filled = interpolate_columns(np.arange(g, dtype=float), np.nan_to_num(xy.reshape(g, 2 * k)), valid)
    smooth = savgol_filter(filled, window, 2, axis=0).reshape(g, k, 2)
    step = smooth - xy
    dist = np.linalg.norm(step, axis=-1, keepdims=True)
    scale = np.minimum(1.0, cap / np.maximum(dist, 1e-12))
    return np.where(mask[..., None], xy + step * scale, xy)


def propose_track(track: Track, settings) -> tuple[np.ndarray, np.ndarray]:
    a = analyse(track, settings)
    size = _size(track)
    rows = a["rows"]
    xy, mask = a["xy"].copy(), a["mask"]
    reason = np.full(mask.shape, UNCHANGED, dtype=np.int8)
    if settings.mode == "smooth":
        out = np.where(mask[..., None] & np.isfinite(a["rebuilt"]), a["rebuilt"], xy)
        far = np.linalg.norm(out - xy, axis=-1) > settings.outlier_threshold * size
        reason[:] = np.where(far, OUTLIER, SMOOTHED)
        return out[rows], reason[rows]
    swapped = fix_swaps(xy, mask, a["rebuilt"], swap_groups(track.layout), settings.swap_margin * size)
    outliers = fix_outliers(xy, mask, a, settings.outlier_threshold * size)
    out = smooth_jitter(xy, mask, a["fps"], settings.smooth_cap * size)
    out = np.where((outliers | swapped)[..., None], xy, out)  # corrected points are not smoothed further
    reason[:] = SMOOTHED
    reason[outliers] = OUTLIER
    reason[swapped] = SWAP
    return out[rows], reason[rows]


def propose(tracks: list[Track], settings) -> list[tuple[np.ndarray, np.ndarray]]:
    return [propose_track(t, settings) for t in tracks]
