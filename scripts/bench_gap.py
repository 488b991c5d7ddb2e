"""Memory and time of a file whose last image lies 10^9 frames after the others (docs/speed.md):
python scripts/bench_gap.py [FILE] [--methods jar savgol ...]. Each run is a fresh `jarfix` process
measured by its peak resident memory (wait4) and wall time."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ROOT.parent / "shared" / "data" / "bonn_posetrack18" / "dense" / "000001_bonn_train.json"  # 152 poses


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("file", nargs="?", default=str(DEFAULT))
    ap.add_argument("--gap", type=int, default=10**9)
    ap.add_argument("--methods", nargs="+", default=["jar", "savgol", "gaussian", "oneeuro", "kalman"])
    args = ap.parse_args()
    doc = json.loads(Path(args.file).read_text())
    poses = sum(1 for a in doc["annotations"] if any(v > 0 for v in a["keypoints"][2::3]))
    labelled = {a["image_id"] for a in doc["annotations"]}
    last = max((img for img in doc["images"] if img["id"] in labelled), key=lambda img: img["frame_id"])
    last["frame_id"] += args.gap
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "gap.json"
        src.write_text(json.dumps(doc))
        print(f"{Path(args.file).name}: {poses} poses, last labelled frame_id + {args.gap:,}")
        for method in args.methods:
            start = time.perf_counter()
            child = subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "jarfix.cli",
                    "posetrack",
                    str(src),
                    str(Path(tmp) / "out.json"),
                    "--method",
                    method,
                    "--quiet",
                    "--jobs",
                    "1",
                ],
                stderr=subprocess.PIPE,
                text=True,
            )
            err = child.stderr.read()
            _, status, usage = os.wait4(child.pid, 0)
            wall = time.perf_counter() - start
            code = os.waitstatus_to_exitcode(status)
            print(
                f"  {method:10s} exit {code}  {wall:5.2f} s  peak RSS {usage.ru_maxrss / 1024:6.0f} MB"
                + (f"  {err.strip()[-200:]}" if code else "")
            )


if __name__ == "__main__":
    main()
