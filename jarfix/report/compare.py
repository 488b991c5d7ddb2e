"""Two versions of annotation files compared (``jarfix report BEFORE AFTER``): annotations paired by id,
else by position; two labellings whose ids differ (two annotators' work) by image and person; files, folders
and archives."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path

import numpy as np

from jarfix.adapters.formats import read
from jarfix.batch import archives, files
from jarfix.errors import InputError
from jarfix.report.builder import ReportBuilder, ReportEntry
from jarfix.tracks import SMOOTHED, UNCHANGED, AnnotationSet


def _annotation_list(doc) -> list:
    """The annotations (objects) of a document or results list; none of a file with nothing to refine."""
    annotations = doc if isinstance(doc, list) else doc.get("annotations", [])
    return annotations if all(isinstance(a, dict) for a in annotations) else []


class Relabelled(Exception):
    """The two files' annotations cannot be paired by id or position: they are two labellings."""


def _pair_annotations(
    before: list, after: list, before_path: str, after_path: str, prefix: str = "annotations"
) -> np.ndarray:
    """For each annotation of BEFORE, the index of its partner in AFTER: by 'id', else by position.
    Raises Relabelled where neither pairs them (ids that differ, other counts or another order)."""
    b_ids = [a.get("id") for a in before]
    a_ids = [a.get("id") for a in after]
    if None not in b_ids and None not in a_ids:
        where = {aid: j for j, aid in enumerate(a_ids)}
        if len(a_ids) != len(b_ids) or any(i not in where for i in b_ids):
            raise Relabelled
        return np.array([where[i] for i in b_ids], dtype=np.int64)
    if len(before) != len(after):
        raise Relabelled
    # paired by position, the partners must at least show the same image, with the same detector score (a
    # results list sorted otherwise, or two people of one image swapped)
    if any(b.get(key) != a.get(key) for b, a in zip(before, after) for key in ("image_id", "score")):
        raise Relabelled
    return np.arange(len(before))


def _image_keys(annset: AnnotationSet, annotations: list) -> tuple[list, list]:
    """Each annotation's image by id and by file name (None where the file does not say)."""
    doc = annset.document
    images = annset.images if isinstance(doc, list) else doc.get("images", [])
    names = {img.get("id"): img.get("file_name") for img in images or [] if isinstance(img, dict)}
    ids = [a.get("image_id") for a in annotations]
    return ids, [names.get(i) for i in ids]


def _keypoints_of(annset: AnnotationSet, count: int) -> list:
    """Each annotation's (K, 3) keypoints as read (None for one in no track)."""
    rows: list = [None] * count
    for t in annset.tracks:
        for r, i in enumerate(t.annotations):
            rows[i] = t.keypoints[r]
    return rows


def _pose_distance(a: np.ndarray | None, b: np.ndarray | None) -> float:
    """Mean distance between the keypoints two poses both have (inf if none)."""
    if a is None or b is None or a.shape != b.shape:
        return np.inf
    both = (a[:, 2] > 0) & (b[:, 2] > 0)
    return float(np.linalg.norm(a[both, :2] - b[both, :2], axis=1).mean()) if both.any() else np.inf


def pair_labellings(before: AnnotationSet, after: AnnotationSet, b_anns: list, a_anns: list) -> tuple[np.ndarray, str]:
    """Two labellings of the same frames (annotation ids that differ): for each annotation of BEFORE, its
    partner in AFTER (-1 for none), and how they were paired. Images are matched by file name where both
    files give every image one, else by id. People: where both files give track ids, each track of BEFORE is
    matched with one of AFTER (two annotators number their people independently: Hungarian assignment on
    the median distance of their poses over the images both label), and an annotation pairs with its
    matched track's on the same image; the others pair with the nearest pose of their image (Hungarian
    assignment on the mean distance of the keypoints both have)."""
    b_ids, b_names = _image_keys(before, b_anns)
    a_ids, a_names = _image_keys(after, a_anns)
    by_name = None not in b_names and None not in a_names  # a frame's file name outlives its id
    b_keys, a_keys = (b_names, a_names) if by_name else (b_ids, a_ids)
    b_kps, a_kps = _keypoints_of(before, len(b_anns)), _keypoints_of(after, len(a_anns))
    b_tracks, a_tracks = [a.get("track_id") for a in b_anns], [a.get("track_id") for a in a_anns]
    theirs_of: dict = {}
    for j, key in enumerate(a_keys):
        theirs_of.setdefault(key, []).append(j)
    mine_of: dict = {}
    for i, key in enumerate(b_keys):
        mine_of.setdefault(key, []).append(i)
    # every (BEFORE, AFTER) annotation pair on a shared image, with its pose distance
    candidates = [
        (i, j, _pose_distance(b_kps[i], a_kps[j]))
        for key, mine in mine_of.items()
        for i in mine
        for j in theirs_of.get(key, [])
    ]
    partner = np.full(len(b_anns), -1, dtype=np.int64)
    taken = np.zeros(len(a_anns), bool)
    matched = _match_tracks(candidates, b_tracks, a_tracks)
    by_track = 0
    for i, j, d in candidates:
        if matched.get(b_tracks[i], _NONE) == a_tracks[j] and partner[i] < 0 and not taken[j] and np.isfinite(d):
            partner[i], taken[j] = j, True
            by_track += 1
    by_pose = 0
    for key, mine in mine_of.items():
        left = [i for i in mine if partner[i] < 0]
        free = [j for j in theirs_of.get(key, []) if not taken[j]]
        if left and free:
            by_pose += _nearest(left, free, b_kps, a_kps, partner, taken)
    tracks = ", ".join(f"{b!r}={a!r}" for b, a in matched.items())
    people = (
        "; ".join(
            s
            for s in (
                f"matched tracks ({by_track}; BEFORE=AFTER track ids: {tracks})" if by_track else "",
                f"nearest pose ({by_pose})" if by_pose else "",
            )
            if s
        )
        or "no pose in common"
    )
    how = (
        f"paired by image ({'file name' if by_name else 'image id'}) and person, {people}; "
        f"{int((partner >= 0).sum())} of {len(b_anns)} annotation(s) paired"
    )
    return partner, how


_NONE = object()  # no matched track


def _match_tracks(candidates: list, b_tracks: list, a_tracks: list) -> dict:
    """BEFORE's track ids matched one to one with AFTER's, by the median pose distance over their shared images."""
    from scipy.optimize import linear_sum_assignment

    if None in b_tracks or None in a_tracks:
        return {}
    b_ids, a_ids = list(dict.fromkeys(b_tracks)), list(dict.fromkeys(a_tracks))
    b_at, a_at = {t: n for n, t in enumerate(b_ids)}, {t: n for n, t in enumerate(a_ids)}
    apart: dict = {}
    for i, j, d in candidates:
        if np.isfinite(d):
            apart.setdefault((b_at[b_tracks[i]], a_at[a_tracks[j]]), []).append(d)
    if not apart:
        return {}
    cost = np.full((len(b_ids), len(a_ids)), np.inf)
    for (r, c), ds in apart.items():
        cost[r, c] = np.median(ds)
    rows, cols = linear_sum_assignment(np.where(np.isfinite(cost), cost, 1e12))
    return {b_ids[r]: a_ids[c] for r, c in zip(rows, cols) if np.isfinite(cost[r, c])}


def _nearest(left: list, free: list, b_kps: list, a_kps: list, partner: np.ndarray, taken: np.ndarray) -> int:
    """The annotations ``left`` of one image paired with the nearest ``free`` ones of the other file's."""
    from scipy.optimize import linear_sum_assignment

    cost = np.array([[_pose_distance(b_kps[i], a_kps[j]) for j in free] for i in left])
    paired = 0
    for r, c in zip(*linear_sum_assignment(np.where(np.isfinite(cost), cost, 1e12))):
        if np.isfinite(cost[r, c]):
            partner[left[r]], taken[free[c]] = free[c], True
            paired += 1
    return paired


def _distances(apart: list) -> str:
    """The distances between the paired keypoints annotated in both labellings (arrays, px)."""
    d = np.concatenate(apart or [np.zeros(0)])
    if not d.size:
        return "no keypoint annotated in both"
    return (
        f"{d.size} keypoint(s) annotated in both, {np.median(d):.1f} px apart at the median "
        f"(90th percentile {np.percentile(d, 90):.1f} px)"
    )


def compare_files(
    before_path: str | os.PathLike,
    after_path: str | os.PathLike,
    fmt: str | None,
    *,
    images: str | os.PathLike | None = None,
    file_name: str | None = None,
) -> ReportEntry:
    """A report entry for two versions of one file (``jarfix report BEFORE AFTER``): the tracks of BEFORE
    with ``original`` from BEFORE and ``keypoints`` from AFTER (annotations paired by id, else position).
    Raises InputError (naming the file) when the two do not match."""
    before = read(before_path, fmt, images=images)  # fmt None: detected
    after = read(after_path, fmt or (before.format if before.tracks else None), images=images)
    b_path, a_path = str(before_path), str(after_path)
    if not before.tracks and before.style.get("raw") != after.style.get("raw"):  # nothing of it is compared
        before.notes = [n.replace(": copied unchanged", f": differs in {a_path}, not compared") for n in before.notes]
    b_anns, a_anns = _annotation_list(before.document), _annotation_list(after.document)
    relabelled = None
    try:
        partner = _pair_annotations(
            b_anns, a_anns, b_path, a_path, "" if isinstance(after.document, list) else "annotations"
        )
    except Relabelled:
        partner, relabelled = pair_labellings(before, after, b_anns, a_anns)
    rows = _keypoints_of(after, len(a_anns))
    flags, apart = 0, []
    for t in before.tracks:
        new = []
        for r, i in enumerate(t.annotations):
            j = int(partner[i])
            if j < 0:  # no partner in AFTER: not compared
                new.append(t.keypoints[r])
                continue
            kp = rows[j]
            if relabelled is not None and kp is not None and kp.shape == t.keypoints.shape[1:]:
                # a keypoint one labelling has and the other not is not compared
                both = (kp[:, 2] > 0) & (t.keypoints[r, :, 2] > 0)
                apart.append(np.linalg.norm(kp[both, :2] - t.keypoints[r, both, :2], axis=-1))
                kp = np.where(both[:, None], kp, t.keypoints[r])
            if kp is None or kp.shape != t.keypoints.shape[1:]:
                got = "no keypoints" if kp is None else f"{kp.shape[0]} keypoints"
                raise InputError(
                    f"{got}, but annotations[{i}] of {b_path} has {t.keypoints.shape[1]} keypoints",
                    a_path,
                    f"annotations[{j}].keypoints",
                )
            new.append(kp)
        t.original = t.keypoints
        t.keypoints = np.array(new).reshape(t.original.shape)
        moved = np.any(t.keypoints[..., :2] != t.original[..., :2], axis=-1) & (t.original[..., 2] > 0)
        t.reason = np.where(moved, SMOOTHED, UNCHANGED).astype(np.int8)
        flags += int((t.keypoints[..., 2] != t.original[..., 2]).sum())
    if relabelled is not None:
        before.notes.append(f"annotation ids differ: {relabelled}; {_distances(apart)}")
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


def run_report(
    before: str | os.PathLike,
    after: str | os.PathLike,
    fmt: str | None,
    out_dir: str | os.PathLike,
    images_root: str | os.PathLike | None = None,
    images: str | os.PathLike | None = None,
    max_plotted_tracks: int = 12,
) -> dict:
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
