"""Fix mode's corrections at every confidence threshold from one run: the existing protocol's restored
and damage, the share of moves that are drawn errors, and the corrections on the clean sets.

Fix mode runs once per set and seed with every correction applied (``apply_threshold`` 0), keeping
each correction's confidence (``Track.trust``); a threshold then keeps the corrections at or above it
(the others stay as labelled: what fix mode does at that threshold, but for the light smoothing
beside them, at most 3 % of size). Restored: a drawn-error keypoint back within 10 % of size of its
clean label; damage: a good keypoint moved more than 5 % (as scripts/bench.py); moves: keypoints
moved more than 10 % (all per keypoint; scripts/bench.py's restored counts rows). A last row per set runs fix
mode with its default threshold, as a user does. The videos are the fixed split's (jarfix.research.benchmark.split).

    nice python scripts/bench_threshold.py --data ../shared/data --part validation --seeds 5,6,7 [--rate 0.05]
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
from pathlib import Path

import numpy as np

from jarfix import pipeline
from jarfix.adapters import coco, posetrack
from jarfix.numerics.trajectory import vector_length
from jarfix.research.benchmark import corruption, split
from jarfix.settings import Settings
from jarfix.tracks import OUTLIER, SWAP

ROOT = Path(__file__).resolve().parents[1]
THRESHOLDS = (0.0, 0.1, 0.3, 0.45, 0.5, 0.7)


def load(data: Path, name: str, part: str):
    files, adapter = (
        (split.penn_action(data, part), coco)
        if name == "penn"
        else (split.bonn(data, name.split("-")[1], part), posetrack)
    )
    return corruption.read_tracks(files, adapter)


def keypoints(clean, given, sizes, records, settings: Settings | None = None) -> dict:
    """Per keypoint of every track, after fix mode with ``settings`` (default: every correction applied):
    totals, and for the corrected ones their confidence and what they would count."""
    settings = settings or dataclasses.replace(Settings(), apply_threshold=0.0)
    work = []
    for t in given:
        w = copy.copy(t)
        w.keypoints, w.original, w.reason = t.keypoints.copy(), t.keypoints.copy(), None
        work.append(w)
    pipeline.refine_tracks(work, settings)
    out = {"keypoints": 0, "drawn": 0, "good": 0, "restored_uncorrected": 0, "damaged_uncorrected": 0, "rows": []}
    for i, (c, w, size) in enumerate(zip(clean, work, sizes)):
        bad = records[i].corrupted if records is not None else np.zeros(c.mask.shape, bool)
        mask = c.mask
        off = vector_length(w.xy - c.xy) / size[:, None]
        moved = vector_length(w.xy - given[i].xy) / size[:, None] > 0.10
        corrected = mask & ((w.reason == OUTLIER) | (w.reason == SWAP))
        out["keypoints"] += int(mask.sum())
        out["drawn"] += int((mask & bad).sum())
        out["good"] += int((mask & ~bad).sum())
        out["restored_uncorrected"] += int((mask & bad & ~corrected & (off < 0.10)).sum())
        out["damaged_uncorrected"] += int((mask & ~bad & ~corrected & (off > 0.05)).sum())
        trust = w.trust if w.trust is not None else np.full(mask.shape, np.nan)  # None: a track left unchanged
        out["rows"].append(
            np.c_[trust[corrected], bad[corrected], off[corrected] < 0.10, off[corrected] > 0.05, moved[corrected]]
        )
    out["rows"] = np.concatenate(out["rows"]) if out["rows"] else np.zeros((0, 5))
    return out


def at_threshold(runs: list[dict], threshold: float) -> dict:
    tot = {
        k: sum(r[k] for r in runs)
        for k in ("keypoints", "drawn", "good", "restored_uncorrected", "damaged_uncorrected")
    }
    rows = np.concatenate([r["rows"] for r in runs])
    on = rows[:, 0] >= threshold
    bad, ok, hurt, moved = (rows[:, j] > 0 for j in range(1, 5))
    big = on & moved
    return {
        "threshold": threshold,
        "corrected_per_1000": 1000 * on.sum() / max(tot["keypoints"], 1),
        "restored_%": 100 * (tot["restored_uncorrected"] + (on & bad & ok).sum()) / max(tot["drawn"], 1),
        "damage_%": 100 * (tot["damaged_uncorrected"] + (on & ~bad & hurt).sum()) / max(tot["good"], 1),
        "moves_drawn_%": 100 * (big & bad).sum() / max(big.sum(), 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data")
    parser.add_argument("--part", choices=("tune", "validation"), default="validation")
    parser.add_argument("--seeds", default="5,6,7")
    parser.add_argument("--rate", type=float, default=0.05, help="drawn errors per pose (0.05: the existing protocol)")
    parser.add_argument("--sets", default="penn,bonn-dense,bonn-sparse")
    args = parser.parse_args()
    if not (args.data / "penn_action").is_dir():
        parser.error(f"{args.data}: no benchmark data there (give --data)")
    print(f"part {args.part}, seeds {args.seeds}, {args.rate:g} drawn errors per pose; clean: as published\n")
    print("| set | errors | threshold | corrections per 1,000 | restored_% | damage_% | moves > 10 % drawn_% |")
    print("|---|---|---|---|---|---|---|")
    for name in args.sets.split(","):
        clean, sizes = load(args.data, name, args.part)
        drawn, default = [], []
        for seed in map(int, args.seeds.split(",")):
            bad, records = corruption.corrupt_tracks(clean, seed=seed, sizes=sizes, rate=args.rate)
            drawn.append(keypoints(clean, bad, sizes, records))
            default.append(keypoints(clean, bad, sizes, records, Settings()))
        published = [keypoints(clean, clean, sizes, None)]
        for label, runs in ((f"{args.rate:g}", drawn), ("none", published)):
            for t in THRESHOLDS + (("default",) if label != "none" else ()):
                # "default": fix mode run with its own threshold (it applies only what it keeps)
                r = at_threshold(default, 0.0) if t == "default" else at_threshold(runs, t)
                cells = (f"{r['corrected_per_1000']:.2f}",) + (
                    (f"{r['restored_%']:.2f}", f"{r['damage_%']:.2f}", f"{r['moves_drawn_%']:.1f}")
                    if label != "none"
                    else ("", "", "")
                )
                shown = f"{t:g}" if t != "default" else f"{Settings().apply_threshold:g}, as run"
                print(f"| {name} | {label} | {shown} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
