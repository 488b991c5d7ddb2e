"""Joint-angle-based refinement (JAR) of tracks: angles -> refiner -> rebuilt keypoints.

Per track, on the video's frame grid (unlabelled frames are unobserved samples, not jumps):
1. decompose the keypoints into a base point, one absolute angle per limb and limb lengths;
2. refine every angle sequence with the BiGRU-Attention refiner, estimate smooth limb lengths
   (robust eq. 6) and smooth the base point (Savitzky-Golay, eq. 4-5);
3. rebuild: ``smooth`` mode returns the full reconstruction (the paper's output); ``fix`` mode
   keeps each keypoint unless it is judged wrong:
   - swaps: a left/right group (a single joint, forearm, lower leg, whole limb) is swapped back in a
     frame where the swapped assignment is closer to the reconstruction by ``swap_margin`` per pair;
     then where it is closer to the keypoints' own running medians (a reconstruction can follow a
     short swap), if that does not make the pair's trajectories rougher;
   - outliers: a keypoint further than ``outlier_threshold`` from its prediction (its parent plus
     the refined angle and the estimated length) and ``temporal_threshold`` from its own running
     median, or further than ``outlier_threshold_alone`` from its prediction, or further than
     ``temporal_threshold_alone`` from its running median, or (in its first or last ``END_FRAMES``
     annotated frames, where a running median cannot tell) further than ``END_THRESHOLD`` from its
     prediction, or on another keypoint (within ``COINCIDENT``) that is usually further away than
     ``outlier_threshold`` (one joint clicked twice), is replaced by the linear interpolation of its
     own trajectory over the outliers,
     unless that is within ``outlier_threshold`` of where it is;
   - crossed pairs: an outlier whose prediction lies on its left/right counterpart is swapped with it;
   - acceptance: a run of corrections is kept only if it makes the trajectory less rough;
   - jitter: the other keypoints move towards a light Savitzky-Golay smoothing of the corrected
     track, by at most ``smooth_cap`` of the person's size.
Thresholds are fractions of the person's size; they were chosen with scripts/bench.py
(docs/PIPELINE.md).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import binary_dilation, label, maximum, median_filter, minimum

from jarfix.angles import decompose, reconstruct
from jarfix.basepoint import smooth_base
from jarfix.filters import interpolate_columns
from jarfix.limbs import estimate_lengths
from jarfix.savgol import savgol_filter
from jarfix.skeleton import KinematicTree, build_tree
from jarfix.tracks import OUTLIER, SMOOTHED, SWAP, Layout, Track

SWAP_CHAINS = (("shoulder", "elbow", "wrist"), ("hip", "knee", "ankle"), ("elbow", "wrist"), ("knee", "ankle"))
LENGTH_BLOCK = 4  # frames pooled (median) per unknown of the limb-length solve
JITTER_WINDOW_S = 0.37  # Savitzky-Golay window of the jitter step, seconds (order 2): 11 frames at 30 fps
REFINER_BATCH = 256  # windows per forward pass: bounds the attention's memory (4 heads x 100 x 100 each)
DEFAULT_STRIDE = 50  # half the window: as accurate as 10 on synthetic and real tracks, 5x faster (docs/MODEL.md)
END_FRAMES = 2  # a keypoint's first and last annotated frames: the joint-angle model alone judges them ...
END_THRESHOLD = 0.12  # ... at this fraction of the person's size
COINCIDENT = 0.02  # a keypoint this close (fraction of size) to another, usually apart, is a candidate outlier
PERSIST_WINDOW = 17  # labelled samples of the running medians of persistent_evidence: a run of up to 8 stays a minority
PERSIST_LIMB = 0.15  # a keypoint whose every limb vector is this far (fraction of size) from its running median ...
PERSIST_BODY = 0.08  # ... and its place in the pose (from the pose's centre) this far from its own is a candidate
PERSIST_ACCEPT = 0.45  # such candidates need a run to be only this much less rough (others: settings.accept_ratio)


def _model(settings):
    """The refiner: numpy on CPU (``settings.backend``), else torch with ``settings.threads`` threads."""
    if settings.device == "cpu" and settings.backend == "numpy":
        from jarfix.npmodel import load_default

        return load_default()
    import torch

    from jarfix.model import load_default

    threads = settings.threads or _idle_cores()
    if torch.get_num_threads() != threads:
        torch.set_num_threads(threads)
    return load_default(settings.device)


def _idle_cores() -> int:
    """Threads for the refiner: the cores not already busy. Its GRUs take many small steps, and
    threads that wait on a loaded core made it 10x slower on a busy 2-core machine (docs/MODEL.md)."""
    import os

    cores = os.cpu_count() or 1
    try:
        busy = os.getloadavg()[0]
    except OSError:
        busy = cores - 1
    return max(1, min(cores, cores - int(busy)))  # measured idle: 2 threads 1.4x faster than 1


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


def nanmedian(a: np.ndarray, axis: int) -> np.ndarray:
    """np.nanmedian by one sort (NaNs sort last): numpy's own takes a slow masked-array path along
    short axes, which made it a fifth of the pipeline's time. All-NaN slices give NaN, silently."""
    a = np.sort(a, axis=axis)
    n = np.sum(~np.isnan(a), axis=axis, keepdims=True)
    lo = np.take_along_axis(a, np.maximum((n - 1) // 2, 0), axis=axis)
    hi = np.take_along_axis(a, np.maximum(n // 2, 0), axis=axis)
    return np.squeeze(np.where(n > 0, (lo + hi) / 2, np.nan), axis=axis)


def track_lengths(lengths: np.ndarray, observed: np.ndarray, block: int = LENGTH_BLOCK) -> np.ndarray:
    """Limb lengths (G, L) by eq. 6 (jarfix.limbs), solved on block medians of ``block`` frames and
    interpolated back: lengths change slowly, and the solve costs a tenth (docs/PIPELINE.md)."""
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


def _refiner_window(settings) -> int:
    if settings.refiner == "smoothnet":
        from jarfix.baselines_nn import SmoothNetConfig

        return SmoothNetConfig.window
    return _model(settings).config.window


def padded_length(length: np.ndarray, window: int) -> np.ndarray:
    """The length a sequence is padded to for the refiner: rounded up to a multiple of an eighth of
    its power of two (at most 12.5 % longer), but not beyond the window if it fits in one. It
    depends on the sequence alone, so a track's result does not depend on which other tracks share
    its batch (or on the number of worker processes)."""
    length = np.asarray(length)
    step = 2 ** np.maximum(np.floor(np.log2(np.maximum(length, 1))).astype(int) - 3, 0)
    padded = -(-length // step) * step
    return np.where(length <= window, np.minimum(padded, window), padded)


def refine_many(angles: list[np.ndarray], observed: list[np.ndarray], settings) -> list[np.ndarray]:
    """Refine the (N_i, G_i) angle sequences of many tracks: sequences are padded (unobserved) to
    :func:`padded_length` and those of one padded length go through the refiner together, which is
    many times faster than one small batch per track."""
    from jarfix.refiner import refine_angles

    rows = [(i, r) for i, a in enumerate(angles) for r in range(len(a))]
    window = settings.window or _refiner_window(settings)
    padded = padded_length(np.array([angles[i].shape[1] for i, _ in rows], dtype=int), window)
    out = [np.empty_like(a) for a in angles]
    for t in np.unique(padded):
        members = [rows[o] for o in np.flatnonzero(padded == t)]
        x = np.full((len(members), t), np.nan)
        ok = np.zeros((len(members), t), bool)
        for m, (i, r) in enumerate(members):
            g = angles[i].shape[1]
            x[m, :g], ok[m, :g] = angles[i][r], observed[i][r]
        if settings.refiner == "smoothnet":  # the SmoothNet-architecture baseline, for comparisons
            from jarfix.baselines_nn import smoothnet_refine_angles

            refined = smoothnet_refine_angles(x, ok)
        else:
            refined = refine_angles(x, ok, model=_model(settings), window=settings.window,
                                    stride=settings.stride or DEFAULT_STRIDE, device=settings.device,
                                    batch_size=REFINER_BATCH).angles
        for m, (i, r) in enumerate(members):
            out[i][r] = refined[m, :angles[i].shape[1]]
    return out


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
    for xy, mask, tree, suspect in items:
        dec = decompose(xy, mask, tree, kind=settings.angle_kind)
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
    fps = settings.fps or 30.0
    out = []
    for (xy, mask, tree, _), dec, (_, length_ok, base_ok), refined in zip(items, decs, oks, refined_all):
        refined = np.where(np.isfinite(refined), refined, dec.angles)  # (G, L)
        lengths = track_lengths(dec.lengths, length_ok)
        base = smooth_base(dec.base, valid=base_ok if base_ok.any() else None, fps=fps)
        rebuilt, _ = reconstruct(dec.replace(angles=refined, lengths=lengths, base=base,
                                             angle_mask=dec.angle_mask | np.isfinite(refined),
                                             length_mask=np.isfinite(lengths)), tree)
        out.append(Analysis(tree, _absolute(refined, tree) if dec.kind == "relative" else refined, lengths, base,
                            rebuilt))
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
    window = settings.window or 100
    near_kernel, context_kernel = np.ones((window // 2 * 2 + 1, 1), bool), np.ones((2 * window + 1, 1), bool)
    pieces, places, out = [], [], []
    for i, (dec, ok, suspect, prev) in enumerate(zip(decs, angle_oks, suspects, previous)):
        out.append(prev.refined.copy())
        limb_suspect, _ = _limb_suspects(prev.tree, suspect)
        context, n = label(binary_dilation(limb_suspect, context_kernel), structure=[[0, 1, 0]] * 3)
        for region in range(1, n + 1):
            rows, cols = np.nonzero(context == region)
            l, start, stop = cols[0], rows.min(), rows.max() + 1
            pieces.append((dec.angles[start:stop, l][None], ok[start:stop, l][None]))
            places.append((i, l, start, stop))
    refined = refine_many([p[0] for p in pieces], [p[1] for p in pieces], settings)
    for (i, l, start, stop), r in zip(places, refined):
        keep = binary_dilation(_limb_suspects(previous[i].tree, suspects[i])[0][:, l], near_kernel[:, 0])[start:stop]
        out[i][start:stop, l] = np.where(keep, r[0], out[i][start:stop, l])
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
    for l, (p, c) in enumerate(tree.limbs):
        direction = np.stack([np.cos(a.refined[:, l]), np.sin(a.refined[:, l])], axis=-1)
        pred[:, c] = nodes[:, p] + a.lengths[:, l, None] * direction
    dist = np.linalg.norm(xy - pred[:, :k], axis=-1)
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
        [np.cos(a.refined[:, limbs]), np.sin(a.refined[:, limbs])], axis=-1)
    back = np.where(node_mask[:, child, None], back, np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        guess = nanmedian(back, axis=1)
    return np.where(np.isfinite(guess), guess, a.base)


def fix_swaps(xy: np.ndarray, mask: np.ndarray, reference: np.ndarray, groups, margin: float,
              rounds: int = 3, exclude: np.ndarray | None = None) -> np.ndarray:
    """Swap back, frame by frame, the left/right groups whose swap brings the keypoints closest to
    ``reference``: in each round the group with the largest total gain, if it gains more than
    ``margin`` (pixels) per pair; keypoints in ``exclude`` are not touched. Modifies ``xy``; returns
    the (G, K) mask of swapped keypoints."""
    swapped = np.zeros(mask.shape, bool) if exclude is None else exclude.copy()
    if not groups:
        return swapped
    ref_ok = np.isfinite(reference[..., 0])
    mirror = np.arange(mask.shape[1])
    for g in groups:
        mirror[g[:, 0]], mirror[g[:, 1]] = g[:, 1], g[:, 0]
    for _ in range(rounds):
        now = np.linalg.norm(xy - reference, axis=-1)  # (G, K): each keypoint from its reference
        alt = np.linalg.norm(xy[:, mirror] - reference, axis=-1)  # ... its counterpart from it
        free = mask & ref_ok & ~swapped
        gains = []
        for g in groups:
            left, right = g[:, 0], g[:, 1]
            ok = (free[:, left] & free[:, right]).all(axis=1)
            gain = (now[:, left] + now[:, right] - alt[:, left] - alt[:, right]).sum(1)
            gains.append(np.where(ok & (gain > margin * len(g)), gain, -np.inf))
        gains = np.stack(gains, axis=1)  # (G, groups)
        best = np.argmax(gains, axis=1)
        do = np.isfinite(gains[np.arange(len(best)), best])
        if not do.any():
            break
        for gi, g in enumerate(groups):
            rows = np.flatnonzero(do & (best == gi))[:, None]
            if len(rows):
                left, right = g[:, 0], g[:, 1]
                xy[rows, left], xy[rows, right] = xy[rows, right].copy(), xy[rows, left].copy()
                swapped[rows, left] = swapped[rows, right] = True
    return swapped if exclude is None else swapped & ~exclude


def filled_grid(xy: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(G, K, 2) trajectories on the frame grid with unannotated samples filled linearly."""
    g, k, _ = xy.shape
    return interpolate_columns(np.arange(g, dtype=float), np.nan_to_num(xy.reshape(g, 2 * k)),
                               np.repeat(mask, 2, axis=1)).reshape(g, k, 2)


def mirror_pairs(layout: Layout) -> list[tuple[int, int]]:
    """The (left, right) keypoint pairs of a layout."""
    return [tuple(g[0]) for g in swap_groups(layout) if len(g) == 1]


def smooth_jitter(xy: np.ndarray, mask: np.ndarray, fps: float, cap: float) -> np.ndarray:
    """Light Savitzky-Golay smoothing on the grid (gaps interpolated), each move capped at ``cap`` px."""
    g = len(xy)
    window = int(round(JITTER_WINDOW_S * fps)) | 1
    window = min(window, g if g % 2 else g - 1)
    if window < 5:
        return xy.copy()
    smooth = savgol_filter(filled_grid(xy, mask), window, 2)
    step = smooth - xy
    dist = np.linalg.norm(step, axis=-1, keepdims=True)
    scale = np.minimum(1.0, cap / np.maximum(dist, 1e-12))
    return np.where(mask[..., None], xy + step * scale, xy)


def near_ends(mask: np.ndarray, n: int) -> np.ndarray:
    """(G, K): the first and last ``n`` annotated samples of each keypoint."""
    count = np.cumsum(mask, axis=0)
    return mask & ((count <= n) | (count > count[-1] - n))


def bridged(xy: np.ndarray, mask: np.ndarray, gaps: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """(G, K, 2): each trajectory interpolated linearly over its ``gaps`` from its other annotated
    samples (constant beyond the first/last); ``fallback`` for keypoints with no other sample."""
    keep = mask & ~gaps
    return np.where(keep.any(axis=0)[:, None], filled_grid(xy, keep), fallback)


def coincident(xy: np.ndarray, mask: np.ndarray, close: float, apart: float) -> np.ndarray:
    """(G, K): keypoints within ``close`` (pixels) of another keypoint of the same pose that is
    usually (the track's median) more than ``apart`` away: one joint clicked twice."""
    k = mask.shape[1]
    dist = np.linalg.norm(xy[:, :, None] - xy[:, None, :], axis=-1)  # (G, K, K)
    dist = np.where(mask[:, :, None] & mask[:, None, :] & ~np.eye(k, dtype=bool), dist, np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        typical = nanmedian(dist, axis=0)  # (K, K)
    return ((dist < close) & (typical > apart)).any(axis=2)


def running_median(xy: np.ndarray, mask: np.ndarray, window: int) -> np.ndarray:
    """(G, K, 2) running median of each keypoint's trajectory over ``window`` frames (gaps interpolated)."""
    return median_filter(filled_grid(xy, mask), size=(min(window, len(xy)), 1, 1), mode="nearest")


def deviation(xy: np.ndarray, mask: np.ndarray, median: np.ndarray) -> np.ndarray:
    """(G, K) distance of each keypoint from its running median (:func:`running_median`): large for
    a keypoint that jumps away and back, small for smooth fast motion; 0 where not annotated."""
    return np.where(mask, np.linalg.norm(xy - median, axis=-1), 0.0)


def _roughness(xy: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(G, K) |second difference| of each trajectory on the grid, gaps filled linearly (so a
    sparsely labelled track is judged by its labelled frames)."""
    filled = filled_grid(xy, mask)
    acc = np.linalg.norm(filled[2:] - 2 * filled[1:-1] + filled[:-2], axis=-1)
    return np.pad(acc, ((1, 1), (0, 0)))


def _run_totals(values: np.ndarray, selected: np.ndarray, margin: int = 2,
                observed: np.ndarray | None = None) -> np.ndarray:
    """(G,) for each selected frame: the sum of ``values`` over its run of consecutive selected frames,
    widened by ``margin`` frames on each side; 0 elsewhere. With ``observed`` (G,), runs are counted
    over the observed samples (selected samples with only unobserved frames between them form one
    run, as on a sparsely labelled track) and widened by ``margin`` observed samples."""
    if observed is not None and not observed.all():
        selected_runs = _bridge_unobserved(selected, observed)
    else:
        selected_runs, observed = selected, None
    runs, n = label(selected_runs)
    if n == 0:
        return np.zeros(len(values))
    idx = np.arange(len(values))
    first = minimum(idx, runs, np.arange(1, n + 1)).astype(int)
    last = maximum(idx, runs, np.arange(1, n + 1)).astype(int)
    samples = np.flatnonzero(observed) if observed is not None else np.zeros(0, int)
    if len(samples):
        first = np.minimum(first, samples[np.maximum(np.searchsorted(samples, first) - margin, 0)])
        last = np.maximum(last, samples[np.minimum(np.searchsorted(samples, last, side="right") - 1 + margin,
                                                   len(samples) - 1)])
    else:
        first, last = np.maximum(first - margin, 0), np.minimum(last + margin, len(values) - 1)
    csum = np.concatenate([[0.0], np.cumsum(values)])
    totals = csum[last + 1] - csum[first]
    return np.where(selected, totals[np.maximum(runs, 1) - 1], 0.0)


def _bridge_unobserved(selected: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """(G,) ``selected`` also on the unobserved frames between two selected observed samples."""
    g = len(selected)
    at = np.arange(g)
    marked = selected & observed
    prev_obs = np.maximum.accumulate(np.where(observed, at, -1))
    next_obs = np.minimum.accumulate(np.where(observed, at, g)[::-1])[::-1]
    prev_ok = np.where(prev_obs >= 0, marked[np.clip(prev_obs, 0, g - 1)], False)
    next_ok = np.where(next_obs < g, marked[np.clip(next_obs, 0, g - 1)], False)
    return selected | (~observed & prev_ok & next_ok)


def _smoother(candidate: np.ndarray, current: np.ndarray, mask: np.ndarray, changed: np.ndarray,
              ratio: float) -> np.ndarray:
    """(G, K): the changed keypoints whose run of changes makes their trajectory at least ``ratio``
    times less rough. A wrong keypoint's replacement removes jumps; a good one's in fast motion does not."""
    keep = np.zeros_like(changed)
    if not changed.any():
        return keep
    new, old = _roughness(candidate, mask), _roughness(current, mask)
    for k in np.flatnonzero(changed.any(axis=0)):
        keep[:, k] = changed[:, k] & (_run_totals(new[:, k], changed[:, k], observed=mask[:, k])
                                      < ratio * _run_totals(old[:, k], changed[:, k], observed=mask[:, k]))
    return keep


def _crossed_pairs(xy: np.ndarray, mask: np.ndarray, pred: np.ndarray, outliers: np.ndarray, swapped: np.ndarray,
                   layout: Layout) -> np.ndarray:
    """(G, K): left/right pairs with an outlier on either side whose predictions each lie within half
    their distance of the other side's keypoint (or one of them within a quarter): the annotator
    swapped them. The swap must still pass the roughness test."""
    crossed = np.zeros(mask.shape, bool)
    if not outliers.any():
        return crossed
    for left, right in mirror_pairs(layout):
        apart = np.linalg.norm(xy[:, left] - xy[:, right], axis=-1)
        to_right = np.linalg.norm(pred[:, left] - xy[:, right], axis=-1)
        to_left = np.linalg.norm(pred[:, right] - xy[:, left], axis=-1)
        near = ((to_right < apart / 2) & (to_left < apart / 2)) | (np.minimum(to_right, to_left) < apart / 4)
        pair = (mask[:, left] & mask[:, right] & (outliers[:, left] | outliers[:, right])
                & ~swapped[:, left] & ~swapped[:, right] & near)
        crossed[:, left] |= pair
        crossed[:, right] |= pair
    return crossed


def _keep_smoother_swaps(fixed: np.ndarray, xy: np.ndarray, mask: np.ndarray, swapped: np.ndarray, layout: Layout,
                         ratio: float) -> np.ndarray:
    """Undo, pair by pair, the runs of swaps that do not make the two trajectories ``ratio`` times less rough."""
    keep = swapped.copy()
    if not swapped.any():
        return keep
    new, old = _roughness(fixed, mask), _roughness(xy, mask)
    for left, right in mirror_pairs(layout):
        pair = swapped[:, left] & swapped[:, right]
        if not pair.any():
            continue
        both = mask[:, left] & mask[:, right]
        undo = pair & (_run_totals(new[:, left] + new[:, right], pair, observed=both)
                       >= ratio * _run_totals(old[:, left] + old[:, right], pair, observed=both))
        fixed[undo, left], fixed[undo, right] = xy[undo, left], xy[undo, right]
        keep[undo, left] = keep[undo, right] = False
    return keep


def _beyond(dist: np.ndarray, mask: np.ndarray, threshold: float, adaptive: float) -> np.ndarray:
    """dist > threshold, the threshold raised per keypoint to ``adaptive`` times the keypoint's median
    distance over the track: a fast wrist misses its prediction by more than a slow hip does."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        typical = nanmedian(np.where(mask, dist, np.nan), axis=0)
    return np.nan_to_num(dist) > np.maximum(threshold, adaptive * np.nan_to_num(typical))


def _aligned(reference: np.ndarray, xy: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The reconstruction moved, per frame, by the median offset to the keypoints (drift of the chain)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        offset = nanmedian(np.where(mask[..., None], xy - reference, np.nan), axis=1)
    return reference + np.nan_to_num(offset)[:, None, :]


# --------------------------------------------------------------------------- errors that persist (issue 13)
# A wrong keypoint repeated over several labelled frames moves a 13-frame running median with it, and
# the refiner follows it; at a track's ends a running median cannot tell at all. The evidence below
# does not depend on the error being brief: medians over PERSIST_WINDOW *labelled* samples, whatever
# the gap in frame numbers (a run of up to 8 stays a minority), with windows shifted inside the
# track at its ends (not padded with the end sample, which may be the error), of quantities that
# stay put while the person moves: each limb vector (a displaced joint changes all of its limbs at
# once) and each keypoint's place relative to the pose's centre.


def sample_running_median(values: np.ndarray, observed: np.ndarray, window: int) -> np.ndarray:
    """(G, C) running median of each column over its ``observed`` samples only, ``window`` samples
    wide (odd; shifted inside the column's samples at its ends; the median of all of them when there
    are fewer); NaN where not observed. Columns with the same observed rows are done together."""
    out = np.full(values.shape, np.nan)
    if (observed == observed[:, :1]).all():  # one pattern for all columns (the usual case)
        groups = [(observed[:, 0], np.arange(observed.shape[1]))]
    else:
        patterns, which = np.unique(np.packbits(observed, axis=0).T, axis=0, return_inverse=True)
        groups = [(observed[:, np.flatnonzero(which.ravel() == p)[0]], np.flatnonzero(which.ravel() == p))
                  for p in range(len(patterns))]
    half = window // 2
    for pattern, cols in groups:
        rows = np.flatnonzero(pattern)
        n = len(rows)
        if n == 0:
            continue
        x = values[np.ix_(rows, cols)]
        if n <= window:
            out[np.ix_(rows, cols)] = np.median(x, axis=0)
            continue
        medians = median_filter(x, size=(window, 1), mode="nearest")
        medians[:half], medians[n - half:] = medians[half], medians[n - 1 - half]  # windows shifted inside
        out[np.ix_(rows, cols)] = medians
    return out


@dataclass
class Persistent:
    """Evidence against errors that persist (:func:`persistent_evidence`), on the frame grid."""

    off_limb: np.ndarray  # (G, K) pixels
    off_place: np.ndarray  # (G, K) pixels


def persistent_evidence(xy: np.ndarray, mask: np.ndarray, tree: KinematicTree,
                        window: int = PERSIST_WINDOW) -> Persistent:
    """How far (pixels) each keypoint's limb vectors are from their running medians over ``window``
    labelled samples (the smallest over the keypoint's limbs: a displaced joint moves all of them, a
    displaced neighbour only one), and how far its place relative to the pose's centre (the median
    of the annotated keypoints) is from its own; 0 where not annotated or without limbs."""
    g, k = mask.shape
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        centre = nanmedian(np.where(mask[..., None], xy, np.nan), axis=1)  # (G, 2)
    place = np.nan_to_num(xy - centre[:, None])
    typical = sample_running_median(place.reshape(g, 2 * k), np.repeat(mask, 2, axis=1), window).reshape(g, k, 2)
    off_place = np.where(mask, np.linalg.norm(place - typical, axis=-1), 0.0)
    limbs = tree.limbs[(tree.limbs < k).all(axis=1)]
    if len(limbs) == 0:
        return Persistent(np.zeros((g, k)), off_place)
    ok = mask[:, limbs[:, 0]] & mask[:, limbs[:, 1]]  # (G, L)
    vec = np.nan_to_num(xy[:, limbs[:, 1]] - xy[:, limbs[:, 0]])
    typical = sample_running_median(vec.reshape(g, -1), np.repeat(ok, 2, axis=1), window).reshape(vec.shape)
    off_limb = np.where(ok, np.linalg.norm(vec - typical, axis=-1), np.inf)
    least = np.full((g, k), np.inf)
    for l, (parent, child) in enumerate(limbs):
        least[:, parent] = np.fmin(least[:, parent], off_limb[:, l])
        least[:, child] = np.fmin(least[:, child], off_limb[:, l])
    return Persistent(np.where(mask & np.isfinite(least), least, 0.0), off_place)


def persistent_candidates(evidence: Persistent, mask: np.ndarray, size: float, settings) -> np.ndarray:
    """(G, K): keypoints whose limbs and place in the pose both moved away from their running medians
    over labelled samples (:func:`persistent_evidence`), by ``PERSIST_LIMB`` and ``PERSIST_BODY``."""
    return (_beyond(evidence.off_limb, mask, PERSIST_LIMB * size, settings.adaptive)
            & _beyond(evidence.off_place, mask, PERSIST_BODY * size, settings.adaptive))


def held_to_base(xy: np.ndarray, mask: np.ndarray, gaps: np.ndarray, replacement: np.ndarray,
                 base: np.ndarray) -> np.ndarray:
    """``replacement`` (G, K, 2), except for the ``gaps`` before a keypoint's first or after its last
    other annotated sample (a track's ends, where its own trajectory can only be held constant):
    there the keypoint keeps its offset from the smoothed base point at that nearest sample, so it
    moves on with the person."""
    keep = mask & ~gaps
    seen = np.cumsum(keep, axis=0)
    beyond = gaps & ((seen == 0) | (seen == seen[-1:])) & keep.any(axis=0)
    if not beyond.any() or not np.isfinite(base).all():
        return replacement
    offset = filled_grid(np.nan_to_num(xy - base[:, None]), keep)
    return np.where(beyond[..., None], base[:, None] + offset, replacement)


@dataclass
class _Job:
    track: Track
    size: float
    xy: np.ndarray
    mask: np.ndarray
    rows: np.ndarray
    tree: KinematicTree
    median: np.ndarray | None = None  # running_median of xy, once computed
    evidence: Persistent | None = None  # persistent_evidence of xy, once computed


def propose(tracks: list[Track], settings) -> list[tuple[np.ndarray, np.ndarray]]:
    """New coordinates (T, K, 2) and reason codes (T, K) for each track; see the module docstring."""
    from threadpoolctl import threadpool_limits

    # one BLAS thread: the refiner's and the solvers' matrices are small, and BLAS threads waiting
    # on a busy core made the numpy refiner 30x slower on a 2-core machine (docs/BENCHMARKS.md)
    with threadpool_limits(limits=1, user_api="blas"):
        return _propose(tracks, settings)


def _propose(tracks: list[Track], settings) -> list[tuple[np.ndarray, np.ndarray]]:
    from jarfix.pipeline import track_size

    jobs = []
    for t in tracks:
        xy, mask, rows = _grid(t)
        jobs.append(_Job(t, track_size(t), xy, mask, rows, build_tree(t.layout, root=settings.root, annotated=t.mask)))
    firsts = analyse_many([(j.xy, j.mask, j.tree, None) for j in jobs], settings)
    if settings.mode == "smooth":
        return [_smooth_output(j, a, settings) for j, a in zip(jobs, firsts)]
    suspects = []
    for j, a in zip(jobs, firsts):
        _, dist = local_predictions(j.xy, j.mask, a)
        j.median = running_median(j.xy, j.mask, settings.temporal_window)
        jumpy = deviation(j.xy, j.mask, j.median) > settings.temporal_threshold * j.size
        j.evidence = persistent_evidence(j.xy, j.mask, j.tree)
        persistent = persistent_candidates(j.evidence, j.mask, j.size, settings)
        suspects.append(j.mask & (((dist > settings.outlier_threshold * j.size) & jumpy) | persistent))
    again = [i for i, sus in enumerate(suspects) if sus.any()]  # the rest keep their first analysis
    seconds = list(firsts)
    for i, a in zip(again, analyse_many([(jobs[i].xy, jobs[i].mask, jobs[i].tree, suspects[i]) for i in again],
                                        settings, previous=[firsts[i] for i in again])):
        seconds[i] = a
    return [_fix_output(j, a, settings) for j, a in zip(jobs, seconds)]


def _smooth_output(j: _Job, a: Analysis, settings) -> tuple[np.ndarray, np.ndarray]:
    out = np.where(j.mask[..., None] & np.isfinite(a.rebuilt), a.rebuilt, j.xy)
    reason = np.where(np.linalg.norm(out - j.xy, axis=-1) > settings.outlier_threshold * j.size, OUTLIER, SMOOTHED)
    return out[j.rows], reason[j.rows].astype(np.int8)


def _candidates(fixed: np.ndarray, mask: np.ndarray, a: Analysis, off_median: np.ndarray, size: float,
                settings, evidence: Persistent) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(G, K) candidate outliers (see the module docstring), the (G, K, 2) predictions, and which of
    the candidates the evidence against persistent errors found (:func:`persistent_candidates`)."""
    pred, dist = local_predictions(fixed, mask, a)
    jumpy = _beyond(off_median, mask, settings.temporal_threshold * size, settings.adaptive)
    very_jumpy = _beyond(off_median, mask, settings.temporal_threshold_alone * size, settings.adaptive)
    far = _beyond(dist, mask, settings.outlier_threshold * size, settings.adaptive)
    very_far = _beyond(dist, mask, settings.outlier_threshold_alone * size, settings.adaptive)
    far_at_end = _beyond(dist, mask, END_THRESHOLD * size, settings.adaptive) & near_ends(mask, END_FRAMES)
    on_another = coincident(fixed, mask, COINCIDENT * size, settings.outlier_threshold * size)
    persistent = mask & persistent_candidates(evidence, mask, size, settings)
    return mask & ((far & jumpy) | very_far | very_jumpy | far_at_end | on_another | persistent), pred, persistent


def _replace(fixed: np.ndarray, mask: np.ndarray, outliers: np.ndarray, pred: np.ndarray, size: float,
             settings, persistent: np.ndarray, base: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Replace the outliers by their own trajectory bridged across them (the prediction where a
    keypoint has nothing else; held at its offset from ``base`` beyond its first or last good sample,
    :func:`held_to_base`), where that moves them and makes the trajectory less rough (by
    ``settings.accept_ratio``, or ``PERSIST_ACCEPT`` for the ``persistent`` ones: the skeleton's
    evidence against them does not depend on the run being brief)."""
    replacement = bridged(fixed, mask, outliers, pred)
    if base is not None:
        replacement = held_to_base(fixed, mask, outliers, replacement, base)
    outliers = outliers & (np.linalg.norm(replacement - fixed, axis=-1) > settings.outlier_threshold * size)
    candidate = np.where(outliers[..., None], replacement, fixed)
    kept = _smoother(candidate, fixed, mask, outliers, settings.accept_ratio)
    if PERSIST_ACCEPT > settings.accept_ratio and (outliers & persistent & ~kept).any():
        kept |= persistent & _smoother(candidate, fixed, mask, outliers, PERSIST_ACCEPT)
    outliers = kept
    return np.where(outliers[..., None], replacement, fixed), outliers


def _fix_output(j: _Job, a: Analysis, settings) -> tuple[np.ndarray, np.ndarray]:
    mask, size = j.mask, j.size
    fixed = j.xy.copy()
    layout, window, margin = j.track.layout, settings.temporal_window, settings.swap_margin * size
    groups = swap_groups(layout)
    swapped = fix_swaps(fixed, mask, _aligned(a.rebuilt, j.xy, mask), groups, margin)
    swapped = _keep_smoother_swaps(fixed, j.xy, mask, swapped, layout, settings.swap_accept_ratio)
    # swaps the reconstruction missed (it can follow a short swap): against each keypoint's own
    # running median, kept if they do not make the pair's trajectories rougher
    median = j.median if not swapped.any() else running_median(fixed, mask, window)
    trial = fixed.copy()
    more = fix_swaps(trial, mask, median, groups, margin, exclude=swapped | ~mask)
    if more.any():
        more = _keep_smoother_swaps(trial, fixed, mask, more, layout, settings.swap_accept_ratio)
        if more.any():
            fixed, swapped = trial, swapped | more
            median = running_median(fixed, mask, window)
    evidence = j.evidence if not swapped.any() else persistent_evidence(fixed, mask, j.tree)
    outliers, pred, persistent = _candidates(fixed, mask, a, deviation(fixed, mask, median), size, settings, evidence)
    outliers &= ~swapped
    crossed = _crossed_pairs(fixed, mask, pred, outliers, swapped, layout)
    if crossed.any():  # wrong on one side, and each side is where the other should be: a swap
        before = fixed.copy()
        fixed = np.where(crossed[..., None], before[:, layout.mirror()], fixed)
        kept = _keep_smoother_swaps(fixed, before, mask, crossed, layout, settings.accept_ratio)
        swapped |= kept
        outliers &= ~kept
    # a torso-centre base point moves with the body; a head base point is smoothed over 50 frames and
    # lags at a track's ends (measured: docs/PIPELINE.md)
    fixed, outliers = _replace(fixed, mask, outliers, pred, size, settings, persistent,
                               a.base if a.tree.virtual else None)
    out = smooth_jitter(fixed, mask, settings.fps or 30.0, settings.smooth_cap * size)
    out = np.where((outliers | swapped)[..., None], fixed, out)  # corrected points are not smoothed further
    reason = np.full(mask.shape, SMOOTHED, dtype=np.int8)
    reason[outliers] = OUTLIER
    reason[swapped] = SWAP
    return out[j.rows], reason[j.rows]
