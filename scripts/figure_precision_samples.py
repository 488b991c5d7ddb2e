"""A sample of fix mode's proposals on clean published annotations, drawn as trajectories.

    python scripts/figure_precision_samples.py [--data ../shared/data] [--part validation] [--method jar]
                                               [--sets bonn-dense,bonn-sparse,penn] [--per-set 4] [--seed 0]
                                               [--out docs/figures/precision_samples.png]
    python scripts/figure_precision_samples.py --applied --out docs/figures/precision_applied.png

The sets of the split's part as published (scripts/bench_precision.py's clean section) are refined;
``--per-set`` proposals of each set are drawn at random (``--seed``), or with ``--applied`` every
proposal fix mode applies (its confidence at or above the threshold). One panel per proposal: the x
and y of the keypoint it moves farthest, in % of the person's size from its value on the proposal's
first frame, over the proposal's frames and 20 frames either side, as read (grey, labelled frames
dotted) and after fix mode (blue); the proposal's frames are shaded.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench  # noqa: E402
import bench_precision as bp  # noqa: E402

from jarfix import pipeline  # noqa: E402
from jarfix.review import proposals  # noqa: E402

CONTEXT = 20  # frames either side of a proposal


def samples(
    data: Path, part: str, method: str, sets: list[str], per_set: int, seed: int, applied: bool = False
) -> list[dict]:
    rng = np.random.default_rng(seed)
    out = []
    for name in sets:
        loaded = bench.load_set(data, name, None, bp.REAL_SETS[name](data, part))
        work, _ = bp.refine(loaded.tracks, pipeline.Settings(), method)
        found = proposals.find_proposals([work])
        if applied:
            chosen = [i for i, p in enumerate(found) if p.applied]
        else:
            chosen = sorted(rng.choice(len(found), min(per_set, len(found)), replace=False)) if found else []
        for i in chosen:
            p = found[i]
            t, size = work[p.track], loaded.sizes[p.track]
            r, k = np.nonzero(p.changed)
            moved = np.linalg.norm(t.keypoints[p.rows[r], k, :2] - t.original[p.rows[r], k, :2], axis=-1)
            kp = int(k[np.argmax(moved)])
            first, last = t.frames[p.rows[0]], t.frames[p.rows[-1]]
            near = np.flatnonzero((t.frames >= first - CONTEXT) & (t.frames <= last + CONTEXT) & t.mask[:, kp])
            origin = t.original[p.rows[0], kp, :2]
            scale = 100 / size[near][:, None]
            out.append(
                {
                    "set": name,
                    "video": t.video,
                    "track": t.track_id,
                    "keypoint": t.layout.names[kp],
                    "kind": p.kind,
                    "confidence": p.confidence,
                    "frames": t.frames[near],
                    "span": (first, last),
                    "read": (t.original[near, kp, :2] - origin) * scale,
                    "fixed": (t.keypoints[near, kp, :2] - origin) * scale,
                }
            )
    return out


def draw(entries: list[dict], path: Path, columns: int = 4) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = max(1, -(-len(entries) // columns))
    fig, axes = plt.subplots(rows, columns, figsize=(3.8 * columns, 2.9 * rows), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for ax, e in zip(axes.ravel(), entries):
        ax.axis("on")
        ax.axvspan(e["span"][0] - 0.5, e["span"][1] + 0.5, color="0.92")
        for c, (label, style) in enumerate((("x", "-"), ("y", "--"))):
            ax.plot(e["frames"], e["read"][:, c], style, color="0.5", marker=".", ms=4, lw=1, label=f"{label} as read")
            ax.plot(e["frames"], e["fixed"][:, c], style, color="tab:blue", lw=1.2, label=f"{label} fix mode")
        ax.set_title(
            f"{e['set']} {e['video']} track {e['track']}\n{e['keypoint']} {e['kind']}, conf {e['confidence']:.2f}",
            fontsize=8,
        )
        ax.tick_params(labelsize=7)
        ax.set_xlabel("frame", fontsize=7)
        ax.set_ylabel("% of size", fontsize=7)
    handles, labels = axes.ravel()[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=8)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=bench.DEFAULT_DATA)
    parser.add_argument("--part", choices=("tune", "validation"), default="validation")
    parser.add_argument("--method", default="jar")
    parser.add_argument("--sets", default="bonn-dense,bonn-sparse,penn")
    parser.add_argument("--per-set", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--applied", action="store_true", help="every proposal fix mode applies, not a sample")
    parser.add_argument("--out", type=Path, default=bench.ROOT / "docs" / "figures" / "precision_samples.png")
    args = parser.parse_args()
    entries = samples(args.data, args.part, args.method, args.sets.split(","), args.per_set, args.seed, args.applied)
    for e in entries:
        print(
            f"{e['set']} {e['video']} track {e['track']} frames {e['span'][0]}-{e['span'][1]} {e['keypoint']} "
            f"{e['kind']} conf {e['confidence']:.3f}"
        )
    if entries:
        draw(entries, args.out)
        print(f"{len(entries)} proposals drawn into {args.out}")
    else:
        print("no proposals")


if __name__ == "__main__":
    main()
