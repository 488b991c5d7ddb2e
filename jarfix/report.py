"""The quality report for annotators: what jarfix changed, and how jittery the tracks were before and after.

``write_report`` (or a :class:`ReportBuilder` fed file by file) writes into one folder:

- ``summary.json``: totals for the run and for each file (tracks, poses, keypoints changed by reason,
  outliers and swaps fixed, tracks left unchanged and why) and velocity/acceleration statistics before
  and after, in px/frame and in % of the person's size;
- ``tracks.csv``: one row per file x video x track x keypoint;
- ``changes.csv``: one row per changed keypoint, the largest change first;
- ``report.html``: one self-contained page (plots embedded as PNG, no network) for people to read.

Motion is measured over labelled frames only. PoseTrack labels a dense block and every 4th frame
elsewhere, so consecutive labelled poses can be several frames apart: **velocity** is the displacement
between consecutive labelled poses divided by their frame gap (px/frame); **acceleration**
(x[t+1] - 2 x[t] + x[t-1], px/frame^2) is taken only where three labelled poses are one frame apart,
so sparse stretches add no acceleration samples. Both count only keypoints annotated in every frame
used. Relative values divide by the person's size (max of width and height of the box around the
annotated keypoints as read, Track.person_size(); the mean of the two frames for velocity, the
middle frame for acceleration), the same divisor before and after.

A keypoint counts as changed when its x or y moved by at least half of the last decimal the writer
keeps (exactly what the writer writes back); with ``compare_files`` any difference counts.
"""
from __future__ import annotations

import dataclasses
import html
import json
import os
import warnings
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np
import pandas as pd

from jarfix import archives, files, plots
from jarfix.errors import InputError
from jarfix.tracks import MOVE_TOLERANCE, OUTLIER, REASONS, SMOOTHED, SWAP, UNCHANGED, AnnotationSet, Track

WRITE_TOLERANCE = MOVE_TOLERANCE  # what cocolike.apply_tracks writes back as moved
COMPARED = "changed (compared files)"
NO_REASON = "changed (no reason recorded)"
TABLE_ROWS = 40  # rows of each table in report.html (the CSVs hold everything)
CHANGE_ROWS = 20
MAX_CROPS = 8
MAX_PLOTTED_KEYPOINTS = 3
STAT_KEYS = ("mean", "p95", "max")


@dataclass
class ReportEntry:
    """One annotation file: its tracks hold ``original`` (as read) and ``keypoints`` (corrected)."""

    file_name: str
    annset: AnnotationSet
    excluded: dict = field(default_factory=dict)  # (video, track_id) -> why the track was left unchanged
    compared: bool = False  # original/keypoints come from two files: no reason codes are known
    tolerance: float = WRITE_TOLERANCE


def excluded_from_results(results) -> dict:
    """``excluded`` from pipeline.refine_set's TrackResults: the tracks whose status is 'unchanged: why'."""
    return {(r.video, r.track_id): r.status.split(":", 1)[1].strip()
            for r in results if r.status.startswith("unchanged")}


# --------------------------------------------------------------------------------------------- motion

def motion(xy: np.ndarray, mask: np.ndarray, frames: np.ndarray, size: np.ndarray) -> dict[str, np.ndarray]:
    """Speed ((T-1) x K, px/frame) and |acceleration| ((T-2) x K, px/frame^2), NaN where undefined, and
    both in % of person size (see the module doc)."""
    gap = np.diff(frames).astype(float)
    speed = np.linalg.norm(np.diff(xy, axis=0), axis=-1) / gap[:, None]
    speed[~(mask[1:] & mask[:-1])] = np.nan
    acc = np.linalg.norm(xy[2:] - 2 * xy[1:-1] + xy[:-2], axis=-1)
    run = (gap[1:] == 1) & (gap[:-1] == 1)
    acc[~(mask[2:] & mask[1:-1] & mask[:-2] & run[:, None])] = np.nan
    return {"velocity_px": speed, "velocity_pct": 100 * speed / ((size[1:] + size[:-1]) / 2)[:, None],
            "acceleration_px": acc, "acceleration_pct": 100 * acc / size[1:-1, None]}


def stats(values: np.ndarray) -> dict:
    """mean, 95th percentile and max of the finite values (None when there are none)."""
    v = values[np.isfinite(values)]
    if v.size == 0:
        return {"mean": None, "p95": None, "max": None, "n": 0}
    return {"mean": round(float(v.mean()), 4), "p95": round(float(np.percentile(v, 95)), 4),
            "max": round(float(v.max()), 4), "n": int(v.size)}


def _column_stats(a: np.ndarray) -> dict[str, np.ndarray]:
    """Per keypoint (columns of a (n x K) array with NaNs): mean, p95, max."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns give NaN
        if a.shape[0] == 0:
            nan = np.full(a.shape[1], np.nan)
            return {"mean": nan, "p95": nan, "max": nan}
        return {"mean": np.nanmean(a, 0), "p95": np.nanpercentile(a, 95, axis=0), "max": np.nanmax(a, 0)}


def _plain(v):
    return v.item() if isinstance(v, np.generic) else v


# --------------------------------------------------------------------------------------------- builder

@dataclass
class _Kept:
    """What the report keeps of a changed track for its plots (arrays only, not the document)."""

    file_name: str
    track: Track
    changed: np.ndarray
    images: list[str]


class ReportBuilder:
    """Collects the report file by file (``add``), so that a large run needs no documents in memory,
    then ``write``s it."""

    def __init__(self):
        self.changes: list[pd.DataFrame] = []
        self.keypoint_rows: list[pd.DataFrame] = []
        self.track_rows: list[dict] = []
        self.files: list[dict] = []
        self.samples: dict[str, list[np.ndarray]] = {}  # run-wide motion samples, by "<key>_<when>"
        self.kept: list[_Kept] = []
        self.notes: list[str] = []

    def add(self, entry: ReportEntry | tuple | str, annset: AnnotationSet | None = None,
            excluded: dict | None = None) -> dict:
        """Add one file: a ReportEntry, a (file_name, annset, excluded) tuple, or those three as arguments.
        Returns the file's summary."""
        if isinstance(entry, tuple):
            entry = ReportEntry(*entry)
        elif not isinstance(entry, ReportEntry):
            entry = ReportEntry(str(entry), annset, dict(excluded or {}))
        annset = entry.annset
        doc = annset.document
        annotations = doc if isinstance(doc, list) else doc.get("annotations", [])
        image_names = {} if isinstance(doc, list) else {
            img.get("id"): str(img.get("file_name", "")) for img in doc.get("images", []) if isinstance(img, dict)}
        samples: dict[str, list[np.ndarray]] = {}
        changes, kp_rows, track_rows = [_empty_changes()], [], []
        for track in annset.tracks:
            c, k, t, s = self._add_track(entry, track, annotations, image_names)
            changes.append(c)
            kp_rows.append(k)
            track_rows.append(t)
            for key, v in s.items():
                samples.setdefault(key, []).append(v)
                self.samples.setdefault(key, []).append(v)
        changes = pd.concat([c for c in changes if len(c)] or changes[:1], ignore_index=True)
        self.changes.append(changes)
        self.keypoint_rows.extend(kp_rows)
        self.track_rows.extend(track_rows)
        known = {(t.video, t.track_id) for t in annset.tracks}
        summary = {"file": entry.file_name, **_totals(changes, track_rows, samples),
                   "notes": list(annset.notes) + [f"excluded track {k!r} is not in this file"
                                                  for k in entry.excluded if k not in known]}
        self.files.append(summary)
        return summary

    def _add_track(self, entry: ReportEntry, track: Track, annotations: list, image_names: dict):
        names = list(track.layout.names)
        before, after = track.original, track.keypoints
        mask = before[..., 2] > 0
        diff = after[..., :2] - before[..., :2]
        moved = np.any(np.abs(diff) >= entry.tolerance if entry.tolerance > 0 else diff != 0, axis=-1)
        changed = mask & moved
        size = dataclasses.replace(track, keypoints=before).person_size()
        disp = np.linalg.norm(diff, axis=-1)
        reason = track.reason if track.reason is not None else np.zeros(mask.shape, np.int8)
        labels = np.array([NO_REASON, *REASONS[1:]], dtype=object)
        if entry.compared:
            labels[:] = COMPARED
        status = ("unchanged: " + str(entry.excluded[(track.video, track.track_id)])
                  if (track.video, track.track_id) in entry.excluded else "refined")
        ident = {"file": entry.file_name, "video": _plain(track.video), "track": _plain(track.track_id)}

        rows, ks = np.nonzero(changed)
        anns = [annotations[i] for i in track.annotations] if rows.size else []
        row_images = np.array([image_names.get(a.get("image_id"), "") for a in anns] or [""], dtype=object)
        ann_ids = np.array([_plain(a.get("id", "")) for a in anns] or [""], dtype=object)
        changes = pd.DataFrame({
            **ident, "frame": track.frames[rows].astype(int), "image": row_images[rows] if rows.size else [],
            "annotation_id": ann_ids[rows] if rows.size else [], "keypoint": np.array(names, object)[ks],
            "before_x": before[rows, ks, 0], "before_y": before[rows, ks, 1],
            "after_x": after[rows, ks, 0], "after_y": after[rows, ks, 1],
            "displacement_px": disp[rows, ks], "displacement_pct": 100 * disp[rows, ks] / size[rows],
            "person_size_px": size[rows], "reason": labels[np.clip(reason[rows, ks], 0, len(labels) - 1)],
            "kept_index": len(self.kept) if rows.size else -1,
        })
        if rows.size:
            self.kept.append(_Kept(entry.file_name, track, changed, list(row_images)))

        m_before = motion(before[..., :2], mask, track.frames, size)
        m_after = motion(after[..., :2], mask, track.frames, size)
        per_kp = {**ident, "keypoint": names, "status": status, "poses": len(track),
                  "annotated": mask.sum(0), "changed": changed.sum(0)}
        for code, name in ((SMOOTHED, "smoothed"), (OUTLIER, "outlier"), (SWAP, "swap")):
            per_kp[f"changed_{name}"] = (changed & (reason == code)).sum(0) * (not entry.compared)
        per_kp["changed_other"] = per_kp["changed"] - sum(per_kp[f"changed_{n}"] for n in ("smoothed", "outlier", "swap"))
        per_kp["flagged_not_moved"] = (mask & ~moved & (reason != UNCHANGED)).sum(0)
        cdisp = np.where(changed, disp, np.nan)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            per_kp["disp_mean_px"] = np.nan_to_num(np.nanmean(cdisp, 0)) if len(track) else np.zeros(len(names))
            per_kp["disp_max_px"] = np.nan_to_num(np.nanmax(cdisp, 0)) if len(track) else np.zeros(len(names))
        for key in ("velocity", "acceleration"):
            short = key[:3]
            for when, m in (("before", m_before), ("after", m_after)):
                for stat, v in _column_stats(m[f"{key}_px"]).items():
                    per_kp[f"{short}_{stat}_px_{when}"] = v
                per_kp[f"{short}_p95_pct_{when}"] = _column_stats(m[f"{key}_pct"])["p95"]
        samples = {f"{key}_{when}": m[key][np.isfinite(m[key])]
                   for when, m in (("before", m_before), ("after", m_after)) for key in m}
        swap_frames = int((changed & (reason == SWAP)).any(1).sum()) if not entry.compared else 0
        track_row = {
            **ident, "status": status, "poses": len(track), "changed": int(changed.sum()),
            "outliers": int((changed & (reason == OUTLIER)).sum()) * (not entry.compared),
            "swap_frames": swap_frames,
            "max_disp_px": float(disp[changed].max()) if rows.size else 0.0,
            "max_disp_pct": float(np.nanmax(changes["displacement_pct"], initial=0)) if rows.size else 0.0,
            "vel_p95_px_before": stats(samples["velocity_px_before"])["p95"],
            "vel_p95_px_after": stats(samples["velocity_px_after"])["p95"],
            "kept_index": len(self.kept) - 1 if rows.size else -1,
        }
        return changes, pd.DataFrame(per_kp), track_row, samples

    # ------------------------------------------------------------------------------------------ output

    def summary(self) -> dict:
        changes = pd.concat(self.changes, ignore_index=True) if self.changes else _empty_changes()
        run = {"files": len(self.files), **_totals(changes, self.track_rows, self.samples)}
        return {"run": run, "files": self.files, "notes": self.notes,
                "definitions": {
                    "changed": "x or y moved (by at least the writer's rounding, or any difference for "
                               "compared files); only annotated keypoints (v > 0) count",
                    "swaps_fixed": "frames (poses) in which at least one keypoint was changed for a left/right swap",
                    "velocity": "distance between consecutive labelled poses of a track / their frame gap (px/frame)",
                    "acceleration": "|x[t+1] - 2 x[t] + x[t-1]| where three labelled poses are one frame apart "
                                    "(px/frame^2); sparse stretches give none",
                    "pct": "relative to the person's size as read: max(width, height) of the box around the "
                           "annotated keypoints, in %",
                }}

    def write(self, out_dir: str | os.PathLike, images_root: str | os.PathLike | None = None,
              max_plotted_tracks: int = 12) -> dict:
        """Write summary.json, tracks.csv, changes.csv and report.html into ``out_dir``; returns the summary."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        summary = self.summary()
        changes = pd.concat(self.changes, ignore_index=True) if self.changes else _empty_changes()
        changes = changes.sort_values(["displacement_px", "file", "frame"], ascending=[False, True, True],
                                      kind="stable", ignore_index=True)
        keypoints = (pd.concat(self.keypoint_rows, ignore_index=True) if self.keypoint_rows else pd.DataFrame())
        changes.drop(columns="kept_index").to_csv(out / "changes.csv", index=False, float_format="%.3f")
        keypoints.to_csv(out / "tracks.csv", index=False, float_format="%.4f")
        with open(out / "summary.json", "w") as f:
            json.dump(summary, f, indent=2, default=str)
            f.write("\n")
        page = _html(summary, changes, pd.DataFrame(self.track_rows), self.kept, images_root, max_plotted_tracks)
        (out / "report.html").write_text(page, encoding="utf-8")
        return summary


def write_report(entries: Iterable[ReportEntry | tuple], out_dir: str | os.PathLike,
                 images_root: str | os.PathLike | None = None, max_plotted_tracks: int = 12) -> dict:
    """The report over ``entries`` (ReportEntry, or (file_name, annset, excluded) tuples) into ``out_dir``."""
    builder = ReportBuilder()
    for entry in entries:
        builder.add(entry)
    return builder.write(out_dir, images_root, max_plotted_tracks)


def _empty_changes() -> pd.DataFrame:
    cols = ["file", "video", "track", "frame", "image", "annotation_id", "keypoint", "before_x", "before_y",
            "after_x", "after_y", "displacement_px", "displacement_pct", "person_size_px", "reason", "kept_index"]
    return pd.DataFrame({c: pd.Series(dtype=float if c.startswith(("before", "after", "disp", "person")) else object)
                         for c in cols})


def _totals(changes: pd.DataFrame, track_rows: list[dict], samples: dict[str, list[np.ndarray]]) -> dict:
    unchanged = [r for r in track_rows if r["status"] != "refined"]
    why: dict[str, int] = {}
    for r in unchanged:
        key = r["status"].split(":", 1)[1].strip()
        why[key] = why.get(key, 0) + 1
    pooled = {k: np.concatenate(v) if v else np.zeros(0) for k, v in samples.items()}
    motion_stats = {
        key: {when: {unit: stats(pooled.get(f"{key}_{unit}_{when}", np.zeros(0))) for unit in ("px", "pct")}
              for when in ("before", "after")}
        for key in ("velocity", "acceleration")}
    return {
        "tracks": len(track_rows), "poses": int(sum(r["poses"] for r in track_rows)),
        "keypoints_changed": int(len(changes)),
        "changed_by_reason": {str(k): int(v) for k, v in changes["reason"].value_counts().sort_index().items()},
        "outliers_fixed": int(sum(r["outliers"] for r in track_rows)),
        "swaps_fixed": int(sum(r["swap_frames"] for r in track_rows)),
        "tracks_changed": int(sum(r["changed"] > 0 for r in track_rows)),
        "tracks_unchanged": len(unchanged), "unchanged_why": why,
        "unchanged_tracks": [{"video": r["video"], "track": r["track"], "why": r["status"].split(":", 1)[1].strip()}
                             for r in unchanged],
        "displacement_px": stats(changes["displacement_px"].to_numpy(float)),
        "displacement_pct": stats(changes["displacement_pct"].to_numpy(float)),
        **motion_stats,
    }


# --------------------------------------------------------------------------------------------- compare

def _adapter(fmt: str):
    if fmt == "posetrack":
        from jarfix.adapters import posetrack as adapter
    elif fmt == "coco":
        from jarfix.adapters import coco as adapter
    else:
        raise InputError(f"unknown format {fmt!r} (posetrack or coco)")
    return adapter


def _annotation_list(doc) -> list:
    return doc if isinstance(doc, list) else doc.get("annotations", [])


def _pair_annotations(before: list, after: list, before_path: str, after_path: str) -> np.ndarray:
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
    return np.arange(len(before))


def compare_files(before_path: str | os.PathLike, after_path: str | os.PathLike, fmt: str, *,
                  images: str | os.PathLike | None = None, file_name: str | None = None) -> ReportEntry:
    """A report entry for two versions of one file (``jarfix report BEFORE AFTER``): the tracks of BEFORE
    with ``original`` from BEFORE and ``keypoints`` from AFTER (annotations paired by id, else position).
    Raises InputError (naming the file) when the two do not match."""
    adapter = _adapter(fmt)
    before = adapter.read(before_path, images=images)
    after = adapter.read(after_path, images=images)
    b_path, a_path = str(before_path), str(after_path)
    b_anns, a_anns = _annotation_list(before.document), _annotation_list(after.document)
    partner = _pair_annotations(b_anns, a_anns, b_path, a_path)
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


def run_report(before: str | os.PathLike, after: str | os.PathLike, fmt: str, out_dir: str | os.PathLike,
               images_root: str | os.PathLike | None = None, images: str | os.PathLike | None = None,
               max_plotted_tracks: int = 12) -> dict:
    """``jarfix report BEFORE AFTER --out DIR``: two files, two folders or two archives compared."""
    builder = ReportBuilder()
    with ExitStack() as stack:
        b_root = stack.enter_context(_opened(Path(before)))
        a_root = stack.enter_context(_opened(Path(after)))
        for name, b, a in pair_files(b_root, a_root):
            shown = name if b_root == Path(before) else f"{before}:{name}"
            try:
                builder.add(compare_files(b, a, fmt, images=images, file_name=shown))
            except InputError as e:  # name the archive member, not the temporary folder
                if b_root != Path(before) and e.file in (str(b), str(a)):
                    e.file = f"{before if e.file == str(b) else after}:{name}"
                raise
    return builder.write(out_dir, images_root, max_plotted_tracks)


# --------------------------------------------------------------------------------------------- HTML

CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:24px;color:#222;max-width:1240px}
h1{font-size:22px}h2{font-size:18px;margin-top:32px;border-bottom:1px solid #ddd}h3{font-size:14px}
table{border-collapse:collapse;font-size:12px;margin:8px 0}
th,td{border:1px solid #ddd;padding:3px 7px;text-align:right}th{background:#f3f3f3}
td.t,th.t{text-align:left}img{max-width:100%;display:block;margin:6px 0}
.crops{display:flex;flex-wrap:wrap;gap:12px}.crops figure{margin:0;width:280px}
.crops img{height:300px;width:auto;max-width:280px;object-fit:contain}figcaption{font-size:11px;color:#444;overflow-wrap:anywhere}
td.t{max-width:330px;overflow-wrap:anywhere}
.note{color:#555;font-size:12px}.before{color:#d62728;font-weight:bold}.after{color:#2ca02c;font-weight:bold}
"""


def _esc(v) -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return ""
    if isinstance(v, (float, np.floating)):
        return html.escape(f"{v:.4g}" if abs(v) < 1e4 else f"{v:.0f}")
    return html.escape(str(_plain(v)))


def _table(df: pd.DataFrame, text_cols: tuple[str, ...] = ()) -> str:
    if df.empty:
        return "<p class='note'>none</p>"
    cls = ["t" if c in text_cols else "" for c in df.columns]
    head = "".join(f"<th class='{k}'>{html.escape(str(c))}</th>" for c, k in zip(df.columns, cls))
    body = "".join("<tr>" + "".join(f"<td class='{k}'>{_esc(v)}</td>" for v, k in zip(row, cls)) + "</tr>"
                   for row in df.itertuples(index=False))
    return f"<table><tr>{head}</tr>{body}</table>"


def _capped(df: pd.DataFrame, what: str, text_cols: tuple[str, ...], rows: int = TABLE_ROWS,
            total: int | None = None) -> str:
    total = len(df) if total is None else total
    more = f"<p class='note'>{total - rows} more {what} in the CSVs.</p>" if total > rows else ""
    return _table(df.head(rows), text_cols) + more


def _change_table(changes: pd.DataFrame) -> pd.DataFrame:
    """The first (largest) changes, formatted for reading."""
    c = changes.head(CHANGE_ROWS)

    def xy(x, y):
        return [f"{a:.1f}, {b:.1f}" for a, b in zip(c[x], c[y])]

    return pd.DataFrame({"file": c["file"], "track": c["track"], "frame": c["frame"],
                         "frame image": [os.path.basename(str(v)) for v in c["image"]],
                         "keypoint": c["keypoint"], "before x, y": xy("before_x", "before_y"),
                         "after x, y": xy("after_x", "after_y"), "moved (px)": c["displacement_px"],
                         "moved (% size)": c["displacement_pct"], "reason": c["reason"]})


def _motion_table(run: dict) -> pd.DataFrame:
    rows = []
    for key, unit_name in (("velocity", "px/frame"), ("acceleration", "px/frame²")):
        for unit, label in (("px", unit_name), ("pct", "% of person size")):
            b, a = run[key]["before"][unit], run[key]["after"][unit]
            rows.append({"measure": f"{key} ({label})", "samples": b["n"],
                         **{f"{s} before": b[s] for s in STAT_KEYS}, **{f"{s} after": a[s] for s in STAT_KEYS}})
    return pd.DataFrame(rows)


def _img(fig, alt: str, photo: bool = False) -> str:
    return f"<img alt='{html.escape(alt, quote=True)}' src='{plots.data_uri(fig, photo)}'>"


def _track_plot(k: _Kept, title: str) -> str:
    t, changed = k.track, k.changed
    disp = np.where(changed, np.linalg.norm(t.keypoints[..., :2] - t.original[..., :2], axis=-1), 0)
    top = np.lexsort((-changed.sum(0), -disp.max(0)))[:MAX_PLOTTED_KEYPOINTS]  # largest change first
    top = top[changed[:, top].any(0)]
    fig = plots.track_figure(t.frames, t.original[:, top, :2], t.keypoints[:, top, :2], t.original[:, top, 2] > 0,
                             changed[:, top], [t.layout.names[i] for i in top], title)
    return _img(fig, title)


def _crops(changes: pd.DataFrame, kept: list[_Kept], images_root) -> str:
    if images_root is None or changes.empty:
        return ""
    frames = (changes.groupby(["kept_index", "frame"], sort=False)["displacement_px"].sum()
              .sort_values(ascending=False, kind="stable"))
    out, tried = [], 0
    for (i, frame), total in frames.items():
        if len(out) >= MAX_CROPS or tried >= 4 * MAX_CROPS:
            break
        k = kept[int(i)]
        r = int(np.searchsorted(k.track.frames, frame))
        path = Path(images_root) / k.images[r]
        tried += 1
        if not k.images[r] or not path.is_file():
            continue
        t = k.track
        fig = plots.crop_figure(path, t.original[r, :, :2], t.keypoints[r, :, :2], t.original[r, :, 2] > 0,
                                k.changed[r], t.layout.skeleton)
        if fig is not None:
            caption = (f"{k.file_name}, video {t.video}, track {t.track_id}, frame {frame} ({k.images[r]}): "
                       f"{int(k.changed[r].sum())} keypoint(s), {total:.0f} px in all")
            out.append(f"<figure>{_img(fig, caption, photo=True)}<figcaption>{html.escape(caption)}"
                       "</figcaption></figure>")
    if not out:
        return (f"<h2>Frames</h2><p class='note'>No frame image found below {html.escape(str(images_root))} "
                "for the most-changed frames.</p>")
    return ("<h2>Most-changed frames</h2><p class='note'>Keypoints <span class='before'>before</span> and "
            "<span class='after'>after</span>; the arrows show the changes.</p>"
            f"<div class='crops'>{''.join(out)}</div>")


def _html(summary: dict, changes: pd.DataFrame, tracks: pd.DataFrame, kept: list[_Kept], images_root,
          max_plotted_tracks: int) -> str:
    run = summary["run"]
    totals = pd.DataFrame([{
        "files": run["files"], "tracks": run["tracks"], "poses": run["poses"],
        "keypoints changed": run["keypoints_changed"], "outliers fixed": run["outliers_fixed"],
        "swaps fixed (frames)": run["swaps_fixed"], "tracks changed": run["tracks_changed"],
        "tracks left unchanged": run["tracks_unchanged"],
        "median disp. (px)": float(changes["displacement_px"].median()) if len(changes) else None,
        "max disp. (px)": run["displacement_px"]["max"]}])
    reasons = pd.DataFrame(list(run["changed_by_reason"].items()), columns=["reason", "keypoints"])
    why = pd.DataFrame(list(run["unchanged_why"].items()), columns=["why left unchanged", "tracks"])
    file_table = pd.DataFrame([{
        "file": f["file"], "tracks": f["tracks"], "poses": f["poses"], "changed": f["keypoints_changed"],
        "outliers": f["outliers_fixed"], "swaps (frames)": f["swaps_fixed"], "unchanged tracks": f["tracks_unchanged"],
        "vel. p95 before (px/frame)": f["velocity"]["before"]["px"]["p95"],
        "vel. p95 after": f["velocity"]["after"]["px"]["p95"]} for f in summary["files"]])
    if len(file_table):
        file_table = file_table.sort_values("changed", ascending=False, kind="stable")
    worst = tracks.sort_values(["changed", "max_disp_px"], ascending=False, kind="stable") if len(tracks) else tracks
    worst_changed = worst[worst["changed"] > 0] if len(worst) else worst
    shown = worst_changed.drop(columns="kept_index").rename(columns={
        "max_disp_px": "max disp. (px)", "max_disp_pct": "max disp. (%)", "swap_frames": "swaps (frames)",
        "vel_p95_px_before": "vel. p95 before", "vel_p95_px_after": "vel. p95 after"}) if len(worst) else worst
    text = ("file", "video", "track", "status")
    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>jarfix report</title>",
        f"<style>{CSS}</style></head><body><h1>jarfix quality report</h1>",
        "<p class='note'>Everything here is also in <code>summary.json</code>, <code>tracks.csv</code> (per keypoint "
        "of each track) and <code>changes.csv</code> (every changed keypoint, largest first), next to this file.</p>",
        "<h2>Summary</h2>", _table(totals), _table(reasons, ("reason",)),
        "<h2>Jitter: velocity and acceleration, before and after</h2>", _table(_motion_table(run), ("measure",)),
        f"<p class='note'>{html.escape(summary['definitions']['velocity'])}; acceleration: "
        f"{html.escape(summary['definitions']['acceleration'])}. Relative values: "
        f"{html.escape(summary['definitions']['pct'])}.</p>",
        "<h2>Files, most changes first</h2>", _capped(file_table, "files", ("file",)),
        "<h2>Tracks with the most changes</h2>", _capped(shown, "tracks", text),
    ]
    if len(why):
        parts += ["<h2>Tracks left unchanged</h2>", _table(why, ("why left unchanged",))]
    notes = summary["notes"] + [f"{f['file']}: {n}" for f in summary["files"] for n in f["notes"]]
    if notes:
        parts += ["<h2>Notes</h2><ul>", *(f"<li>{html.escape(n)}</li>" for n in notes[:TABLE_ROWS]), "</ul>"]
    if len(changes):
        parts += ["<h2>Displacements</h2>",
                  _img(plots.histogram_figure(changes["displacement_px"].to_numpy(float),
                                              changes["displacement_pct"].to_numpy(float)), "displacement histogram"),
                  "<h2>Largest changes</h2>", _capped(_change_table(changes), "changed keypoints",
                                                      text + ("frame image", "keypoint", "reason", "before x, y",
                                                              "after x, y"), CHANGE_ROWS, len(changes))]
        plotted = worst_changed.head(max_plotted_tracks)
        parts += [f"<h2>Trajectories and velocities of the {len(plotted)} most-changed track(s)</h2>",
                  "<p class='note'>Per keypoint (the most-changed ones): x and y over frames <span class='before'>"
                  "before</span> and <span class='after'>after</span>, changed points circled; then the velocity "
                  "components (y axis of positions points up in the image).</p>"]
        for row in plotted.itertuples(index=False):
            title = f"{row.file} | video {row.video} | track {row.track}: {row.changed} keypoints changed"
            parts.append(_track_plot(kept[int(row.kept_index)], title))
        parts.append(_crops(changes, kept, images_root))
    else:
        parts.append("<h2>Changes</h2><p>No keypoint was changed.</p>")
    parts.append("</body></html>")
    return "\n".join(parts)
