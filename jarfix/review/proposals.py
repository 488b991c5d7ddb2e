"""What fix mode proposes, as a person reviews it: the corrections that are not mere smoothing.

A run of fix mode (jarfix.pipeline with method jar, mode fix: jarfix.decide.fix) leaves every track with ``original``
(as read), ``keypoints`` (corrected) and ``reason`` (why each keypoint moved; a keypoint that did not
move has reason ``unchanged``). A **proposal** is one track's run of consecutive annotated poses in
which keypoints were changed for one reason, ``outlier`` or ``swap``, with every keypoint changed
for that reason in those poses: a swap's two sides are accepted or rejected together. The other
changed keypoints (reason ``smoothed``) are the **smoothing**, taken or left as a whole.

Fix mode applies a correction only where its confidence (its probability of repairing a real
error, jarfix.decide.confidence) is at least ``Settings.apply_threshold``; the others are left as
labelled and kept as **suggestions** (``Track.suggested``). Both are proposals here (``applied``
says which), the most likely first: a person sees the likely errors before the doubtful ones.

A proposal's **confidence** is its corrections' mean confidence from fix mode. Where fix mode gave
none (a run without the confidence model), it is how much it smooths the trajectories it changes:
1 - (roughness after / roughness before), the roughness being the summed |second difference| of the changed
keypoints' trajectories on the frame grid (gaps filled linearly) over the run widened by
``CONTEXT_FRAMES`` frames (jarfix.numerics.trajectory.roughness and run_totals). It is the measure fix mode's
acceptance test thresholds (accept_ratio, swap_accept_ratio; jarfix.decide), taken here for the
proposal alone: 1 for a jump removed entirely, near 0 for a change that hardly helps. It is 0 where the
trajectory cannot tell: at a track's first or last annotated pose after a gap (sparse labelling), where
fix mode judged the keypoint by the joint-angle model alone; and where the proposal alone, against the
trajectory as read, does not make it smoother (clipped at 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jarfix.errors import InputError, ResultsNeedImages
from jarfix.numerics.trajectory import frame_grid, numbered_runs, roughness, run_totals
from jarfix.tracks import COORD_DECIMALS, MOVE_TOLERANCE, OUTLIER, SMOOTHED, SWAP, Track

KINDS = {"outlier": OUTLIER, "swap": SWAP}  # what a person reviews, by the reason codes of jarfix.tracks
CONTEXT_FRAMES = 2  # frames either side of a run over which its roughness is measured (as fix mode's acceptance test)


@dataclass
class Proposal:
    kind: str  # a key of KINDS
    file: int  # index of the file in the run
    track: int  # index of the track in its file's track list
    rows: np.ndarray  # the track's rows (poses) of the run, consecutive
    changed: np.ndarray  # (len(rows), K) keypoints this proposal changes
    confidence: float
    applied: bool = True  # fix mode applies it (False: a suggestion, below the confidence threshold)

    @property
    def keypoints(self) -> np.ndarray:
        return np.flatnonzero(self.changed.any(axis=0))


def confidence(track: Track, rows: np.ndarray, changed: np.ndarray, corrected: np.ndarray | None = None) -> float:
    """See the module docstring: 1 - roughness with the change / without, for the changed keypoints
    (``corrected``: the track's coordinates with the change, by default its ``keypoints``)."""
    corrected = track.keypoints[..., :2] if corrected is None else corrected
    ks = np.flatnonzero(changed.any(axis=0))
    mask = track.original[:, ks, 2] > 0
    before = track.original[:, ks, :2]
    after = before.copy()
    after[rows] = np.where(changed[:, ks, None], corrected[rows][:, ks, :2], before[rows])
    grid_before, grid_mask, grid_rows = frame_grid(before, mask, track.frames)
    grid_after, _, _ = frame_grid(after, mask, track.frames)
    run = np.zeros(len(grid_mask), bool)
    run[grid_rows[rows[0]] : grid_rows[rows[-1]] + 1] = True
    first = grid_rows[rows[0]]
    rough = run_totals(roughness(grid_before, grid_mask).sum(axis=1), run, CONTEXT_FRAMES)[first]
    if rough < MOVE_TOLERANCE:  # no roughness to remove (a track's first or last pose after a gap): cannot tell
        return 0.0
    rough_after = run_totals(roughness(grid_after, grid_mask).sum(axis=1), run, CONTEXT_FRAMES)[first]
    return float(np.clip(1.0 - rough_after / rough, 0.0, 1.0))


def _confidence(track: Track, rows: np.ndarray, changed: np.ndarray, after: np.ndarray) -> float:
    """fix mode's confidence of the run's corrections (their mean), else :func:`confidence`."""
    if track.trust is not None:
        trust = track.trust[rows][changed]
        if np.isfinite(trust).all():
            return float(trust.mean())
    return confidence(track, rows, changed, after)


def find_proposals(files: list[list[Track]]) -> list[Proposal]:
    """The proposals of the refined tracks of each file, applied and suggested (see the module
    docstring), most confident first."""
    out = []
    for fi, tracks in enumerate(files):
        for ti, track in enumerate(tracks):
            sources = [(True, track.reason, track.keypoints[..., :2])]
            if track.suggested is not None:
                sources.append((False, track.suggested_reason, track.suggested))
            for applied, reason, after in sources:
                for kind, code in KINDS.items():
                    selected = reason == code
                    numbered, n = numbered_runs(selected.any(axis=1))
                    for run in range(1, n + 1):
                        rows = np.flatnonzero(numbered == run)
                        out.append(
                            Proposal(
                                kind,
                                fi,
                                ti,
                                rows,
                                selected[rows],
                                _confidence(track, rows, selected[rows], after),
                                applied,
                            )
                        )
    out.sort(key=lambda p: (-round(p.confidence, 3), p.file, p.track, int(p.rows[0]), p.kind, not p.applied))
    return out


def smoothing_mask(track: Track) -> np.ndarray:
    """(T, K) the keypoints fix mode only smoothed."""
    return track.reason == SMOOTHED


def _plain(v):
    return v.item() if isinstance(v, np.generic) else v


def as_record(p: Proposal, track: Track, index: int, file_name: str) -> dict:
    """A proposal as decisions.json holds it: where it is, what it changes (each keypoint's coordinates
    before as read and after as the writer would write them) and its decision (None: undecided)."""
    names = track.layout.names
    r, k = np.nonzero(p.changed)
    rows = p.rows[r]
    before = track.original[rows, k, :2]
    after = np.round((track.keypoints[..., :2] if p.applied else track.suggested)[rows, k], COORD_DECIMALS)
    changes = [
        [int(track.frames[row]), names[kk], float(bx), float(by), float(ax), float(ay)]
        for row, kk, (bx, by), (ax, ay) in zip(rows, k, before, after)
    ]
    return {
        "id": index,
        "kind": p.kind,
        "file": file_name,
        "video": _plain(track.video),
        "track": _plain(track.track_id),
        "frames": [int(f) for f in track.frames[p.rows]],
        "keypoints": [names[kk] for kk in p.keypoints],
        "confidence": round(p.confidence, 3),
        "applied": p.applied,
        "changes": changes,
        "decision": None,
    }


def records(proposals: list[Proposal], annsets: list, names: list[str]) -> list[dict]:
    return [as_record(p, annsets[p.file].tracks[p.track], i, names[p.file]) for i, p in enumerate(proposals)]


def _read_for_review(path, fmt: str, images=None):
    """The annotation file at ``path`` (a results list with ``images``, its ground truth)."""
    from jarfix.adapters.formats import read

    try:
        return read(path, fmt, images=images)
    except ResultsNeedImages:
        raise InputError("a results list needs --images GT.json (its ground truth) to be reviewed", str(path)) from None


def run_fix(
    paths: list, fmt: str, settings, profile: str, explicit: dict, progress: bool = False, check=None, images=None
) -> list:
    """Read the files and refine their tracks as `jarfix posetrack|coco` does (nothing written): each
    file with its profile (jarfix.profiles: ``profile``, or chosen per file for "auto"), ``explicit``
    settings on top; ``check(annsets)``, if given, runs between the reading and the refining; ``images``:
    the ground truth of results lists. The AnnotationSets, their tracks holding ``original``,
    ``keypoints`` and ``reason``, and the profile of each file."""
    from jarfix.batch import runner

    annsets = [_read_for_review(path, fmt, images) for path in paths]
    if check is not None:
        check(annsets)
    refined = runner.refine_files(annsets, settings, profile, tuple(explicit.items()), progress=progress)
    return annsets, [name for name, _, _ in refined]
