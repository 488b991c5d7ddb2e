"""Why corrupted frames at a track's ends are missed, and how other replacements would do there.

    python scripts/analyse_track_ends.py [--set bonn-sparse] [--seeds 1,2,5,6] [--data ../shared/data]

The default pipeline runs on each track of the set, corrupted as in scripts/bench.py (the labelled
protocol), with ``jarfix.decide.fix.candidates`` and ``jarfix.decide.fix.replace`` wrapped to see
their inputs and outputs. Two tables come out:

1. every missed corrupted frame in a track's first or last 2 labelled frames, by kind of error and
   by why it was missed: replaced but still more than 10 % of the size off, never a candidate, or
   a candidate that was not replaced;
2. for the corrupted keypoints that JAR replaced beyond their keypoint's first or last good sample,
   the share restored (within 10 % of the size) by JAR's replacement and by other rules.
"""

from __future__ import annotations

import argparse
import collections
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import NamedTuple

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench  # noqa: E402  (scripts/bench.py: the sets and the corruption)

from jarfix import pipeline  # noqa: E402
from jarfix.decide import fix  # noqa: E402
from jarfix.decide.persistent import beyond_good_samples  # noqa: E402
from jarfix.numerics.trajectory import filled_grid, interpolate_columns  # noqa: E402
from jarfix.research.benchmark import corruption, metrics  # noqa: E402

TOL = 0.10  # restored: within this fraction of the person's size (jarfix.research.benchmark.metrics.restored_frames)
KINDS = ("displace", "swap", "snap")


class Wrapped:
    """fix.candidates and fix.replace wrapped: the last call's candidates, and replace's inputs and result."""

    def __init__(self):
        self.calls: dict = {}
        self._candidates, self._replace = fix.candidates, fix.replace

        def candidates(*args, **kwargs):
            out = self._candidates(*args, **kwargs)
            self.calls["candidates"] = out[0].copy()
            return out

        def replace(fixed, mask, outliers, pred, size, settings, persistent, base=None, tree=None, typical=None):
            out, kept = self._replace(fixed, mask, outliers, pred, size, settings, persistent, base, tree, typical)
            self.calls["replace"] = (
                fixed.copy(),
                mask.copy(),
                kept.copy(),
                pred.copy(),
                size,
                None if base is None else base.copy(),
                tree,
                out.copy(),
            )
            return out, kept

        fix.candidates, fix.replace = candidates, replace

    def restore(self):
        fix.candidates, fix.replace = self._candidates, self._replace


def miss_reason(reason: np.ndarray, flagged: np.ndarray, wrong: np.ndarray) -> str:
    """Why a missed frame's still-wrong keypoints (``wrong``) are wrong: their reason codes and candidacy."""
    if (reason[wrong] >= 2).all():
        return "replaced, but more than 10 % off"
    if (flagged[wrong] & (reason[wrong] < 2)).any():
        return "a candidate, not replaced"
    return "never a candidate"


def other_replacements(fixed, mask, kept, pred, base, tree, out) -> dict[str, np.ndarray]:
    """(G, K, 2) replacements of the kept outliers by JAR's rule and by the other rules compared."""
    good = mask & ~kept
    rules = {
        "JAR's": out,
        "the position held": filled_grid(fixed, good),
        "the refiner's prediction (annotated parent)": pred,
    }
    if base is not None:
        rules["the offset from the base point held, every keypoint"] = base[:, None] + filled_grid(
            np.nan_to_num(fixed - base[:, None]), good
        )
    hung, hung_held = out.copy(), out.copy()
    frames = np.arange(len(fixed), dtype=float)
    k = mask.shape[1]
    for p, c in tree.limbs:
        if c >= k or p >= k:
            continue
        limb = pred[:, c] - np.where(mask[:, p, None], fixed[:, p], np.nan)  # refined angle x estimated length
        hung[:, c] = out[:, p] + limb
        samples = good[:, c] & good[:, p]
        if samples.any():
            held = interpolate_columns(
                frames,
                np.where(samples[:, None], fixed[:, c] - fixed[:, p], 0.0),
                np.repeat(samples[:, None], 2, axis=1),
            )
            direction = limb / np.maximum(np.linalg.norm(limb, axis=-1, keepdims=True), 1e-9)
            hung_held[:, c] = out[:, p] + direction * np.linalg.norm(held, axis=-1, keepdims=True)
    rules["the replaced parent + refined angle x estimated length"] = hung
    rules["the replaced parent + refined angle x held limb length"] = hung_held
    rules["the mean of JAR's and the previous"] = 0.5 * (out + hung_held)
    return rules


class RefinedTrack(NamedTuple):
    truth: object  # the track as annotated
    track: object  # corrupted, as the pipeline got it
    record: corruption.Corruption
    size: np.ndarray  # (T,) person sizes
    work: object  # the pipeline's output
    restored: np.ndarray  # (T,) corrupted frames restored within TOL
    rows: np.ndarray  # (T,) grid row of each labelled frame
    candidates: np.ndarray | None  # (G, K) the last call's outlier candidates


def arguments(doc: str, seeds: str) -> argparse.Namespace:
    """--set, --seeds (default ``seeds``) and --data, for a script whose docstring is ``doc``."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--set", default="bonn-sparse", choices=sorted(bench.SETS))
    parser.add_argument("--seeds", default=seeds)
    parser.add_argument("--data", type=Path, default=bench.DEFAULT_DATA)
    return parser.parse_args()


def refined_tracks(loaded, seeds: str, wrapped: Wrapped, wanted) -> Iterator[RefinedTrack]:
    """Each track of ``loaded`` corrupted at each of the ``seeds`` (as scripts/bench.py does) whose
    ``wanted(record)`` (T,) frames are not all False, through the default pipeline with
    ``wrapped``'s calls recorded."""
    for seed in (int(s) for s in seeds.split(",")):
        bad, records = corruption.corrupt_tracks(loaded.tracks, seed=seed, sizes=loaded.sizes)
        for truth, track, record, size in zip(loaded.tracks, bad, records, loaded.sizes):
            if not wanted(record).any():
                continue
            work = bench.copies([track])[0]
            wrapped.calls.clear()
            pipeline.refine_tracks([work], pipeline.Settings())
            rows = np.searchsorted(np.arange(truth.frames[0], truth.frames[-1] + 1), truth.frames)
            restored = metrics.restored_frames(truth.xy, work.xy, record.corrupted, size, TOL)
            yield RefinedTrack(truth, track, record, size, work, restored, rows, wrapped.calls.get("candidates"))


def still_wrong(t: RefinedTrack, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frame ``i``'s corrupted keypoints, which of them are still more than TOL off, and which were
    outlier candidates."""
    ks = np.flatnonzero(t.record.corrupted[i])
    wrong = np.linalg.norm(t.work.xy[i, ks] - t.truth.xy[i, ks], axis=-1) / t.size[i] > TOL
    flagged = t.candidates[t.rows[i], ks] if t.candidates is not None else np.zeros(len(ks), bool)
    return ks, wrong, flagged


def main() -> None:
    args = arguments(__doc__, "1,2,5,6")
    loaded = bench.load_set(args.data, args.set, None)
    wrapped = Wrapped()
    misses, corrupted_end_frames = collections.Counter(), 0
    errors, kinds = collections.defaultdict(list), []
    try:
        for t in refined_tracks(loaded, args.seeds, wrapped, lambda r: (r.kind != "") & r.at_track_end):
            truth, record, work, rows = t.truth, t.record, t.work, t.rows
            at_end = (record.kind != "") & record.at_track_end
            corrupted_end_frames += int(at_end.sum())
            for i in np.flatnonzero(at_end & ~t.restored):
                ks, wrong, flagged = still_wrong(t, i)
                misses[(record.kind[i], miss_reason(work.reason[i, ks], flagged, wrong))] += 1
            if "replace" not in wrapped.calls:
                continue
            fixed, mask, kept, pred, psize, base, tree, out = wrapped.calls["replace"]
            on_grid = np.full(fixed.shape, np.nan)
            on_grid[rows] = truth.xy
            corrupted = np.zeros(mask.shape, bool)
            corrupted[rows] = record.corrupted
            kind = np.full(len(mask), "", object)
            kind[rows] = record.kind
            beyond = beyond_good_samples(kept & corrupted, mask & ~kept)
            if not beyond.any():
                continue
            rules = other_replacements(fixed, mask, kept, pred, base, tree, out)
            for g, k in zip(*np.nonzero(beyond)):
                kinds.append(kind[g])
                for name, placed in rules.items():
                    err = np.linalg.norm(placed[g, k] - on_grid[g, k]) / psize
                    errors[name].append(err if np.isfinite(err) else np.inf)
    finally:
        wrapped.restore()
    missed = sum(misses.values())
    print(
        f"{args.set}, seeds {args.seeds}: {corrupted_end_frames} corrupted frames at track ends, {missed} missed "
        f"({100 * (1 - missed / max(corrupted_end_frames, 1)):.1f} % restored)\n"
    )
    reasons = sorted({r for _, r in misses})
    print("| why missed | " + " | ".join(KINDS) + " | all |\n|---|" + "---|" * (len(KINDS) + 1))
    for r in reasons:
        counts = [misses[(kd, r)] for kd in KINDS]
        print(f"| {r} | " + " | ".join(map(str, counts)) + f" | {sum(counts)} |")
    kinds = np.array(kinds)
    print(f"\n{len(kinds)} corrupted keypoint-frames replaced beyond their keypoint's first/last good sample\n")
    print(
        "| replacement | restored % | "
        + " | ".join(KINDS)
        + " | median error / size |\n|---|---|"
        + "---|" * len(KINDS)
        + "---|"
    )
    for name, err in errors.items():
        err = np.array(err)
        per_kind = [f"{100 * np.mean(err[kinds == kd] <= TOL):.1f}" if (kinds == kd).any() else "-" for kd in KINDS]
        print(f"| {name} | {100 * np.mean(err <= TOL):.1f} | " + " | ".join(per_kind) + f" | {np.median(err):.3f} |")
    if len(kinds):
        jar = np.array(errors["JAR's"]) <= TOL
        best_other = np.array(errors["the replaced parent + refined angle x held limb length"]) <= TOL
        print(
            f"\nJAR's against the refined angle with the held length: both right {int((jar & best_other).sum())}, "
            f"JAR's only {int((jar & ~best_other).sum())}, the other only {int((~jar & best_other).sum())}, "
            f"neither {int((~jar & ~best_other).sum())}"
        )


if __name__ == "__main__":
    main()
