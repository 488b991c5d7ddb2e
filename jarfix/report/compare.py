"""Two versions of annotation files compared (``jarfix report BEFORE AFTER``): annotations paired by id,
else by position; files, folders and archives."""
from __future__ import annotations

import os
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Iterator

import numpy as np

from jarfix import archives, files
from jarfix.adapters import adapter_for
from jarfix.errors import InputError
from jarfix.report.builder import ReportBuilder, ReportEntry
from jarfix.tracks import SMOOTHED, UNCHANGED


def _annotation_list(doc) -> list:
    """The annotations (objects) of a document or results list; none of a file with nothing to refine."""
    annotations = doc if isinstance(doc, list) else doc.get("annotations", [])
    return annotations if all(isinstance(a, dict) for a in annotations) else []


def _pair_annotations(before: list, after: list, before_path: str, after_path: str,
                      prefix: str = "annotations") -> np.ndarray:
    """For each annotation of BEFORE, the index of its partner in AFTER: by 'id', else by position."""
    b_ids = [a.get("id") for a in before]
    a_ids = [a.get("id") for a in after]
    if None not in b_ids and None not in a_ids:
        where = {aid: j for j, aid in enumerate(a_ids)}
        missing = [i for i in b_ids if i not in where]
        if missing or len(a_ids) != len(b_ids):
            extra = [i for i in a_ids if i not in set(b_ids)]
            what = "; ".join(s for s in (
                f"{len(missing)} id(s) of {before_path} are missing here (first {missing[0]!r})" if missing else "",
                f"{len(extra)} id(s) are not in {before_path} (first {extra[0]!r})" if extra else "") if s)
            raise InputError(f"annotation ids differ from the BEFORE file: {what}", after_path, "annotations")
        return np.array([where[i] for i in b_ids], dtype=np.int64)
    if len(before) != len(after):
        raise InputError(f"{len(after)} annotations, but {before_path} has {len(before)} (without ids they are "
                         "paired by position)", after_path, "annotations")
    # paired by position, the partners must at least show the same image, with the same detector score (a
    # results list sorted otherwise, or two people of one image swapped)
    for i, (b, a) in enumerate(zip(before, after)):
        for key in ("image_id", "score"):
            if b.get(key) != a.get(key):
                raise InputError(f"{key} {a.get(key)!r}, where {before_path} has {b.get(key)!r}: without ids the "
                                 "annotations are paired by position, and these are in another order", after_path,
                                 f"{prefix}[{i}]")
    return np.arange(len(before))


def compare_files(before_path: str | os.PathLike, after_path: str | os.PathLike, fmt: str, *,
                  images: str | os.PathLike | None = None, file_name: str | None = None) -> ReportEntry:
    """A report entry for two versions of one file (``jarfix report BEFORE AFTER``): the tracks of BEFORE
    with ``original`` from BEFORE and ``keypoints`` from AFTER (annotations paired by id, else position).
    Raises InputError (naming the file) when the two do not match."""
    adapter = adapter_for(fmt)
    before = adapter.read(before_path, images=images)
    after = adapter.read(after_path, images=images)
    b_path, a_path = str(before_path), str(after_path)
    if not before.tracks and before.style.get("raw") != after.style.get("raw"):  # nothing of it is compared
        before.notes = [n.replace(": copied unchanged", f": differs in {a_path}, not compared") for n in before.notes]
    b_anns, a_anns = _annotation_list(before.document), _annotation_list(after.document)
    partner = _pair_annotations(b_anns, a_anns, b_path, a_path, "" if isinstance(after.document, list) else "annotations")
    rows: list[np.ndarray | None] = [None] * len(a_anns)
    for t in after.tracks:
        for r, i in enumerate(t.annotations):
            rows[i] = t.keypoints[r]
    flags = 0
    for t in before.tracks:
        new = []
        for r, i in enumerate(t.annotations):
            j = int(partner[i])
            kp = rows[j]
            if kp is None or kp.shape != t.keypoints.shape[1:]:
                got = "no keypoints" if kp is None else f"{kp.shape[0]} keypoints"
                raise InputError(f"{got}, but annotations[{i}] of {b_path} has {t.keypoints.shape[1]} keypoints",
                                 a_path, f"annotations[{j}].keypoints")
            new.append(kp)
        t.original = t.keypoints
        t.keypoints = np.array(new).reshape(t.original.shape)
        moved = np.any(t.keypoints[..., :2] != t.original[..., :2], axis=-1) & (t.original[..., 2] > 0)
        t.reason = np.where(moved, SMOOTHED, UNCHANGED).astype(np.int8)
        flags += int((t.keypoints[..., 2] != t.original[..., 2]).sum())
    if flags:
        before.notes.append(f"{flags} visibility flag(s) differ between the files (not counted as changes)")
    return ReportEntry(file_name or b_path, before, {}, compared=True, tolerance=0.0)


@contextmanager
def _opened(path: Path) -> Iterator[Path]:
    """A folder for an archive (unpacked), else the path itself."""
    if files.archive_kind(path) and not path.is_dir():
        with archives.unpacked(path) as folder:
            yield folder
    else:
        yield path


def pair_files(before: Path, after: Path) -> list[tuple[str, Path, Path]]:
    """(name, before file, after file): one pair for two files, or every *.json below BEFORE with the file
    of the same relative path below AFTER."""
    if not before.exists():
        raise InputError("no such file or folder", str(before))
    if not after.exists():
        raise InputError("no such file or folder", str(after))
    if not before.is_dir():
        if after.is_dir():
            raise InputError("BEFORE is a file: AFTER must be a file too", str(after))
        return [(str(before), before, after)]
    if not after.is_dir():
        raise InputError("BEFORE is a folder: AFTER must be a folder too", str(after))
    jobs = files.plan_jobs(before, after)
    missing = [j.name for j in jobs if not j.target.is_file()]
    if missing:
        raise InputError(f"{len(missing)} file(s) of BEFORE are missing here (first {missing[0]})", str(after))
    return [(j.name, j.source, j.target) for j in jobs]


def unpaired_files(after: Path, paired: set[str]) -> list[str]:
    """The *.json files below the folder AFTER (relative paths, sorted) that are not among the ``paired``
    names of pair_files (none when AFTER is a file)."""
    if not after.is_dir():
        return []
    names = (str(p.relative_to(after)) for p in files.json_files(after).files)
    return [name for name in names if name not in paired]


def run_report(before: str | os.PathLike, after: str | os.PathLike, fmt: str, out_dir: str | os.PathLike,
               images_root: str | os.PathLike | None = None, images: str | os.PathLike | None = None,
               max_plotted_tracks: int = 12) -> dict:
    """``jarfix report BEFORE AFTER --out DIR``: two files, two folders or two archives compared."""
    builder = ReportBuilder(mode="compare")
    with ExitStack() as stack:
        b_root = stack.enter_context(_opened(Path(before)))
        a_root = stack.enter_context(_opened(Path(after)))
        try:
            pairs = pair_files(b_root, a_root)
            extra = unpaired_files(a_root, {name for name, _, _ in pairs})
            if extra:  # not an error (BEFORE's files missing from AFTER are): said in the summary and on the page
                builder.notes.append(f"AFTER holds {len(extra)} file(s) not in BEFORE, left out (first: {extra[0]})")
            for name, b, a in pairs:
                shown = name if b_root == Path(before) else f"{before}:{name}"
                builder.add(compare_files(b, a, fmt, images=images, file_name=shown))
        except InputError as e:  # name the archive (and its member), not the temporary folder it is unpacked in
            for root, given in ((b_root, before), (a_root, after)):
                if root != Path(given):
                    e.file = _as_given(e.file, root, given)
                    e.message = e.message.replace(f"{root}{os.sep}", f"{given}:").replace(str(root), str(given))
            raise
    return builder.write(out_dir, images_root, max_plotted_tracks)


def _as_given(name: str | None, root: Path, given) -> str | None:
    """``name``, a path below ``root`` (the folder the archive ``given`` was unpacked in), as ARCHIVE:member."""
    if name is None or not Path(name).is_relative_to(root):
        return name
    member = Path(name).relative_to(root).as_posix()
    return str(given) if member == "." else f"{given}:{member}"
