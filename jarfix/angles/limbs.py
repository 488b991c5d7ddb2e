"""Limb lengths over a track (paper eq. 6-7): consistent proportions, slow change, robust to outliers.

Eq. 6 asks for lengths whose ratios stay near the typical ratios R_ij and that change little from
frame to frame. We solve it in log-length space, u = log L, where both terms become linear:

* proportions: u[n, i] - s[n] - c[i], with c[i] the typical log length of limb i (median over the
  track) and s[n] a free per-frame scale (the person's distance to the camera). Minimising over
  s[n], the sum of squares is exactly (1 / L) * sum_{i<j} (u[n,i] - u[n,j] - log R_ij)^2, the
  pairwise term of eq. 6 with log ratios, but each residual has two unknowns instead of L.
* smoothness: (u[n, i] - u[n-1, i]) / sqrt(frame gap): relative change, penalised alike for long
  and short limbs; a gap of g frames allows g times the variance.
* data: u[n, i] - log(observed length), where both ends were annotated. Eq. 6 has no such term
  (its optimum is free in scale); without it nothing ties the lengths to the image.

Foreshortening. 2D lengths do change when a limb turns toward the camera, sometimes fast (a
pitcher's forearm triples in length within 3 frames in Penn Action). So the proportion term is
weak (0.05), and the smoothness term is quadratic only for changes up to 2.5 % per frame and
grows linearly beyond (``smooth_scale``): small jitter is smoothed, a real fast turn costs a
bounded price and is followed when it lasts (8 frames x2.5 are followed within 7 % on generated
tracks; plain squares never followed it).

Outliers. One wrong keypoint must not bend a track: its limbs' lengths jump in one frame.
(1) Observations more than 0.2 (log; 22 %) from the running median of the 5 nearest observations
of their limb are left out: a running median removes runs of 1-2 frames and keeps longer ones.
(2) The data and proportion residuals have a robust loss (soft_l1, scale 5 %), for what (1)
misses. With one wrong keypoint in 5 % of the frames of generated tracks, lengths moved at most
3.5 % (12 tracks; 4.6 % without (1), 5-7 % with plain-square smoothness and no (1) at this
responsiveness).

The residuals are linear in (u, s). The solver (``_solve_newton``) takes Newton steps with banded
Cholesky solves: ~15x faster than scipy.optimize.least_squares(method="trf"), the paper's method,
on Penn Action tracks, with the same minimum (tests/angles/trf_reference.py keeps that solver as the
tests' reference). The track is mirrored at its ends (the end frames' smoothness residuals weigh
sqrt 2) so that a wrong first or last frame is not cheaper to follow.
"""

from __future__ import annotations

import numpy as np

from jarfix.numerics.scipy_kernels import banded_cholesky_solve
from jarfix.numerics.trajectory import nanmedian, running_median

DEFAULT_WEIGHTS = {"data": 1.0, "proportion": 0.05, "smooth": 2.5}
SMOOTH_SCALE = 0.025  # log change per frame beyond which the smoothness term turns robust
SPIKE_THRESHOLD = 0.2  # log: observations this far from their running median are left out
SPIKE_WINDOW = 5  # observations
SWITCH = 0.1  # log: Newton's steps (not IRLS') once a step moves no length more than this
NEWTON_TOL = 1e-5  # log: the Newton solver stops once a step moves no length more than this


def _rho(name: str, z: np.ndarray) -> np.ndarray:
    """scipy's robust losses: rho(z), rho'(z), rho''(z) for z = (residual / f_scale)^2."""
    if name == "soft_l1":
        t = 1 + z
        return np.stack([2 * (t**0.5 - 1), t**-0.5, -0.5 * t**-1.5])
    if name == "huber":
        big = z > 1
        zz = np.where(big, z, 1.0)
        return np.stack(
            [np.where(big, 2 * zz**0.5 - 1, z), np.where(big, zz**-0.5, 1.0), np.where(big, -0.5 * zz**-1.5, 0.0)]
        )
    if name == "cauchy":
        t = 1 + z
        return np.stack([np.log1p(z), 1 / t, -1 / t**2])
    if name == "linear":
        return np.stack([z, np.ones_like(z), np.zeros_like(z)])
    raise ValueError(f"loss must be soft_l1, huber, cauchy or linear, got {name!r}")


def _spikes(log_obs: np.ndarray, obs: np.ndarray, threshold: float, window: int) -> np.ndarray:
    """Observations more than ``threshold`` from the median of the ``window`` nearest observations of their limb.

    A running median removes any run shorter than half its window and keeps longer ones, which
    is the line between a wrong keypoint and a limb really turning (see the module docstring).
    """
    half = window // 2
    spikes = np.zeros(obs.shape, dtype=bool)
    full = obs.all(0)
    if full.any() and len(obs) > half + 1:  # limbs observed in every frame: all at once
        values = log_obs[:, full]
        spikes[:, full] = np.abs(values - running_median(values, 2 * half + 1, mode="mirror")) > threshold
    for i in np.flatnonzero(~full):
        rows = np.flatnonzero(obs[:, i])
        if len(rows) <= half + 1:
            continue
        values = log_obs[rows, i]
        spikes[rows, i] = np.abs(values - running_median(values, 2 * half + 1, mode="mirror")) > threshold
    return spikes


def estimate_lengths(
    lengths: np.ndarray,
    mask: np.ndarray | None = None,
    frames: np.ndarray | None = None,
    weights: dict | None = None,
    loss: str = "soft_l1",
    f_scale: float = 0.05,
    smooth_scale: float | None = SMOOTH_SCALE,
    spike_threshold: float | None = SPIKE_THRESHOLD,
    spike_window: int = SPIKE_WINDOW,
    max_nfev: int | None = None,
) -> np.ndarray:
    """Smoothed limb lengths (T, L) from observed lengths (T, L) (NaN or ``mask`` False: not observed).

    ``frames``: (T,) increasing frame index of each row (gaps loosen the smoothness term).
    ``weights``: relative weights of the "data", "proportion" and "smooth" terms (see module doc).
    ``f_scale``: residual size, in log units (0.05 = 5 %), beyond which ``loss`` stops being quadratic.
    ``smooth_scale``: the same for the smoothness term, in log change per frame (None: plain squares).
    ``spike_threshold``, ``spike_window``: the running-median screen (None: off).
    ``max_nfev``: most Newton iterations; None: the solver's default.
    Returns lengths for every frame, interpolated where a limb was not observed; a limb never
    observed in the track is NaN throughout.
    """
    lengths = np.asarray(lengths, dtype=float)
    if lengths.ndim != 2:
        raise ValueError(f"lengths must be (T, L), got {lengths.shape}")
    t, num_limbs = lengths.shape
    observed = np.isfinite(lengths) & (lengths > 0)
    if mask is not None:
        observed &= np.asarray(mask, dtype=bool)
    frames = np.arange(t) if frames is None else np.asarray(frames)
    if frames.shape != (t,) or (t > 1 and np.any(np.diff(frames) <= 0)):
        raise ValueError(f"frames must be {t} increasing frame indices")
    w = {**DEFAULT_WEIGHTS, **(weights or {})}
    _rho(loss, np.zeros(1))  # an unknown loss fails here, before any solve

    out = np.full((t, num_limbs), np.nan)
    seen = observed.any(0)
    if t == 0 or not seen.any():
        return out
    log_obs = np.log(np.where(observed, lengths, 1.0))[:, seen]
    obs = observed[:, seen]
    if spike_threshold is not None:
        obs &= ~_spikes(log_obs, obs, spike_threshold, spike_window)

    # Typical log length of each limb and, as a first guess, the per-frame scale.
    typical = nanmedian(np.where(obs, log_obs, np.nan), axis=0)
    scale0 = nanmedian(np.where(obs, log_obs - typical, np.nan), axis=1)  # NaN: no limb observed
    has_scale = np.isfinite(scale0)
    scale0 = np.interp(np.arange(t), np.flatnonzero(has_scale), scale0[has_scale])
    u0 = np.where(obs, log_obs, typical + scale0[:, None])

    # The solver's cost is linear in the track length (banded solves): any track in one piece.
    u, _ = _solve_newton(log_obs, obs, typical, frames, u0, scale0, w, loss, f_scale, smooth_scale, max_nfev)
    out[:, seen] = np.exp(u)
    return out


def _loss_terms(name: str, z: np.ndarray):
    """rho(z), rho'(z) and rho'(z) + 2 z rho''(z) (the second derivative of rho(r^2) / 2 in r)."""
    if name == "soft_l1":  # the default, in fewer operations
        t = 1 + z
        a = 1 / np.sqrt(t)
        return 2 * (t * a - 1), a, a / t
    rho, d1, d2 = _rho(name, z)
    return rho, d1, d1 + 2 * z * d2


_pbsv = banded_cholesky_solve()


def _solve_newton(
    log_obs,
    obs,
    typical,
    frames,
    u0,
    scale0,
    w,
    loss,
    f_scale,
    smooth_scale,
    max_nfev,
    ends=(True, True),
    tol: float | None = None,
) -> np.ndarray:
    """Log lengths (t, L) minimising the residuals of the module docstring for one stretch of frames,
    and the objective there, by Newton's method with banded Cholesky solves.

    Unknowns frame-major, x[n] = (u[n, 0..L-1], s[n]) for each frame n: the Hessian is banded with
    L + 1 sub-diagonals (proportions couple u[n, i] with s[n], smoothness u[n, i] with
    u[n + 1, i]), so a step costs O(T L^2) in one LAPACK call (dpbsv). Each residual's loss
    has the second derivative rho' + 2 z rho'' (soft_l1: (1 + z)^-1.5 > 0, convex); where that
    is below rho' / 100 (huber's and cauchy's tails), rho' / 100 is used. The first steps use
    rho' instead (iteratively reweighted least squares: a majoriser, so always downhill, and
    safe far from the minimum where Newton's steps on soft_l1 overshoot); Newton's from when
    a step moves no log length more than ``SWITCH``. A backtracking line search keeps every
    step downhill; stops when no log length moves more than ``tol`` in a step.
    """
    t, n_limbs = obs.shape
    if t == 1:
        return np.where(obs, log_obs, u0), np.nan
    tol = NEWTON_TOL if tol is None else tol
    w_d, w_p = w["data"], w["proportion"]
    gap = np.diff(frames).astype(float)[:, None]
    w_s = np.broadcast_to(w["smooth"] / np.sqrt(gap), (t - 1, n_limbs)).copy()
    w_s[0] *= 2**0.5 if ends[0] else 1  # mirrored ends (module docstring)
    w_s[-1] *= 2**0.5 if ends[1] else 1
    w_s = w_s.ravel()
    fq_smooth = None if smooth_scale is None else w["smooth"] * smooth_scale  # = f_scale * q_smooth
    width = n_limbs + 1
    n_x = t * width
    # Residuals, flat: data (observed u[n, i]), proportions (every u[n, i]), smoothness.
    # Each is wt * (x[plus] - x[minus] - tgt); x has a trailing 0 for the data rows' minus.
    cell = (np.arange(t)[:, None] * width + np.arange(n_limbs)).ravel()  # x index of u[n, i]
    obs_flat = obs.ravel()
    n_d, n_p = int(obs_flat.sum()), t * n_limbs
    plus = np.concatenate([cell[obs_flat], cell, cell[n_limbs:]])
    minus = np.concatenate([np.full(n_d, n_x), np.repeat(np.arange(t) * width + n_limbs, n_limbs), cell[:-n_limbs]])
    wt = np.concatenate([np.full(n_d, float(w_d)), np.full(n_p, float(w_p)), w_s])
    tgt = wt * np.concatenate([log_obs.ravel()[obs_flat], np.tile(typical, t), np.zeros(len(w_s))])
    fq = np.concatenate([np.full(n_d + n_p, float(f_scale)), np.full(len(w_s), fq_smooth or np.inf)])
    inv_fq2 = 1 / fq**2
    half_fq2 = 0.5 * fq[: n_d + n_p] ** 2 if fq_smooth is None else 0.5 * fq**2
    # Lower band storage, band[k, j] = H[j + k, j]: u[n, i]'s s[n] lies n_limbs - i below its
    # diagonal, u[n + 1, i] width below. The flat band's entries of the proportion residuals, then
    # of the smoothness residuals (their order in the residuals).
    below = np.tile(n_limbs - np.arange(n_limbs), t)
    off_diagonal = np.concatenate([below * n_x + cell, width * n_x + cell[:-n_limbs]])
    wt2 = wt * wt

    def evaluate(x):
        r = wt * (x[plus] - x[minus]) - tgt
        z = r * r * inv_fq2
        if fq_smooth is None:
            rho, a, h = _loss_terms(loss, z[: n_d + n_p])
            cost = half_fq2 @ rho + 0.5 * (r[n_d + n_p :] @ r[n_d + n_p :])
            ones = np.ones(len(w_s))
            a, h = np.concatenate([a, ones]), np.concatenate([h, ones])
        else:
            rho, a, h = _loss_terms(loss, z)
            cost = half_fq2 @ rho
        return cost, r, a, h

    def step(r, a, h, newton):
        g = wt * a * r  # d cost / d (x[plus] - x[minus])
        hw = wt2 * (np.maximum(h, 0.01 * a) if newton else a)
        grad = np.bincount(plus, g, n_x + 1) - np.bincount(minus, g, n_x + 1)
        band = np.zeros((width + 1, n_x))
        band[0] = np.bincount(plus, hw, n_x + 1)[:n_x] + np.bincount(minus, hw, n_x + 1)[:n_x]
        band.reshape(-1)[off_diagonal] = -hw[n_d:]
        band[0] += 1e-12 * band[0].max()  # a stretch without observations is free in scale
        _, dx, info = _pbsv(band, -grad[:n_x], lower=1)
        if info != 0:
            raise np.linalg.LinAlgError(f"dpbsv failed: {info}")
        return np.append(dx, 0.0), grad[:n_x] @ dx

    x = np.zeros(n_x + 1)
    x[cell] = u0.ravel()
    x[np.arange(t) * width + n_limbs] = scale0
    cost, r, a, h = evaluate(x)
    newton = False
    for _ in range(max_nfev or 50):
        dx, slope = step(r, a, h, newton)
        if slope >= 0:  # at the minimum to rounding
            break
        alpha = 1.0
        while True:
            new = evaluate(x + alpha * dx)
            if new[0] <= cost + 1e-4 * alpha * slope or alpha < 1e-3:
                break
            alpha *= 0.5
        if new[0] > cost:
            break
        x = x + alpha * dx
        cost, r, a, h = new
        move = alpha * np.abs(dx).max()
        if move < tol:
            break
        newton = newton or move < SWITCH
    return x[cell].reshape(t, n_limbs), cost
