"""Fit the confidence model of fix mode's corrections (jarfix.decide.confidence) on the training videos.

Fix mode runs with every correction applied (``apply_threshold`` 0) on every video but the validation
part of the benchmark's split (jarfix.research.benchmark.split) and seeds other than 5-7: Penn Action's
``dev/`` and the 718 videos of ``more/`` outside the validation part, Bonn PoseTrack's tuning videos
(dense and sparse), each with 1 and with 5 errors per 100 poses drawn by the benchmark's corruption;
the tuning motion-capture trials labelled as the precision benchmark does
(jarfix.research.benchmark.precision.labelled_mocap: 30 fps, click noise of 1.5 and 2.5 % of the
person's size, every frame and every 4th frame labelled, 2 cameras) with none, 1 and 5 errors per
100 poses. Each run of corrections of a keypoint is a real error where most of its samples were
corrupted. Gradient-boosted trees per kind (outlier, swap; jarfix.research.training.forest:
scikit-learn, fitted on the runs of 4 videos in 5, weighted by their samples) are fitted on the runs'
features, then calibrated (Platt) on the other videos' runs at 1 error per 100 poses, the realistic
rate. A second stage per kind (a logistic regression on the first stage's logit and the other runs of
the same track: confidence.track_context) is fitted on the first stage's out-of-fold probabilities and
calibrated alike. The trees and coefficients are written to jarfix/weights/confidence.npz (numpy
inference at runtime: no scikit-learn), and the held-out videos' precision of moves and recall at each
threshold are printed.

    nice .venv/bin/python scripts/fit_confidence.py [--data ../shared/data] [--cache /tmp/runs.npz]

About 20 minutes of CPU to collect the runs (kept in ``--cache`` when given), a minute to fit.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import zlib
from pathlib import Path

import numpy as np

from jarfix import pipeline
from jarfix.adapters import coco, posetrack
from jarfix.decide import confidence
from jarfix.numerics.forest import forest_logit
from jarfix.numerics.trajectory import frame_grid
from jarfix.research.benchmark import corruption, mocap, precision, split
from jarfix.research.training import forest
from jarfix.settings import Settings

ROOT = Path(__file__).resolve().parents[1]
REAL_SEEDS = {"penn": (0, 1, 2, 3, 4, 10), "bonn-dense": (0, 1, 2, 3, 4, 10, 11, 12, 13, 14)}
REAL_SEEDS["bonn-sparse"] = REAL_SEEDS["bonn-dense"]
MOCAP_SEEDS = (0, 1, 2, 3)
RATES = (0.01, 0.05)  # drawn errors per pose: realistic, and the recall benchmark's protocol
CALIBRATION_RATE = 0.01
MOCAP_FRAMES = 1200  # of the 60 fps trials: 600 frames at the benchmark's 30 fps
MOCAP_CAMERAS = 2
BALANCE = True
FOLDS = 5  # videos (by a hash of the name): the model is fitted on 4 folds and calibrated on the 5th
THRESHOLDS = tuple(np.round(np.arange(0.05, 0.96, 0.05), 2))
GOAL = 0.90  # precision of moves at 1 error per 100 poses that the threshold rule asks of every set
MARGIN = 0.01  # ... with a point to spare: a set of 15 videos moves by more than that on unseen videos
FLOOR = 0.5  # ... and no lower: an applied correction is, by its probability, at least as likely real as not
SETS = ("penn", "bonn-dense", "bonn-sparse", "mocap1", "mocap4")  # mocap<step>: labelled every step-th frame


def runs_of(tracks, records, settings, tag: str) -> list[tuple]:
    """(kind, features, real-error share, samples, moved, moved real, real, tag, video, track) of every
    run of corrections fix mode makes (moved: samples it moves by more than 10 % of size; track: the
    track's index in ``tracks``)."""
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
    for key, kind, runs, features, moved in made:
        i = index[key]
        t = tracks[i]
        _, gmask, rows = frame_grid(t.xy, t.mask, t.frames)
        bad = np.zeros(gmask.shape, bool)
        if records is not None:
            bad[rows] = records[i].corrupted
        video = str(t.video).split("/")[0]  # a motion-capture trial's cameras are one video
        for (k, run), f in zip(runs, features):
            b, m = bad[run, k], moved[run, k]
            out.append((kind == "swap", f, b.mean(), len(run), m.sum(), (m & b).sum(), b.sum(), tag, video, i))
    return out


def penn_training(data: Path) -> list[Path]:
    """Penn Action's videos outside the validation part: ``dev/`` and the rest of ``more/``."""
    validation = set(split.penn_action(data, "validation"))
    more = sorted((data / "penn_action" / "more").glob("*.json"))
    return split.penn_action(data, "tune") + [f for f in more if f not in validation]


def collect(data: Path) -> dict[str, np.ndarray]:
    # every correction is applied (threshold 0), so the shipped model's confidence changes nothing here;
    # neither stage is evaluated, so that the runs can be collected for features it was not fitted on
    shipped = confidence.probability, confidence.in_track
    confidence.probability = lambda features, kind: np.ones(len(features))
    confidence.in_track = lambda prob, swap, group=None: np.asarray(prob, float)
    try:
        return _collect(data)
    finally:
        confidence.probability, confidence.in_track = shipped


def _collect(data: Path) -> dict[str, np.ndarray]:
    settings = dataclasses.replace(Settings(), apply_threshold=0.0)
    at30 = dataclasses.replace(settings, fps=mocap.FPS / precision.FRAME_STEP)
    found = []
    for seed in MOCAP_SEEDS:
        truth = mocap.mocap_tracks(split.mocap(data, "tune"), seed=seed, cameras=MOCAP_CAMERAS, max_frames=MOCAP_FRAMES)
        for noise in precision.CLICK_NOISE:
            for step in (1, precision.SPARSE_STEP):
                lab = precision.labelled_mocap(truth, noise, seed, step)
                found += runs_of(lab.labels, None, at30, f"mocap{step}/r0/s{seed}")
                for rate in RATES:
                    bad, records = corruption.corrupt_tracks(lab.labels, seed=seed, sizes=lab.size, rate=rate)
                    found += runs_of(bad, records, at30, f"mocap{step}/r{rate}/s{seed}")
    sets = {"penn": (penn_training(data), coco)}
    sets.update({f"bonn-{d}": (split.bonn(data, d, "tune"), posetrack) for d in ("dense", "sparse")})
    for name, (files, adapter) in sets.items():
        tracks, sizes = corruption.read_tracks(files, adapter)
        for seed in REAL_SEEDS[name]:
            for rate in RATES:
                bad, records = corruption.corrupt_tracks(tracks, seed=seed, sizes=sizes, rate=rate)
                found += runs_of(bad, records, settings, f"{name}/r{rate}/s{seed}")
    keys = ("swap", "x", "y", "n", "moved", "moved_bad", "nbad", "tag", "video", "track")
    return {k: np.array([r[i] for r in found]) for i, k in enumerate(keys)}


def folds(runs) -> np.ndarray:
    """Each run's fold (0 to FOLDS - 1): its video's, by a hash of the video's name."""
    return np.array([zlib.crc32(str(v).encode()) % FOLDS for v in runs["video"]])


def sigmoid(z: np.ndarray) -> np.ndarray:
    return 1 / (1 + np.exp(-np.clip(z, -50, 50)))


def platt(z: np.ndarray, y: np.ndarray, w: np.ndarray) -> tuple[float, float]:
    """a, b of p = 1 / (1 + exp(-(a z + b))): :func:`logistic` on Platt's smoothed targets, weighted."""
    pos, neg = w[y > 0.5].sum(), w[y <= 0.5].sum()
    t = np.where(y > 0.5, (pos + 1) / (pos + 2), 1 / (neg + 2))
    a, b = logistic(np.c_[z, np.ones(len(z))], t, w)
    return float(a), float(b)


def balance(runs, chosen) -> np.ndarray:
    """Per run, the weight that gives each set (Penn Action, Bonn dense, Bonn sparse, motion capture
    dense, every 4th frame) of the ``chosen`` runs the same total: Penn Action's many videos do not
    drown the sets labelled otherwise."""
    sets = np.array([str(t).split("/")[0] for t in runs["tag"]])
    out = np.ones(len(sets))
    for s in np.unique(sets[chosen]):
        mine = sets == s
        out[mine] = (
            chosen.sum()
            / len(np.unique(sets[chosen]))
            / max((runs["n"] * (mine & chosen)).sum(), 1)
            * runs["n"][chosen].mean()
        )
    return out


def fit(runs, columns=None, seed: int = 0, fold: int = 0) -> tuple[dict, np.ndarray]:
    """The model (confidence.model's arrays) fitted on the folds but ``fold``, calibrated on it, and
    every run's calibrated probability."""
    cols = np.arange(runs["x"].shape[1]) if columns is None else np.asarray(columns)
    out = {"features": np.array(confidence.FEATURES)[cols]}
    prob = np.zeros(len(runs["y"]))
    test = folds(runs) == fold
    at_rate = np.array([f"/r{CALIBRATION_RATE}/" in t for t in runs["tag"]])
    for kind, swap in (("outlier", False), ("swap", True)):
        mine = runs["swap"] == swap
        x, y, n = runs["x"][:, cols], (runs["y"] >= 0.5).astype(float), runs["n"].astype(float)
        fitted = mine & ~test
        n = n * balance(runs, fitted) if BALANCE else n
        trees = forest.export(forest.fit(x[fitted], y[fitted], n[fitted], seed))
        z = forest_logit(x[mine], trees)
        cal = (test & at_rate)[mine]
        a, b = platt(z[cal], y[mine][cal], n[mine][cal])
        prob[mine] = sigmoid(a * z + b)
        out.update({f"{kind}/trees/{k}": v for k, v in trees.items()})
        out[f"{kind}/platt"] = np.array([a, b])
    return out, prob


def tracks_of(runs) -> np.ndarray:
    """Each run's track (its set, rate and seed, video and index): the group of confidence.track_context."""
    return np.array([f"{t}|{v}|{i}" for t, v, i in zip(runs["tag"], runs["video"], runs["track"])])


def logistic(x: np.ndarray, y: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The coefficients of a weighted logistic regression of ``y`` on ``x`` (Newton's method, a small ridge)."""
    coef = np.zeros(x.shape[1])
    for _ in range(30):
        p = sigmoid(x @ coef)
        hess = x.T @ (x * (p * (1 - p) * w)[:, None]) + 1e-3 * w.sum() * np.eye(x.shape[1])
        coef -= np.linalg.solve(hess, x.T @ ((p - y) * w))
    return coef


def fit_context(runs, prob: np.ndarray, fold: int = 0) -> tuple[dict, np.ndarray]:
    """The second stage (confidence.in_track's coefficients per kind, the calibration folded in) fitted on
    the runs' out-of-fold first-stage probabilities ``prob`` of the folds but ``fold`` and calibrated
    (Platt) on it at 1 error per 100 poses, and every run's probability."""
    x = confidence.track_context(prob, tracks_of(runs))
    y = (runs["y"] >= 0.5).astype(float)
    test = folds(runs) == fold
    at_rate = np.array([f"/r{CALIBRATION_RATE}/" in t for t in runs["tag"]])
    out, second = {}, np.zeros(len(y))
    for kind, swap in (("outlier", False), ("swap", True)):
        mine = runs["swap"] == swap
        fitted = mine & ~test
        w = runs["n"] * balance(runs, fitted)
        coef = logistic(x[fitted], y[fitted], w[fitted])
        cal = mine & test & at_rate
        a, b = platt(x[cal] @ coef, y[cal], w[cal])
        coef = a * coef + b * (np.arange(len(coef)) == len(coef) - 1)
        out[f"{kind}/context"] = coef
        second[mine] = sigmoid(x[mine] @ coef)
    return out, second


def context_out_of_fold(runs, prob: np.ndarray) -> np.ndarray:
    """Every run's probability from the second stage of the folds without its video."""
    out, fold = np.zeros(len(prob)), folds(runs)
    for f in range(FOLDS):
        out[fold == f] = fit_context(runs, prob, fold=f)[1][fold == f]
    return out


def out_of_fold(runs) -> np.ndarray:
    """Every run's probability from the model of the folds without its video (calibrated on its fold)."""
    prob, fold = np.zeros(len(runs["y"])), folds(runs)
    for f in range(FOLDS):
        prob[fold == f] = fit(runs, fold=f)[1][fold == f]
    return prob


def curves(runs, prob) -> dict[str, np.ndarray]:
    """Per set, (len(THRESHOLDS), 3): at 1 error per 100 poses the share of moves (> 10 % of size) that
    are drawn errors and the share of the drawn-error samples in the corrections applied, and the
    latter at 5 errors per 100 poses."""
    out = {}
    for name in SETS:
        mine = {r: np.array([t.startswith(name + "/") and f"/r{r}/" in t for t in runs["tag"]]) for r in RATES}
        rows = []
        for t in THRESHOLDS:
            on = {r: m & (prob >= t) for r, m in mine.items()}
            moves = runs["moved_bad"][on[0.01]].sum() / max(runs["moved"][on[0.01]].sum(), 1)
            rows.append([moves] + [runs["nbad"][on[r]].sum() / max(runs["nbad"][mine[r]].sum(), 1) for r in RATES])
        out[name] = 100 * np.array(rows)
    return out


def chosen_threshold(curve: dict[str, np.ndarray]) -> float:
    """The lowest threshold of at least FLOOR at which every set's precision of moves is at least GOAL +
    MARGIN."""
    ok = np.all([c[:, 0] >= 100 * (GOAL + MARGIN) for c in curve.values()], axis=0) & (np.array(THRESHOLDS) >= FLOOR)
    return float(THRESHOLDS[int(np.argmax(ok))]) if ok.any() else float(THRESHOLDS[-1])


def table(curve) -> list[str]:
    lines = ["| threshold | " + " | ".join(curve) + " |", "|---" * (len(curve) + 1) + "|"]
    for i, t in enumerate(THRESHOLDS):
        lines.append(
            f"| {t:g} | " + " | ".join("{:.1f} / {:.1f} / {:.1f}".format(*c[i]) for c in curve.values()) + " |"
        )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data")
    parser.add_argument("--cache", type=Path, help="the collected runs (.npz): read if it exists, else written")
    parser.add_argument("--out", type=Path, default=ROOT / "jarfix" / "weights" / confidence.MODEL_FILE)
    args = parser.parse_args()
    if args.cache and args.cache.is_file():
        with np.load(args.cache) as z:
            runs = {k: z[k] for k in z.files}
    else:
        if not (args.data / "mocap_cmu_bvh").is_dir():
            parser.error(f"{args.data}: no benchmark data there (give --data)")
        runs = collect(args.data)
        if args.cache:
            np.savez(args.cache, **runs)
    for kind, swap in (("outlier", False), ("swap", True)):
        mine = runs["swap"] == swap
        print(f"# {kind}: {mine.sum()} runs, {int((runs['y'][mine] >= 0.5).sum())} real errors")
    first = out_of_fold(runs)
    np.savez(args.out, **fit(runs)[0], **fit_context(runs, first)[0])
    print("out of fold, per set: moves that are drawn errors at 1 error per 100 poses / drawn-error samples")
    print("in the corrections applied, at 1 and at 5 errors per 100 poses (%); the first stage alone:")
    print("\n".join(table(curves(runs, first))))
    curve = curves(runs, context_out_of_fold(runs, first))
    print("with the track's context (what fix mode uses):")
    print("\n".join(table(curve)))
    print(
        f"the lowest threshold of at least {FLOOR:g} with every set's precision of moves >= "
        f"{100 * (GOAL + MARGIN):g} %: {chosen_threshold(curve):g}"
    )


if __name__ == "__main__":
    main()
