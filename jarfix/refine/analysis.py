"""A track in the joint-angle model, refined: decomposition, refined angles (jarfix.refine.batching),
limb lengths (eq. 6), smoothed base point, and the reconstruction; where each keypoint should be."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from jarfix.angles.basepoint import smooth_base
from jarfix.angles.decomposition import Decomposition, decompose, reconstruct
from jarfix.angles.limbs import estimate_lengths
from jarfix.angles.skeleton import KinematicTree
from jarfix.numerics.trajectory import column_runs, dilated, nanmedian, vector_length
from jarfix.refine.batching import refine_many
from jarfix.settings import DEFAULT_WINDOW

LENGTH_BLOCK = 4  # frames pooled (median) per unknown of the limb-length solve


def track_lengths(lengths: np.ndarray, observed: np.ndarray, block: int = LENGTH_BLOCK) -> np.ndarray:
    """Limb lengths (G, L) by eq. 6 (jarfix.angles.limbs), solved on block medians of ``block`` frames and
    interpolated back: lengths change slowly, and the solve costs a tenth (docs/pipeline.md)."""
    g, num = lengths.shape
    nb = -(-g // block)
    padded = np.full((nb * block, num), np.nan)
    padded[:g] = np.where(observed, lengths, np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # blocks with nothing observed
        pooled = nanmedian(padded.reshape(nb, block, num), axis=1)
        centres = np.arange(nb) * block + (min(block, g) - 1) / 2.0
        est = estimate_lengths(pooled, np.isfinite(pooled), frames=np.arange(nb) * block)
        typical = nanmedian(padded, axis=0)
    est = np.where(np.isfinite(est), est, typical)
    if nb == 1:
        return np.broadcast_to(est, (g, num)).copy()
    t = np.arange(g, dtype=float)
    return np.stack([np.interp(t, centres, est[:, l]) for l in range(num)], axis=1)


@dataclass
class Analysis:
    """A track in the joint-angle model on its frame grid (G frames), refined."""

    tree: KinematicTree
    refined: np.ndarray  # (G, L) refined absolute limb angles, radians
    lengths: np.ndarray  # (G, L) estimated limb lengths, pixels
    base: np.ndarray  # (G, 2) smoothed base point
    rebuilt: np.ndarray  # (G, K, 2) full reconstruction (NaN where not annotated)
    decomposition: Decomposition | None = None  # of the track's keypoints, before refinement
    base_valid: np.ndarray | None = None  # (G,) the base point samples it was smoothed from


def _limb_suspects(tree: KinematicTree, suspect: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(G, L) limbs touching a suspect keypoint, and (G,) frames whose root is suspect."""
    node = suspect
    if tree.virtual:
        node = np.concatenate([suspect, suspect[:, list(tree.virtual_members)].any(-1, keepdims=True)], axis=-1)
    return node[:, tree.limbs[:, 0]] | node[:, tree.limbs[:, 1]], node[:, tree.root]


def analyse_many(items: list[tuple], settings, previous: list[Analysis] | None = None) -> list[Analysis]:
    """Decompose and refine tracks given as (xy, mask, tree, suspect) on their frame grids. ``suspect``
    (G, K) keypoints (or None) are left out as evidence: their limbs' angles and lengths count as
    unobserved, so the refiner fills them in from the rest of the track. With ``previous`` analyses
    of the same tracks, only the stretches of limb angles around suspects are refined again."""
    decs, oks = [], []
    for n, (xy, mask, tree, suspect) in enumerate(items):
        dec = previous[n].decomposition if previous is not None else None  # the same keypoints: computed once
        dec = dec if dec is not None else decompose(xy, mask, tree, kind=settings.angle_kind)
        angle_ok, length_ok, base_ok = dec.angle_mask, dec.length_mask, dec.base_mask
        if suspect is not None and suspect.any():
            limb_suspect, root_suspect = _limb_suspects(tree, suspect)
            angle_ok, length_ok, base_ok = angle_ok & ~limb_suspect, length_ok & ~limb_suspect, base_ok & ~root_suspect
        decs.append(dec)
        oks.append((angle_ok, length_ok, base_ok))
    if previous is None:
        refined_all = [r.T for r in refine_many([d.angles.T for d in decs], [ok[0].T for ok in oks], settings)]
    else:
        refined_all = _refine_around(decs, [ok[0] for ok in oks], [item[3] for item in items], previous, settings)
    fps = settings.frame_rate
    out = []
    for n, ((_, _, tree, _), dec, (_, length_ok, base_ok), refined) in enumerate(zip(items, decs, oks, refined_all)):
        refined = np.where(np.isfinite(refined), refined, dec.angles)  # (G, L)
        lengths = track_lengths(dec.lengths, length_ok)
        before = previous[n] if previous is not None else None
        if before is not None and np.array_equal(base_ok, before.base_valid):  # no new root suspect: as before
            base = before.base
        else:
            base = smooth_base(dec.base, valid=base_ok if base_ok.any() else None, fps=fps)
        rebuilt, _ = reconstruct(
            dec.replace(
                angles=refined,
                lengths=lengths,
                base=base,
                angle_mask=dec.angle_mask | np.isfinite(refined),
                length_mask=np.isfinite(lengths),
            ),
            tree,
        )
        out.append(
            Analysis(
                tree,
                _absolute(refined, tree) if dec.kind == "relative" else refined,
                lengths,
                base,
                rebuilt,
                dec,
                base_ok,
            )
        )
    return out


def _absolute(relative: np.ndarray, tree: KinematicTree) -> np.ndarray:
    """(G, L) relative limb angles -> absolute ones, adding each parent limb's, from the root down."""
    out = np.empty_like(relative)
    for l, parent in enumerate(tree.parent_limb):
        out[:, l] = relative[:, l] + (out[:, parent] if parent >= 0 else 0.0)
    return out


def _refine_around(decs, angle_oks, suspects, previous: list[Analysis], settings) -> list[np.ndarray]:
    """Refined angles (G, L) per track: the previous ones, except within half a window of a suspect,
    where a stretch reaching a whole window further on each side is refined again."""
    window = settings.window or DEFAULT_WINDOW
    pieces, places, out, nears = [], [], [], []
    for i, (dec, ok, suspect, prev) in enumerate(zip(decs, angle_oks, suspects, previous)):
        out.append(prev.refined.copy())
        limb_suspect, _ = _limb_suspects(prev.tree, suspect)
        nears.append(dilated(limb_suspect, window // 2))
        for start, l, stop in column_runs(dilated(limb_suspect, window)):
            pieces.append((dec.angles[start:stop, l][None], ok[start:stop, l][None]))
            places.append((i, l, start, stop))
    refined = refine_many([p[0] for p in pieces], [p[1] for p in pieces], settings)
    for (i, l, start, stop), r in zip(places, refined):
        out[i][start:stop, l] = np.where(nears[i][start:stop, l], r[0], out[i][start:stop, l])
    return out


def local_predictions(xy: np.ndarray, mask: np.ndarray, a: Analysis) -> tuple[np.ndarray, np.ndarray]:
    """Where each keypoint should be: its parent plus the refined angle times the estimated length
    (the root: back from its children). Returns the predictions (G, K, 2) and the distances (G, K) of
    the keypoints from them (NaN where not annotated)."""
    tree = a.tree
    k = tree.num_keypoints
    nodes, node_mask = tree.nodes(xy, mask)
    nodes = nodes.copy()
    pred = np.full(nodes.shape, np.nan)
    pred[:, tree.root] = _root_prediction(nodes, node_mask, a)
    if tree.virtual:
        nodes[:, tree.root] = a.base  # the torso centre is only known through its smoothed track
    # every limb at once: a child's prediction hangs from its parent's annotated position, not from
    # the parent's prediction, so the limbs do not depend on each other
    direction = np.stack([np.cos(a.refined), np.sin(a.refined)], axis=-1)  # (G, L, 2)
    pred[:, tree.limbs[:, 1]] = nodes[:, tree.limbs[:, 0]] + a.lengths[..., None] * direction
    dist = vector_length(xy - pred[:, :k])
    return pred[:, :k], np.where(mask, dist, np.nan)


def _root_prediction(nodes: np.ndarray, node_mask: np.ndarray, a: Analysis) -> np.ndarray:
    """Where the root should be: back from each of its children along the refined limb (the median
    over the children), else the smoothed base point. The base point alone lags fast head motion."""
    tree = a.tree
    limbs = np.flatnonzero(tree.limbs[:, 0] == tree.root)
    if tree.virtual or len(limbs) == 0:
        return a.base
    child = tree.limbs[limbs, 1]
    back = nodes[:, child] - a.lengths[:, limbs, None] * np.stack(
        [np.cos(a.refined[:, limbs]), np.sin(a.refined[:, limbs])], axis=-1
    )
    back = np.where(node_mask[:, child, None], back, np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        guess = nanmedian(back, axis=1)
    return np.where(np.isfinite(guess), guess, a.base)
