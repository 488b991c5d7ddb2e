"""Peak memory of one large file: a PoseTrack file of about SIZE MB (one video, people of 150 frames
each, entering one after the other), refined by `jarfix posetrack` in a process of its own.

Usage: python scripts/bench_memory.py [--mb 200] [--methods none jar] [--jobs 1] [--keep DIR]
                                      [--trees TREE ...] [--repeat 1] [--max-ratio X]

Prints, per method: the run's seconds and the peak memory of its whole process tree (the largest sum
of the resident sets of the main process and its workers, sampled every 20 ms) as a multiple of the
file's size, with the main process's and the largest worker's own peaks beside it. ``--trees``:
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
import threading
from pathlib import Path

from jarfix.research.benchmark import example

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_speed  # noqa: E402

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
    """One run of ``jarfix posetrack``: its figures printed; the peak memory of its whole process tree
    returned (the largest sum of the resident sets of the process and its workers, sampled every 20 ms
    as scripts/bench_speed.py does; the main process's and the largest worker's own peaks are printed
    beside it)."""
    root = "" if tree == "." else str(Path(tree).resolve())
    cmd = [sys.executable, "-c", MEASURED, root, "posetrack", str(src)]
    cmd += [
        str(folder / f"out-{method}-{Path(tree).resolve().name}.json"),
        "--method",
        method,
        "--jobs",
        jobs,
        "--quiet",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    peak_kb, done = [0], threading.Event()

    def sample():
        while not done.is_set():
            peak_kb[0] = max(peak_kb[0], bench_speed._tree_rss_kb(proc.pid))
            done.wait(0.02)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    out, err = proc.communicate()
    done.set()
    sampler.join()
    if proc.returncode != 0 or not out.strip():
        sys.exit(f"{method}: failed\n{err}")
    code, seconds, own, workers = out.split()
    peak = peak_kb[0] << 10
    print(
        f"{tree:12.12s} --method {method:5s} exit {code}  {float(seconds):6.1f} s  peak of the tree "
        f"{peak / 2**20:6.0f} MB = {peak / size:.1f}x the file (main {int(own) / 2**20:.0f} MB, "
        f"largest worker {int(workers) / 2**20:.0f} MB)",
        flush=True,
    )
    return peak


if __name__ == "__main__":
    main()
