"""Speed of decompose + reconstruct (and of limb lengths and base point smoothing) on one core.

    OMP_NUM_THREADS=1 python scripts/bench_angles.py [--poses 100000] [--repeat 5]

Poses are generated (COCO 17 keypoints, 16 limbs), as 100 tracks of 1000 frames, once fully
annotated and once with 10 % of the keypoints missing at random (the root included, which is the
slow path: the base point is estimated there). Prints the best of ``--repeat`` runs, per kind.
"""

from __future__ import annotations

import argparse
import os
from functools import partial

import numpy as np

from jarfix.angles.basepoint import smooth_base
from jarfix.angles.decomposition import decompose, reconstruct
from jarfix.angles.limbs import estimate_lengths
from jarfix.angles.skeleton import build_tree
from jarfix.research.benchmark.timing import best_of
from jarfix.tracks import COCO17, Layout


def poses(rng, tracks: int, frames: int, missing: float):
    """Random-walk poses around a person-sized box, (tracks, frames, 17, 2), and their mask."""
    start = rng.uniform(100, 500, (tracks, 1, 17, 2))
    xy = start + np.cumsum(rng.normal(0, 2, (tracks, frames, 17, 2)), axis=1)
    return xy, rng.random((tracks, frames, 17)) >= missing


def skeleton_track(rng, tree, frames: int) -> np.ndarray:
    """One person-like track for the limb-length timing: smooth angles, foreshortening, 2 px noise."""
    t = np.arange(frames)[:, None]
    n = tree.num_limbs
    lengths = rng.uniform(30, 70, n) * (0.8 + 0.2 * np.cos(2 * np.pi * t / rng.uniform(60, 150, n)))
    angles = rng.uniform(-np.pi, np.pi, n) + 0.8 * np.sin(2 * np.pi * t / rng.uniform(30, 90, n))
    pos = np.zeros((frames, tree.num_nodes, 2))
    pos[:, tree.root] = 300 + np.cumsum(rng.normal(0, 1, (frames, 2)), axis=0)
    for l, (p, c) in enumerate(tree.limbs):
        pos[:, c] = pos[:, p] + lengths[:, l, None] * np.stack([np.cos(angles[:, l]), np.sin(angles[:, l])], -1)
    return pos[:, : tree.num_keypoints] + rng.normal(0, 2, (frames, tree.num_keypoints, 2))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=100_000)
    parser.add_argument("--frames", type=int, default=1000, help="frames per track")
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args(argv)
    rng = np.random.default_rng(0)
    tracks = max(1, args.poses // args.frames)
    n = tracks * args.frames
    print(
        f"{n} poses ({tracks} tracks x {args.frames} frames), COCO 17, "
        f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}, best of {args.repeat}"
    )
    for root in (None, "torso"):
        tree = build_tree(Layout(COCO17), root=root)
        for missing in (0.0, 0.1):
            xy, mask = poses(rng, tracks, args.frames, missing)
            for kind in ("absolute", "relative"):
                dec = decompose(xy, mask, tree, kind=kind)
                t_dec = best_of(args.repeat, partial(decompose, xy, mask, tree, kind=kind))
                t_rec = best_of(args.repeat, partial(reconstruct, dec, tree))
                print(
                    f"  root {tree.root_name:6s} missing {missing:4.0%} {kind:9s}: decompose {t_dec:.3f} s, "
                    f"reconstruct {t_rec:.3f} s, total {t_dec + t_rec:.3f} s "
                    f"({(t_dec + t_rec) / n * 1e6:.2f} us/pose)"
                )

    tree = build_tree(Layout(COCO17))
    xy, mask = poses(rng, tracks, args.frames, 0.1)
    dec = decompose(xy, mask, tree)
    t_base = best_of(min(args.repeat, 3), lambda: smooth_base(dec.base))
    one = decompose(skeleton_track(rng, tree, args.frames), mask[0], tree)
    t_len = best_of(min(args.repeat, 3), lambda: estimate_lengths(one.lengths, one.length_mask))
    print(f"limb lengths (eq. 6) of one {args.frames}-frame track (16 limbs, 10 % missing): {t_len:.3f} s")
    print(f"base point smoothing of {tracks} tracks of {args.frames} frames: {t_base:.3f} s")


if __name__ == "__main__":
    main()
