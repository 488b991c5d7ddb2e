"""Write the small PoseTrack18-style example that the project ships (examples/walk_posetrack18.json);
see jarfix.research.benchmark.example.

    python scripts/make_example.py [OUT.json] [--seed N]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from jarfix.research.benchmark.example import make_document


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "out", nargs="?", default=str(Path(__file__).resolve().parents[1] / "examples" / "walk_posetrack18.json")
    )
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(make_document(args.seed), f, separators=(",", ":"))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
