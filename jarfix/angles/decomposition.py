"""Position matrix M1 <-> base point, joint angles M2 and limb lengths ML (paper eq. 1-3, 7).

Axes: ``...`` is any batch of tracks, T frames, K keypoints, L limbs of a :class:`KinematicTree`.
Everything is vectorised over the batch and the frames; only the limbs are looped over, in
topological order, where a child needs its parent's result. Internally arrays are node- or
limb-major ((N, P) or (L, P) for P = all poses), so that each step reads contiguous rows; the
(..., T, L) arrays of a Decomposition are views of (L, ..., T) memory.

Missing keypoints. A limb has a length only where both ends are annotated, and an angle only where
its end points are annotated (for ``kind="relative"``, also those of its parent limb: a joint
angle needs three points). Elsewhere angle and length are NaN with mask False. An annotated child
whose limb gives no angle hangs from its nearest annotated ancestor (or from the base point when
there is none): its position is kept as ``offsets``, the vector from that ``anchor``. So
``reconstruct(decompose(...))`` gives back every annotated keypoint, up to rounding, and leaves
every unannotated one NaN.

The base point is the root where the root is annotated. Where it is not, it is estimated from the
annotated keypoints nearest to the root in the tree plus their mean offset to the root over the
track, so the base track stays continuous for smoothing; ``base_mask`` says which frames are real.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from jarfix.angles.skeleton import KinematicTree
from jarfix.numerics.trajectory import move_axis

KINDS = ("absolute", "relative")


@dataclass
class Decomposition:
    """A batch of tracks in the joint-angle model. Shapes: (..., T, ...) as noted."""

    kind: str  # "absolute": image-plane angle of each limb; "relative": angle to the parent limb
    base: np.ndarray  # (..., T, 2) base point; NaN only in frames with no annotated keypoint
    base_mask: np.ndarray  # (..., T) True where the base point is the annotated root, not an estimate
    angles: np.ndarray  # (..., T, L) radians, unwrapped over time; NaN where not defined
    angle_mask: np.ndarray  # (..., T, L)
    lengths: np.ndarray  # (..., T, L) pixels; NaN unless both ends of the limb are annotated
    length_mask: np.ndarray  # (..., T, L)
    offsets: np.ndarray  # (..., T, L, 2) child minus anchor where the child cannot use its angle, else NaN
    anchor: np.ndarray  # (..., T, L) node the offset starts from (num_nodes = base point), -1 if unused
    mask: np.ndarray  # (..., T, K) the input mask: which keypoints reconstruct() returns

    def replace(self, **changes) -> Decomposition:
        return replace(self, **changes)


def wrap(angle: np.ndarray) -> np.ndarray:
    """Angles into [-pi, pi)."""
    return (angle + np.pi) % (2 * np.pi) - np.pi


def unwrap(angle: np.ndarray, valid: np.ndarray | None = None, axis: int = -1) -> np.ndarray:
    """Like np.unwrap along ``axis``, stepping over missing (NaN or not ``valid``) entries.

    Each valid entry is unwrapped against the previous valid one, however far back; missing
    entries come back NaN.
    """
    a = move_axis(np.asarray(angle, dtype=float), axis, -1)
    v = np.isfinite(a) if valid is None else move_axis(np.asarray(valid, dtype=bool), axis, -1) & np.isfinite(a)
    shape = a.shape
    series = (int(np.prod(shape[:-1])), shape[-1])
    a, v = a.reshape(series), v.reshape(series)
    out = np.full(a.shape, np.nan)
    values = a[v]  # the valid entries, one series after the other
    if len(values):
        counts = v.sum(-1)
        starts = np.cumsum(counts) - counts
        turns = np.zeros(len(values))
        np.cumsum(np.round(np.diff(values) * (0.5 / np.pi)), out=turns[1:])
        # Count turns within each series only: subtract the count at its first entry.
        turns -= np.repeat(turns[np.minimum(starts, len(values) - 1)], counts)
        out[v] = values - (2 * np.pi) * turns
    return move_axis(out.reshape(shape), -1, axis)


def _node_major(xy: np.ndarray, mask: np.ndarray, tree: KinematicTree):
    """(..., K, 2) keypoints and (..., K) mask -> x, y, mask as (N, P) arrays over all nodes.

    Coordinates that are not finite count as unannotated. A virtual root (the last node) exists
    where all its members are annotated.
    """
    k, n = tree.num_keypoints, tree.num_nodes
    flat = xy.reshape(-1, k, 2)
    x, y = np.empty((n, len(flat))), np.empty((n, len(flat)))
    x[:k], y[:k] = flat[..., 0].T, flat[..., 1].T
    m = np.empty((n, len(flat)), dtype=bool)
    m[:k] = mask.reshape(-1, k).T
    m[:k] &= np.isfinite(x[:k]) & np.isfinite(y[:k])
    if tree.virtual:
        members = list(tree.virtual_members)
        m[k] = m[members].all(0)
        x[k] = np.where(m[k], x[members].mean(0), np.nan)
        y[k] = np.where(m[k], y[members].mean(0), np.nan)
    return x, y, m


def _estimate_root(x: np.ndarray, y: np.ndarray, m: np.ndarray, tree: KinematicTree, frames: int):
    """Base point (P,) x and y: the root, estimated where it is missing (see the module docstring)."""
    r = tree.root
    base_x, base_y = np.where(m[r], x[r], np.nan), np.where(m[r], y[r], np.nan)
    missing = np.flatnonzero(~m[r])
    if not len(missing):
        return base_x, base_y
    # Mean offset root - node per track over the frames where both are annotated (NaN if never):
    # a mean, not a median, is as good for a continuous estimate and many times faster.
    n = tree.num_nodes
    both = (m & m[r]).reshape(n, -1, frames)
    count = both.sum(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        off_x = np.where(both, (x[r] - x).reshape(both.shape), 0.0).sum(-1) / count  # (N, tracks)
        off_y = np.where(both, (y[r] - y).reshape(both.shape), 0.0).sum(-1) / count
    track = missing // frames
    off_x, off_y = off_x[:, track], off_y[:, track]  # (N, M)
    mx, xx, yy = m[:, missing], x[:, missing], y[:, missing]
    # The annotated nodes nearest to the root in the tree that have an offset; failing those, the centroid.
    usable = mx & np.isfinite(off_x)
    depth = np.where(usable, tree.depth[:, None], np.iinfo(int).max)
    nearest = usable & (depth == depth.min(0))
    weight = np.where(nearest.any(0), nearest, mx)
    guess_x = np.where(nearest, xx + np.nan_to_num(off_x), np.where(mx, xx, 0.0))
    guess_y = np.where(nearest, yy + np.nan_to_num(off_y), np.where(mx, yy, 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):  # frames with nothing annotated stay NaN
        total = weight.sum(0)
        base_x[missing] = np.where(weight, guess_x, 0.0).sum(0) / total
        base_y[missing] = np.where(weight, guess_y, 0.0).sum(0) / total
    return base_x, base_y


def _check(xy: np.ndarray, mask: np.ndarray, tree: KinematicTree) -> tuple[np.ndarray, np.ndarray]:
    xy = np.asarray(xy, dtype=float)
    mask = np.asarray(mask, dtype=bool)
    if xy.ndim < 3 or xy.shape[-1] != 2 or xy.shape[-2] != tree.num_keypoints:
        raise ValueError(f"xy must be (..., T, {tree.num_keypoints}, 2), got {xy.shape}")
    if mask.shape != xy.shape[:-1]:
        raise ValueError(f"mask must be {xy.shape[:-1]}, got {mask.shape}")
    return xy, mask


def decompose(xy: np.ndarray, mask: np.ndarray, tree: KinematicTree, kind: str = "absolute") -> Decomposition:
    """Keypoints (..., T, K, 2) with mask (..., T, K) -> :class:`Decomposition` (paper M1 -> M2, ML).

    Keypoints with non-finite coordinates count as unannotated.
    """
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    xy, mask = _check(xy, mask, tree)
    shape = mask.shape[:-1]  # (..., T)
    n, num_limbs = tree.num_nodes, tree.num_limbs
    parent, child = tree.limbs[:, 0], tree.limbs[:, 1]
    x, y, m = _node_major(xy, mask, tree)  # (N, P)
    base_x, base_y = _estimate_root(x, y, m, tree, shape[-1])

    vx, vy = x[child] - x[parent], y[child] - y[parent]  # (L, P)
    complete = m[child] & m[parent]
    absolute = np.where(complete, np.arctan2(vy, vx), np.nan)
    lengths = np.where(complete, np.sqrt(vx * vx + vy * vy), np.nan)
    if kind == "absolute":
        angles, angle_mask = absolute, complete
    else:
        has_parent_limb = (tree.parent_limb >= 0)[:, None]
        pl = np.maximum(tree.parent_limb, 0)
        angle_mask = complete & (complete[pl] | ~has_parent_limb)
        angles = np.where(angle_mask, wrap(absolute - np.where(has_parent_limb, absolute[pl], 0.0)), np.nan)
    series = (num_limbs, int(np.prod(shape[:-1])), shape[-1])  # (L, tracks, T)
    angles = unwrap(angles.reshape(series), angle_mask.reshape(series)).reshape(angle_mask.shape)

    # Nearest annotated ancestor of each node per pose; n stands for the base point.
    ancestor = np.empty(m.shape, dtype=np.intp)
    ancestor[tree.root] = n
    for p, c in tree.limbs:
        ancestor[c] = np.where(m[p], p, ancestor[p])
    uses_offset = m[child] & ~angle_mask  # (L, P)
    anchor = np.full(uses_offset.shape, -1, dtype=np.intp)
    offsets = np.full(uses_offset.shape + (2,), np.nan)
    limb, pose = np.nonzero(uses_offset)
    if len(limb):
        start = ancestor[child[limb], pose]
        on_base, node = start == n, np.minimum(start, n - 1)
        anchor[limb, pose] = start
        offsets[limb, pose, 0] = x[child[limb], pose] - np.where(on_base, base_x[pose], x[node, pose])
        offsets[limb, pose, 1] = y[child[limb], pose] - np.where(on_base, base_y[pose], y[node, pose])

    def per_pose(a: np.ndarray) -> np.ndarray:  # (L, P, ...) -> a (..., T, L, ...) view
        return move_axis(a.reshape(a.shape[:1] + shape + a.shape[2:]), 0, len(shape))

    return Decomposition(
        kind=kind,
        base=np.stack([base_x, base_y], axis=-1).reshape(shape + (2,)),
        base_mask=m[tree.root].reshape(shape),
        angles=per_pose(angles),
        angle_mask=per_pose(angle_mask),
        lengths=per_pose(lengths),
        length_mask=per_pose(complete),
        offsets=per_pose(offsets),
        anchor=per_pose(anchor),
        mask=m[: tree.num_keypoints].T.reshape(mask.shape),
    )


def reconstruct(dec: Decomposition, tree: KinematicTree) -> tuple[np.ndarray, np.ndarray]:
    """:class:`Decomposition` -> keypoints (..., T, K, 2) and their mask (..., T, K), equal to ``dec.mask``.

    A child is placed from its parent by angle and length where both are given (masks True) and
    the parent is annotated, else from its anchor by its offset. Unannotated keypoints are NaN.
    Uses ``dec.base`` for the root, so a smoothed base point moves the whole pose.
    """
    n, k = tree.num_nodes, tree.num_keypoints
    shape = dec.mask.shape[:-1]
    axis, poses = len(shape), int(np.prod(shape))

    def limb_major(a: np.ndarray) -> np.ndarray:  # (..., T, L, ...) -> (L, P, ...), no copy for our own views
        a = move_axis(np.asarray(a), axis, 0)
        return a.reshape((a.shape[0], poses) + a.shape[1 + axis :])

    m = np.empty((n, poses), dtype=bool)
    m[:k] = dec.mask.reshape(-1, k).T
    if tree.virtual:
        m[k] = m[list(tree.virtual_members)].all(0)
    base = dec.base.reshape(-1, 2)
    px, py = np.full((n + 1, m.shape[1]), np.nan), np.full((n + 1, m.shape[1]), np.nan)
    px[n], py[n] = base[:, 0], base[:, 1]
    px[tree.root] = np.where(m[tree.root], base[:, 0], np.nan)
    py[tree.root] = np.where(m[tree.root], base[:, 1], np.nan)

    relative = dec.kind == "relative"
    angles = limb_major(dec.angles).astype(float, copy=relative)  # relative: overwritten with absolute angles
    lengths, anchor, offsets = limb_major(dec.lengths), limb_major(dec.anchor), limb_major(dec.offsets)
    use_angle = limb_major(dec.angle_mask) & limb_major(dec.length_mask) & m[tree.limbs[:, 0]]
    for level in tree.limb_levels:  # the limbs of one depth at once: their parents and anchors are placed
        p, c = tree.limbs[level, 0], tree.limbs[level, 1]
        angle = angles[level]
        if relative:
            parent_limb = tree.parent_limb[level]
            below = parent_limb >= 0
            if below.any():
                angle[below] = angle[below] + angles[parent_limb[below]]
        use = use_angle[level]
        px[c] = np.where(use, px[p] + lengths[level] * np.cos(angle), np.nan)
        py[c] = np.where(use, py[p] + lengths[level] * np.sin(angle), np.nan)
        row, pose = np.nonzero(anchor[level] >= 0)
        if len(pose):
            start = anchor[level[row], pose]
            px[c[row], pose] = px[start, pose] + offsets[level[row], pose, 0]
            py[c[row], pose] = py[start, pose] + offsets[level[row], pose, 1]
        if relative:  # the direction these limbs really have, for their children's relative angles
            angle = np.where(use, angle, np.nan)
            if len(pose):
                angle[row, pose] = np.arctan2(py[c[row], pose] - py[p[row], pose], px[c[row], pose] - px[p[row], pose])
            angles[level] = angle

    keep = m[:k].T
    xy = np.stack([np.where(keep, px[:k].T, np.nan), np.where(keep, py[:k].T, np.nan)], axis=-1)
    return xy.reshape(shape + (k, 2)), dec.mask.copy()
