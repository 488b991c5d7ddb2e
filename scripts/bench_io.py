"""Cost of reading into tracks and writing back, against plain json.load/json.dump of the same files.

Usage: python scripts/bench_io.py [FOLDER] [--repeat N]   (default: ../shared/data/penn_action/dev)
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from jarfix.adapters import coco
from jarfix.research.benchmark.timing import best_of


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "folder", nargs="?", default=str(Path(__file__).resolve().parents[2] / "shared/data/penn_action/dev")
    )
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    files = sorted(Path(args.folder).glob("*.json"))
    out_dir = Path(tempfile.mkdtemp())  # every file gets its own output path, as in a real run
    poses = sum(coco.read(f).num_poses for f in files)

    def plain():
        for f in files:
            with open(f) as fh:
                doc = json.load(fh)
            with open(out_dir / f"plain-{f.name}", "w") as fh:
                json.dump(doc, fh, separators=(",", ":"))

    def plain_dumps():  # json.dumps builds the text in C; json.dump streams it through Python
        for f in files:
            with open(f) as fh:
                doc = json.load(fh)
            (out_dir / f"dumps-{f.name}").write_text(json.dumps(doc, separators=(",", ":")))

    def jarfix_io():
        for f in files:
            coco.write(coco.read(f), out_dir / f"jarfix-{f.name}")

    floor = best_of(args.repeat, plain)
    floor_dumps = best_of(args.repeat, plain_dumps)
    ours = best_of(args.repeat, jarfix_io)
    print(f"{len(files)} files, {poses} poses (best of {args.repeat})")
    print(f"json.load + json.dump : {floor:.3f} s  {poses / floor:,.0f} poses/s")
    print(f"json.load + json.dumps: {floor_dumps:.3f} s  {poses / floor_dumps:,.0f} poses/s")
    print(
        f"jarfix read + write   : {ours:.3f} s  {poses / ours:,.0f} poses/s  "
        f"({ours / floor:.2f}x json.dump, {ours / floor_dumps:.2f}x json.dumps)"
    )


if __name__ == "__main__":
    main()
