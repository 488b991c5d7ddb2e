"""The precision of fix mode: how many good keypoints it changes, and how many of its changes are real errors.

The recall benchmark (scripts/bench.py) draws an error into 5 % of the frames; this one asks the
question a dataset's maintainer asks, on data where almost everything is right:

- **motion capture labelled as a person would** (:func:`labelled_mocap`): clean 2D tracks of
  :mod:`jarfix.research.benchmark.mocap`, taken at 30 fps (every 2nd frame of the 60 fps trials, as
  PoseTrack and Penn Action videos are), labelled densely or every 4th frame (``sparse_step``; camera
  ``c`` of a trial labels the frames ``c mod 4``, so the cameras together cover every frame), with
  Gaussian click noise of ``noise`` times the person's size per coordinate (:func:`click_noise`);
- errors drawn by the existing protocol (:func:`jarfix.research.benchmark.corruption.corrupt_tracks`) at a
  realistic rate, :data:`REALISTIC_RATE` errors per labelled pose, or none.

Per keypoint (:func:`keypoint_outcomes`), against the labels fix mode was given:

- **proposed**: fix mode gave it reason ``outlier`` or ``swap`` (what a person reviews, jarfix.review;
  **swapped**: reason ``swap``);
- **moved**: fix mode moved it by more than :data:`MOVE_TOL` (10 %) of the person's size (the drawn
  errors move a keypoint by at least that much; smoothing is capped at 3 %);
- **restored** (drawn errors only): back within 10 % of size of its label before the error.

A proposal or move of a keypoint that carries no drawn error is a **false** one (on the clean sets
every one is; on real annotations a few may be real errors of the dataset: their share is the upper
bound of the false ones). :func:`tally` counts them, :func:`rates` turns the counts into false
corrections per 1,000 labelled keypoints, precision (the share of proposed or moved keypoints that
carry a drawn error) and recall (the share of drawn-error keypoints restored). Counts add up over
tracks, groups and seeds, rates do not: pool counts, then take rates.

:func:`speed_terciles` breaks them down by the keypoint's local speed (the true trajectory's
central difference, % of size per frame); :func:`calibration` bins the proposals' confidence
(jarfix.review.proposals) against the share that are drawn errors; :func:`independent_check`
judges each correction against an independent labelling of the same footage.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from jarfix.research.benchmark.metrics import relative_error
from jarfix.tracks import OUTLIER, SWAP, Track

MOVE_TOL = 0.10  # fraction of size: a keypoint moved farther than this counts as corrected
CLICK_NOISE = (0.015, 0.025)  # click noise of a person labelling, fraction of size per coordinate
SPARSE_STEP = 4  # every 4th frame labelled, as PoseTrack's sparse part
FRAME_STEP = 2  # the 60 fps motion capture taken at 30 fps
REALISTIC_RATE = 0.01  # drawn errors per labelled pose
CONFIDENCE_EDGES = (0.0, 0.1, 0.25, 0.5, 0.75, 0.9, 1.0)  # calibration bins (the last one closed)
COUNTS = (
    "keypoints",
    "corrupted",
    "proposed",
    "proposed_true",
    "swapped",
    "swapped_true",
    "moved",
    "moved_true",
    "restored",
)
CORRECTION_REASONS = (OUTLIER, SWAP)


# --------------------------------------------------------------------------- labelled motion capture


def subsample(track: Track, step: int, offset: int = 0, renumber: int = 1) -> Track:
    """The rows of ``track`` whose frame is ``offset`` modulo ``step``, frames divided by ``renumber``
    (``renumber=step, offset=0``: every step-th frame as a video of 1/step the frame rate)."""
    rows = np.flatnonzero(track.frames % step == offset % step)
    kp = track.keypoints[rows].copy()
    return dataclasses.replace(
        track,
        frames=track.frames[rows] // renumber,
        keypoints=kp,
        annotations=track.annotations[rows].copy(),
        original=kp.copy(),
        reason=np.zeros(kp.shape[:2], np.int8),
    )


def local_speed(track: Track) -> np.ndarray:
    """(T, K) each keypoint's speed in % of the person's size per frame: the central difference
    over the neighbouring rows (one-sided at the ends), divided by the frames between them; NaN where
    the keypoint or a neighbour is not annotated."""
    xy = np.where(track.mask[..., None], track.xy, np.nan)
    if len(track) < 2:
        return np.full(track.mask.shape, np.nan)
    nxt = np.r_[np.arange(1, len(track)), len(track) - 1]
    prv = np.r_[0, np.arange(len(track) - 1)]
    span = (track.frames[nxt] - track.frames[prv]).astype(float)
    d = np.linalg.norm(xy[nxt] - xy[prv], axis=-1) / span[:, None]
    return 100 * d / track.person_size()[:, None]


def click_noise(tracks: list[Track], noise: float, seed: int) -> list[Track]:
    """Copies of ``tracks`` with Gaussian noise of ``noise`` times the row's person size per coordinate
    on the annotated keypoints (track i draws from ``default_rng([seed, i, 2])``)."""
    out = []
    for i, t in enumerate(tracks):
        rng = np.random.default_rng([seed, i, 2])
        kp = t.keypoints.copy()
        step = rng.normal(size=t.xy.shape) * (noise * t.person_size())[:, None, None]
        kp[..., :2] += np.where(t.mask[..., None], step, 0.0)
        out.append(dataclasses.replace(t, keypoints=kp, original=kp.copy(), reason=np.zeros_like(t.reason)))
    return out


@dataclasses.dataclass
class Labelled:
    """Tracks as a person labelled them (``labels``), the truth on the same rows, the local speed of the
    truth (T, K) and the person's size (T,) per track, and the trial group of each track."""

    truth: list
    labels: list
    speed: list
    size: list
    group: list


def labelled_mocap(
    tracks: list[Track],
    noise: float,
    seed: int,
    sparse_step: int = 1,
    frame_step: int = FRAME_STEP,
    groups: dict | None = None,
) -> Labelled:
    """Clean motion-capture tracks (:func:`jarfix.research.benchmark.mocap.mocap_tracks`; ``video`` is
    "<trial>/cam<c>") at 1/``frame_step`` of their frame rate, labelled every ``sparse_step``-th frame
    (track i on the frames i mod sparse_step) with :func:`click_noise`. The speed is measured on the
    truth before the sparse labelling (every frame). ``groups`` maps a group's name to its trials."""
    group_of = {trial: g for g, trials in (groups or {}).items() for trial in trials}
    truth, speed = [], []
    for i, t in enumerate(tracks):
        dense = subsample(t, frame_step, 0, frame_step)
        rows = np.flatnonzero(dense.frames % sparse_step == i % sparse_step)
        truth.append(subsample(dense, sparse_step, i))
        speed.append(local_speed(dense)[rows])
    return Labelled(
        truth,
        click_noise(truth, noise, seed),
        speed,
        [t.person_size() for t in truth],
        [group_of.get(str(t.video).split("/")[0], "other") for t in truth],
    )


# --------------------------------------------------------------------------- counting


def keypoint_outcomes(clean_xy, input_xy, output_xy, reason, mask, size, corrupted) -> dict[str, np.ndarray]:
    """(T, K) bool per outcome of one track (module docstring): ``clean_xy`` the labels before any drawn
    error, ``input_xy`` what fix mode was given, ``output_xy`` and ``reason`` what it returned,
    ``corrupted`` the keypoints carrying a drawn error."""
    mask = np.asarray(mask, bool)
    corrupted = np.asarray(corrupted, bool) & mask
    proposed = mask & np.isin(reason, CORRECTION_REASONS)
    swapped = mask & (np.asarray(reason) == SWAP)
    moved = mask & (relative_error(input_xy, output_xy, size) > MOVE_TOL)
    restored = corrupted & (relative_error(clean_xy, output_xy, size) <= MOVE_TOL)
    return {
        "keypoints": mask,
        "corrupted": corrupted,
        "proposed": proposed,
        "proposed_true": proposed & corrupted,
        "swapped": swapped,
        "swapped_true": swapped & corrupted,
        "moved": moved,
        "moved_true": moved & corrupted,
        "restored": restored,
    }


def tally(outcomes: dict[str, np.ndarray], which: np.ndarray | None = None) -> dict[str, int]:
    """The counts (:data:`COUNTS`) of :func:`keypoint_outcomes`, over the ``which`` keypoints (all)."""
    return {k: int(np.count_nonzero(outcomes[k] if which is None else outcomes[k] & which)) for k in COUNTS}


def add(a: dict[str, int], b: dict[str, int]) -> dict[str, int]:
    return {k: a.get(k, 0) + b.get(k, 0) for k in COUNTS}


def _share(num: int, den: int, scale: float = 100.0) -> float:
    return scale * num / den if den else float("nan")


def rates(counts: dict[str, int]) -> dict[str, float]:
    """Per 1,000 labelled keypoints: false proposals (and the swaps among them) and false moves (of
    keypoints without a drawn error); precision of the proposals and of the moves (% that carry a drawn error);
    recall (% of
    the drawn-error keypoints restored). NaN where the denominator is 0."""
    c = counts
    return {
        "false_proposed_per_1000": _share(c["proposed"] - c["proposed_true"], c["keypoints"], 1000),
        "of_them_swapped_per_1000": _share(c["swapped"] - c["swapped_true"], c["keypoints"], 1000),
        "false_moved_per_1000": _share(c["moved"] - c["moved_true"], c["keypoints"], 1000),
        "precision_proposed_%": _share(c["proposed_true"], c["proposed"]),
        "precision_moved_%": _share(c["moved_true"], c["moved"]),
        "recall_%": _share(c["restored"], c["corrupted"]),
    }


def speed_terciles(speeds: list[np.ndarray], masks: list[np.ndarray]) -> tuple[np.ndarray, list[np.ndarray]]:
    """The two cut points of the local speeds of the annotated keypoints (their 1/3 and 2/3
    quantiles) and, per track, each keypoint's tercile (0 slow, 1, 2 fast; -1 where the speed is unknown)."""
    pooled = np.concatenate([s[m] for s, m in zip(speeds, masks)] + [np.zeros(0)])
    pooled = pooled[np.isfinite(pooled)]
    edges = np.quantile(pooled, [1 / 3, 2 / 3]) if len(pooled) else np.array([np.nan, np.nan])
    return edges, [np.where(np.isfinite(s), np.digitize(s, edges), -1) for s in speeds]


# --------------------------------------------------------------------------- calibration


def proposal_is_real(changed: np.ndarray, corrupted_rows: np.ndarray) -> bool:
    """A proposal (its (n, K) ``changed`` keypoints over its rows) is a real error when at least half
    of the keypoints it changes carry a drawn error (``corrupted_rows``: the corruption of its rows)."""
    n = np.count_nonzero(changed)
    return bool(n) and 2 * np.count_nonzero(changed & corrupted_rows) >= n


def calibration(confidences, real, edges=CONFIDENCE_EDGES) -> list[dict]:
    """Per confidence bin [lo, hi) (the last one closed): proposals, how many are real errors, and
    their share (%)."""
    c, r = np.asarray(confidences, float), np.asarray(real, bool)
    rows = []
    for i, (lo, hi) in enumerate(zip(edges[:-1], edges[1:])):
        inside = (c >= lo) & ((c <= hi) if i == len(edges) - 2 else (c < hi))
        n, k = int(inside.sum()), int((inside & r).sum())
        rows.append({"confidence": f"{lo:.2f}-{hi:.2f}", "proposals": n, "real": k, "real_%": _share(k, n)})
    return rows


# --------------------------------------------------------------------------- independent labelling


def nearest_pose(xy: np.ndarray, mask: np.ndarray, others: list[tuple[np.ndarray, np.ndarray]]) -> int | None:
    """The index of the pose among ``others`` ((K, 2) xy, (K,) mask each, in the same keypoint order)
    nearest to ``xy``: least mean distance over the keypoints annotated in both; None if none shares one."""
    best, best_d = None, np.inf
    for i, (oxy, om) in enumerate(others):
        both = mask & om
        if both.any():
            d = float(np.linalg.norm(xy[both] - oxy[both], axis=-1).mean())
            if d < best_d:
                best, best_d = i, d
    return best


def independent_check(refined: list[Track], other: list[Track], confidence: dict | None = None) -> list[dict]:
    """Each outlier or swap correction of the ``refined`` tracks (``original`` as read, ``keypoints``
    corrected, ``reason``) on a frame that the ``other`` labelling also labels, judged against it: the
    person is the other labelling's pose nearest to the pose as read on that frame, and the keypoint
    (by name) must be annotated there. Per corrected keypoint: track index, frame, keypoint name, kind,
    distance in px to the other labelling before and after, ``farther`` (after > before) and the
    proposal's confidence (``confidence``: (track index, row, keypoint) -> value, where known)."""
    by_frame: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}
    if not refined:
        return []
    names = refined[0].layout.names
    for t in other:
        idx = np.array([t.layout.names.index(n) if n in t.layout.names else -1 for n in names])
        for r, f in enumerate(t.frames):
            xy = np.where((idx >= 0)[:, None], t.original[r, idx, :2], np.nan)
            by_frame.setdefault(int(f), []).append((xy, (idx >= 0) & (t.original[r, idx, 2] > 0)))
    out = []
    for ti, t in enumerate(refined):
        labelled = t.original[..., 2] > 0
        rows = np.flatnonzero((np.isin(t.reason, CORRECTION_REASONS) & labelled).any(axis=1))
        for r in rows:
            poses = by_frame.get(int(t.frames[r]), [])
            j = nearest_pose(t.original[r, :, :2], labelled[r], poses)
            if j is None:
                continue
            oxy, om = poses[j]
            for k in np.flatnonzero(np.isin(t.reason[r], CORRECTION_REASONS) & labelled[r] & om):
                before = float(np.linalg.norm(t.original[r, k, :2] - oxy[k]))
                after = float(np.linalg.norm(t.keypoints[r, k, :2] - oxy[k]))
                out.append(
                    {
                        "track": ti,
                        "frame": int(t.frames[r]),
                        "keypoint": names[k],
                        "kind": "swap" if t.reason[r, k] == SWAP else "outlier",
                        "before_px": before,
                        "after_px": after,
                        "farther": after > before,
                        "confidence": (confidence or {}).get((ti, int(r), int(k)), float("nan")),
                    }
                )
    return out
