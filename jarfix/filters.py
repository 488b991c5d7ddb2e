"""Classic keypoint-trajectory filters: the baselines JAR is compared against.

Every filter in :data:`FILTERS` has the same signature::

    fn(xy: (T, K, 2) float, mask: (T, K) bool, frames: (T,) int, size: float, fps: float) -> (T, K, 2)

``frames`` are the video frame indices of the rows (increasing, gaps allowed: PoseTrack labels a
dense block, then every 4th frame). Window filters run on the full frame grid
``frames[0] .. frames[-1]``: every keypoint is linearly interpolated over the frames where it is
missing (unlabelled frames or v=0), filtered, and sampled back at the labelled rows. Sequential
filters (One Euro, Kalman) step over the real frame times instead. Outputs at masked positions
are the input values (the caller ignores them); they never feed into good ones.

Thresholds given in pixels by the source tools are scaled to the person: ``px * size / 400``,
i.e. the source value holds for a person 400 px tall (``size`` = max(w, h) of the person box).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from jarfix.numerics.savgol import savgol_filter
from jarfix.numerics.trajectory import filled_grid, frame_grid, interpolate_columns, running_median

REFERENCE_SIZE = 400.0  # px: person size at which pixel thresholds of the source tools apply

Filter = Callable[[np.ndarray, np.ndarray, np.ndarray, float, float], np.ndarray]


# --------------------------------------------------------------------------- helpers

# running medians: mode 'nearest' instead of the zero padding of scipy.signal.medfilt (used by MMPose
# and Anipose), which drags the first and last window/2 frames towards the image origin.


def _grid_filter(xy, mask, frames, smooth: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """Run ``smooth`` (acting along axis 0 of a (G, C) array) on the frame grid, sample back."""
    xy = np.asarray(xy, float)
    if len(xy) == 0 or not mask.any():
        return xy.copy()
    grid, grid_mask, rows = frame_grid(xy, mask, frames)
    out = smooth(filled_grid(grid, grid_mask).reshape(len(grid), -1))[rows].reshape(xy.shape)
    return np.where(mask[..., None], out, xy)


def _gaussian(grid: np.ndarray, sigma: float) -> np.ndarray:
    from scipy.ndimage import gaussian_filter1d  # here: scipy.ndimage is slow to import, and only two peers use it

    return gaussian_filter1d(grid, sigma, axis=0)


def _odd_window(window: int, length: int) -> int:
    """The largest odd window <= ``window`` that fits ``length`` samples."""
    w = min(window, length)
    return w if w % 2 == 1 else w - 1


def _savgol(grid: np.ndarray, window: int, polyorder: int) -> np.ndarray:
    w = _odd_window(window, len(grid))
    if w <= polyorder:
        return grid
    return savgol_filter(grid, w, polyorder)


# --------------------------------------------------------------------------- filters


def none(xy, mask, frames, size, fps):
    """Identity: the unfiltered input."""
    return np.array(xy, float, copy=True)


def savgol(xy, mask, frames, size, fps, window: int = 11, polyorder: int = 2):
    """Savitzky–Golay, window 11, polyorder 2: the defaults of MMPose's ``SavizkyGolayFilter``
    (mmpose/core/post_processing/temporal_filters/savizky_golay_filter.py). Shorter tracks use
    the largest odd window that fits (MMPose edge-pads them instead)."""
    return _grid_filter(xy, mask, frames, lambda g: _savgol(g, window, polyorder))


def gaussian(xy, mask, frames, size, fps, sigma: float = 4.0):
    """Plain ``scipy.ndimage.gaussian_filter1d`` with sigma 4 frames (MMPose GaussianFilter's sigma),
    without MMPose's median prefilter (that one is :func:`median`)."""
    return _grid_filter(xy, mask, frames, lambda g: _gaussian(g, sigma))


def median(xy, mask, frames, size, fps, window: int = 11, sigma: float = 4.0):
    """MMPose's ``GaussianFilter`` (window 11, sigma 4; mmpose/core/post_processing/temporal_filters/
    gaussian_filter.py, after akanazawa/human_dynamics smooth_bbox.py): a median filter over
    ``window`` frames, then gaussian_filter1d(sigma). Edges are padded with the nearest value."""
    return _grid_filter(xy, mask, frames, lambda g: _gaussian(running_median(g, window), sigma))


def hampel(
    xy, mask, frames, size, fps, window: int = 7, n_sigmas: float = 3.0, sg_window: int = 11, sg_polyorder: int = 2
):
    """Hampel outlier rejection then Savitzky–Golay, Pose2Sim-style (Pose2Sim/filtering.py
    ``hampel_filter``: window 7, each coordinate separately, an outlier is replaced by the window
    median). Threshold: 3 scaled MADs (1.4826 * MAD), the classic Hampel identifier (Pose2Sim
    uses 2). The Savitzky–Golay step uses MMPose's defaults (11, 2)."""

    def smooth(g):
        med = running_median(g, window)
        dev = np.abs(g - med)
        mad = 1.4826 * running_median(dev, window)
        g = np.where((mad > 0) & (dev > n_sigmas * mad), med, g)
        return _savgol(g, sg_window, sg_polyorder)

    return _grid_filter(xy, mask, frames, smooth)


def _anipose_bad(grid: np.ndarray, size: float, window: int, offset_px: float) -> np.ndarray:
    """Anipose ``filter_pose_medfilt``: a point is bad when |dx| + |dy| from the running median
    reaches the offset. (G, K*2) -> (G, K*2) bool (the same for x and y)."""
    err = np.abs(grid - running_median(grid, window))
    err = err[:, 0::2] + err[:, 1::2]
    return np.repeat(err >= offset_px * size / REFERENCE_SIZE, 2, axis=1)


def anipose(xy, mask, frames, size, fps, window: int = 13, offset_px: float = 25.0):
    """Anipose's 2D median filter (anipose/filter_pose.py ``filter_pose_medfilt``; defaults
    ``medfilt = 13``, ``offset_threshold = 25`` px in anipose/common.py): points whose |dx| + |dy|
    from the 13-frame running median reaches 25 px * size / 400 (0.0625 * size) are dropped and
    refilled by linear interpolation over frame time (Anipose's ``spline = false`` branch; its
    default is a cubic spline, the refill :func:`dlc` uses). Good points are left as they are."""

    def smooth(g):
        bad = _anipose_bad(g, size, window, offset_px)
        return interpolate_columns(np.arange(len(g), dtype=float), g, ~bad)

    # Grid frames filled in between labels may be judged bad too; harmless, as the output is
    # sampled back at labelled rows only.
    return _grid_filter(xy, mask, frames, smooth)


def anipose_savgol(
    xy, mask, frames, size, fps, window: int = 13, offset_px: float = 25.0, sg_window: int = 11, sg_polyorder: int = 2
):
    """:func:`anipose` followed by Savitzky–Golay with MMPose's defaults (11, 2)."""

    def smooth(g):
        bad = _anipose_bad(g, size, window, offset_px)
        g = interpolate_columns(np.arange(len(g), dtype=float), g, ~bad)
        return _savgol(g, sg_window, sg_polyorder)

    return _grid_filter(xy, mask, frames, smooth)


def jump_outliers(xy, mask, frames, size, epsilon: float = 0.1, max_run: int = 6) -> np.ndarray:
    """(T, K) bool: points that jump more than ``epsilon * size`` per frame from the last accepted
    position of the same keypoint, as DeepLabCut's ``extract_outlier_frames(outlieralgorithm=
    "jump")`` flags frames. DeepLabCut's default epsilon is 20 px with no notion of person size;
    20 px of a 400 px person (0.05 * size) already flags plain annotation jitter and real limb
    motion at 30 fps, so the default here is 0.1 * size (20 px of a 200 px person). The allowed
    jump grows with the frame spacing of consecutive rows. After ``max_run`` rejected rows in a
    row the point is accepted again, so a real fast move does not lock the keypoint out for good.
    Loops over rows, vectorised over keypoints."""
    T, K, _ = xy.shape
    eps = epsilon * size
    bad = np.zeros((T, K), bool)
    ref = np.zeros((K, 2))
    has_ref = np.zeros(K, bool)
    run = np.zeros(K, int)
    for t in range(T):
        step = frames[t] - frames[t - 1] if t else 1
        m = mask[t]
        dist = np.linalg.norm(np.where(m[:, None], xy[t], 0.0) - ref, axis=1)
        jump = m & has_ref & (dist > eps * step) & (run < max_run)
        bad[t] = jump
        accept = m & ~jump
        ref[accept] = xy[t, accept]
        has_ref |= accept
        run = np.where(jump, run + 1, np.where(accept, 0, run))
    return bad


def dlc(xy, mask, frames, size, fps, epsilon: float = 0.1, max_run: int = 6):
    """DeepLabCut-style: :func:`jump_outliers` marks bad points, which are refilled by a cubic
    spline through the good points of the keypoint over frame time, as DeepLabCut's
    ``filterpredictions(filtertype="spline")`` does (``columnwise_spline_interp``, scipy
    CubicSpline). Outside the first/last good point the nearest good value is held."""
    from scipy import interpolate  # here: a third of a second to import, only this peer needs it

    xy = np.asarray(xy, float)
    out = xy.copy()
    bad = jump_outliers(xy, mask, frames, size, epsilon, max_run)
    good = mask & ~bad
    t = np.asarray(frames, float)
    for k in np.flatnonzero(bad.any(axis=0)):  # only the few keypoints that have bad points
        g = np.flatnonzero(good[:, k])
        b = np.flatnonzero(bad[:, k])
        if len(g) == 0:
            continue
        if len(g) == 1:
            out[b, k] = xy[g[0], k]
            continue
        tb = np.clip(t[b], t[g[0]], t[g[-1]])
        out[b, k] = interpolate.CubicSpline(t[g], xy[g, k], axis=0)(tb)
    return out


def oneeuro(xy, mask, frames, size, fps, min_cutoff: float = 1.0, beta: float = 0.007, d_cutoff: float = 1.0):
    """One Euro filter (Casiez, Roussel & Vogel, CHI 2012), per coordinate, causal. Defaults are
    the reference implementation's (min_cutoff 1 Hz, beta 0.007, d_cutoff 1 Hz) with time in
    seconds (frame / fps). MMPose's OneEuroFilter uses min_cutoff 0.004, beta 0.7 with time in
    frames instead. Speed enters the cutoff in px/s of a 400 px person (speed * 400 / size), so
    the result does not depend on the image resolution. Missing points hold the state."""
    xy = np.asarray(xy, float)
    T, K, _ = xy.shape
    z = xy.reshape(T, K * 2)
    valid = np.repeat(mask, 2, axis=1)
    t = np.asarray(frames, float) / fps
    speed_scale = REFERENCE_SIZE / size

    def alpha(te, cutoff):
        r = 2 * np.pi * cutoff * te
        return r / (r + 1)

    out = z.copy()
    x_prev = np.zeros(K * 2)
    dx_prev = np.zeros(K * 2)
    t_prev = np.zeros(K * 2)
    started = np.zeros(K * 2, bool)
    for i in range(T):
        v = valid[i]
        zi = np.where(v, z[i], 0.0)
        te = np.where(started, t[i] - t_prev, 1.0)
        dx = (zi - x_prev) / te
        dx_hat = alpha(te, d_cutoff) * dx + (1 - alpha(te, d_cutoff)) * dx_prev
        a = alpha(te, min_cutoff + beta * np.abs(dx_hat) * speed_scale)
        x_hat = a * zi + (1 - a) * x_prev
        step = v & started
        first = v & ~started
        x_prev = np.where(step, x_hat, np.where(first, zi, x_prev))
        dx_prev = np.where(step, dx_hat, np.where(first, 0.0, dx_prev))
        t_prev = np.where(v, t[i], t_prev)
        started |= v
        out[i] = np.where(v, x_prev, z[i])
    return out.reshape(T, K, 2)


def kalman(xy, mask, frames, size, fps, measurement_std: float = 0.02, acceleration_std: float = 5.0):
    """Constant-velocity Kalman filter with Rauch–Tung–Striebel smoother, one 1D model per
    coordinate, vectorised over keypoints. Noise is scaled to the person: measurement std
    0.02 * size (about the human annotation noise measured between two PoseTrack annotations of
    the same Bonn video: 8 px median on a 360 px person), white-noise acceleration with spectral
    density (5 * size)^2 per second^3 (chosen on noisy 0.7-1 Hz sinusoids at 30 and 60 fps:
    2 gave the lowest error there, 5 keeps faster sports motion). Predicts over gaps and
    missing points with the real frame times."""
    xy = np.asarray(xy, float)
    T, K, _ = xy.shape
    if T == 0:
        return xy.copy()
    N = K * 2
    z = xy.reshape(T, N)
    valid = np.repeat(mask, 2, axis=1)
    r = (measurement_std * size) ** 2
    q = (acceleration_std * size) ** 2
    dts = np.diff(np.asarray(frames, float), prepend=frames[0]) / fps

    # initial state: the first observation of each coordinate, velocity unknown
    first = np.argmax(valid, axis=0)
    x = np.zeros((N, 2))
    x[:, 0] = np.where(valid.any(axis=0), z[first, np.arange(N)], 0.0)
    P = np.zeros((N, 2, 2))
    P[:, 0, 0] = r
    P[:, 1, 1] = (2.0 * size) ** 2  # up to two person sizes per second

    xf = np.zeros((T, N, 2))
    Pf = np.zeros((T, N, 2, 2))
    xp = np.zeros((T, N, 2))
    Pp = np.zeros((T, N, 2, 2))
    Fs = np.zeros((T, 2, 2))
    for i in range(T):
        dt = dts[i]
        F = np.array([[1.0, dt], [0.0, 1.0]])
        Q = q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
        x = x @ F.T
        P = F @ P @ F.T + Q
        xp[i], Pp[i], Fs[i] = x, P, F
        v = valid[i]
        innovation = np.where(v, z[i] - x[:, 0], 0.0)
        S = P[:, 0, 0] + r
        gain = np.where(v[:, None], P[:, :, 0] / S[:, None], 0.0)  # (N, 2)
        x = x + gain * innovation[:, None]
        P = P - gain[:, :, None] * P[:, None, 0, :]
        xf[i], Pf[i] = x, P

    xs = xf.copy()
    Ps = Pf.copy()
    for i in range(T - 2, -1, -1):
        F = Fs[i + 1]
        C = Pf[i] @ F.T @ np.linalg.inv(Pp[i + 1])
        xs[i] = xf[i] + np.einsum("nij,nj->ni", C, xs[i + 1] - xp[i + 1])
        Ps[i] = Pf[i] + C @ (Ps[i + 1] - Pp[i + 1]) @ np.swapaxes(C, 1, 2)
    out = xs[..., 0].reshape(T, K, 2)
    return np.where(mask[..., None], out, xy)


def oracle(xy, mask, frames, corrupted_mask) -> np.ndarray:
    """The protocol's ceiling: exactly the corrupted keypoints are replaced by linear
    interpolation over frame time from the uncorrupted annotated ones; all else is untouched.
    Not in :data:`FILTERS` (it needs the corruption mask)."""
    xy = np.asarray(xy, float)
    T, K, _ = xy.shape
    if T == 0:
        return xy.copy()
    good = np.repeat(mask & ~corrupted_mask, 2, axis=1)
    values = np.nan_to_num(xy.reshape(T, K * 2))
    out = interpolate_columns(np.asarray(frames, float), values, good).reshape(T, K, 2)
    return np.where((mask & corrupted_mask)[..., None], out, xy)


FILTERS: dict[str, Filter] = {
    "none": none,
    "savgol": savgol,
    "gaussian": gaussian,
    "median": median,
    "oneeuro": oneeuro,
    "hampel": hampel,
    "anipose": anipose,
    "anipose_savgol": anipose_savgol,
    "dlc": dlc,
    "kalman": kalman,
}
