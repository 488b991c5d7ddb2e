"""decompose -> reconstruct on every track of the shared real data; prints the largest error.

    OMP_NUM_THREADS=1 python scripts/check_angles_real.py [--data ../shared/data] [--roots] [--limbs]

For every file and track, both angle kinds, with the default root (the paper's nose, or the torso
centre where the nose is not annotated) and with the torso root: the largest distance between an
annotated keypoint and its reconstruction, and whether the reconstruction marks exactly the
annotated keypoints. ``--roots`` also prints the base point comparison behind the root choice
(docs/pipeline.md); ``--limbs`` how far the estimated limb lengths move from the observed ones.
"""

from __future__ import annotations

import argparse
import glob
import os
import sys
import time
from pathlib import Path

import numpy as np

from jarfix.angles.basepoint import smooth_base
from jarfix.angles.decomposition import decompose, reconstruct
from jarfix.angles.skeleton import build_tree
from jarfix.tracks import track_size

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
SETS = {  # name: (glob under the data folder, adapter module)
    "penn_action/dev": ("penn_action/dev/*.json", "coco"),
    "bonn_posetrack18/dense": ("bonn_posetrack18/dense/*.json", "posetrack"),
    "bonn_posetrack18/sparse": ("bonn_posetrack18/sparse/*.json", "posetrack"),
    "posetrack18_samples": ("posetrack18_samples/*.json", "posetrack"),
}


def read_tracks(path: str, adapter: str) -> list:
    """The tracks of one file, through jarfix.adapters."""
    import importlib

    module = importlib.import_module(f"jarfix.adapters.{adapter}")
    return module.read(path).tracks


def sized_tracks(data: Path, name: str, adapter):
    """(track, person size) for every track of a set whose size is known."""
    for path in files_of(data, name):
        for track in read_tracks(path, adapter):
            size = track_size(track)
            if size > 1.0:
                yield track, size


def files_of(data: Path, name: str) -> list[str]:
    pattern, _ = SETS[name]
    return sorted(glob.glob(str(data / pattern)))


def round_trip_error(track, root=None) -> dict:
    """Largest reconstruction error (px) of the annotated keypoints of one track, per angle kind."""
    tree = build_tree(track.layout, root=root, annotated=track.mask)
    out = {"root": tree.root_name}
    for kind in ("absolute", "relative"):
        dec = decompose(track.xy, track.mask, tree, kind=kind)
        xy, mask = reconstruct(dec, tree)
        if not np.array_equal(mask, track.mask) or np.isfinite(xy[~track.mask]).any():
            raise AssertionError(f"{track.video}/{track.track_id}: reconstruction invents or drops keypoints")
        err = np.abs(xy - track.xy)[track.mask]
        out[kind] = float(err.max()) if err.size else 0.0
    return out


def check(data: Path, names=tuple(SETS), limit: int | None = None) -> dict:
    """Per data set: tracks, poses, max error per kind (default root and torso root)."""
    results = {}
    for name in names:
        _, adapter = SETS[name]
        stats = {"tracks": 0, "poses": 0, "max_absolute": 0.0, "max_relative": 0.0, "roots": {}}
        for path in files_of(data, name)[:limit]:
            for track in read_tracks(path, adapter):
                if not track.mask.any():
                    continue
                for root in (None, "torso"):
                    r = round_trip_error(track, root)
                    stats["max_absolute"] = max(stats["max_absolute"], r["absolute"])
                    stats["max_relative"] = max(stats["max_relative"], r["relative"])
                    if root is None:
                        stats["roots"][r["root"]] = stats["roots"].get(r["root"], 0) + 1
                stats["tracks"] += 1
                stats["poses"] += len(track)
        results[name] = stats
    return results


def base_candidates(track) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Candidate base points of a track: (T, 2) positions and (T,) mask, by name."""
    names, xy, mask = track.layout.names, track.xy, track.mask
    out = {}
    for n in ("nose", "head", "head_bottom", "head_top"):
        if n in names:
            i = names.index(n)
            out[n] = (xy[:, i], mask[:, i])
    for virtual in ("mid_shoulder", "mid_hip", "torso"):
        tree = build_tree(track.layout, root=virtual)
        members = list(tree.virtual_members)
        out[virtual] = (xy[:, members].mean(1), mask[:, members].all(1))
    return out


def compare_roots(data: Path, fps: float = 30.0) -> None:
    """How much of each candidate base point's motion the base point smoothing removes.

    Smoothing the base point moves the whole reconstructed pose rigidly, so a base point whose
    track is closer to its own smoothed track loses less real motion. Residual = distance between
    the raw and the smoothed candidate (the paper's 50-frame local quadratic), per frame, as a
    fraction of the person's size (median over the track of the keypoint box's larger side), over
    runs of consecutive frames where the candidate exists. Also: how often it exists.
    """
    print(f"\nbase point candidates (fps {fps}): residual of Savitzky-Golay smoothing, % of person size")
    print(f"{'set':26s}{'candidate':14s}{'exists':>8s}{'RMS':>8s}{'median':>8s}{'p90':>8s}{'frames':>8s}")
    for name in SETS:
        _, adapter = SETS[name]
        residuals: dict[str, list] = {}
        present: dict[str, list] = {}
        for track, size in sized_tracks(data, name, adapter):
            consecutive = np.r_[False, np.diff(track.frames) == 1]
            for cand, (xy, ok) in base_candidates(track).items():
                present.setdefault(cand, []).append(ok)
                # Only runs of consecutive frames: sparse frames would mix in interpolation.
                run_id = np.cumsum(~(ok & consecutive))
                for rid in np.unique(run_id[ok]):
                    rows = np.flatnonzero((run_id == rid) & ok)
                    if len(rows) < 9:
                        continue
                    smooth = smooth_base(xy[rows], fps=fps)
                    residuals.setdefault(cand, []).append(np.linalg.norm(xy[rows] - smooth, axis=1) / size)
        for cand in present:
            exists = np.concatenate(present[cand]).mean()
            r = np.concatenate(residuals.get(cand, [np.array([])])) * 100
            if r.size:
                print(
                    f"{name:26s}{cand:14s}{exists:8.3f}{np.sqrt(np.mean(r**2)):8.2f}{np.median(r):8.2f}"
                    f"{np.percentile(r, 90):8.2f}{r.size:8d}"
                )
            else:
                print(f"{name:26s}{cand:14s}{exists:8.3f}{'-':>8s}{'-':>8s}{'-':>8s}{0:8d}")


def hidden_root_error(data: Path, seed: int = 0) -> None:
    """How well the base point is estimated where the root is missing.

    In every track, hide the root (a keypoint root) or one random member (a virtual root) in 10 %
    of the frames where it exists, decompose, and compare the estimated base point with the real
    root position, as a fraction of the person's size.
    """
    rng = np.random.default_rng(seed)
    print("\nbase point estimated where the root is hidden (10 % of frames): error, % of person size")
    print(f"{'set':26s}{'root':14s}{'median':>8s}{'p90':>8s}{'frames':>8s}")
    for name in SETS:
        _, adapter = SETS[name]
        errors: dict[str, list] = {}
        for track, size in sized_tracks(data, name, adapter):
            for root in ("nose", "head", "head_bottom", "mid_shoulder", "torso"):
                if root not in track.layout.names and root not in ("mid_shoulder", "torso"):
                    continue
                tree = build_tree(track.layout, root=root)
                node_xy, node_mask = tree.nodes(track.xy, track.mask)
                rows = np.flatnonzero(node_mask[:, tree.root])
                hide = rows[rng.random(len(rows)) < 0.1]
                if not len(hide):
                    continue
                mask = track.mask.copy()
                if tree.virtual:
                    mask[hide, rng.choice(tree.virtual_members, len(hide))] = False
                else:
                    mask[hide, tree.root] = False
                base = decompose(track.xy, mask, tree).base[hide]
                errors.setdefault(root, []).append(np.linalg.norm(base - node_xy[hide, tree.root], axis=1) / size)
        for root, e in errors.items():
            e = np.concatenate(e) * 100
            print(f"{name:26s}{root:14s}{np.median(e):8.2f}{np.percentile(e, 90):8.2f}{e.size:8d}")


def compare_limbs(data: Path) -> None:
    """How far the estimated limb lengths move from the observed ones, and how long it takes."""
    from jarfix.angles.limbs import estimate_lengths

    print("\nlimb lengths: |estimated - observed| / observed, where observed, %")
    print(f"{'set':26s}{'median':>8s}{'p90':>8s}{'p99':>8s}{'s/track':>9s}{'max s':>8s}")
    for name in SETS:
        _, adapter = SETS[name]
        changes, times = [], []
        for path in files_of(data, name):
            for track in read_tracks(path, adapter):
                if len(track) < 2:
                    continue
                tree = build_tree(track.layout, annotated=track.mask)
                dec = decompose(track.xy, track.mask, tree)
                t0 = time.perf_counter()
                est = estimate_lengths(dec.lengths, dec.length_mask, frames=track.frames)
                times.append(time.perf_counter() - t0)
                ok = dec.length_mask & (dec.lengths > 0)
                changes.append(np.abs(est[ok] - dec.lengths[ok]) / dec.lengths[ok])
        c = np.concatenate(changes) * 100
        print(
            f"{name:26s}{np.median(c):8.2f}{np.percentile(c, 90):8.2f}{np.percentile(c, 99):8.2f}"
            f"{np.mean(times):9.3f}{np.max(times):8.3f}"
        )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path(os.environ.get("JARFIX_DATA", DEFAULT_DATA)))
    parser.add_argument("--roots", action="store_true", help="also print the base point comparison")
    parser.add_argument("--limbs", action="store_true", help="also print how much limb lengths change")
    args = parser.parse_args(argv)
    if not args.data.is_dir():
        print(f"no data at {args.data}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    results = check(args.data)
    print(f"{'set':26s}{'tracks':>7s}{'poses':>7s}{'max err abs (px)':>18s}{'max err rel (px)':>18s}  default roots")
    worst = 0.0
    for name, s in results.items():
        worst = max(worst, s["max_absolute"], s["max_relative"])
        print(
            f"{name:26s}{s['tracks']:7d}{s['poses']:7d}{s['max_absolute']:18.2e}{s['max_relative']:18.2e}  {s['roots']}"
        )
    print(
        f"max error over all tracks, both kinds, default and torso roots: {worst:.2e} px "
        f"({time.perf_counter() - t0:.1f} s)"
    )
    if args.roots:
        compare_roots(args.data)
        hidden_root_error(args.data)
    if args.limbs:
        compare_limbs(args.data)
    return 0 if worst < 1e-6 else 1


if __name__ == "__main__":
    sys.exit(main())
