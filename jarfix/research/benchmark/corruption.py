"""Seeded corruption of real annotations: the errors a refiner must find and undo.

The protocol follows the JAR paper's noise model (section III-C, step 3): 5 % of the frames of
each track are erroneous, and each erroneous frame brings a few secondary frames next to it that
carry the same error. Two protocols (``protocol``):

- ``labelled`` (the default): the secondary frames are the neighbouring *labelled* rows
  of the track, whatever the gap in frame numbers (an annotator labelling every 4th frame repeats a
  mistake on the next labelled frames), a run of up to ``max_run`` (8) rows in all (the count of
  secondary rows drawn from |N(0, max_run / 3)|, clipped); a displacement drifts from row to row
  by a random walk of ``drift`` (2 %) of the size per row and coordinate (a hand-placed point is
  not copied exactly);
- ``old``: the count drawn from |N(0, 2)| (3 sigma < 6), clipped to 0-5, and the secondary frames
  stay within the contiguous run of frame numbers of the erroneous one (on PoseTrack's sparse part,
  a labelled frame every 4th frame, an error then never spans two labelled frames); the same
  offset on every frame.

The errors are the ones annotators and detectors make:

- ``displace``: one keypoint moved by 15-50 % of the person's size in a random direction;
- ``swap``: left and right exchanged for a lower leg (knee + ankle), a forearm (elbow + wrist)
  or a single joint, using :meth:`Layout.mirror`;
- ``snap``: a keypoint put onto another joint's position (a skeleton neighbour or its mirror
  counterpart when one is far enough, else any joint).

Only annotated keypoints are corrupted (both sides annotated for a swap), and an error must move
a keypoint by at least ``min_effect`` (10 % of size) in every frame it is applied to (a
secondary frame where it would not is left clean), so that every recorded corruption is a
visible one. The person's size is max(w, h) of the annotation box where the
document has one, else :meth:`Track.person_size`.
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass

import numpy as np

from jarfix.tracks import Layout, Track

KINDS = ("displace", "swap", "snap")
PROTOCOLS = ("labelled", "old")
DEFAULT_PROTOCOL = "labelled"
MAX_RUN = 8  # labelled protocol: rows of one error at most (the erroneous one and its secondaries)
DRIFT = 0.02  # labelled protocol: random-walk step of a displacement per row, fraction of size
END_ROWS = 2  # a track's first and last rows count as its ends in the breakdown by position
LIMBS = (("knee", "ankle"), ("elbow", "wrist"))


@dataclass
class Corruption:
    """What was done to one track: ``corrupted`` (T, K) marks the keypoints changed, ``kind``
    (T,) the kind of error of each row ('' for clean rows), ``event`` (T,) which error a row
    belongs to (1, 2, ... in the order drawn; 0 for clean rows)."""

    corrupted: np.ndarray
    kind: np.ndarray
    event: np.ndarray

    @property
    def frames(self) -> np.ndarray:
        """(T,) bool: rows holding a corruption."""
        return self.kind != ""

    @property
    def run_length(self) -> np.ndarray:
        """(T,) for each corrupted row, how many rows (labelled frames) its error spans; 0 elsewhere."""
        counts = np.bincount(self.event, minlength=1)
        counts[0] = 0
        return counts[self.event]

    @property
    def at_track_end(self) -> np.ndarray:
        """(T,) bool: the track's first and last :data:`END_ROWS` rows."""
        rows = np.arange(len(self.kind))
        return (rows < END_ROWS) | (rows >= len(rows) - END_ROWS)


def read_tracks(files, adapter) -> tuple[list[Track], list[np.ndarray]]:
    """The tracks of ``files`` read by ``adapter`` (jarfix.adapters.coco or posetrack), and each one's
    :func:`box_sizes`."""
    tracks, sizes = [], []
    for f in files:
        s = adapter.read(f)
        tracks += s.tracks
        sizes += [box_sizes(t, s.document["annotations"]) for t in s.tracks]
    return tracks, sizes


def box_sizes(track: Track, annotations: list | None = None) -> np.ndarray:
    """(T,) person size per row: max(w, h) of the annotation's ``bbox`` where ``annotations``
    (the document's list, indexed by ``track.annotations``) has a positive one, else the extent
    of the annotated keypoints; rows with neither get the track's median."""
    size = track.person_size()
    if annotations is not None:
        for r, a in enumerate(track.annotations):
            box = annotations[int(a)].get("bbox") if 0 <= int(a) < len(annotations) else None
            if box is not None and len(box) == 4 and max(box[2], box[3]) > 0:
                size[r] = max(box[2], box[3])
    if np.isnan(size).all():
        return np.ones_like(size)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.where(np.isfinite(size) & (size > 0), size, np.nanmedian(size))


def limb_pairs(layout: Layout) -> list[list[tuple[int, int]]]:
    """The swappable groups of (left, right) index pairs: lower legs, forearms, single joints."""
    mirror = layout.mirror()
    singles = [
        [(i, int(mirror[i]))]
        for i in range(layout.num_keypoints)
        if mirror[i] != i and layout.names[i].startswith("left")
    ]
    groups = []
    for limb in LIMBS:
        pairs = [(layout.index(f"left_{j}"), layout.index(f"right_{j}")) for j in limb]
        if all(a is not None and b is not None for a, b in pairs):
            groups.append(pairs)
    return groups + singles


def _neighbours(layout: Layout, k: int) -> list[int]:
    near = {b for a, b in layout.skeleton if a == k} | {a for a, b in layout.skeleton if b == k}
    near.add(int(layout.mirror()[k]))
    near.discard(k)
    return sorted(near)


def _draw_error(kind, rng, xy, mask, layout, size, min_effect):
    """An error for one frame (xy (K, 2), mask (K,)), as a function of a row's (xy, mask, drift)
    that returns the new xy and the keypoints changed (``drift`` (2,) px is added to a
    displacement's offset); None when this frame cannot have it."""
    annotated = np.flatnonzero(mask)
    if kind == "displace":
        if len(annotated) == 0:
            return None
        k = int(rng.choice(annotated))
        angle = rng.uniform(0, 2 * np.pi)
        offset = rng.uniform(0.15, 0.5) * size * np.array([np.cos(angle), np.sin(angle)])

        def displace(xy, mask, drift=0.0):
            xy = xy.copy()
            changed = np.zeros(len(mask), bool)
            changed[k] = mask[k]
            xy[changed] += offset + drift
            return xy, changed

        return displace

    if kind == "swap":

        def far(pairs):
            return (
                all(mask[a] and mask[b] for a, b in pairs)
                and max(np.linalg.norm(xy[a] - xy[b]) for a, b in pairs) >= min_effect * size
            )

        groups = limb_pairs(layout)
        limbs = [g for g in groups if len(g) > 1 and far(g)]
        singles = [g for g in groups if len(g) == 1 and far(g)]
        options = limbs + ([None] if singles else [])  # lower leg, forearm, single joint
        if not options:
            return None
        pairs = options[int(rng.integers(len(options)))]
        if pairs is None:
            pairs = singles[int(rng.integers(len(singles)))]

        def swap(xy, mask, drift=0.0):
            xy = xy.copy()
            changed = np.zeros(len(mask), bool)
            for a, b in pairs:
                if mask[a] and mask[b] and (xy[a] != xy[b]).any():
                    xy[[a, b]] = xy[[b, a]]
                    changed[[a, b]] = True
            return xy, changed

        return swap

    if kind == "snap":
        source = target = None
        for k in rng.permutation(annotated):
            reachable = [j for j in annotated if j != k and np.linalg.norm(xy[j] - xy[k]) >= min_effect * size]
            near = [j for j in _neighbours(layout, int(k)) if j in reachable]
            pool = near or reachable
            if pool:
                source, target = int(k), int(rng.choice(pool))
                break
        if source is None:
            return None

        def snap(xy, mask, drift=0.0):
            xy = xy.copy()
            changed = np.zeros(len(mask), bool)
            if mask[source] and mask[target]:
                xy[source] = xy[target]
                changed[source] = True
            return xy, changed

        return snap
    raise ValueError(f"unknown corruption kind {kind!r}")


def corrupt_track(
    track: Track,
    rng: np.random.Generator,
    sizes: np.ndarray | None = None,
    rate: float = 0.05,
    max_neighbours: int = 5,
    kinds=KINDS,
    min_effect: float = 0.1,
    protocol: str = DEFAULT_PROTOCOL,
    max_run: int = MAX_RUN,
    drift: float = DRIFT,
) -> tuple[Track, Corruption]:
    """A corrupted copy of one track and what was done to it (see the module docstring;
    ``max_neighbours`` applies to the old protocol, ``max_run`` and ``drift`` to the labelled one)."""
    if protocol not in PROTOCOLS:
        raise ValueError(f"unknown corruption protocol {protocol!r}; choose from {', '.join(PROTOCOLS)}")
    labelled = protocol == "labelled"
    T, K = track.keypoints.shape[:2]
    keypoints = track.keypoints.copy()
    xy = keypoints[..., :2]
    mask = track.mask
    sizes = box_sizes(track) if sizes is None else np.asarray(sizes, float)
    corrupted = np.zeros((T, K), bool)
    kind = np.full(T, "", dtype=object)
    event = np.zeros(T, int)
    # rows an error may spread over: the whole track (labelled), or a contiguous run of frames (old)
    run = np.zeros(T, int) if labelled else np.cumsum(np.r_[True, np.diff(track.frames) != 1])

    n_errors = int(rate * T + rng.random())  # stochastic rounding: 5 % on average, short tracks too
    done = 0
    for row in rng.permutation(T):
        if done >= n_errors:
            break
        if kind[row] or not mask[row].any():
            continue
        if labelled:
            n_extra = min(max_run - 1, int(round(abs(rng.normal(0.0, max_run / 3)))))
        else:
            n_extra = min(max_neighbours, int(round(abs(rng.normal(0.0, 2.0)))))
        before = int(rng.integers(n_extra + 1))
        rows = [row]
        for step, count in ((-1, before), (1, n_extra - before)):
            r = row
            for _ in range(count):
                r += step
                if r < 0 or r >= T or run[r] != run[row] or kind[r]:
                    break
                rows.append(r)
        for name in rng.permutation(list(kinds)):
            error = _draw_error(str(name), rng, xy[row], mask[row], track.layout, sizes[row], min_effect)
            if error is not None:
                break
        else:
            continue
        walk = _drift(rng, np.array(rows) - row, sizes[rows] * drift) if labelled else np.zeros((len(rows), 2))
        for r, shift in zip(rows, walk):
            new, changed = error(xy[r], mask[r], shift)
            moved = np.linalg.norm(new - xy[r], axis=-1).max() if changed.any() else 0.0
            if moved >= min_effect * sizes[r]:  # secondary frames too: only visible errors
                xy[r] = new
                corrupted[r] |= changed
                kind[r] = str(name)
                event[r] = done + 1
        done += 1
    out = dataclasses.replace(
        track, keypoints=keypoints, frames=track.frames.copy(), annotations=track.annotations.copy()
    )
    return out, Corruption(corrupted, kind, event)


def _drift(rng: np.random.Generator, steps: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """(n, 2) random walk away from the erroneous row (step 0, no drift) to rows ``steps`` away
    (negative: before it), one N(0, scale) step per row and coordinate."""
    walk = np.zeros((len(steps), 2))
    for side in (steps > 0, steps < 0):
        order = np.argsort(np.abs(steps[side]))
        idx = np.flatnonzero(side)[order]
        walk[idx] = np.cumsum(rng.normal(0.0, 1.0, (len(idx), 2)) * scale[idx, None], axis=0)
    return walk


def corrupt_tracks(
    tracks: list[Track],
    seed: int = 0,
    sizes: list[np.ndarray] | None = None,
    rate: float = 0.05,
    max_neighbours: int = 5,
    kinds=KINDS,
    min_effect: float = 0.1,
    protocol: str = DEFAULT_PROTOCOL,
) -> tuple[list[Track], list[Corruption]]:
    """Corrupted copies of ``tracks`` (the inputs are not modified) and, per track, what was
    done. Track i draws from ``default_rng([seed, i])``: the same seed gives the same corruption,
    and a track's corruption does not depend on the other tracks."""
    out, records = [], []
    for i, track in enumerate(tracks):
        rng = np.random.default_rng([seed, i])
        t, rec = corrupt_track(
            track, rng, None if sizes is None else sizes[i], rate, max_neighbours, kinds, min_effect, protocol
        )
        out.append(t)
        records.append(rec)
    return out, records
