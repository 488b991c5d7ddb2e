"""The trust-region solver of the limb-length problem (scipy.optimize.least_squares, method "trf", the
paper's method): the reference that jarfix.angles.limbs' Newton solver is tested against."""

import numpy as np
from scipy import sparse
from scipy.optimize import least_squares

from jarfix.angles.limbs import _rho


def per_row_loss(name: str, scale: np.ndarray):
    """A least_squares loss: ``name`` with its own scale per residual, as a multiple of f_scale.

    Row i gets rho_i(z) = q^2 rho(z / q^2) for q = scale[i]: the same as f_scale * q for that row.
    An infinite scale means plain squares.
    """
    robust = np.isfinite(scale)
    q2 = scale[robust] ** 2

    def loss(z):
        out = _rho("linear", z)
        r = _rho(name, z[robust] / q2)
        out[:, robust] = r * np.array([q2, np.ones_like(q2), 1 / q2])
        return out

    return loss


def solve_trf(
    log_obs, obs, typical, frames, u0, scale0, w, loss, f_scale, smooth_scale, max_nfev, ends=(True, True)
) -> np.ndarray:
    """Log lengths (t, L) minimising the residuals of the module docstring for one stretch of frames,
    and the objective there (least_squares' cost)."""
    t, n_limbs = obs.shape
    if t == 1:
        return np.where(obs, log_obs, u0), np.nan
    # Unknowns: u (t x n_limbs, row-major), then s (t). Each block of residuals is
    # weight * (x[plus] - x[minus] - target): linear, so the Jacobian is a constant sparse matrix.
    n_u = t * n_limbs
    u_index = np.arange(n_u).reshape(t, n_limbs)
    scale_index = np.repeat(n_u + np.arange(t), n_limbs).reshape(t, n_limbs)
    gap = np.diff(frames).astype(float)[:, None]
    smooth_weight = np.broadcast_to(w["smooth"] / np.sqrt(gap), (t - 1, n_limbs)).copy()
    # The track mirrored beyond its ends: the end frame has two neighbours like every other one, so
    # a wrong first or last frame is not cheaper to follow than a wrong frame inside.
    smooth_weight[0] *= 2**0.5 if ends[0] else 1
    smooth_weight[-1] *= 2**0.5 if ends[1] else 1
    smooth_weight = smooth_weight.ravel()
    blocks = [  # (plus, minus or None, weight, target)
        (u_index[obs], None, w["data"], log_obs[obs]),
        (u_index.ravel(), scale_index.ravel(), w["proportion"], np.tile(typical, t)),
        (u_index[1:].ravel(), u_index[:-1].ravel(), smooth_weight, 0.0),
    ]
    jacobians, targets = [], []
    for plus, minus, weight, tgt in blocks:
        m = len(plus)
        weight = np.broadcast_to(weight, (m,))
        rows, cols, vals = np.arange(m), plus, weight
        if minus is not None:
            rows, cols, vals = (
                np.concatenate([rows, rows]),
                np.concatenate([plus, minus]),
                np.concatenate([weight, -weight]),
            )
        jacobians.append(sparse.csr_matrix((vals, (rows, cols)), shape=(m, n_u + t)))
        targets.append(weight * tgt)
    jac = sparse.vstack(jacobians).tocsr()
    target = np.concatenate(targets)
    # Data and proportions are robust at f_scale; smoothness at smooth_scale (None: plain squares).
    q_smooth = np.inf if smooth_scale is None else w["smooth"] * smooth_scale / f_scale
    row_scale = np.concatenate([np.ones(len(targets[0]) + len(targets[1])), np.full(len(targets[2]), q_smooth)])
    x0 = np.concatenate([u0.ravel(), scale0])
    result = least_squares(
        lambda x: jac @ x - target,
        x0,
        jac=lambda x: jac,
        method="trf",
        loss=per_row_loss(loss, row_scale),
        f_scale=f_scale,
        tr_solver="lsmr",
        tr_options={"maxiter": 20},
        max_nfev=max_nfev,
    )  # inexact steps: ~1.5x faster
    return result.x[:n_u].reshape(t, n_limbs), result.cost
