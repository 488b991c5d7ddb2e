"""The quality report for annotators: what jarfix changed, and how jittery the tracks were before and after.

A :class:`ReportBuilder`, fed file by file, writes into one folder:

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

The builder is told the run's ``mode``: ``fix`` (default) and ``smooth`` wrote the changes listed;
``flag`` wrote the files unchanged, so the changes listed are those fix mode would make (the summary
says ``"applied": false``, the page says so at the top and every judged track reads ``flagged``);
``compare`` is ``jarfix report`` (two versions of the files, jarfix.report.compare).
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from jarfix.adapters.jsonio import write_text_atomic
from jarfix.errors import shown
from jarfix.report.html import FLAG_NOTE, Kept, page
from jarfix.report.statistics import column_stats, motion, plain, stats
from jarfix.tracks import (
    MOVE_TOLERANCE,
    OUTLIER,
    REASONS,
    SMOOTHED,
    SWAP,
    UNCHANGED,
    AnnotationSet,
    Outcome,
    Track,
    TrackStatus,
)

REPORT_FILES = ("summary.json", "tracks.csv", "changes.csv", "report.html")  # what ReportBuilder.write writes
WRITE_TOLERANCE = MOVE_TOLERANCE  # what jarfix.adapters.writeback writes back as moved
COMPARED = "changed (compared files)"
NO_REASON = "changed (no reason recorded)"
SAME = "no keypoint differs (compared files)"  # why a track of two compared files is unchanged
MODES = ("fix", "smooth", "flag", "compare")


@dataclass
class ReportEntry:
    """One annotation file: its tracks hold ``original`` (as read) and ``keypoints`` (corrected)."""

    file_name: str
    annset: AnnotationSet
    excluded: dict = field(default_factory=dict)  # (video, track_id) -> why the track was left unchanged
    compared: bool = False  # original/keypoints come from two files: no reason codes are known
    tolerance: float = WRITE_TOLERANCE


def excluded_from_results(results) -> dict:
    """``excluded`` from pipeline.refine_tracks' TrackResults: why each track left unchanged was."""
    return {(r.video, r.track_id): r.status.why for r in results if r.status.outcome is Outcome.UNCHANGED}


class ReportBuilder:
    """Collects the report file by file (``add``), so that a large run needs no documents in memory,
    then ``write``s it."""

    def __init__(self, mode: str = "fix"):
        """``mode``: the run's --mode (``fix``, ``smooth`` or ``flag``: nothing written changed), or
        ``compare`` for ``jarfix report``."""
        if mode not in MODES:
            raise ValueError(f"unknown report mode {mode!r}; choose from {', '.join(MODES)}")
        self.mode = mode
        self.changes: list[pd.DataFrame] = []
        self.keypoint_rows: list[pd.DataFrame] = []
        self.track_rows: list[dict] = []
        self.files: list[dict] = []
        self.samples: dict[str, list[np.ndarray]] = {}  # run-wide motion samples, by "<key>_<when>"
        self.kept: list[Kept] = []
        self.notes: list[str] = []

    def add(
        self, entry: ReportEntry | tuple | str, annset: AnnotationSet | None = None, excluded: dict | None = None
    ) -> dict:
        """Add one file: a ReportEntry, a (file_name, annset, excluded) tuple, or those three as arguments.
        Returns the file's summary."""
        if isinstance(entry, tuple):
            entry = ReportEntry(*entry)
        elif not isinstance(entry, ReportEntry):
            entry = ReportEntry(str(entry), annset, dict(excluded or {}))
        annset = entry.annset
        doc = annset.document
        annotations = doc if isinstance(doc, list) else doc.get("annotations", [])
        images = annset.images if annset.images is not None else [] if isinstance(doc, list) else doc.get("images", [])
        image_names = {img.get("id"): str(img.get("file_name", "")) for img in images if isinstance(img, dict)}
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
        summary = {
            "file": entry.file_name,
            **_totals(changes, track_rows, samples),
            "notes": list(annset.notes)
            + [f"excluded track {k!r} is not in this file" for k in entry.excluded if k not in known],
        }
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
        if (track.video, track.track_id) in entry.excluded:
            status = TrackStatus(Outcome.UNCHANGED, str(entry.excluded[(track.video, track.track_id)]).strip())
        elif entry.compared and not changed.any():
            status = TrackStatus(Outcome.UNCHANGED, SAME)
        else:
            status = TrackStatus(Outcome.FLAGGED if self.mode == "flag" else Outcome.REFINED)
        ident = {"file": entry.file_name, "video": plain(track.video), "track": plain(track.track_id)}

        rows, ks = np.nonzero(changed)
        anns = [annotations[i] for i in track.annotations] if rows.size else []
        row_images = np.array([image_names.get(a.get("image_id"), "") for a in anns] or [""], dtype=object)
        ann_ids = np.array([plain(a.get("id", "")) for a in anns] or [""], dtype=object)
        changes = pd.DataFrame(
            {
                **ident,
                "frame": track.frames[rows].astype(int),
                "image": row_images[rows] if rows.size else [],
                "annotation_id": ann_ids[rows] if rows.size else [],
                "keypoint": np.array(names, object)[ks],
                "before_x": before[rows, ks, 0],
                "before_y": before[rows, ks, 1],
                "after_x": after[rows, ks, 0],
                "after_y": after[rows, ks, 1],
                "displacement_px": disp[rows, ks],
                "displacement_pct": 100 * disp[rows, ks] / size[rows],
                "person_size_px": size[rows],
                "reason": labels[np.clip(reason[rows, ks], 0, len(labels) - 1)],
                "kept_index": len(self.kept) if rows.size else -1,
            }
        )
        if rows.size:
            self.kept.append(Kept(entry.file_name, track, changed, list(row_images)))

        m_before = motion(before[..., :2], mask, track.frames, size)
        m_after = motion(after[..., :2], mask, track.frames, size)
        per_kp = {
            **ident,
            "keypoint": names,
            "status": str(status),
            "poses": len(track),
            "annotated": mask.sum(0),
            "changed": changed.sum(0),
        }
        for code, name in ((SMOOTHED, "smoothed"), (OUTLIER, "outlier"), (SWAP, "swap")):
            per_kp[f"changed_{name}"] = (changed & (reason == code)).sum(0) * (not entry.compared)
        per_kp["changed_other"] = per_kp["changed"] - sum(
            per_kp[f"changed_{n}"] for n in ("smoothed", "outlier", "swap")
        )
        per_kp["flagged_not_moved"] = (mask & ~moved & (reason != UNCHANGED)).sum(0)
        cdisp = np.where(changed, disp, np.nan)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            per_kp["disp_mean_px"] = np.nan_to_num(np.nanmean(cdisp, 0)) if len(track) else np.zeros(len(names))
            per_kp["disp_max_px"] = np.nan_to_num(np.nanmax(cdisp, 0)) if len(track) else np.zeros(len(names))
        for key in ("velocity", "acceleration"):
            short = key[:3]
            for when, m in (("before", m_before), ("after", m_after)):
                for stat, v in column_stats(m[f"{key}_px"]).items():
                    per_kp[f"{short}_{stat}_px_{when}"] = v
                per_kp[f"{short}_p95_pct_{when}"] = column_stats(m[f"{key}_pct"])["p95"]
        samples = {
            f"{key}_{when}": m[key][np.isfinite(m[key])]
            for when, m in (("before", m_before), ("after", m_after))
            for key in m
        }
        swap_frames = int((changed & (reason == SWAP)).any(1).sum()) if not entry.compared else 0
        track_row = {
            **ident,
            "status": status,
            "poses": len(track),
            "changed": int(changed.sum()),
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
        notes = ([FLAG_NOTE] if self.mode == "flag" else []) + list(self.notes)
        return {
            "mode": self.mode,
            "applied": self.mode != "flag",
            "run": run,
            "files": self.files,
            "notes": notes,
            "definitions": {
                "mode": "the run's --mode (fix, smooth, flag), or compare for jarfix report",
                "applied": "whether the changes listed are in the files written: false for --mode flag, "
                "where they are those fix mode would make and the files were written unchanged",
                "changed": "x or y moved (by at least the writer's rounding, or any difference for "
                "compared files); only annotated keypoints (v > 0) count",
                "swaps_fixed": "frames (poses) in which at least one keypoint was changed for a left/right swap",
                "velocity": "distance between consecutive labelled poses of a track / their frame gap (px/frame)",
                "acceleration": "|x[t+1] - 2 x[t] + x[t-1]| where three labelled poses are one frame apart "
                "(px/frame^2); sparse stretches give none",
                "pct": "relative to the person's size as read: max(width, height) of the box around the "
                "annotated keypoints, in %",
            },
        }

    def write(
        self, out_dir: str | os.PathLike, images_root: str | os.PathLike | None = None, max_plotted_tracks: int = 12
    ) -> dict:
        """Write summary.json, tracks.csv, changes.csv and report.html into ``out_dir``; returns the summary."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        summary = self.summary()
        changes = pd.concat(self.changes, ignore_index=True) if self.changes else _empty_changes()
        changes = changes.sort_values(
            ["displacement_px", "file", "frame"], ascending=[False, True, True], kind="stable", ignore_index=True
        )
        keypoints = pd.concat(self.keypoint_rows, ignore_index=True) if self.keypoint_rows else pd.DataFrame()
        # each file atomically (jarfix.adapters.jsonio.write_text_atomic): a full disk names it and leaves no part of it
        write_text_atomic(
            out / "changes.csv", csv_cells(changes.drop(columns="kept_index")).to_csv(index=False, float_format="%.3f")
        )
        write_text_atomic(out / "tracks.csv", csv_cells(keypoints).to_csv(index=False, float_format="%.4f"))
        write_text_atomic(out / "summary.json", json.dumps(summary, indent=2, default=str) + "\n")
        html = page(summary, changes, pd.DataFrame(self.track_rows), self.kept, images_root, max_plotted_tracks)
        write_text_atomic(out / "report.html", html)
        return summary


FORMULA_START = ("=", "+", "-", "@")  # a cell a spreadsheet would run as a formula (a leading tab or CR: shown escapes)
_NUMBER = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?")


def _csv_cell(value):
    if not isinstance(value, str):
        return value
    text = shown(value)  # names from the input: control characters escaped, undecodable bytes shown as \xff
    return "'" + text if text.startswith(FORMULA_START) and not _NUMBER.fullmatch(text) else text


def csv_cells(df: pd.DataFrame) -> pd.DataFrame:
    """``df`` with its text cells safe in a spreadsheet: one that would start a formula (=, +, -, @) gets a
    leading ', control characters are escaped; numbers (negative coordinates) stay numbers."""
    text = [c for c in df.columns if pd.api.types.is_string_dtype(df[c].dtype)]  # object or str columns
    return df.assign(**{c: df[c].map(_csv_cell) for c in text}) if text else df


def _empty_changes() -> pd.DataFrame:
    cols = [
        "file",
        "video",
        "track",
        "frame",
        "image",
        "annotation_id",
        "keypoint",
        "before_x",
        "before_y",
        "after_x",
        "after_y",
        "displacement_px",
        "displacement_pct",
        "person_size_px",
        "reason",
        "kept_index",
    ]
    return pd.DataFrame(
        {c: pd.Series(dtype=float if c.startswith(("before", "after", "disp", "person")) else object) for c in cols}
    )


def _totals(changes: pd.DataFrame, track_rows: list[dict], samples: dict[str, list[np.ndarray]]) -> dict:
    unchanged = [r for r in track_rows if r["status"].outcome is Outcome.UNCHANGED]  # not flagged ones
    why: dict[str, int] = {}
    for r in unchanged:
        key = r["status"].why
        why[key] = why.get(key, 0) + 1
    pooled = {k: np.concatenate(v) if v else np.zeros(0) for k, v in samples.items()}
    motion_stats = {
        key: {
            when: {unit: stats(pooled.get(f"{key}_{unit}_{when}", np.zeros(0))) for unit in ("px", "pct")}
            for when in ("before", "after")
        }
        for key in ("velocity", "acceleration")
    }
    return {
        "tracks": len(track_rows),
        "poses": int(sum(r["poses"] for r in track_rows)),
        "keypoints_changed": int(len(changes)),
        "changed_by_reason": {str(k): int(v) for k, v in changes["reason"].value_counts().sort_index().items()},
        "outliers_fixed": int(sum(r["outliers"] for r in track_rows)),
        "swaps_fixed": int(sum(r["swap_frames"] for r in track_rows)),
        "tracks_changed": int(sum(r["changed"] > 0 for r in track_rows)),
        "tracks_unchanged": len(unchanged),
        "unchanged_why": why,
        "unchanged_tracks": [{"video": r["video"], "track": r["track"], "why": r["status"].why} for r in unchanged],
        "displacement_px": stats(changes["displacement_px"].to_numpy(float)),
        "displacement_pct": stats(changes["displacement_pct"].to_numpy(float)),
        **motion_stats,
    }
