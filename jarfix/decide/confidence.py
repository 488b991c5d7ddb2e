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
  samples, whether it holds a track's first or last sample, the local speed and the labelling's gap;

and by the evidence around it (:func:`_context`): an error is local, a whole pose off the model is not
one keypoint's error, and fast motion continues what it was doing:

- ``neighbour_residual``: the keypoint's residual against its skeleton neighbours' on the run;
  ``pose_residual``: the median residual of the rest of the pose there; ``end_residual``: the
  keypoint's residual on the run against its residual on the samples beside it;
- ``deviation``: the jump into (and out of) the run less the motion the step before it carried on;
  ``along``: the cosine between the two (continuing motion near 1);
- ``crowd``: the share of the pose's other keypoints proposed for a correction on the run's samples;
  ``gap_beside``: the labelling's gap beside the run against its usual gap;
- ``flip``: whether the keypoint and its mirror swap their left/right order against the shoulders'
  (else the hips') on the run, relative to the samples beside it;
- ``nearest``: the distance from the keypoint to the nearest other keypoint of its pose on the run, and
  ``nearest_beside``, that against the same beside the run: a keypoint put onto another joint (an
  annotator's click on the wrong joint, a detector's double) lies on it only where it is wrong;
- ``track_residual``: the keypoint's residual on the run against its median residual over the track, and
  ``track_jump``: the jump against the keypoint's 90th percentile step per frame over the track, times
  the jump's frames (a dancer's wrist is off the model and fast all through the track; an error stands
  out of its own track);
- ``pose_limb``: how much the corrections bring all the pose's limbs back to their lengths in the track
  on the run (``limb`` judges the keypoint's own limbs, which a swap of a whole arm keeps: swapping
  both elbows and wrists of a spinning dancer keeps the forearms and tears the upper arms);
- ``is_head`` ... ``is_ankle``: the keypoint's group, by its name (wrists and ankles move fastest).

Gradient-boosted trees per kind (outlier, swap: fitted by scripts/fit_confidence.py on the training
videos, calibrated at 1 error per 100 poses; the trees in jarfix/weights/confidence.npz, evaluated here
in numpy, jarfix.numerics.forest) give each run its probability of being a real error. A second stage
(:func:`in_track`) weighs it with the other corrections proposed in the same track: several other likely
errors say the track was labelled carelessly, many unlikely ones that it moves in ways the model does
not know. The runs of one swapped limb share their mean (:func:`joined_swaps`). That is the confidence
of the correction. Fix mode applies the corrections at or above ``Settings.apply_threshold`` and keeps
the others as suggestions (jarfix.decide.fix).
"""

from __future__ import annotations

import functools
from importlib import resources

import numpy as np

from jarfix.numerics.forest import forest_logit
from jarfix.numerics.trajectory import vector_length
from jarfix.tracks import Layout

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
    "neighbour_residual",
    "pose_residual",
    "end_residual",
    "deviation",
    "along",
    "crowd",
    "gap_beside",
    "flip",
    "nearest",
    "nearest_beside",
    "track_residual",
    "track_jump",
    "pose_limb",
    "is_head",
    "is_shoulder",
    "is_elbow",
    "is_wrist",
    "is_hip",
    "is_knee",
    "is_ankle",
)
BASE = 12  # the first features: the run's own jumps, limbs and residual
RECORD: list | None = None  # a list while scripts/fit_confidence.py runs: (key, kind, runs, features, moved) per track
SPEED_REACH = 8  # labelled samples either side of a run whose steps give the keypoint's local speed
MOVED = 0.10  # fraction of size: a move the benchmarks count (RECORD keeps which samples made one)
LOGIT_CAP = 20.0  # the model never says 0 or 1 (a threshold of 1 applies nothing)
TINY = 1e-3  # fraction of the person's size: the floor of a length in a ratio

MODEL_FILE = "confidence.npz"  # jarfix/weights: the fitted model, written by scripts/fit_confidence.py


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
    xy: np.ndarray,
    mask: np.ndarray,
    fixed: np.ndarray,
    changed: np.ndarray,
    size: float,
    tree,
    pred: np.ndarray,
    proposed: np.ndarray | None = None,
) -> tuple[list[tuple[int, np.ndarray]], np.ndarray]:
    """The runs of ``changed`` (:func:`correction_runs`) and their (R, len(FEATURES)) features (see the
    module docstring), from the labels ``xy``, the corrected ``fixed`` and the joint-angle model's
    predictions ``pred`` on the frame grid; ``proposed``: every keypoint proposed for a correction of
    any kind (default ``changed``)."""
    runs = correction_runs(changed, mask)
    proposed = changed if proposed is None else proposed
    names = tuple(tree.names[: tree.num_keypoints])
    mirror, groups = _by_name(names)
    out = np.zeros((len(runs), len(FEATURES)))
    size = max(float(size), 1e-9)
    labelled, typical_of, gap_of, nb_of, usual_of = {}, {}, {}, {}, {}  # per keypoint, per limb: once per track
    pose_limb = _pose_limbs(xy, fixed, mask, tree, size) if runs else None
    for i, (k, run) in enumerate(runs):
        if k not in labelled:
            labelled[k] = np.flatnonzero(mask[:, k])
            gaps = np.diff(labelled[k])
            gap_of[k] = float(np.median(gaps)) if len(gaps) else 1.0
            usual_of[k] = _usual(xy, pred, labelled[k], k, size)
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
        jumps_in, jumps_out, exp, fixed_jumps, coh, spans = [], [], [], [], [], []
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
            spans.append(r1 - r0)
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
        context = _context(
            xy, mask, proposed, pred, size, k, run, prev, nxt, rows, a, b, nb, mirror, names, residual, gap
        ) + (
            np.log((residual + 0.01) / (usual_of[k][0] + 0.01)),
            np.log((jump + TINY) / (usual_of[k][1] * (_mean(spans) or 1.0) + 0.01)),
            float(pose_limb[run].mean()),
        )
        out[i, BASE : BASE + len(context)] = context
        out[i, BASE + len(context) :] = groups[k]
        out[i, :BASE] = (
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


GROUPS = ("shoulder", "elbow", "wrist", "hip", "knee", "ankle")  # by name; any other keypoint is the head's


def _groups(names) -> np.ndarray:
    """(K, 7) one-hot: the head (and face), then GROUPS, by the keypoint's name."""
    out = np.zeros((len(names), 1 + len(GROUPS)))
    for k, name in enumerate(names):
        hit = [i for i, g in enumerate(GROUPS) if g in name]
        out[k, 1 + hit[0] if hit else 0] = 1.0
    return out


@functools.cache
def _by_name(names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Each keypoint's left/right mirror and its group (:func:`_groups`), once per layout."""
    return Layout(names).mirror(), _groups(names)


def _axis(xy, names, rows):
    """(len(rows), 2) the left-to-right axis of the shoulders (else the hips) on ``rows``, NaN where unlabelled."""
    for part in ("shoulder", "hip"):
        if f"left_{part}" in names and f"right_{part}" in names:
            a, b = names.index(f"left_{part}"), names.index(f"right_{part}")
            return xy[rows, b] - xy[rows, a]
    return np.full((len(rows), 2), np.nan)


def _finite(values: np.ndarray) -> np.ndarray:
    return values[np.isfinite(values)]


def _context(xy, mask, changed_any, pred, size, k, run, prev, nxt, rows, a, b, nb, mirror, names, res, usual):
    """The evidence around a run beyond its own jumps (module docstring): 10 numbers."""
    on = run
    # the residuals of the neighbours and of the rest of the pose on the run's samples
    off = vector_length(xy[on] - pred[on]) / size  # (len(run), K)
    off = np.where(mask[on], off, np.nan)
    near = _finite(off[:, nb]) if nb else off[:0, 0]
    nb_res = float(near.mean()) if len(near) else 0.0
    others = np.arange(mask.shape[1]) != k
    rest = _finite(off[:, others])
    pose_res = float(np.median(rest)) if len(rest) else 0.0
    # the residual on the samples either side of the run
    ends = [r for r in (prev, nxt) if r is not None]
    end_res = _finite(vector_length(xy[ends, k] - pred[ends, k]) / size) if ends else off[:0, 0]
    end_res = float(end_res.mean()) if len(end_res) else res
    # the jump against the motion it would continue: the step before it carried on (and after)
    dev, along = [], []
    for r0, r1, r2 in (
        (rows[a - 2] if a > 1 else None, prev, run[0]),
        (rows[b + 2] if b + 2 < len(rows) else None, nxt, run[-1]),
    ):
        if r0 is None or r1 is None:
            continue
        u = (xy[r1, k] - xy[r0, k]) / (r1 - r0)  # the velocity outside the run
        v = xy[r2, k] - xy[r1, k]
        dev.append(vector_length(v - u * (r2 - r1)) / size)
        along.append(float(u @ v) / max(vector_length(u) * vector_length(v), (TINY * size) ** 2))
    # other proposals in the same poses, the labelling's gaps either side
    crowd = float(changed_any[on][:, others].mean()) if others.any() else 0.0
    gaps = [run[0] - prev if prev is not None else 0, nxt - run[-1] if nxt is not None else 0]
    # the left/right order of the keypoint and its mirror against the shoulders', on the run and beside it
    flip = 0.0
    m = mirror[k]
    if m != k and ends:
        at = np.concatenate([run, ends])
        side = ((xy[at, k] - xy[at, m]) * _axis(xy, names, at)).sum(axis=-1)
        ok = mask[at, m] & np.isfinite(side)
        s_run, s_end = np.sign(side[: len(run)][ok[: len(run)]]), np.sign(side[len(run) :][ok[len(run) :]])
        if len(s_run) and len(s_end):
            flip = float(-np.mean(s_run) * np.sign(np.sum(s_end)))
    nearest = _nearest(xy, mask, k, run, size)
    beside = _nearest(xy, mask, k, np.asarray(ends, int), size) if ends else nearest
    return (
        np.log((res + 0.01) / (nb_res + 0.01)),
        pose_res,
        np.log((res + 0.01) / (end_res + 0.01)),
        np.log(_mean(dev) + 0.01) if dev else 0.0,
        _mean(along),
        crowd,
        np.log(max(gaps) / usual + 1e-3) if max(gaps) else 0.0,
        flip,
        np.log(nearest + 0.01),
        np.log((nearest + 0.01) / (beside + 0.01)),
    )


def _usual(xy, pred, rows, k, size) -> tuple[float, float]:
    """Keypoint ``k``'s median residual over its labelled ``rows`` and the 90th percentile of its steps
    between them per frame (a track labelled densely in one stretch and every 4th frame in another has
    steps of both), in units of ``size`` (0 where there are none)."""
    off = _finite(vector_length(xy[rows, k] - pred[rows, k])) / size
    steps = vector_length(np.diff(xy[rows, k], axis=0)) / np.diff(rows) / size
    return (float(np.median(off)) if len(off) else 0.0, float(np.percentile(steps, 90)) if len(steps) else 0.0)


def _pose_limbs(xy, fixed, mask, tree, size) -> np.ndarray:
    """(G,) per pose, the sum over its limbs of |length - the limb's median over the track| as labelled
    less the same after ``fixed``, in units of ``size``: positive where the corrections bring the limbs
    back to their lengths (limbs labelled at both ends on fewer than 3 samples are left out)."""
    n = tree.num_keypoints
    limbs = np.array([(p, c) for p, c in tree.limbs if p < n and c < n], int).reshape(-1, 2)
    both = mask[:, limbs[:, 0]] & mask[:, limbs[:, 1]]  # (G, E)
    before = np.where(both, vector_length(xy[:, limbs[:, 0]] - xy[:, limbs[:, 1]]), np.nan)
    after = vector_length(fixed[:, limbs[:, 0]] - fixed[:, limbs[:, 1]])
    enough = both.sum(axis=0) >= 3
    typical = np.nanmedian(before[:, enough], axis=0)
    change = np.abs(before[:, enough] - typical) - np.abs(after[:, enough] - typical)
    return np.where(both[:, enough], change, 0.0).sum(axis=1) / size


def _nearest(xy, mask, k, rows, size) -> float:
    """The mean over ``rows`` of keypoint ``k``'s distance to the nearest other labelled keypoint of its
    pose, in units of ``size`` (1 where the pose has no other)."""
    d = vector_length(xy[rows] - xy[rows, k][:, None]) / size  # (len(rows), K)
    d = np.where(mask[rows], d, np.inf)
    d[:, k] = np.inf
    d = d.min(axis=1)
    d = d[np.isfinite(d)]
    return float(d.mean()) if len(d) else 1.0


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
    """(G, K) the confidence of each corrected keypoint (its run's :func:`probability` in its track's
    context, :func:`in_track`; the runs of one swapped limb, both sides, share the mean of theirs,
    :func:`joined_swaps`, so that they are applied or left together), NaN elsewhere. ``key``: what
    RECORD's entries name the track by."""
    out = np.full(mask.shape, np.nan)
    found, swap, prob = [], [], []  # every run of both kinds, whether a swap, its first stage's probability
    for kind, changed in (("outlier", outliers), ("swap", swapped)):
        if not changed.any():
            continue
        runs, features = run_features(xy, mask, fixed, changed, size, tree, pred, outliers | swapped)
        if RECORD is not None:
            RECORD.append((key, kind, runs, features, vector_length(fixed - xy) > MOVED * size))
        found += runs
        swap += [kind == "swap"] * len(runs)
        prob.append(probability(features, kind))
    if found:
        swap = np.array(swap)
        p = joined_swaps(found, in_track(np.concatenate(prob), swap), swap, tree, layout.mirror())
        for (k, run), q in zip(found, p):
            out[run, k] = q
    return out


def joined_swaps(runs, prob, swap, tree, mirror) -> np.ndarray:
    """``prob`` (R,) with each group of swap runs that are one event given the group's mean: the runs of
    a keypoint, its mirror and its skeleton neighbours that share a labelled sample (a lower leg swapped
    is four runs: both knees and both ankles). Applied or left together, a swapped limb is never torn.
    ``runs``: (keypoint, rows) per run; ``swap``: (R,) whether each is a swap; ``mirror``: Layout.mirror."""
    prob = np.asarray(prob, float).copy()
    idx = np.flatnonzero(swap)
    if len(idx) < 2:
        return prob
    n = tree.num_keypoints
    linked = np.eye(n, dtype=bool)
    linked[np.arange(n), mirror[:n]] = True
    for a, b in tree.limbs:
        if a < n and b < n:
            linked[a, b] = linked[b, a] = True
    k = np.array([runs[i][0] for i in idx])
    first = np.array([runs[i][1][0] for i in idx])
    last = np.array([runs[i][1][-1] for i in idx])
    adj = linked[k[:, None], k[None, :]] & (first[:, None] <= last[None, :]) & (first[None, :] <= last[:, None])
    label = np.arange(len(idx))
    while True:  # each run takes the least label it is linked to, until the groups settle (a few steps)
        new = np.where(adj, label[None, :], len(idx)).min(axis=1)
        if (new == label).all():
            break
        label = new
    label = np.unique(label, return_inverse=True)[1].ravel()
    prob[idx] = (np.bincount(label, weights=prob[idx]) / np.bincount(label))[label]
    return prob


def _mean(values: list) -> float:
    return float(sum(values)) / len(values) if values else 0.0


@functools.cache
def model() -> dict[str, np.ndarray]:
    """The shipped model (jarfix/weights/confidence.npz), per kind: the trees ``<kind>/trees/<array>``
    (jarfix.numerics.forest.forest_logit), their calibration ``<kind>/platt`` (a, b) and the second
    stage's coefficients ``<kind>/context`` (:func:`in_track`); read once."""
    with resources.as_file(resources.files("jarfix").joinpath("weights", MODEL_FILE)) as path:
        with np.load(path) as z:
            out = {k: z[k] for k in z.files}
    if tuple(str(f) for f in out["features"]) != FEATURES:
        raise ValueError(f"{MODEL_FILE}: fitted on other features than confidence.FEATURES (refit it)")
    return out


@functools.cache
def _trees(kind: str) -> dict[str, np.ndarray]:
    prefix = f"{kind}/trees/"
    return {k[len(prefix) :]: v for k, v in model().items() if k.startswith(prefix)}


def track_context(prob: np.ndarray, group: np.ndarray | None = None) -> np.ndarray:
    """(R, 4) the inputs of the second stage per run: the logit of its :func:`probability`, log(1 + the sum
    of the probabilities of the other runs of its track, of both kinds), log(1 + their number), and 1.
    ``group``: (R,) each run's track (default: one track)."""
    prob = np.asarray(prob, float)
    inv = np.unique(group, return_inverse=True)[1].ravel() if group is not None else np.zeros(len(prob), int)
    others = np.bincount(inv, weights=prob)[inv] - prob
    count = np.bincount(inv)[inv] - 1
    p = np.clip(prob, 1e-9, 1 - 1e-9)
    return np.c_[np.log(p / (1 - p)), np.log1p(np.maximum(others, 0.0)), np.log1p(count), np.ones(len(prob))]


def in_track(prob: np.ndarray, swap: np.ndarray, group: np.ndarray | None = None) -> np.ndarray:
    """(R,) each run's probability of being a real error given the other corrections proposed in its track
    (:func:`track_context`; calibrated at a realistic error rate, as :func:`probability`): a track whose
    other corrections are likely real errors was labelled carelessly; one with many unlikely ones moves
    in ways the model does not know. ``swap``: (R,) whether each run is a swap."""
    m = model()
    coef = np.where(np.asarray(swap, bool)[:, None], m["swap/context"], m["outlier/context"])
    z = (track_context(prob, group) * coef).sum(axis=1)
    return 1.0 / (1.0 + np.exp(-np.clip(z, -LOGIT_CAP, LOGIT_CAP)))


def probability(features: np.ndarray, kind: str) -> np.ndarray:
    """(R,) the probability that each run of ``kind`` (``"outlier"`` or ``"swap"``) is a real error:
    the trees' output, calibrated at a realistic error rate."""
    z = forest_logit(features, _trees(kind))
    a, b = model()[f"{kind}/platt"]
    return 1.0 / (1.0 + np.exp(-np.clip(a * z + b, -LOGIT_CAP, LOGIT_CAP)))
