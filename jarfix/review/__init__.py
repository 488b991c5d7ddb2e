"""Review before apply: `jarfix review` writes the corrections fix mode proposes (decisions.json, each
undecided) and a page to decide them in the browser (review.html); `jarfix apply` writes the input
with exactly the accepted ones (jarfix.review.apply)."""
from __future__ import annotations

import os
from pathlib import Path

from jarfix.errors import InputError
from jarfix.jsonio import write_text_atomic


def review(input_path: str | os.PathLike, out_dir: str | os.PathLike, fmt: str, settings,
           images_root: str | os.PathLike | None = None, progress: bool = False) -> dict:
    """Write OUT_DIR/decisions.json and OUT_DIR/review.html for one annotation file; returns the decisions."""
    from jarfix.review import decisions, page, proposals

    src, out = Path(input_path), Path(out_dir)
    if src.is_dir() or not src.exists():
        raise InputError("give one annotation file (folders and archives: one review per file)", str(src))
    if out.exists() and not out.is_dir():
        raise InputError("must be a folder", str(out))
    annset = proposals.run_fix(src, fmt, settings, progress=progress)
    found = proposals.find_proposals(annset.tracks)
    smoothed = sum(int(proposals.smoothing_mask(t).sum()) for t in annset.tracks)
    doc = decisions.new_document(src, fmt, settings, proposals.records(found, annset.tracks), smoothed)
    html = page.render(doc, annset, found, images_root, out)
    out.mkdir(parents=True, exist_ok=True)
    decisions.write(doc, out / "decisions.json")
    write_text_atomic(out / "review.html", html)
    return doc
