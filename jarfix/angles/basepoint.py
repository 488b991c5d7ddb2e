"""Smoothing of the base point track (paper eq. 4-5): a local quadratic fit, Savitzky-Golay.

The paper uses a window of 50 frames without saying the frame rate; we take 30 fps, so the window
is ``PAPER_WINDOW_S`` = 50/30 s and scales with the video's frame rate.

Gaps. The frames of a track need not be consecutive (PoseTrack val-style files are labelled every
4th frame; people leave the picture). The valid samples are linearly interpolated onto the full
frame grid, smoothed there (Savitzky-Golay, jarfix.numerics.savgol) and read back at the track's frames, so
that the polynomial is fitted over the same span of time as in a dense track. A gap longer than
half the window splits the track into segments that are smoothed separately: a straight line across
a long absence is not evidence of motion. A segment shorter than the shortest usable window
(polyorder + 2, made odd) is left as it is.
"""

from __future__ import annotations

import numpy as np

from jarfix.numerics.savgol import savgol_filter

PAPER_WINDOW_FRAMES = 50
ASSUMED_PAPER_FPS = 30.0
PAPER_WINDOW_S = PAPER_WINDOW_FRAMES / ASSUMED_PAPER_FPS


def window_length(
    fps: float, window_s: float = PAPER_WINDOW_S, polyorder: int = 2, max_frames: int | None = None
) -> int:
    """Savitzky-Golay window in frames: ``window_s * fps``, odd, at most ``max_frames``, at least polyorder + 2.

    Returns 0 when ``max_frames`` is below the shortest usable window (nothing to smooth).
    """

    def odd_at_most(w: int) -> int:
        return w if w % 2 else w - 1

    shortest = polyorder + 2 + (polyorder + 2 + 1) % 2  # polyorder + 2, made odd
    target = int(round(window_s * fps))
    w = max(target + 1 - target % 2, shortest)  # odd, rounded up: 50 frames -> 51
    if max_frames is not None:
        w = min(w, odd_at_most(int(max_frames)))
    return w if w >= shortest else 0


def _segments(frames: np.ndarray, max_gap: int) -> list[np.ndarray]:
    """Split sorted sample frames where consecutive ones are more than ``max_gap`` apart."""
    cuts = np.flatnonzero(np.diff(frames) > max_gap) + 1
    return np.split(np.arange(len(frames)), cuts)


def smooth_base(
    values: np.ndarray,
    frames: np.ndarray | None = None,
    valid: np.ndarray | None = None,
    fps: float = ASSUMED_PAPER_FPS,
    window_s: float = PAPER_WINDOW_S,
    polyorder: int = 2,
) -> np.ndarray:
    """The paper's smoothed base point track S_B: Savitzky-Golay over time of (..., T, D) values (D = 2).

    ``frames``: (T,) increasing frame index of each row (default 0..T-1), shared by the batch.
    ``valid``: (..., T) rows to fit (default: the finite ones). Rows inside a smoothed segment's
    span get the smoothed value, valid or not; other rows are returned unchanged.
    """
    values = np.asarray(values, dtype=float)
    t, d = values.shape[-2:]
    frames = np.arange(t) if frames is None else np.asarray(frames)
    if frames.shape != (t,) or (t > 1 and np.any(np.diff(frames) <= 0)):
        raise ValueError(f"frames must be {t} increasing frame indices")
    finite = np.isfinite(values).all(-1)
    valid = finite if valid is None else np.asarray(valid, dtype=bool) & finite
    window = window_length(fps, window_s, polyorder)
    max_gap = max(1, window // 2)  # longest gap bridged by interpolation

    out = values.copy()
    flat_in, flat_out, flat_valid = values.reshape(-1, t, d), out.reshape(-1, t, d), valid.reshape(-1, t)
    for track_in, track_out, ok in zip(flat_in, flat_out, flat_valid):  # a loop over tracks, not frames
        rows = np.flatnonzero(ok)
        for seg in _segments(frames[rows], max_gap):
            if len(seg) == 0:
                continue
            first, last = frames[rows[seg[0]]], frames[rows[seg[-1]]]
            grid = np.arange(first, last + 1)
            w = window_length(fps, window_s, polyorder, max_frames=len(grid))
            if w == 0:
                continue
            dense = np.stack([np.interp(grid, frames[rows[seg]], track_in[rows[seg], j]) for j in range(d)], -1)
            smooth = savgol_filter(dense, w, polyorder)
            inside = np.flatnonzero((frames >= first) & (frames <= last))
            track_out[inside] = smooth[frames[inside] - first]
    return out
