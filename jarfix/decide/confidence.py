"""How likely a correction is to repair a real error: evidence that tells fast motion from a mistake.

Each keypoint's run of corrections (consecutive labelled samples it moves in, for one reason) is
described by what separates the two on real and motion-capture tracks (docs/precision.md):

- ``jump``: the jumps into and out of the run against the keypoint's own local speed (the steps
  between its labelled samples around the run): a fast wrist moves far every frame, an error only
  at the run's ends;
- ``reversal``: an error moves away and back (the jump out undoes the jump in); fast motion carries
  on or turns;
- ``coherence``: fast motion moves a limb together, so the keypoint's jumps are matched by its
  skeleton neighbours' (the elbow with the wrist); an error moves one keypoint alone;
- ``limb``: how much the correction brings the keypoint's limbs back to their lengths in the track;
- ``gain``: how much of the jumps into and out of the run the correction removes;
- ``residual``: how far the labels lie from the joint-angle model's prediction (pass 2), and
  ``residual_speed``, that residual against the keypoint's local speed per labelled step;
- ``move``, ``length``, ``at_end``, ``speed``, ``gap``: the size of the correction, the run's
  samples, whether it holds a track's first or last sample, the local speed and the labelling's gap.

A logistic model over these (fitted on the tuning part of the benchmark, the weights in
``WEIGHTS``) gives each run its probability of being a real error: the confidence of the
correction. Fix mode applies the corrections at or above ``Settings.apply_threshold`` and keeps the
others as suggestions (jarfix.decide.fix).
"""

from __future__ import annotations

import numpy as np

from jarfix.numerics.trajectory import vector_length

FEATURES = (
    "jump",
    "reversal",
    "coherence",
    "limb",
    "gain",
    "move",
    "length",
    "at_end",
    "speed",
    "gap",
    "residual",
    "residual_speed",
)
RECORD: list | None = None  # set to a list by scripts/fit_confidence.py: (key, kind, runs, features) of every track
SPEED_REACH = 8  # labelled samples either side of a run whose steps give the keypoint's local speed
TINY = 1e-3  # fraction of the person's size: the floor of a length in a ratio

# fitted by scripts/fit_confidence.py on the tuning part (docs/precision.md); one row per kind of
# correction (outlier, swap): the intercept, then one weight per feature of FEATURES
WEIGHTS = {
    "outlier": np.array(
        [-2.494, 1.124, -0.2182, 0.8134, 2.607, 2.974, -0.01056, 0.13, -0.7558, 0.7485, 0.3532, -0.5686, 0.4294]
    ),
    "swap": np.array(
        [-2.868, 1.856, 0.1304, 0.06917, 0.749, 1.172, 0.3194, 1.047, -0.3636, 1.048, 0.5219, -0.6739, 1.959]
    ),
}
SCALE = {
    "outlier": (
        np.array([1.242, 0.6726, -0.3496, 0.06096, 0.6109, 0.2289, 0.6795, 0.08225, -3.653, 0.4307, 0.2062, 1.035]),
        np.array([0.9817, 0.5212, 0.5024, 0.1259, 0.5063, 0.1439, 0.6646, 0.2747, 1.03, 0.6408, 0.147, 1.221]),
    ),
    "swap": (
        np.array([0.508, 0.6041, -0.3771, 0.01266, 0.346, 0.1085, 0.2381, 0.03397, -3.464, 0.2096, 0.09546, 0.1146]),
        np.array([0.9055, 0.5427, 0.6191, 0.06039, 0.5476, 0.1331, 0.483, 0.1811, 0.7473, 0.4967, 0.1249, 1.224]),
    ),
}


def neighbours(tree, k: int) -> list[int]:
    """The keypoints joined to keypoint ``k`` by a limb of the kinematic ``tree``."""
    n = tree.num_keypoints
    out = [int(c) for p, c in tree.limbs if p == k and c < n] + [int(p) for p, c in tree.limbs if c == k and p < n]
    return out


def correction_runs(changed: np.ndarray, mask: np.ndarray) -> list[tuple[int, np.ndarray]]:
    """(keypoint, grid rows) of each run of consecutive labelled samples of a keypoint in ``changed``."""
    runs = []
    for k in np.flatnonzero(changed.any(axis=0)):
        rows = np.flatnonzero(mask[:, k])
        on = changed[rows, k]
        edges = np.flatnonzero(np.diff(np.r_[0, on.astype(np.int8), 0]))
        for a, b in zip(edges[::2], edges[1::2]):
            runs.append((int(k), rows[a:b]))
    return runs


def _step(xy, k, r0, r1):
    return xy[r1, k] - xy[r0, k]


def run_features(
    xy: np.ndarray, mask: np.ndarray, fixed: np.ndarray, changed: np.ndarray, size: float, tree, pred: np.ndarray
) -> tuple[list[tuple[int, np.ndarray]], np.ndarray]:
    """The runs of ``changed`` (:func:`correction_runs`) and their (R, len(FEATURES)) features (see the
    module docstring), from the labels ``xy``, the corrected ``fixed`` and the joint-angle model's
    predictions ``pred`` on the frame grid."""
    runs = correction_runs(changed, mask)
    out = np.zeros((len(runs), len(FEATURES)))
    size = max(float(size), 1e-9)
    labelled, typical_of, gap_of, nb_of = {}, {}, {}, {}  # per keypoint, per limb: once per track
    for i, (k, run) in enumerate(runs):
        if k not in labelled:
            labelled[k] = np.flatnonzero(mask[:, k])
            gaps = np.diff(labelled[k])
            gap_of[k] = float(np.median(gaps)) if len(gaps) else 1.0
        rows, gap = labelled[k], gap_of[k]
        a, b = np.searchsorted(rows, run[0]), np.searchsorted(rows, run[-1])
        prev = rows[a - 1] if a > 0 else None
        nxt = rows[b + 1] if b + 1 < len(rows) else None
        # local speed: steps between labelled samples outside the run, within SPEED_REACH samples
        around = np.r_[rows[max(a - SPEED_REACH, 0) : a], rows[b + 1 : b + 1 + SPEED_REACH]]
        r0, r1 = around[:-1], around[1:]
        outside = (r1 > r0) & ~((r0 < run[0]) & (run[0] < r1))
        steps = vector_length(xy[r1[outside], k] - xy[r0[outside], k]) / (r1 - r0)[outside]
        speed = float(np.median(steps)) / size if len(steps) else 0.0
        jumps_in, jumps_out, exp, fixed_jumps, coh = [], [], [], [], []
        v_in = v_out = None
        if k not in nb_of:
            nb_of[k] = neighbours(tree, k)
        nb = nb_of[k]
        for r0, r1, which in ((prev, run[0], "in"), (run[-1], nxt, "out")):
            if r0 is None or r1 is None:
                continue
            v = _step(xy, k, r0, r1)
            (jumps_in if which == "in" else jumps_out).append(vector_length(v) / size)
            if which == "in":
                v_in = v
            else:
                v_out = v
            exp.append(speed * (r1 - r0))
            fixed_jumps.append(vector_length(_step(fixed, k, r0, r1)) / size)
            # the neighbours' steps over the same samples (as labelled)
            for n in nb:
                if mask[r0, n] and mask[r1, n]:
                    w = _step(xy, n, r0, r1)
                    coh.append(vector_length(v - w) / max(vector_length(v), TINY * size))
        jump_list = jumps_in + jumps_out
        jump = _mean(jump_list)
        expected = _mean(exp)
        if v_in is not None and v_out is not None:
            denom = max(vector_length(v_in) * vector_length(v_out), (TINY * size) ** 2)
            reversal = float(-(v_in @ v_out) / denom)
        else:
            reversal = 0.0
        coherence = min(coh) if coh else 1.0
        # limb lengths against their medians over the track, before and after the correction
        limb_before, limb_after = [], []
        for n in nb:
            both = mask[run, k] & mask[run, n]
            if (k, n) not in typical_of:
                common = mask[:, k] & mask[:, n]
                typical_of[k, n] = (
                    np.median(vector_length(xy[common, k] - xy[common, n])) if common.sum() >= 3 else None
                )
            typical = typical_of[k, n]
            if typical is None:
                continue
            at = run[both]
            if not len(at):
                continue
            limb_before.append(float(np.abs(vector_length(xy[at, k] - xy[at, n]) - typical).sum()) / len(at))
            limb_after.append(float(np.abs(vector_length(fixed[at, k] - fixed[at, n]) - typical).sum()) / len(at))
        limb = (_mean(limb_before) - _mean(limb_after)) / size
        before = sum(jump_list)
        gain = 1.0 - sum(fixed_jumps) / before if before > TINY else 0.0
        move = float(vector_length(fixed[run, k] - xy[run, k]).sum()) / len(run) / size
        off = vector_length(xy[run, k] - pred[run, k])
        off = off[np.isfinite(off)]
        residual = float(off.sum()) / len(off) / size if len(off) else 0.0
        out[i] = (
            np.log((jump + TINY) / (expected + 0.01)),
            reversal,
            np.log(coherence + 0.05),
            limb,
            gain,
            move,
            np.log(len(run)),
            float(prev is None or nxt is None),
            np.log(speed + TINY),
            np.log(gap),
            residual,
            np.log((residual + TINY) / (speed * gap + 0.01)),
        )
    return runs, out


def trust(
    xy: np.ndarray,
    mask: np.ndarray,
    fixed: np.ndarray,
    outliers: np.ndarray,
    swapped: np.ndarray,
    pred: np.ndarray,
    size: float,
    tree,
    layout,
    key=None,
) -> np.ndarray:
    """(G, K) the confidence of each corrected keypoint (its run's :func:`probability`; a swap's two
    sides share the mean of theirs, so that they are applied or left together), NaN elsewhere.
    ``key``: what RECORD's entries name the track by."""
    out = np.full(mask.shape, np.nan)
    for kind, changed in (("outlier", outliers), ("swap", swapped)):
        if not changed.any():
            continue
        runs, features = run_features(xy, mask, fixed, changed, size, tree, pred)
        if RECORD is not None:
            RECORD.append((key, kind, runs, features))
        for (k, run), p in zip(runs, probability(features, kind)):
            out[run, k] = p
    if swapped.any():
        mirror = layout.mirror()
        pair = swapped & swapped[:, mirror]
        out = np.where(pair, (out + out[:, mirror]) / 2, out)
    return out


def _mean(values: list) -> float:
    return float(sum(values)) / len(values) if values else 0.0


def probability(features: np.ndarray, kind: str) -> np.ndarray:
    """(R,) the logistic model's probability that each run of ``kind`` is a real error."""
    mean, spread = SCALE[kind]
    w = WEIGHTS[kind]
    z = w[0] + ((features - mean) / spread) @ w[1:]
    return 1.0 / (1.0 + np.exp(-z))
