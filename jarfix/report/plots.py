"""Figures of the quality report, rendered off-screen (Agg) into PNG data URIs for one self-contained HTML.

Matplotlib's ``Figure`` is used directly, without pyplot: no global backend state, nothing left open.
Colours are the same everywhere: before (as read) red, after (corrected) green.
"""

from __future__ import annotations

import base64
import io
import os
import warnings

import numpy as np
from matplotlib.figure import Figure

from jarfix.errors import shown
from jarfix.settings import MAX_IMAGE_PIXELS

BEFORE, AFTER = "#d62728", "#2ca02c"
DPI = 80


def data_uri(fig: Figure, photo: bool = False) -> str:
    """The figure as a base64 ``data:`` URI: PNG with a 256-colour palette (line plots stay sharp and
    small), or JPEG for ``photo`` (frame crops)."""
    from PIL import Image

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, facecolor="white")
    im = Image.open(io.BytesIO(buf.getvalue())).convert("RGB")
    out = io.BytesIO()
    if photo:
        im.save(out, "JPEG", quality=85)
    else:
        im.quantize(256, method=Image.Quantize.MEDIANCUT).save(out, "PNG", optimize=True)
    kind = "jpeg" if photo else "png"
    return f"data:image/{kind};base64," + base64.b64encode(out.getvalue()).decode("ascii")


def track_figure(
    frames: np.ndarray,
    before: np.ndarray,
    after: np.ndarray,
    mask: np.ndarray,
    changed: np.ndarray,
    names: list[str],
    title: str,
) -> Figure:
    """One row per keypoint (names: their order in ``before``/``after``, T x k x 2): x and y over frames
    before and after, changed points circled, and the velocity components before and after (as in Fig. 9
    of the JAR paper). Velocity is the difference between labelled frames divided by the frame gap; a
    sample with no sample next to it (a keypoint annotated in two consecutive poses only, or between
    gaps) is drawn as a marker, and a keypoint with none says so in its velocity panels."""
    rows = len(names)
    height = 2.3 * rows + 0.9
    fig = Figure(figsize=(15, height))
    fig.subplots_adjust(left=0.06, right=0.99, bottom=0.5 / height, top=1 - 0.4 / height, wspace=0.3, hspace=0.1)
    axes = fig.subplots(rows, 4, squeeze=False, sharex=True)
    gap = np.diff(frames).astype(float)
    legend = None  # the first velocity panel with samples holds the velocity legend
    for r, name in enumerate(names):
        m, c = mask[:, r], changed[:, r]
        for col, axis in enumerate("xy"):
            ax = axes[r, col]
            ax.plot(frames[m], before[m, r, col], ".-", color=BEFORE, lw=2.2, ms=4, alpha=0.55, label="before")
            ax.plot(frames[m], after[m, r, col], ".-", color=AFTER, lw=1.1, ms=2.5, label="after")
            ax.plot(frames[c], before[c, r, col], "o", mfc="none", mec=BEFORE, ms=8, mew=1.5, label="changed")
            ax.set_ylabel(f"{shown(name)}\n{axis} (px)", parse_math=False)  # a name is text, never mathtext
            if axis == "y":
                ax.invert_yaxis()  # image y grows downwards: up on the plot is up in the frame
        ok = m[1:] & m[:-1]
        lone = ok & ~np.r_[False, ok[:-1]] & ~np.r_[ok[1:], False]  # no sample either side: no line to draw
        for col, axis in enumerate("xy"):
            ax = axes[r, 2 + col]
            for xy, colour, lw, alpha, label in (
                (before, BEFORE, 2.2, 0.55, "before"),
                (after, AFTER, 1.1, 1, "after"),
            ):
                v = np.where(ok, np.diff(xy[:, r, col]) / gap, np.nan)
                ax.plot(frames[1:], v, "-", color=colour, lw=lw, alpha=alpha, label=label)
                ax.plot(frames[1:][lone], v[lone], "o", color=colour, ms=7 if label == "before" else 4, alpha=alpha)
            if not ok.any():
                ax.text(
                    0.5,
                    0.5,
                    f"no velocity: {shown(name)} is not annotated\nin two consecutive poses",
                    ha="center",
                    va="center",
                    transform=ax.transAxes,
                    fontsize=9,
                    color="0.35",
                    parse_math=False,
                )
                ax.set_yticks([])
            else:
                legend = ax if legend is None else legend
                ax.axhline(0, color="0.7", lw=0.6)
            ax.set_ylabel(f"v{axis} (px/frame)")
    for ax in axes[-1]:
        ax.set_xlabel("frame")
    for ax in axes.ravel():
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=8)
    axes[0, 0].legend(fontsize=8, loc="best")
    if legend is not None:
        legend.legend(fontsize=8, loc="best")
    fig.suptitle(shown(title), fontsize=11, y=1 - 0.1 / height, va="top", parse_math=False)
    return fig


def histogram_figure(disp_px: np.ndarray, disp_pct: np.ndarray) -> Figure:
    """Histograms of the displacement of the changed keypoints, in pixels and in % of person size."""
    fig = Figure(figsize=(11, 3.2))
    fig.subplots_adjust(left=0.07, right=0.99, bottom=0.16, top=0.96, wspace=0.22)
    axes = fig.subplots(1, 2)
    for ax, values, label in (
        (axes[0], disp_px, "displacement (px)"),
        (axes[1], disp_pct, "displacement (% of person size)"),
    ):
        values = values[np.isfinite(values)]
        ax.hist(values, bins=40, color=AFTER, edgecolor="white")
        ax.set_yscale("log")
        ax.set_xlabel(label)
        ax.set_ylabel("changed keypoints")
        ax.grid(alpha=0.3)
    return fig


class ImageTooLarge(Exception):
    """A frame image over MAX_IMAGE_PIXELS: not decoded (a decompression bomb, or a scan no report needs)."""


def crop_figure(
    image_path: str | os.PathLike,
    before: np.ndarray,
    after: np.ndarray,
    mask: np.ndarray,
    changed: np.ndarray,
    skeleton,
    margin: float = 0.25,
) -> Figure | None:
    """The frame around the person, keypoints before (red) and after (green), an arrow per changed
    keypoint. None when the image cannot be read; ImageTooLarge over MAX_IMAGE_PIXELS."""
    from PIL import Image

    with warnings.catch_warnings():  # PIL warns from 89 megapixels and refuses from twice that; ours decides
        warnings.simplefilter("ignore", Image.DecompressionBombWarning)
        try:
            with Image.open(image_path) as im:  # reads the header: nothing decoded yet
                if im.width * im.height > MAX_IMAGE_PIXELS:
                    raise ImageTooLarge(f"{im.width}x{im.height} pixels, more than the limit of {MAX_IMAGE_PIXELS:,}")
                im = im.convert("RGB")
                pts = np.concatenate([before[mask], after[mask]])
                lo, hi = pts.min(0), pts.max(0)
                pad = margin * max(float((hi - lo).max()), 40.0)
                box = (
                    max(0, int(lo[0] - pad)),
                    max(0, int(lo[1] - pad)),
                    min(im.width, int(hi[0] + pad) + 1),
                    min(im.height, int(hi[1] + pad) + 1),
                )
                if box[2] <= box[0] or box[3] <= box[1]:
                    return None
                crop = np.asarray(im.crop(box))
        except Image.DecompressionBombError:  # over twice PIL's limit, so over ours too: refused at the header
            raise ImageTooLarge(f"more than the limit of {MAX_IMAGE_PIXELS:,} pixels") from None
        except (OSError, ValueError):
            return None
    # the view: the crop, widened only where keypoints lie outside the image
    x0, y0 = min(box[0], lo[0] - 8), min(box[1], lo[1] - 8)
    x1, y1 = max(box[2], hi[0] + 8), max(box[3], hi[1] + 8)
    fig = Figure(figsize=(3.2, 3.2 * min(max((y1 - y0) / (x1 - x0), 0.6), 1.8)))
    ax = fig.add_axes((0, 0, 1, 1))
    ax.imshow(crop, extent=(box[0], box[2], box[3], box[1]))
    for a, b in skeleton:
        if mask[a] and mask[b]:
            ax.plot(*after[[a, b]].T, "-", color=AFTER, lw=1, alpha=0.7)
    ax.plot(*before[mask & ~changed].T, "o", color=AFTER, ms=3)
    for k in np.flatnonzero(changed):
        ax.annotate("", after[k], before[k], arrowprops=dict(arrowstyle="->", color="yellow", lw=1.2))
    ax.plot(*before[changed].T, "o", color=BEFORE, ms=7, mec="white", mew=0.8, label="before")
    ax.plot(*after[changed].T, "o", color=AFTER, ms=7, mec="white", mew=0.8, label="after")
    ax.set_xlim(x0, x1)
    ax.set_ylim(y1, y0)
    ax.set_axis_off()
    ax.legend(fontsize=7, loc="lower right", framealpha=0.8)
    return fig
