"""Helpers on keypoint trajectories, vectorised over frames and keypoints: the frame grid, gap filling,
a NaN median, a running median, roughness."""

from __future__ import annotations

import functools
import math

import numpy as np


def move_axis(a: np.ndarray, source: int, destination: int) -> np.ndarray:
    """np.moveaxis(a, source, destination) for one axis of an array: the same view, without its
    argument handling, which cost more than the transpose on the decisions' small arrays."""
    nd = a.ndim
    source, destination = source % nd, destination % nd
    if source == destination:
        return a
    order = [i for i in range(nd) if i != source]
    order.insert(destination, source)
    return a.transpose(order)


def nanmedian(a: np.ndarray, axis: int) -> np.ndarray:
    """np.nanmedian by one sort (NaNs sort last): numpy's own takes a slow masked-array path along
    short axes, which made it a fifth of the pipeline's time. All-NaN slices give NaN, silently."""
    a = np.sort(move_axis(np.asarray(a), axis, -1), axis=-1)
    width, shape = a.shape[-1], a.shape[:-1]
    a = a.reshape(-1, width)
    n = width - np.isnan(a).sum(axis=1)
    start = np.arange(len(a)) * width
    flat = a.reshape(-1)
    lo, hi = flat[start + np.maximum((n - 1) // 2, 0)], flat[start + n // 2]
    return np.where(n > 0, (lo + hi) / 2, np.nan).reshape(shape)


def vector_length(v: np.ndarray) -> np.ndarray:
    """Length of each (..., 2) vector: np.linalg.norm(v, axis=-1) bit for bit (the same squares, sum
    and root), without its reduction over a short axis, which cost more than the arithmetic."""
    x, y = v[..., 0], v[..., 1]
    return np.sqrt(x * x + y * y)


def take_rows(values: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """(R, C, ...): ``values`` (T, C, ...) with each column's entries taken from the ``rows`` (R, C)
    of that column (all of its further axes at once; ``rows`` (R, C, ...) as ``values``' further
    axes: each apart): np.take_along_axis, by one flat np.take, which costs a tenth of it."""
    n = math.prod(rows.shape[1:])
    flat = rows.reshape(len(rows), n) * n + np.arange(n)
    by_entry = values.reshape((len(values) * n,) + values.shape[rows.ndim :])
    return by_entry.take(flat, axis=0).reshape(rows.shape[:1] + values.shape[1:])


def zero_nans(x: np.ndarray) -> np.ndarray:
    """np.nan_to_num(x) of a float array (NaN -> 0, +-inf -> +-the largest float), in two numpy calls
    where it holds no inf (numpy's own costs seven)."""
    out = np.where(np.isnan(x), 0.0, x)
    return np.nan_to_num(x) if x.dtype != np.float64 or np.isinf(out).any() else out


def frame_grid(xy: np.ndarray, mask: np.ndarray, frames: np.ndarray):
    """Keypoints (T, K, 2) with their (T, K) mask, labelled at increasing ``frames`` (gaps allowed), put
    on the dense frame grid frames[0] .. frames[-1]: (G, K, 2) (NaN where not annotated), the (G, K)
    mask, and the (T,) grid row of each labelled frame."""
    rows = np.asarray(frames) - frames[0]
    g = int(rows[-1]) + 1
    k = mask.shape[1]
    grid = np.full((g, k, 2), np.nan)
    grid_mask = np.zeros((g, k), bool)
    grid[rows] = np.where(mask[..., None], xy, np.nan)
    grid_mask[rows] = mask
    return grid, grid_mask, rows


def nearest_valid(valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For every row of ``valid`` (T, ...) along axis 0: the index of the nearest valid row at or
    before it (-1 where none) and at or after it (T where none), column by column."""
    n = len(valid)
    at = np.arange(n).reshape((n,) + (1,) * (valid.ndim - 1))
    prev = np.maximum.accumulate(np.where(valid, at, -1), axis=0)
    nxt = np.minimum.accumulate(np.where(valid, at, n)[::-1], axis=0)[::-1]
    return prev, nxt


def interpolate_columns(t: np.ndarray, values: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Linear interpolation in ``t`` (T,) of every column of ``values`` (T, C, ...) over its invalid
    entries (``valid``: (T, C, ...), or (T, C) for all of a column's further axes at once); constant
    beyond the first/last valid entry. Columns without a valid entry are returned unchanged.
    Vectorised over columns."""
    T = len(t)
    prev, nxt = nearest_valid(valid)
    p, n = np.maximum(prev, 0), np.minimum(nxt, T - 1)
    tp, tn = t[p], t[n]
    span = np.where(tn > tp, tn - tp, 1.0)
    w = np.clip((t.reshape((T,) + (1,) * (valid.ndim - 1)) - tp) / span, 0.0, 1.0)
    further = (...,) + (None,) * (values.ndim - valid.ndim)
    vp, vn = take_rows(values, p), take_rows(values, n)
    has_prev, has_next = (prev >= 0)[further], (nxt < T)[further]
    out = np.where(has_prev & has_next, vp + w[further] * (vn - vp), np.where(has_prev, vp, vn))
    return np.where((valid | ~valid.any(axis=0))[further], values, out)


def filled_grid(xy: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(G, K, 2) trajectories on the frame grid with unannotated samples filled linearly."""
    return interpolate_columns(np.arange(len(xy), dtype=float), zero_nans(xy), mask)


def fill_missing(x: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """Linear interpolation over unobserved samples along the last axis (held flat at the ends);
    rows with no observed sample become 0."""
    x = np.asarray(x, float)
    obs = np.asarray(observed, bool) & np.isfinite(x)
    w = x.shape[-1]
    rows = np.where(obs, x, 0.0).reshape(-1, w).T
    return interpolate_columns(np.arange(w, dtype=float), rows, obs.reshape(-1, w).T).T.reshape(x.shape)


def running_median(values: np.ndarray, window: int, mode: str = "nearest") -> np.ndarray:
    """Median over ``window`` frames along axis 0, each column (and further axis) apart; ``mode``: how
    the ends are extended (scipy.ndimage: "nearest" repeats the end sample, "mirror" reflects), or
    "inside": the windows shifted inside the array at its ends (at least ``window`` rows).
    scipy.ndimage.median_filter's result, by one partition of all windows at once: its n-d filter
    cost a tenth of the decisions on short tracks. With NaNs (which order differently): scipy's."""
    values = np.asarray(values)
    n, half = len(values), window // 2
    if mode not in ("nearest", "mirror", "inside") or n == 0:
        return _scipy_median(values, window, mode)
    if values.dtype == np.float64 and np.isfinite(values).all():
        medians = np.partition(values[_window_rows(n, window, mode)], half, axis=1)[:, half]
    elif mode == "inside":  # scipy's medians of the windows that lie inside
        medians = running_median(values.astype(float), window)[half : n - window + half + 1]
    else:
        return _scipy_median(values, window, mode)
    return medians[np.clip(np.arange(n) - half, 0, n - window)] if mode == "inside" else medians


def _scipy_median(values: np.ndarray, window: int, mode: str) -> np.ndarray:
    # imported here: scipy.ndimage is slow to import, and the default path rarely needs it
    from scipy.ndimage import median_filter

    return median_filter(values, size=(window,) + (1,) * (values.ndim - 1), mode=mode)


def numbered_runs(selected: np.ndarray) -> tuple[np.ndarray, int]:
    """scipy.ndimage.label of a 1-D boolean array: each run of True numbered 1, 2, ... in order (0
    elsewhere), and the number of runs."""
    starts = selected & ~np.concatenate([[False], selected[:-1]])
    return np.cumsum(starts) * selected, int(np.count_nonzero(starts))


def column_runs(selected: np.ndarray) -> list[tuple[int, int, int]]:
    """(first frame, column, end frame) of each run of True frames in each column of ``selected``
    (G, C), in the order of their first frames, then columns (scipy.ndimage.label's order)."""
    edge = np.zeros((1, selected.shape[1]), np.int8)
    steps = np.diff(np.concatenate([edge, selected.astype(np.int8), edge]), axis=0).T  # column by column
    columns, starts = np.nonzero(steps == 1)
    _, stops = np.nonzero(steps == -1)
    return sorted(zip(starts.tolist(), columns.tolist(), stops.tolist()))


def dilated(selected: np.ndarray, reach: int) -> np.ndarray:
    """scipy.ndimage.binary_dilation of ``selected`` (G, ...) along axis 0 by a line of 2 * ``reach``
    + 1 frames: True within ``reach`` frames of a True, column by column."""
    g = len(selected)
    counts = np.concatenate([np.zeros((1,) + selected.shape[1:], int), np.cumsum(selected, axis=0)])
    at = np.arange(g)
    return counts[np.minimum(at + reach + 1, g)] > counts[np.maximum(at - reach, 0)]


@functools.lru_cache(maxsize=256)
def _window_rows(n: int, window: int, mode: str) -> np.ndarray:
    """(n, window) row indices of each row's window, centred (``window // 2`` rows before it), the
    ends extended as scipy.ndimage's ``mode`` "nearest" (the end row repeated) or "mirror"
    (d c b | a b c d | c b a); "inside": (n - window + 1, window), the windows inside the rows.
    Read-only: shared by the calls for tracks of one length."""
    if mode == "inside":
        rows = np.arange(n - window + 1)[:, None] + np.arange(window)
    else:
        rows = np.arange(n)[:, None] + np.arange(window) - window // 2
    if mode == "nearest":
        rows = np.clip(rows, 0, n - 1)
    elif mode == "mirror" and n == 1:
        rows = np.zeros_like(rows)
    elif mode == "mirror":
        period = 2 * (n - 1)
        rows = np.abs(rows) % period
        rows = np.where(rows > n - 1, period - rows, rows)
    rows.flags.writeable = False
    return rows


def trajectory_median(
    xy: np.ndarray, mask: np.ndarray, window: int, previous: np.ndarray | None = None, changed: np.ndarray | None = None
) -> np.ndarray:
    """(G, K, 2) running median of each keypoint's trajectory over ``window`` frames (gaps interpolated).
    With ``previous``, that of the same track where only the keypoints ``changed`` (K,) differ (in
    coordinates or mask): only theirs are computed again."""
    window = min(window, len(xy))
    if previous is None:
        return running_median(filled_grid(xy, mask), window)
    out = previous.copy()
    cols = np.flatnonzero(changed)
    out[:, cols] = running_median(filled_grid(xy[:, cols], mask[:, cols]), window)
    return out


def roughness(xy: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(G, K) |second difference| of each trajectory on the grid, gaps filled linearly (so a
    sparsely labelled track is judged by its labelled frames)."""
    filled = filled_grid(xy, mask)
    acc = vector_length(filled[2:] - 2 * filled[1:-1] + filled[:-2])
    out = np.zeros((len(acc) + 2,) + acc.shape[1:])  # np.pad's zero rows either side, without its cost per call
    out[1:-1] = acc
    return out


def run_totals(
    values: np.ndarray, selected: np.ndarray, margin: int = 2, observed: np.ndarray | None = None
) -> np.ndarray:
    """(G,) for each selected frame: the sum of ``values`` over its run of consecutive selected frames,
    widened by ``margin`` frames on each side; 0 elsewhere. With ``observed`` (G,), runs are counted
    over the observed samples (selected samples with only unobserved frames between them form one
    run, as on a sparsely labelled track) and widened by ``margin`` observed samples. (G, C) arrays:
    each column apart."""
    if np.ndim(values) == 1:
        return run_totals(values[:, None], selected[:, None], margin, None if observed is None else observed[:, None])[
            :, 0
        ]
    return span_totals(values, run_spans(selected, margin, observed), selected)


def run_spans(
    selected: np.ndarray, margin: int = 2, observed: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(G, C) twice: for each selected frame, the first and the last frame that :func:`run_totals`
    sums over for it (arbitrary frames elsewhere); to sum several ``values`` over the same runs."""
    g = len(selected)
    runs = selected if observed is None else _bridge_unobserved(selected, observed)
    first, last = _run_ends(runs)
    if observed is not None and observed.any():
        return _widened_by_samples(first, last, observed, margin)
    return np.maximum(first - margin, 0), np.minimum(last + margin, g - 1)


def span_totals(values: np.ndarray, spans: tuple[np.ndarray, np.ndarray], selected: np.ndarray) -> np.ndarray:
    """(G, C): for each selected frame, the sum of ``values`` (G, C) over its :func:`run_spans`; 0 elsewhere."""
    first, last = spans
    csum = np.concatenate([np.zeros((1,) + values.shape[1:]), np.cumsum(values, axis=0)])
    return np.where(selected, take_rows(csum, last + 1) - take_rows(csum, first), 0.0)


def observed_rows(observed: np.ndarray) -> np.ndarray:
    """(G, C): each column's observed rows first, in order, then its other rows."""
    return np.argsort(~observed, axis=0, kind="stable")


def _run_ends(runs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(G, C) twice: for each frame of a run of consecutive ``runs`` frames (column by column), the
    run's first and last frame (arbitrary frames elsewhere)."""
    g = len(runs)
    at = np.arange(g)[:, None]
    before, after = np.zeros_like(runs), np.zeros_like(runs)
    before[1:], after[:-1] = runs[:-1], runs[1:]
    first = np.maximum.accumulate(np.where(runs & ~before, at, 0), axis=0)
    last = np.minimum.accumulate(np.where(runs & ~after, at, g - 1)[::-1], axis=0)[::-1]
    return first, last


def _widened_by_samples(
    first: np.ndarray, last: np.ndarray, observed: np.ndarray, margin: int
) -> tuple[np.ndarray, np.ndarray]:
    """``first`` and ``last`` (G, C) frames moved out to the ``margin``-th observed sample before and
    after them (as far as there is one); columns without an observed sample by ``margin`` frames."""
    g = len(observed)
    count = observed.sum(axis=0)
    upto = np.cumsum(observed, axis=0)  # observed samples at or before each frame
    samples = observed_rows(observed)
    before = take_rows(upto - observed, first)
    wide_first = take_rows(samples, np.clip(before - margin, 0, np.maximum(count - 1, 0)))
    after = np.minimum(take_rows(upto, last) - 1 + margin, count - 1)
    wide_last = take_rows(samples, np.where(after < 0, after + count, after))
    seen = count > 0
    return (
        np.where(seen, np.minimum(first, wide_first), np.maximum(first - margin, 0)),
        np.where(seen, np.maximum(last, wide_last), np.minimum(last + margin, g - 1)),
    )


def _bridge_unobserved(selected: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """``selected`` (G, ...) also on the unobserved frames between two selected observed samples."""
    g = len(selected)
    marked = selected & observed
    prev_obs, next_obs = nearest_valid(observed)
    prev_ok = (prev_obs >= 0) & take_rows(marked, np.maximum(prev_obs, 0))
    next_ok = (next_obs < g) & take_rows(marked, np.minimum(next_obs, g - 1))
    return selected | (~observed & prev_ok & next_ok)
