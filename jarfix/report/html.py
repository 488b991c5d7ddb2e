"""report.html: one self-contained page (plots embedded as PNG, no network), rendered from the Jinja2
template templates/report.html; this module prepares its tables, plots and crops."""

from __future__ import annotations

import html
import os
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources

import jinja2
import numpy as np
import pandas as pd

from jarfix.batch import files
from jarfix.errors import shown
from jarfix.report import plots
from jarfix.report.statistics import plain
from jarfix.tracks import Track

TABLE_ROWS = 40  # rows of each table in report.html (the CSVs hold everything)
CHANGE_ROWS = 20
MAX_CROPS = 8
MAX_PLOTTED_KEYPOINTS = 3
STAT_KEYS = ("mean", "p95", "max")
FLAG_NOTE = (
    "mode flag: nothing was applied: the changes listed are those fix mode would make; "
    "the files were written unchanged"
)  # summary.json's first note and the page's banner


@dataclass
class Kept:
    """What the report keeps of a changed track for its plots (arrays only, not the document)."""

    file_name: str
    track: Track
    changed: np.ndarray
    images: list[str]


def _cell(v) -> str:
    """A table cell's text: numbers to 4 significant digits, nothing for missing values."""
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return ""
    if isinstance(v, (float, np.floating)):
        return f"{v:.4g}" if abs(v) < 1e4 else f"{v:.0f}"
    return str(plain(v))


@dataclass
class Table:
    """A table for the template: (header, class) pairs, rows of (text, class) cells (None: no rows),
    and how many more rows are only in the CSVs."""

    head: list[tuple[str, str]]
    rows: list[list[tuple[str, str]]] | None
    more: int = 0
    what: str = ""


def _table(
    df: pd.DataFrame, text_cols: tuple[str, ...] = (), rows: int | None = None, what: str = "", total: int | None = None
) -> Table:
    """``df`` for the template; with ``rows``, its first rows only (the rest are counted as more)."""
    total = len(df) if total is None else total
    more = total - rows if rows is not None and total > rows else 0
    if rows is not None:
        df = df.head(rows)
    if df.empty:
        return Table([], None, more, what)
    cls = ["t" if c in text_cols else "" for c in df.columns]
    return Table(
        [(str(c), k) for c, k in zip(df.columns, cls)],
        [[(_cell(v), k) for v, k in zip(row, cls)] for row in df.itertuples(index=False)],
        more,
        what,
    )


def _change_table(changes: pd.DataFrame) -> pd.DataFrame:
    """The first (largest) changes, formatted for reading."""
    c = changes.head(CHANGE_ROWS)

    def xy(x, y):
        return [f"{a:.1f}, {b:.1f}" for a, b in zip(c[x], c[y])]

    return pd.DataFrame(
        {
            "file": c["file"],
            "track": c["track"],
            "frame": c["frame"],
            "frame image": [os.path.basename(str(v)) for v in c["image"]],
            "keypoint": c["keypoint"],
            "before x, y": xy("before_x", "before_y"),
            "after x, y": xy("after_x", "after_y"),
            "moved (px)": c["displacement_px"],
            "moved (% size)": c["displacement_pct"],
            "reason": c["reason"],
        }
    )


def _motion_table(run: dict) -> pd.DataFrame:
    rows = []
    for key, unit_name in (("velocity", "px/frame"), ("acceleration", "px/frame²")):
        for unit, label in (("px", unit_name), ("pct", "% of person size")):
            b, a = run[key]["before"][unit], run[key]["after"][unit]
            rows.append(
                {
                    "measure": f"{key} ({label})",
                    "samples": b["n"],
                    **{f"{s} before": b[s] for s in STAT_KEYS},
                    **{f"{s} after": a[s] for s in STAT_KEYS},
                }
            )
    return pd.DataFrame(rows)


@dataclass
class Image:
    alt: str
    src: str  # a data: URI


def _img(fig, alt: str, photo: bool = False) -> Image:
    return Image(alt, plots.data_uri(fig, photo))


def _track_plot(k: Kept, title: str) -> Image:
    t, changed = k.track, k.changed
    disp = np.where(changed, np.linalg.norm(t.keypoints[..., :2] - t.original[..., :2], axis=-1), 0)
    top = np.lexsort((-changed.sum(0), -disp.max(0)))[:MAX_PLOTTED_KEYPOINTS]  # largest change first
    top = top[changed[:, top].any(0)]
    fig = plots.track_figure(
        t.frames,
        t.original[:, top, :2],
        t.keypoints[:, top, :2],
        t.original[:, top, 2] > 0,
        changed[:, top],
        [t.layout.names[i] for i in top],
        title,
    )
    return _img(fig, title)


def _crops(changes: pd.DataFrame, kept: list[Kept], images_root, notes: list[str]) -> list[Image] | None:
    """Crops of the most-changed frames (None: no images root given, or nothing changed); the frames left
    out for their name (outside ``images_root``) or their size are said in ``notes``."""
    if images_root is None or changes.empty:
        return None
    frames = (
        changes.groupby(["kept_index", "frame"], sort=False)["displacement_px"]
        .sum()
        .sort_values(ascending=False, kind="stable")
    )
    out, tried, outside, large = [], 0, [], []
    for (i, frame), total in frames.items():
        if len(out) >= MAX_CROPS or tried >= 4 * MAX_CROPS:
            break
        k = kept[int(i)]
        r = int(np.searchsorted(k.track.frames, frame))
        tried += 1
        path = files.below(images_root, k.images[r]) if k.images[r] else None
        if k.images[r] and path is None:
            outside.append(k.images[r])
        if path is None or not path.is_file():
            continue
        t = k.track
        try:
            fig = plots.crop_figure(
                path,
                t.original[r, :, :2],
                t.keypoints[r, :, :2],
                t.original[r, :, 2] > 0,
                k.changed[r],
                t.layout.skeleton,
            )
        except plots.ImageTooLarge as e:
            large.append(f"{k.images[r]} ({e})")
            continue
        if fig is not None:
            caption = (
                f"{k.file_name}, video {t.video}, track {t.track_id}, frame {frame} ({k.images[r]}): "
                f"{int(k.changed[r].sum())} keypoint(s), {total:.0f} px in all"
            )
            out.append(_img(fig, caption, photo=True))
    if outside:
        notes.append(
            f"{len(outside)} frame image(s) named outside {images_root} (an absolute path, or one that "
            f"climbs out with ..) not shown (first: {outside[0]})"
        )
    if large:
        notes.append(f"{len(large)} frame image(s) too large to crop, not shown (first: {large[0]})")
    return out


def page(
    summary: dict, changes: pd.DataFrame, tracks: pd.DataFrame, kept: list[Kept], images_root, max_plotted_tracks: int
) -> str:
    run = summary["run"]
    totals = pd.DataFrame(
        [
            {
                "files": run["files"],
                "tracks": run["tracks"],
                "poses": run["poses"],
                "keypoints changed": run["keypoints_changed"],
                "outliers fixed": run["outliers_fixed"],
                "swaps fixed (frames)": run["swaps_fixed"],
                "tracks changed": run["tracks_changed"],
                "tracks left unchanged": run["tracks_unchanged"],
                "median disp. (px)": float(changes["displacement_px"].median()) if len(changes) else None,
                "max disp. (px)": run["displacement_px"]["max"],
            }
        ]
    )
    reasons = pd.DataFrame(list(run["changed_by_reason"].items()), columns=["reason", "keypoints"])
    why = pd.DataFrame(list(run["unchanged_why"].items()), columns=["why left unchanged", "tracks"])
    file_table = pd.DataFrame(
        [
            {
                "file": f["file"],
                "tracks": f["tracks"],
                "poses": f["poses"],
                "changed": f["keypoints_changed"],
                "outliers": f["outliers_fixed"],
                "swaps (frames)": f["swaps_fixed"],
                "unchanged tracks": f["tracks_unchanged"],
                "vel. p95 before (px/frame)": f["velocity"]["before"]["px"]["p95"],
                "vel. p95 after": f["velocity"]["after"]["px"]["p95"],
            }
            for f in summary["files"]
        ]
    )
    if len(file_table):
        file_table = file_table.sort_values("changed", ascending=False, kind="stable")
    worst = tracks.sort_values(["changed", "max_disp_px"], ascending=False, kind="stable") if len(tracks) else tracks
    worst_changed = worst[worst["changed"] > 0] if len(worst) else worst
    shown = (
        worst_changed.drop(columns="kept_index").rename(
            columns={
                "max_disp_px": "max disp. (px)",
                "max_disp_pct": "max disp. (%)",
                "swap_frames": "swaps (frames)",
                "vel_p95_px_before": "vel. p95 before",
                "vel_p95_px_after": "vel. p95 after",
            }
        )
        if len(worst)
        else worst
    )
    text = ("file", "video", "track", "status")
    applied = summary.get("applied", True)
    notes = [n for n in summary["notes"] if applied or n != FLAG_NOTE]  # not applied: the banner says it
    notes += [f"{f['file']}: {n}" for f in summary["files"] for n in f["notes"]]
    context = {
        "banner": None if applied else FLAG_NOTE,
        "definitions": summary["definitions"],
        "notes": notes[:TABLE_ROWS],
        "totals": _table(totals),
        "reasons": _table(reasons, ("reason",)),
        "motion": _table(_motion_table(run), ("measure",)),
        "file_table": _table(file_table, ("file",), TABLE_ROWS, "files"),
        "tracks": _table(shown, text, TABLE_ROWS, "tracks"),
        "why": _table(why, ("why left unchanged",)) if len(why) else None,
        "changed": bool(len(changes)),
        "images_root": str(images_root),
    }
    if len(changes):
        plotted = worst_changed.head(max_plotted_tracks)
        context.update(
            histogram=_img(
                plots.histogram_figure(
                    changes["displacement_px"].to_numpy(float), changes["displacement_pct"].to_numpy(float)
                ),
                "displacement histogram",
            ),
            largest=_table(
                _change_table(changes),
                text + ("frame image", "keypoint", "reason", "before x, y", "after x, y"),
                CHANGE_ROWS,
                "changed keypoints",
                len(changes),
            ),
            plots=[
                _track_plot(
                    kept[int(row.kept_index)],
                    f"{row.file} | video {row.video} | track {row.track}: {row.changed} keypoints changed",
                )
                for row in plotted.itertuples(index=False)
            ],
            crops=_crops(changes, kept, images_root, context["notes"]),
        )
    return _template().render(context)


@lru_cache(maxsize=1)
def _template() -> jinja2.Template:
    # Escaping is explicit (the esc filter, html.escape) where text goes into the page: every value of
    # the context is plain text, and the data: URIs of the images need none.
    env = jinja2.Environment(autoescape=False, trim_blocks=True, lstrip_blocks=True, undefined=jinja2.StrictUndefined)
    env.filters["esc"] = lambda text: html.escape(shown(text))  # names from the input: control characters too
    return env.from_string(
        resources.files("jarfix.report").joinpath("templates", "report.html").read_text(encoding="utf-8")
    )
