"""The outlier and swap proposals of fix mode on video 000001's frames, the worst first.

    python scripts/figure_precision_000001.py [--data ../shared/data] [--method jar] [--count 8]
                                              [--out docs/figures/precision_000001.png]

Each of the three labellings of 000001 (the published file, Bonn dense, Bonn sparse) is refined as
`jarfix posetrack` does (scripts/bench_precision.py's check). One panel per proposal, on the frame
where it moves a keypoint farthest: the pose as read (grey), the keypoint as read (red circle) and
as fix mode puts it (blue cross, arrow), and where the independent labelling puts it (green plus;
the published file against Bonn, Bonn against the published file, on the frames both label). The
proposals that move a keypoint away from the other labelling come first (by how much farther), then
the others by how far they move it.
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
from jarfix.adapters import posetrack  # noqa: E402
from jarfix.research.benchmark import precision  # noqa: E402
from jarfix.review import proposals  # noqa: E402

CROP = 130  # px either side of the keypoint
AGAINST = {mine: theirs for mine, theirs in bp.CHECK_PAIRS}


def panels(data: Path, method: str) -> list[dict]:
    """One entry per proposal of the three labellings: where to draw it and what to draw."""
    settings = bench._with(pipeline.Settings(), method)
    out = []
    for mine, path in bp.CHECK_FILES.items():
        annsets, _ = proposals.run_fix([data / path], "posetrack", settings, "auto", {})
        annset = annsets[0]
        image_of = {im["id"]: im["file_name"] for im in annset.document["images"]}
        other = posetrack.read(data / bp.CHECK_FILES[AGAINST[mine]]).tracks
        for p in proposals.find_proposals([annset.tracks]):
            t = annset.tracks[p.track]
            r, k = np.nonzero(p.changed)
            rows = p.rows[r]
            moved = np.linalg.norm(t.keypoints[rows, k, :2] - t.original[rows, k, :2], axis=-1)
            theirs = [_theirs(t, int(row), int(kp), other) for row, kp in zip(rows, k)]
            # the frame the other labelling judges worst where it labels one, else the longest move
            worse = [
                np.linalg.norm(t.keypoints[row, kp, :2] - o) - np.linalg.norm(t.original[row, kp, :2] - o)
                if o is not None
                else -np.inf
                for row, kp, o in zip(rows, k, theirs)
            ]
            i = int(np.argmax(worse)) if np.isfinite(max(worse)) else int(np.argmax(moved))
            row, kp, theirs = int(rows[i]), int(k[i]), theirs[i]
            before = None if theirs is None else float(np.linalg.norm(t.original[row, kp, :2] - theirs))
            after = None if theirs is None else float(np.linalg.norm(t.keypoints[row, kp, :2] - theirs))
            out.append(
                {
                    "labelling": mine,
                    "against": AGAINST[mine],
                    "kind": p.kind,
                    "track": p.track,
                    "frame": int(t.frames[row]),
                    "frames": [int(f) for f in t.frames[p.rows]],
                    "keypoint": t.layout.names[kp],
                    "confidence": p.confidence,
                    "moved": float(moved[i]),
                    "pose": t.original[row, :, :2],
                    "pose_mask": t.original[row, :, 2] > 0,
                    "skeleton": t.layout.skeleton,
                    "read": t.original[row, kp, :2],
                    "fixed": t.keypoints[row, kp, :2],
                    "theirs": theirs,
                    "before": before,
                    "after": after,
                    "image": data
                    / "posetrack18_samples"
                    / image_of[annset.document["annotations"][int(t.annotations[row])]["image_id"]],
                }
            )
    worse = [p for p in out if p["after"] is not None and p["after"] > p["before"]]
    rest = [p for p in out if p not in worse]
    return sorted(worse, key=lambda p: p["before"] - p["after"]) + sorted(rest, key=lambda p: -p["moved"])


def _theirs(t, row: int, kp: int, other) -> np.ndarray | None:
    """Where the other labelling's nearest person on the row's frame has keypoint ``kp`` (None: nowhere)."""
    poses = [
        (o.original[j, :, :2], o.original[j, :, 2] > 0)
        for o in other
        for j in np.flatnonzero(o.frames == t.frames[row])
    ]
    j = precision.nearest_pose(t.original[row, :, :2], t.original[row, :, 2] > 0, poses)
    return poses[j][0][kp] if j is not None and poses[j][1][kp] else None


def draw(entries: list[dict], path: Path, columns: int = 4) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    rows = max(1, -(-len(entries) // columns))
    fig, axes = plt.subplots(rows, columns, figsize=(3.6 * columns, 4.4 * rows), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for ax, e in zip(axes.ravel(), entries):
        image = plt.imread(e["image"])
        ax.imshow(image)
        for a, b in e["skeleton"]:
            if e["pose_mask"][a] and e["pose_mask"][b]:
                ax.plot(*e["pose"][[a, b]].T, color="0.85", lw=1)
        x, y = e["read"]
        ax.annotate("", e["fixed"], e["read"], arrowprops={"arrowstyle": "->", "color": "tab:blue", "lw": 1.5})
        ax.scatter([x], [y], s=60, facecolors="none", edgecolors="tab:red", lw=2)
        ax.scatter(*e["fixed"], s=60, marker="x", color="tab:blue", lw=2)
        if e["theirs"] is not None:
            ax.scatter(*e["theirs"], s=90, marker="+", color="tab:green", lw=2)
        cx, cy = (e["read"] + e["fixed"]) / 2
        h, w = image.shape[:2]
        ax.set_xlim(max(0, cx - CROP), min(w, cx + CROP))
        ax.set_ylim(min(h, cy + CROP), max(0, cy - CROP))
        judged = "" if e["theirs"] is None else f"\n{e['before']:.0f} -> {e['after']:.0f} px from {e['against']}"
        span = f"{e['frames'][0]}-{e['frames'][-1]}" if len(e["frames"]) > 1 else f"{e['frames'][0]}"
        ax.set_title(
            f"{e['labelling']}, track {e['track']}, frames {span}\n{e['keypoint']} {e['kind']} "
            f"(frame {e['frame']}), conf {e['confidence']:.2f}{judged}",
            fontsize=8,
        )
    handles = [
        Line2D([], [], ls="", marker="o", mfc="none", mec="tab:red", mew=2, label="as read"),
        Line2D([], [], ls="", marker="x", color="tab:blue", mew=2, label="fix mode"),
        Line2D([], [], ls="", marker="+", color="tab:green", mew=2, ms=9, label="the other labelling"),
    ]
    fig.legend(handles=handles, loc="lower center", ncol=3, fontsize=8)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=bench.DEFAULT_DATA)
    parser.add_argument("--method", default="jar")
    parser.add_argument("--count", type=int, default=8)
    parser.add_argument("--out", type=Path, default=bench.ROOT / "docs" / "figures" / "precision_000001.png")
    args = parser.parse_args()
    entries = panels(args.data, args.method)
    for e in entries:
        judged = "" if e["theirs"] is None else f"  {e['before']:.1f} -> {e['after']:.1f} px from {e['against']}"
        print(
            f"{e['labelling']} track {e['track']} frames {e['frames']} {e['keypoint']} {e['kind']} "
            f"conf {e['confidence']:.3f} moved {e['moved']:.1f} px{judged}"
        )
    if entries:
        draw(entries[: args.count], args.out)
        print(f"{min(len(entries), args.count)} of {len(entries)} proposals drawn into {args.out}")
    else:
        print("no proposals")


if __name__ == "__main__":
    main()
