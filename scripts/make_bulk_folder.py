"""Build a large folder of COCO-video annotation files (default: at least 1,000,000 poses) from a folder
of real ones by re-identifying copies: copy c of a file gets new video, image and annotation ids
(c x 10^k added, k above every id of the source), new image file names and a new file name
(copyCCC/NAME.json), and is written in the source's own layout. For the bulk-run benchmark
(scripts/bench_bulk.py million); write it outside the repository.

Usage: python scripts/make_bulk_folder.py OUT [--source ../shared/data/penn_action/dev] [--poses 1000000]
"""

from __future__ import annotations

import argparse
import copy
import math
from pathlib import Path

from jarfix.adapters.jsonio import dump_json, load_json

ROOT = Path(__file__).resolve().parents[1]


def id_offset(docs: list[dict]) -> int:
    """A power of ten above every id in the source files."""
    top = max(
        max((x["id"] for x in doc.get(key, [])), default=0)
        for doc in docs
        for key in ("videos", "images", "annotations")
    )
    return 10 ** (len(str(top)))


def reidentified(doc: dict, copy_index: int, offset: int) -> dict:
    """``doc`` as copy ``copy_index``: every id and reference shifted by copy_index x offset, image
    file names and video names prefixed; nothing else changed."""
    new = copy.deepcopy(doc)
    shift = copy_index * offset
    prefix = f"copy{copy_index:03d}_"
    for video in new.get("videos", []):
        video["id"] += shift
        if "name" in video:
            video["name"] = prefix + str(video["name"])
    for image in new.get("images", []):
        image["id"] += shift
        if "video_id" in image:
            image["video_id"] += shift
        if "file_name" in image:
            image["file_name"] = prefix + image["file_name"]
    for ann in new.get("annotations", []):
        ann["id"] += shift
        ann["image_id"] += shift
    return new


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", help="the folder to write (outside the repository)")
    parser.add_argument("--source", default=str(ROOT.parent / "shared/data/penn_action/dev"))
    parser.add_argument("--poses", type=int, default=1_000_000, help="at least this many poses in all")
    args = parser.parse_args()
    out = Path(args.out).resolve()
    if out.is_relative_to(ROOT):
        parser.error("write the folder outside the repository")
    sources = sorted(Path(args.source).glob("*.json"))
    loaded = [(p, *load_json(p)) for p in sources]
    offset = id_offset([doc for _, doc, _ in loaded])
    per_copy = sum(len(doc["annotations"]) for _, doc, _ in loaded)
    copies = math.ceil(args.poses / per_copy)
    for c in range(copies):
        for path, doc, style in loaded:
            dump_json(reidentified(doc, c, offset), out / f"copy{c:03d}" / path.name, style)
    print(
        f"{out}: {copies * len(loaded)} files, {copies * per_copy:,} poses ({copies} copies of {len(loaded)} "
        f"files of {args.source})"
    )


if __name__ == "__main__":
    main()
