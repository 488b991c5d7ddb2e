"""Review before apply: `jarfix review` writes the corrections fix mode proposes for a file or a folder
(decisions.json, each undecided) and a page to decide them in the browser (review.html); `jarfix apply` writes the input
with exactly the accepted ones (jarfix.review.apply)."""

from __future__ import annotations

import os
from pathlib import Path

from jarfix.adapters.jsonio import write_text_atomic
from jarfix.batch import files, housekeeping, outputs
from jarfix.errors import InputError


def review(
    input_path: str | os.PathLike,
    out_dir: str | os.PathLike,
    fmt: str,
    settings,
    profile: str = "auto",
    explicit: dict | None = None,
    images_root: str | os.PathLike | None = None,
    progress: bool = False,
    images: str | os.PathLike | None = None,
) -> dict:
    """Write OUT_DIR/decisions.json and OUT_DIR/review.html for an annotation file or a folder of them;
    returns the decisions and how many of the proposals' frames were found below ``images_root``.
    ``images``: the ground truth of results lists (recorded in the decisions, for jarfix apply)."""
    from jarfix.review import decisions

    src, out = Path(input_path), Path(out_dir)
    jobs = decisions.input_files(src)
    if out.exists() and not out.is_dir():
        raise InputError("must be a folder", str(out))
    if src.is_dir() and Path(os.path.realpath(out)).is_relative_to(os.path.realpath(src)):
        raise InputError(
            "review folder lies inside the input folder: its decisions.json would then be read as an input", str(out)
        )
    link = files.link_into(src, out)
    if link is not None:  # a later review or apply would read the decisions and the page as inputs
        raise InputError(f"a link inside the input leads into the review folder {out}", str(link))
    reads = [j.source for j in jobs] + ([Path(images)] if images else [])
    outputs.check_not_overwritten([out / "decisions.json", out / "review.html"], reads)
    with housekeeping.output_lock(out, reads):  # one review at a time writes this folder
        return _review(src, out, jobs, fmt, settings, profile, dict(explicit or {}), images_root, progress, images)


def _review(
    src: Path,
    out: Path,
    jobs: list,
    fmt: str,
    settings,
    profile: str,
    explicit: dict,
    images_root,
    progress: bool,
    images,
) -> dict:
    from jarfix.review import decisions, page, proposals

    annsets, chosen = proposals.run_fix(
        [j.source for j in jobs], fmt, settings, profile, explicit, progress, images=images
    )
    found = proposals.find_proposals([a.tracks for a in annsets])
    smoothed = sum(int(proposals.smoothing_mask(t).sum()) for a in annsets for t in a.tracks)
    records = proposals.records(found, annsets, [j.name for j in jobs])
    doc = decisions.new_document(src, jobs, fmt, settings, profile, explicit, chosen, records, smoothed, images)
    data = page.page_data(doc, annsets, found, images_root, out)
    out.mkdir(parents=True, exist_ok=True)
    decisions.write(doc, out / "decisions.json")
    write_text_atomic(out / "review.html", page.render(data))
    frames = [path for v in data["views"] for path in v["images"]]
    return {
        "decisions": doc,
        "frames": len(frames),
        "frames_found": sum(path is not None for path in frames),
        "frames_outside": page.outside_root(data),
    }
