"""Fit the confidence model of fix mode's corrections (jarfix.decide.confidence) on the tuning part.

Fix mode runs with every correction applied (``apply_threshold`` 0) on the tuning part of the
benchmark data (jarfix.research.benchmark.split; seeds 0-2 only): clean motion capture labelled as the
precision benchmark does (jarfix.research.benchmark.precision.labelled_mocap: 30 fps, click noise of 1.5 and
2.5 % of the person's size per coordinate, every frame and every 4th frame labelled, 2 cameras),
with no errors and with 1 error per 100 poses drawn by the benchmark's corruption; Penn Action's and Bonn
PoseTrack's (dense and sparse) tuning videos with 1 error per 100 poses. Each run of corrections of a
keypoint is labelled a real error where most of its samples were corrupted; one logistic model per
kind (outlier, swap) is fitted on the runs' features, weighted by their samples, and printed as the
``WEIGHTS`` and ``SCALE`` of jarfix/decide/confidence.py.

    nice .venv/bin/python scripts/fit_confidence.py [--data ../shared/data] [--seeds 0,1,2]
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
from pathlib import Path

import numpy as np

from jarfix import pipeline
from jarfix.adapters import coco, posetrack
from jarfix.decide import confidence
from jarfix.numerics.trajectory import frame_grid
from jarfix.research.benchmark import corruption, mocap, precision, split
from jarfix.settings import Settings

ROOT = Path(__file__).resolve().parents[1]
RATE = 0.01  # drawn errors per pose: a realistic rate (a dataset has well under 1 wrong keypoint in 100)
MOCAP_FRAMES = 1200  # of the 60 fps trials: 600 frames at the benchmark's 30 fps
MOCAP_CAMERAS = 2
PENN_VIDEOS = 100


def runs_of(tracks, records, settings) -> list[tuple[str, np.ndarray, float, int]]:
    """(kind, features, real-error share, samples) of every run of corrections fix mode makes."""
    work = []
    for t in tracks:
        w = copy.copy(t)
        w.keypoints, w.original, w.reason = t.keypoints.copy(), t.keypoints.copy(), None
        work.append(w)
    confidence.RECORD = []
    pipeline.refine_tracks(work, settings)
    made, confidence.RECORD = confidence.RECORD, None
    index = {id(w): i for i, w in enumerate(work)}
    out = []
    for key, kind, runs, features in made:
        i = index[key]
        t = tracks[i]
        _, gmask, rows = frame_grid(t.xy, t.mask, t.frames)
        bad = np.zeros(gmask.shape, bool)
        if records is not None:
            bad[rows] = records[i].corrupted
        for (k, run), f in zip(runs, features):
            out.append((kind, f, float(bad[run, k].mean()), len(run)))
    return out


def logistic(x: np.ndarray, y: np.ndarray, weight: np.ndarray, ridge: float = 1.0) -> np.ndarray:
    """Weighted logistic regression by Newton's method, an L2 ``ridge`` on the weights (not the intercept)."""
    x1 = np.c_[np.ones(len(x)), x]
    w = np.zeros(x1.shape[1])
    penalty = ridge * np.eye(len(w))
    penalty[0, 0] = 0
    for _ in range(50):
        p = 1 / (1 + np.exp(-x1 @ w))
        w -= np.linalg.solve(
            (x1 * (weight * p * (1 - p))[:, None]).T @ x1 + penalty, x1.T @ (weight * (p - y)) + penalty @ w
        )
    return w


def collect(data: Path, seeds) -> list:
    settings = dataclasses.replace(Settings(), apply_threshold=0.0)
    at30 = dataclasses.replace(settings, fps=mocap.FPS / precision.FRAME_STEP)
    found = []
    for seed in seeds:
        truth = mocap.mocap_tracks(split.mocap(data, "tune"), seed=seed, cameras=MOCAP_CAMERAS, max_frames=MOCAP_FRAMES)
        for noise in precision.CLICK_NOISE:
            for step in (1, precision.SPARSE_STEP):
                lab = precision.labelled_mocap(truth, noise, seed, step)
                found += runs_of(lab.labels, None, at30)
                bad, records = corruption.corrupt_tracks(lab.labels, seed=seed, sizes=lab.size, rate=RATE)
                found += runs_of(bad, records, at30)
        sets = [(split.penn_action(data, "tune")[:PENN_VIDEOS], coco)]
        sets += [(split.bonn(data, d, "tune"), posetrack) for d in ("dense", "sparse")]
        for files, adapter in sets:
            tracks, sizes = [], []
            for f in files:
                s = adapter.read(f)
                tracks += s.tracks
                sizes += [corruption.box_sizes(t, s.document["annotations"]) for t in s.tracks]
            bad, records = corruption.corrupt_tracks(tracks, seed=seed, sizes=sizes, rate=RATE)
            found += runs_of(bad, records, settings)
    return found


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data")
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--save", type=Path, help="also keep the runs (kind, features, label, samples) in this .npy")
    args = parser.parse_args()
    if not (args.data / "mocap_cmu_bvh").is_dir():
        parser.error(f"{args.data}: no benchmark data there (give --data)")
    found = collect(args.data, [int(s) for s in args.seeds.split(",")])
    if args.save:
        np.save(args.save, np.array(found, dtype=object), allow_pickle=True)
    weights, scale = {}, {}
    for kind in ("outlier", "swap"):
        mine = [r for r in found if r[0] == kind]
        x = np.array([r[1] for r in mine])
        y = np.array([r[2] >= 0.5 for r in mine], float)
        n = np.array([r[3] for r in mine], float)
        mean, spread = x.mean(axis=0), x.std(axis=0) + 1e-9
        weights[kind], scale[kind] = logistic((x - mean) / spread, y, n), (mean, spread)
        print(f"# {kind}: {len(mine)} runs, {int(y.sum())} real errors")
    print("WEIGHTS = {")
    for kind, w in weights.items():
        print(f'    "{kind}": {_literal(w, 8)},')
    print("}\nSCALE = {")
    for kind, (m, s) in scale.items():
        print(f'    "{kind}": ({_literal(m, 9)},\n{" " * 9}{_literal(s, 9)}),')
    print("}")


def _literal(values: np.ndarray, indent: int) -> str:
    """``values`` as an np.array literal of 4 significant digits, 7 numbers a line."""
    text = [f"{v:.4g}" for v in values]
    lines = [", ".join(text[i : i + 7]) for i in range(0, len(text), 7)]
    return "np.array([" + (",\n" + " " * (indent + 10)).join(lines) + "])"


if __name__ == "__main__":
    main()
