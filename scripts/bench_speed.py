"""The whole command against the json.load + json.dump floor, side by side (docs/speed.md).

Usage: python scripts/bench_speed.py [FOLDER] [--repeat N] [--big-poses N] [--jobs N]
(default: ../shared/data/penn_action/dev, 5 repeats, a 100,000-pose file).

Each repeat runs, alternately (the order flips every repeat), in fresh processes:
- the floor: one Python process that json.loads every file of FOLDER and json.dumps it to its own path
  (``json.dump``, compact separators, as scripts/bench_io.py);
- ``jarfix coco FOLDER OUT --quiet`` (default ``--jobs``: one worker per core).
CPU time is user + sys of the process and all its children (``os.wait4``), wall time from start to
exit, peak memory the largest sum of the resident sets of the process and its children (sampled
every 20 ms from /proc). Then the same for one file of ``--big-poses`` poses built outside the repo
from re-identified copies of FOLDER's files (video, image, annotation and track ids offset per copy), written
compact as those files are.
The machine's load average is printed with the medians: the machine may be shared.
jarfix's modules are compiled to bytecode first, as ``pip install`` does (an editable install writes
it on the first run, unless PYTHONDONTWRITEBYTECODE is set, as on the development machine: then
every run compiled its ~60 modules again, 0.15-0.2 CPU-s, before the workers start).
"""

from __future__ import annotations

import argparse
import compileall
import importlib.util
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

FLOOR = """
import json, sys
from pathlib import Path
out = Path(sys.argv[2])
for f in sorted(Path(sys.argv[1]).glob('*.json')):
    with open(f) as fh:
        doc = json.load(fh)
    with open(out / f.name, 'w') as fh:
        json.dump(doc, fh, separators=(',', ':'))
"""


def _tree_rss_kb(pid: int) -> int:
    """Resident set of ``pid`` and all its descendants, kB (0 for processes already gone)."""
    total, todo = 0, [pid]
    while todo:
        p = todo.pop()
        try:
            with open(f"/proc/{p}/statm") as fh:
                total += int(fh.read().split()[1]) * (os.sysconf("SC_PAGE_SIZE") // 1024)
            for task in os.listdir(f"/proc/{p}/task"):
                with open(f"/proc/{p}/task/{task}/children") as fh:
                    todo.extend(int(c) for c in fh.read().split())
        except (FileNotFoundError, ProcessLookupError, ValueError):
            continue
    return total


def measure(cmd: list[str]) -> dict:
    """Run ``cmd``; wall seconds, CPU seconds (user + sys, children included), peak RSS of its tree (MB)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    peak = [0]
    done = threading.Event()

    def sample():
        while not done.is_set():
            peak[0] = max(peak[0], _tree_rss_kb(proc.pid))
            done.wait(0.02)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    err = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    done.set()
    sampler.join()
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}): {err.decode()[-2000:]}")
    return {"wall": wall, "cpu": usage.ru_utime + usage.ru_stime, "peak_MB": peak[0] / 1024}


def compile_package() -> list[str]:
    """Bytecode for every module of jarfix and jarfix.adapters where they are imported from; their folders."""
    folders = []
    for name in ("jarfix", "jarfix.adapters"):
        for folder in importlib.util.find_spec(name).submodule_search_locations:
            if folder not in folders:
                folders.append(folder)
                compileall.compile_dir(folder, quiet=1)
    return folders


def jarfix_cmd(src: Path, out: Path, jobs: int | None) -> list[str]:
    extra = [] if jobs is None else ["--jobs", str(jobs)]
    return [sys.executable, "-m", "jarfix.cli", "coco", str(src), str(out), "--quiet", *extra]


def side_by_side(src: Path, tmp: Path, repeat: int, jobs: int | None, label: str, poses: int) -> None:
    runs = {"floor": [], "jarfix": []}
    tag = "big" if label == "one file" else "folder"
    for r in range(repeat):
        order = ["floor", "jarfix"] if r % 2 == 0 else ["jarfix", "floor"]
        for what in order:
            out = tmp / f"{what}-{tag}-{r}"
            out.mkdir()
            if what == "floor":
                runs[what].append(measure([sys.executable, "-c", FLOOR, str(src), str(out)]))
            else:
                target = out if src.is_dir() else out / src.name
                runs[what].append(measure(jarfix_cmd(src, target, jobs)))
    med = {w: {k: statistics.median(x[k] for x in v) for k in ("wall", "cpu", "peak_MB")} for w, v in runs.items()}
    load = os.getloadavg()
    print(
        f"\n{label}: {poses:,} poses, {repeat} repeats (pairs alternated), medians; "
        f"load average {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} on {os.cpu_count()} cores"
    )
    print("| what | wall s | CPU s | peak MB (all processes) | poses/s (wall) | poses/s (CPU) |")
    print("|---|---|---|---|---|---|")
    for w, m in med.items():
        print(
            f"| {w} | {m['wall']:.2f} | {m['cpu']:.2f} | {m['peak_MB']:.0f} | {poses / m['wall']:,.0f} | "
            f"{poses / m['cpu']:,.0f} |"
        )
    print(
        f"jarfix / floor: CPU {med['jarfix']['cpu'] / med['floor']['cpu']:.2f}x (goal <= 3), "
        f"wall {med['jarfix']['wall'] / med['floor']['wall']:.2f}x (goal <= 2)"
    )
    print("all runs (wall s / CPU s):", {w: [f"{x['wall']:.2f}/{x['cpu']:.2f}" for x in v] for w, v in runs.items()})


def count_poses(folder: Path) -> int:
    return sum(len(json.loads(f.read_text())["annotations"]) for f in sorted(folder.glob("*.json")))


def build_big(folder: Path, path: Path, poses: int) -> int:
    """One COCO file of ``poses`` annotations: whole copies of FOLDER's files, ids offset per copy."""
    docs = [json.loads(f.read_text()) for f in sorted(folder.glob("*.json"))]
    out = {
        "info": {"description": f"{poses} poses: re-identified copies of {folder}"},
        "videos": [],
        "images": [],
        "annotations": [],
        "categories": docs[0]["categories"],
    }
    copy = 0
    while len(out["annotations"]) < poses:
        for d in docs:
            if len(out["annotations"]) >= poses:
                break
            off = copy * 1_000_000_000
            for v in d.get("videos", []):
                out["videos"].append({**v, "id": v["id"] + off, "name": f"{v['name']}-{copy}"})
            for im in d["images"]:
                out["images"].append({**im, "id": im["id"] + off, "video_id": im["video_id"] + off})
            for a in d["annotations"]:
                out["annotations"].append(
                    {**a, "id": a["id"] + off, "image_id": a["image_id"] + off, "track_id": a["track_id"] + off}
                )
        copy += 1
    del out["annotations"][poses:]
    used = {a["image_id"] for a in out["annotations"]}
    out["images"] = [im for im in out["images"] if im["id"] in used]
    videos = {im["video_id"] for im in out["images"]}
    out["videos"] = [v for v in out["videos"] if v["id"] in videos]
    path.write_text(json.dumps(out, separators=(",", ":")))  # compact, as the Penn Action files it is built from
    return len(out["annotations"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "folder", nargs="?", default=str(Path(__file__).resolve().parents[2] / "shared/data/penn_action/dev")
    )
    parser.add_argument("--repeat", type=int, default=5, help="0: no folder run")
    parser.add_argument("--big-poses", type=int, default=100_000, help="0: no big file")
    parser.add_argument("--big-repeat", type=int, default=3)
    parser.add_argument("--jobs", type=int, default=None, help="jarfix --jobs (default: the command's)")
    args = parser.parse_args()
    folder = Path(args.folder)
    print("bytecode compiled in", ", ".join(compile_package()))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if args.repeat:
            side_by_side(
                folder,
                tmp,
                args.repeat,
                args.jobs,
                f"{folder} ({len(list(folder.glob('*.json')))} files)",
                count_poses(folder),
            )
        if args.big_poses:
            big_dir = tmp / "big"
            big_dir.mkdir()
            n = build_big(folder, big_dir / "big.json", args.big_poses)
            side_by_side(big_dir, tmp, args.big_repeat, args.jobs, "one file", n)


if __name__ == "__main__":
    main()
