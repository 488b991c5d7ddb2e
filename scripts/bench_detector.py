"""Real detector output as a benchmark: the pose2sim_multi results lists, every camera, every detection.

    nice python scripts/bench_detector.py [--data ../shared/data] [--methods jar,savgol,...] [--markdown out.md]
                                          [--mocap-seeds 3,21]

Each camera's untracked results list (``detections/camNN.json``: OpenPose output, spurious people
included) is read with its ``camNN_images.json`` and linked into tracks as the command does, then
refined by each method under the detector profile (the profile ``auto`` picks for a results list),
fix mode. Scored:
- MPJPE and acceleration error (px, px/frame^2) of participant 2's detections (real OpenPose output)
  against the 4-view triangulated reference (gt/), as in scripts/bench.py's pose2sim rows;
- over every keypoint of every track: the keypoints changed, the largest move (in the person's
  size, the track's median box), the keypoints moved beyond their pose's extent or out of the image
  (jarfix.decide.bounds' definitions: further out than they were), and the share of confident
  keypoints (score > 0.3) moved by more than 10 % of the person's size; of those, the share that the
  move brings closer to the reference (participant 2's detections only, where it has one).

With ``--mocap-seeds``: the same methods on the validation trials of the motion capture
(jarfix.research.benchmark.split) with detector-like noise, per seed: MPJPE and acceleration error in px and
in % of the person's size (the median box of the true keypoints).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench  # noqa: E402  (scripts/bench.py: the pose2sim loading and the method runner)

from jarfix import pipeline, profiles  # noqa: E402
from jarfix.decide import bounds  # noqa: E402
from jarfix.research.benchmark import metrics, mocap, split  # noqa: E402
from jarfix.tracks import track_size  # noqa: E402

CONFIDENT = 0.3  # detector score of a confident keypoint
BIG_MOVE = 0.10  # fraction of the person's size
PARTICIPANT = 2  # the real OpenPose participant (1 is synthetic: pose2sim_multi/README.md)
METHODS = ("jar",) + bench.PEERS[1:]


def method_rows(p2s, method: str, settings) -> dict:
    linked = [(c, t) for c in p2s.cams for t in p2s.detections[c].tracks]
    t0 = time.perf_counter()
    outs = bench.run_method(method, [t for _, t in linked], settings)[0]
    seconds = time.perf_counter() - t0
    row = {
        "method": method,
        "tracks": len(linked),
        "keypoints": 0,
        "changed": 0,
        "largest_move_sizes": 0.0,
        "beyond_pose": 0,
        "out_of_image": 0,
        "confident": 0,
        "confident_moved": 0,
    }
    by_annotation = {}
    for (c, t), new in zip(linked, outs):
        start, mask, size = t.xy, t.mask, track_size(t)
        good = bounds.trusted(mask, t.confidence, settings.confidence_floor)
        lo, hi = bounds.pose_boxes(start, mask, good, bounds.POSE_MARGIN * size)
        dist = np.linalg.norm(new - start, axis=-1)
        moved = mask & (dist > 1e-3)
        row["keypoints"] += int(mask.sum())
        row["changed"] += int(moved.sum())
        if moved.any():
            row["largest_move_sizes"] = max(row["largest_move_sizes"], float(dist[moved].max() / size))
        out = ((new < lo[:, None]) & (new < start)) | ((new > hi[:, None]) & (new > start))
        row["beyond_pose"] += int((moved & out.any(-1)).sum())
        w = t.image_size[:, None]
        off = (start >= 0) & (start <= w) & ((new < 0) | (new > w))
        row["out_of_image"] += int((moved & off.any(-1)).sum())
        confident = mask & (np.nan_to_num(t.confidence) > CONFIDENT)
        row["confident"] += int(confident.sum())
        row["confident_moved"] += int((confident & (dist > BIG_MOVE * size)).sum())
        for r, a in enumerate(t.annotations):
            by_annotation[c, a] = (new[r], start[r], confident[r] & (dist[r] > BIG_MOVE * size))
    preds, gts, masks, frames, big, closer = [], [], [], [], 0, 0
    for c in p2s.cams:
        track = next(t for t in p2s.tracked[c].tracks if t.track_id == PARTICIPANT)
        ref = next(t for t in p2s.gt[c].tracks if t.track_id == PARTICIPANT)
        at = np.searchsorted(ref.frames, track.frames)
        got = [by_annotation[c, a] for a in bench._same_detections(p2s, c, track)]
        pred, start, moved = (np.stack(x) for x in zip(*got))
        ok = track.mask & ref.mask[at]
        preds.append(pred)
        gts.append(ref.xy[at])
        masks.append(ok)
        frames.append(track.frames)
        judged = moved & ref.mask[at]
        big += int(judged.sum())
        closer += int(
            (judged & (np.linalg.norm(pred - ref.xy[at], axis=-1) < np.linalg.norm(start - ref.xy[at], axis=-1))).sum()
        )
    row["MPJPE_px"] = metrics.mpjpe(bench._cat(preds), bench._cat(gts), bench._cat(masks))
    row["accel_err_px"] = float(
        np.mean([metrics.acceleration_error(p, g, f, k) for p, g, f, k in zip(preds, gts, frames, masks)])
    )
    row["confident_moved_pct"] = 100.0 * row["confident_moved"] / max(row["confident"], 1)
    row["big_moves_closer"] = f"{closer}/{big}"
    row["seconds"] = seconds
    return row


def mocap_rows(data: Path, methods, settings, seed: int) -> list[dict]:
    """MPJPE and acceleration error of each method on the validation trials with detector-like noise."""
    truth = mocap.mocap_tracks(split.mocap(data, "validation"), seed=seed, max_frames=1200)
    noisy, _ = mocap.detector_noise(truth, seed=seed)
    size = float(np.mean([track_size(t) for t in truth]))
    rows = []
    for m in methods:
        outs = bench.run_method(m, noisy, settings)[0]
        mp = metrics.mpjpe(bench._cat(outs), bench._cat([t.xy for t in truth]), bench._cat([t.mask for t in truth]))
        acc = float(np.mean([metrics.acceleration_error(o, t.xy, t.frames, t.mask) for o, t in zip(outs, truth)]))
        rows.append(
            {
                "seed": seed,
                "method": m,
                "MPJPE_px": mp,
                "MPJPE_pct": 100 * mp / size,
                "accel_err_px": acc,
                "accel_err_pct": 100 * acc / size,
            }
        )
        print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in rows[-1].items()), flush=True)
    return rows


MOCAP_COLUMNS = (
    ("seed", "seed", "{}"),
    ("method", "method", "{}"),
    ("MPJPE_px", "MPJPE px", "{:.2f}"),
    ("MPJPE_pct", "MPJPE % size", "{:.2f}"),
    ("accel_err_px", "accel. err. px", "{:.3f}"),
    ("accel_err_pct", "accel. err. % size", "{:.3f}"),
)


COLUMNS = (
    ("method", "method", "{}"),
    ("MPJPE_px", "MPJPE px", "{:.2f}"),
    ("accel_err_px", "accel. err. px", "{:.2f}"),
    ("changed", "changed", "{}"),
    ("largest_move_sizes", "largest move (sizes)", "{:.2f}"),
    ("beyond_pose", "beyond pose", "{}"),
    ("out_of_image", "out of image", "{}"),
    ("confident_moved_pct", "confident moved > 10 %", "{:.2f} %"),
    ("big_moves_closer", "of those, closer to ref. (p. 2)", "{}"),
)


def markdown(rows: list[dict], columns=COLUMNS) -> str:
    lines = ["| " + " | ".join(c[1] for c in columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(fmt.format(r[k]) for k, _, fmt in columns) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=bench.DEFAULT_DATA)
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--markdown", type=Path)
    parser.add_argument("--mocap-seeds", default="", help="comma-separated seeds of the motion-capture rows")
    args = parser.parse_args(argv)
    if not (args.data / bench.POSE2SIM).is_dir():
        parser.error(f"no {bench.POSE2SIM} below {args.data} (--data)")
    p2s = bench.load_pose2sim(args.data)
    settings = profiles.settings_for(pipeline.Settings(fps=60.0), "detector")
    rows = []
    for m in args.methods.split(","):
        rows.append(method_rows(p2s, m, settings))
        print(" ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in rows[-1].items()), flush=True)
    keypoints = rows[0]["keypoints"]
    text = (
        f"{len(p2s.cams)} cameras, {rows[0]['tracks']} linked tracks, {keypoints} annotated keypoints, "
        f"{rows[0]['confident']} of them confident (score > {CONFIDENT})\n\n" + markdown(rows)
    )
    seeds = [int(x) for x in args.mocap_seeds.split(",") if x]
    if seeds:
        mocap_settings = profiles.settings_for(pipeline.Settings(fps=60.0), "detector")
        found = [r for seed in seeds for r in mocap_rows(args.data, args.methods.split(","), mocap_settings, seed)]
        text += "\nMotion capture, validation trials, detector-like noise\n\n" + markdown(found, MOCAP_COLUMNS)
    print(text)
    if args.markdown:
        args.markdown.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
