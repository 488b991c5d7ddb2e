"""Every corrupted frame the default pipeline misses, anywhere in a track: by kind, position and why.

    python scripts/analyse_misses.py [--set bonn-sparse] [--seeds 10,11,12] [--data ../shared/data]

scripts/analyse_track_ends.py looks at a track's ends; this looks at all of a set's corrupted frames
(the labelled protocol of scripts/bench.py), with the same reasons: replaced but still more than 10 %
of the size off, never a candidate, a candidate not replaced, and one more: the track is too short
for the pipeline to judge (fewer annotated poses than ``min_poses``: left unchanged by design). For
missed swaps it also says which parts of the swapped limb are still wrong and which were swapped
back.
"""

from __future__ import annotations

import collections
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import analyse_track_ends as ends  # noqa: E402  (the refined tracks and the miss reasons)
import bench  # noqa: E402  (the sets)

from jarfix import pipeline  # noqa: E402
from jarfix.tracks import SWAP  # noqa: E402

TOO_SHORT = "track too short to judge"
REASONS = ("replaced, but more than 10 % off", "never a candidate", "a candidate, not replaced", TOO_SHORT)


def part(name: str) -> str:
    """``knee`` for ``left_knee``; other names as they are."""
    return name.split("_", 1)[1] if name.startswith(("left_", "right_")) else name


def main() -> None:
    args = ends.arguments(__doc__, "10,11,12")
    loaded = bench.load_set(args.data, args.set, None)
    min_poses = pipeline.Settings().min_poses
    wrapped = ends.Wrapped()
    corrupted, misses, swaps = collections.Counter(), collections.Counter(), collections.Counter()
    try:
        for t in ends.refined_tracks(loaded, args.seeds, wrapped, lambda r: r.kind != ""):
            record, work, names = t.record, t.work, t.truth.layout.names
            short = int(t.track.mask.any(axis=1).sum()) < min_poses
            for i in np.flatnonzero(record.kind != ""):
                where = "track end" if record.at_track_end[i] else "middle"
                corrupted[(record.kind[i], where)] += 1
                if t.restored[i]:
                    continue
                ks, wrong, flagged = ends.still_wrong(t, i)
                why = TOO_SHORT if short else ends.miss_reason(work.reason[i, ks], flagged, wrong)
                misses[(record.kind[i], where, why)] += 1
                if record.kind[i] == "swap" and not short:
                    limb = "+".join(sorted({part(names[k]) for k in ks}))
                    still = "+".join(sorted({part(names[k]) for k in ks[wrong]}))
                    back = "+".join(sorted({part(names[k]) for k in ks[work.reason[i, ks] == SWAP]})) or "-"
                    swaps[(limb, still, back)] += 1
    finally:
        wrapped.restore()
    total, missed = sum(corrupted.values()), sum(misses.values())
    print(
        f"{args.set}, seeds {args.seeds}: {total} corrupted frames, {missed} missed "
        f"({100 * (1 - missed / max(total, 1)):.1f} % restored)\n"
    )
    print("| kind | position | corrupted | missed | " + " | ".join(REASONS) + " |")
    print("|---|---|---|---|" + "---|" * len(REASONS))
    for kind in ends.KINDS:
        for where in ("middle", "track end"):
            counts = [misses[(kind, where, r)] for r in REASONS]
            print(
                f"| {kind} | {where} | {corrupted[(kind, where)]} | {sum(counts)} | "
                + " | ".join(map(str, counts))
                + " |"
            )
    print(f"\nmissed swaps in tracks long enough to judge, {sum(swaps.values())} frames\n")
    print("| swapped | still wrong | swapped back | frames |\n|---|---|---|---|")
    for (limb, still, back), n in swaps.most_common():
        print(f"| {limb} | {still} | {back} | {n} |")


if __name__ == "__main__":
    main()
