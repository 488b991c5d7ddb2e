"""Peak memory of one large file: a PoseTrack file of about SIZE MB (one video, people of 150 frames
each, entering one after the other), refined by `jarfix posetrack` in a process of its own.

Usage: python scripts/bench_memory.py [--mb 200] [--methods none jar] [--jobs 1] [--keep DIR]
                                      [--trees TREE ...] [--repeat 1] [--max-ratio X]

Prints, per method: the run's seconds, the peak resident memory of its main process and of its
workers, if any (the largest of them), and their sum as a multiple of the file's size. ``--trees``:
run jarfix from these source trees (a checkout's root, e.g. ``git archive REF | tar -x -C DIR``; "."
is this one), one after the other for each method and repeat, so that their figures are side by side.
``--max-ratio``: exit status 1 where a run's peak exceeds that many times the file's size. A
benchmark, not a test: a 200 MB file takes a few minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from jarfix.research.benchmark import example

FRAMES = 150  # frames of each person's track

MEASURED = """import resource, sys, time
tree = sys.argv.pop(1)
if tree:  # jarfix from that tree (scripts/check_identical.py's launcher)
    sys.path.insert(0, tree)
    import jarfix
    jarfix.__path__.append(tree)
    assert jarfix.__file__.startswith(tree), (jarfix.__file__, tree)
from jarfix.cli import main
start = time.monotonic()
code = main(sys.argv[1:])
own, workers = (resource.getrusage(w).ru_maxrss << 10 for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN))
print(code, time.monotonic() - start, own, workers)
"""


def large_document(size_bytes: int) -> dict:
    """One video of copies of the example's two people, FRAMES frames each, one copy after the other."""
    base = example.make_document(seed=3, num_frames=FRAMES, sparse=False)
    per_copy = len(json.dumps(base["images"])) + len(json.dumps(base["annotations"]))
    doc = {k: v for k, v in base.items() if k not in ("images", "annotations")}
    doc["images"], doc["annotations"] = [], []
    first = min(img["id"] for img in base["images"])
    for c in range(max(1, size_bytes // per_copy)):
        shift = c * FRAMES
        doc["images"] += [
            {**img, "id": img["id"] + shift, "frame_id": img["frame_id"] + shift, "nframes": 0}
            for img in base["images"]
        ]
        doc["annotations"] += [
            {
                **a,
                "id": len(doc["annotations"]) + n + 1,
                "image_id": a["image_id"] + shift,
                "track_id": a["track_id"] + 2 * c,
            }
            for n, a in enumerate(base["annotations"])
        ]
    for img in doc["images"]:
        img["nframes"] = len(doc["images"])
    assert min(img["id"] for img in doc["images"]) == first
    return doc


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mb", type=float, default=200)
    parser.add_argument("--methods", nargs="+", default=["none", "jar"])
    parser.add_argument("--jobs", default="1")
    parser.add_argument("--keep", type=Path, help="write the file here (reused if it is there)")
    parser.add_argument("--trees", nargs="+", default=["."], help="source trees to run jarfix from")
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--max-ratio", type=float, help="fail where a peak exceeds this multiple of the size")
    args = parser.parse_args()
    folder = args.keep or Path(tempfile.mkdtemp())
    folder.mkdir(parents=True, exist_ok=True)
    src = folder / f"large-{args.mb:g}mb.json"
    if not src.exists():
        src.write_text(json.dumps(large_document(int(args.mb * 2**20))))
    size = src.stat().st_size
    print(f"{src}: {size / 2**20:.0f} MB")
    failed = False
    for _ in range(args.repeat):
        for method in args.methods:
            for tree in args.trees:
                peak = _measure(src, folder, method, args.jobs, tree, size)
                failed |= args.max_ratio is not None and peak > args.max_ratio * size
    if failed:
        sys.exit(f"a peak exceeded {args.max_ratio:g}x the file's size")


def _measure(src: Path, folder: Path, method: str, jobs: str, tree: str, size: int) -> int:
    """One run of ``jarfix posetrack``: its figures printed; its peak memory (main and workers) returned."""
    root = "" if tree == "." else str(Path(tree).resolve())
    done = subprocess.run(
        [
            sys.executable,
            "-c",
            MEASURED,
            root,
            "posetrack",
            str(src),
            str(folder / f"out-{method}-{Path(tree).resolve().name}.json"),
            "--method",
            method,
            "--jobs",
            jobs,
            "--quiet",
        ],
        capture_output=True,
        text=True,
    )
    if done.returncode != 0 or not done.stdout.strip():
        sys.exit(f"{method}: failed\n{done.stderr}")
    code, seconds, own, workers = done.stdout.split()
    peak = int(own) + int(workers)
    print(
        f"{tree:12.12s} --method {method:5s} exit {code}  {float(seconds):6.1f} s  peak {int(own) / 2**20:6.0f} MB "
        f"+ workers' {int(workers) / 2**20:.0f} MB = {peak / size:.1f}x the file",
        flush=True,
    )
    return peak


if __name__ == "__main__":
    main()
