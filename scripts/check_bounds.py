"""Check the bounds of every correction (jarfix.decide.bounds) on the outputs of the command itself.

    nice python scripts/check_bounds.py [--data ../shared/data] [--method jar] [--mode fix]

Runs ``jarfix posetrack`` / ``jarfix coco`` (profile auto) on every PoseTrack and COCO folder of the
data folder, and on each results list (``*/detections/camNN.json`` with its ``camNN_images.json``),
then reads each input and its output and counts, per file, the keypoints that end
- outside the image (where the file gives its size) where they were inside it (per coordinate);
- more than POSE_MARGIN person sizes outside the box of the trusted input keypoints of their pose
  and its NEIGHBOURS either side, and further out than they were;
- moved while weak (below the profile's confidence floor) before the first or after the last
  trusted sample of their keypoint in the track;
and the largest move in person sizes. Exit status 0 when all counts are 0, 1 otherwise.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from jarfix import profiles
from jarfix.adapters import coco, posetrack
from jarfix.decide import bounds
from jarfix.settings import Settings
from jarfix.tracks import track_size

REPO = Path(__file__).resolve().parents[1]
FOLDERS = {  # folder below the data: the command that reads it
    "penn_action": "coco",
    "pose2sim_multi/gt": "coco",
    "pose2sim_multi/tracked": "coco",
    "bonn_posetrack18": "posetrack",
    "posetrack18_samples": "posetrack",
}
ADAPTERS = {"coco": coco, "posetrack": posetrack}


def _further(new, start, mask, low, high):
    """Keypoints that end beyond ``low``/``high`` and farther out than they started."""
    return mask & (((new < low) & (new < start)) | ((new > high) & (new > start))).any(-1)


def jarfix(args: list[str]) -> None:
    p = subprocess.run([sys.executable, "-m", "jarfix.cli", *args, "--quiet"], capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"jarfix {' '.join(args)}: exit status {p.returncode}\n{p.stderr}")


def violations(before, after, method: str) -> dict:
    """The counts of the module docstring for one file read before and after (same annotations)."""
    profile, _ = profiles.choose(before)
    floor = profiles.settings_for(Settings(method=method), profile).confidence_floor
    out = {
        "file": before.source,
        "profile": profile,
        "keypoints": 0,
        "moved": 0,
        "out_of_image": 0,
        "beyond_pose": 0,
        "weak_extrapolated": 0,
        "largest_move_sizes": 0.0,
    }
    moved_to = {}
    for t in after.tracks:
        for r, a in enumerate(t.annotations):
            moved_to[a] = t.xy[r]
    for t in before.tracks:
        new = np.stack([moved_to[a] for a in t.annotations])
        start, mask, size = t.xy, t.mask, track_size(t)
        good = bounds.trusted(mask, t.confidence, floor)
        lo, hi = bounds.pose_boxes(start, mask, good, bounds.POSE_MARGIN * size)
        moved = mask & (np.abs(new - start) > 1e-3).any(axis=-1)
        out["keypoints"] += int(mask.sum())
        out["moved"] += int(moved.sum())
        out["beyond_pose"] += int((_further(new, start, mask, lo[:, None], hi[:, None]) & moved).sum())
        if t.image_size is not None:
            w = t.image_size[:, None]
            off = (start >= 0) & (start <= w) & ((new < 0) | (new > w))
            out["out_of_image"] += int((moved & off.any(-1)).sum())
        if t.confidence is not None and floor > 0:
            out["weak_extrapolated"] += int((moved & ~good & bounds.beyond_trusted(good)).sum())
        if moved.any():
            out["largest_move_sizes"] = max(
                out["largest_move_sizes"], float(np.linalg.norm(new - start, axis=-1)[moved].max() / size)
            )
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data")
    parser.add_argument("--method", default="jar")
    parser.add_argument("--mode", default="fix")
    args = parser.parse_args(argv)
    data = args.data.resolve()
    if not data.is_dir():
        parser.error(f"no data folder {data} (--data)")
    start = time.perf_counter()
    rows = []
    with tempfile.TemporaryDirectory(prefix="check_bounds_") as tmp:
        for folder, command in FOLDERS.items():
            if not (data / folder).is_dir():
                continue
            out = Path(tmp) / folder
            jarfix([command, str(data / folder), str(out), "--method", args.method, "--mode", args.mode])
            for f in sorted((data / folder).rglob("*.json")):
                before = ADAPTERS[command].read(f)
                if before.tracks:
                    rows.append(
                        violations(before, ADAPTERS[command].read(out / f.relative_to(data / folder)), args.method)
                    )
        for results in sorted(data.glob("*/detections/cam*.json")):
            if results.name.endswith("_images.json"):
                continue
            images = results.with_name(results.stem + "_images.json")
            out = Path(tmp) / f"{results.parent.parent.name}_{results.name}"
            jarfix(
                ["coco", str(results), str(out), "--images", str(images), "--method", args.method, "--mode", args.mode]
            )
            rows.append(violations(coco.read(results, images), coco.read(out, images), args.method))
    keys = ("keypoints", "moved", "out_of_image", "beyond_pose", "weak_extrapolated")
    for profile in sorted({r["profile"] for r in rows}):
        mine = [r for r in rows if r["profile"] == profile]
        print(
            f"{profile}: {len(mine)} files, "
            + ", ".join(f"{k} {sum(r[k] for r in mine)}" for k in keys)
            + f", largest move {max(r['largest_move_sizes'] for r in mine):.2f} person sizes"
        )
    bad = [r for r in rows if any(r[k] for k in keys[2:])]
    for r in bad:
        print("  " + r["file"] + ": " + ", ".join(f"{k} {r[k]}" for k in keys[2:] if r[k]))
    print(
        f"{len(rows)} files with tracks, method {args.method}, mode {args.mode}: "
        f"{'no keypoint beyond a bound' if not bad else f'{len(bad)} file(s) with keypoints beyond a bound'}; "
        f"{time.perf_counter() - start:.0f} s"
    )
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
