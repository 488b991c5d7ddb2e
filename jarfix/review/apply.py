"""`jarfix apply`: write the input (a file or a folder) with exactly the accepted corrections (and the
smoothing if chosen).

The fix is run again with the settings recorded in the decisions file (nothing in it is random) and
its proposals must equal the recorded ones; each keypoint then takes its corrected coordinates if it
belongs to an accepted proposal (or is smoothing, with smoothing applied) and keeps the input's
otherwise. The write-back is the fix commands' own: only changed coordinates are written, every
other byte stays. So accepting everything with the smoothing gives `jarfix posetrack|coco IN OUT`'s
output, and rejecting everything without it gives the input.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from jarfix.errors import InputError
from jarfix.review import decisions
from jarfix.review import proposals as props


@dataclass(frozen=True)
class Choice:
    """How to decide the proposals; by default the decisions file's own (undecided: not applied)."""

    accept_all: bool = False
    reject_all: bool = False
    accept_kinds: tuple[str, ...] | None = None  # accept these kinds (with min_confidence), reject the rest
    min_confidence: float | None = None  # accept those at least this confident (with accept_kinds), reject the rest
    smoothing: str | None = None  # "apply"/"skip"; None: apply with accept_all, skip with reject_all, else the file's

    def __post_init__(self):
        floor = self.min_confidence
        if floor is not None and (
            isinstance(floor, bool)
            or not isinstance(floor, (int, float))
            or not (math.isfinite(floor) and 0 <= floor <= 1)
        ):
            raise InputError(
                f"--min-confidence {_option_value(floor)}: give a number from 0 to 1 (a proposal's confidence)"
            )


def _option_value(value) -> str:
    """``value`` as it was most likely typed: 7, 1.5, nan, inf."""
    if isinstance(value, float) and value.is_integer():
        return str(int(value))
    return str(value)


def accepted(doc: dict, choice: Choice) -> list[bool]:
    """For each proposal of ``doc``: is it applied."""
    recs = doc["proposals"]
    if choice.reject_all:
        return [False] * len(recs)
    if choice.accept_all:  # what fix mode applies: its suggestions stay for a person or --min-confidence
        return [p.get("applied", True) for p in recs]
    if choice.accept_kinds is not None or choice.min_confidence is not None:
        kinds = set(choice.accept_kinds or props.KINDS)
        floor = choice.min_confidence if choice.min_confidence is not None else -np.inf
        return [p["kind"] in kinds and p["confidence"] >= floor for p in recs]
    return [p.get("decision") == "accept" for p in recs]


def smoothing_applied(doc: dict, choice: Choice) -> bool:
    if choice.smoothing is not None:
        return choice.smoothing == "apply"
    if choice.accept_all or choice.reject_all:
        return choice.accept_all
    return doc["smoothing"] == "apply"


def _without_decisions(recs: list[dict]) -> list[dict]:
    return [{k: v for k, v in p.items() if k != "decision"} for p in recs]


def check_same_proposals(recorded: list[dict], derived: list[dict], source: str) -> None:
    recorded, derived = _without_decisions(recorded), _without_decisions(json.loads(json.dumps(derived)))
    if recorded == derived:
        return
    first = next((i for i, (a, b) in enumerate(zip(recorded, derived)) if a != b), min(len(recorded), len(derived)))
    raise InputError(
        f"the input now gives other proposals ({len(derived)}, recorded {len(recorded)}; first "
        "difference at this one): made with another jarfix version?",
        source,
        f"proposals[{first}]",
    )


def apply_decisions(
    input_path: str | os.PathLike,
    decisions_path: str | os.PathLike,
    output_path: str | os.PathLike,
    choice: Choice = Choice(),
    recompute_bbox: bool = False,
    progress: bool = False,
    images: str | os.PathLike | None = None,
) -> dict:
    """Write ``output_path`` (a file, or a folder mirroring an input folder); returns counts of what was
    applied. Nothing is written unless the decisions are for this input and its proposals are theirs.
    ``images``: the ground truth of results lists (default: the one the decisions record)."""
    from jarfix.adapters.writeback import write_set
    from jarfix.batch import files, outputs

    source = str(decisions_path)
    doc = decisions.read(decisions_path)
    src, dst = Path(input_path), Path(output_path)
    jobs = decisions.input_files(src)
    names = decisions.check_input(doc, jobs, decisions_path, folder=src.is_dir())
    planned = files.plan_jobs(src, dst)
    outputs.check_not_overwritten([j.target for j in planned], [decisions_path, *(j.source for j in planned)])
    targets = [j.target for j in planned]
    settings = decisions.settings_from_record(doc["settings"], source)
    fmt = doc["input"]["format"]
    gt = decisions.images_file(doc, images, decisions_path)
    annsets, _ = props.run_fix(
        [j.source for j in jobs],
        fmt,
        settings,
        doc["profile"],
        doc["explicit"],
        progress,
        check=lambda read: decisions.check_root(doc, read, source),
        images=gt,
    )
    found = props.find_proposals([a.tracks for a in annsets])
    check_same_proposals(doc["proposals"], props.records(found, annsets, names), source)
    take = accepted(doc, choice)
    smoothing = smoothing_applied(doc, choice)
    keep = [
        [props.smoothing_mask(t) if smoothing else np.zeros(t.reason.shape, bool) for t in a.tracks] for a in annsets
    ]
    for p, yes in zip(found, take):
        if yes:
            keep[p.file][p.track][p.rows] |= p.changed
            if not p.applied:  # a suggestion: its corrected coordinates, which fix mode left out
                track = annsets[p.file].tracks[p.track]
                rows = track.keypoints[p.rows]
                rows[..., :2] = np.where(p.changed[..., None], track.suggested[p.rows], rows[..., :2])
                track.keypoints[p.rows] = rows
    changed = 0
    for annset, masks, target in zip(annsets, keep, targets):
        for track, k in zip(annset.tracks, masks):
            track.keypoints[..., :2] = np.where(k[..., None], track.keypoints[..., :2], track.original[..., :2])
        changed += write_set(annset, target, recompute_bbox=recompute_bbox)
    decided = [p.get("decision") for p in doc["proposals"]]
    return {
        "files": len(jobs),
        "proposals": len(found),
        "accepted": int(sum(take)),
        "undecided": decided.count(None),
        "smoothing": smoothing,
        "keypoints_changed": changed,
    }
