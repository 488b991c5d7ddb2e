"""Benchmark figures, as plain functions on arrays.

Axes: ``xy`` arrays are (T, K, 2) (rows x keypoints x coordinates), masks (T, K) bool,
``frames`` (T,) int frame indices, ``size`` the person size per row (T,) or one number
(max(w, h) of the person box, see :func:`jarfix.research.benchmark.corruption.box_sizes`).
Figures "in % of size" are distances divided by the row's size, times 100.

Two settings:

- corruption of real annotations (no ground truth beyond the original): :func:`restored_share`,
  :func:`damage`, :func:`mean_error`, :func:`lost_keypoints`, :func:`jitter_ratio`,
  :func:`mean_displacement`, and :func:`oks_ap` on whole documents;
- motion capture with exact ground truth: :func:`mpjpe`, :func:`pck`,
  :func:`acceleration_error`, as SmoothNet (Zeng et al., ECCV 2022) reports them for 2D poses
  (pixels, pixels / frame^2, PCK normalised by the person box).
"""

from __future__ import annotations

import contextlib
import copy
import io

import numpy as np

# COCO keypoint OKS sigmas (pycocotools cocoeval.py / COCO keypoint evaluation page), by name.
COCO_SIGMAS = {
    "nose": 0.026,
    "left_eye": 0.025,
    "right_eye": 0.025,
    "left_ear": 0.035,
    "right_ear": 0.035,
    "left_shoulder": 0.079,
    "right_shoulder": 0.079,
    "left_elbow": 0.072,
    "right_elbow": 0.072,
    "left_wrist": 0.062,
    "right_wrist": 0.062,
    "left_hip": 0.107,
    "right_hip": 0.107,
    "left_knee": 0.087,
    "right_knee": 0.087,
    "left_ankle": 0.089,
    "right_ankle": 0.089,
}
# Names COCO lacks. PoseTrack18's head_bottom / head_top take the COCO eye values of their slots,
# as MMPose's posetrack18 dataset_info does; Penn Action's single 'head' point takes the nose's.
EXTRA_SIGMAS = {"head_bottom": 0.025, "head_top": 0.025, "head": 0.026}
DEFAULT_SIGMA = 0.08  # any other name: about the mean of the COCO body sigmas

AP_NAMES = ("AP", "AP50", "AP75", "AP_M", "AP_L", "AR", "AR50", "AR75", "AR_M", "AR_L")


def _size(size, shape) -> np.ndarray:
    """The size broadcast against (T, K)."""
    s = np.asarray(size, float)
    return s[:, None] if s.ndim == 1 else np.broadcast_to(s, shape)


def relative_error(reference: np.ndarray, output: np.ndarray, size) -> np.ndarray:
    """(T, K) distance between the two, divided by the row's size."""
    d = np.linalg.norm(np.asarray(output, float) - np.asarray(reference, float), axis=-1)
    return d / _size(size, d.shape)


def _mean(values: np.ndarray, which: np.ndarray) -> float:
    return float(values[which].mean()) if which.any() else float("nan")


# --------------------------------------------------------------------------- corruption setting


def restored_frames(
    original, output, corrupted, size, tol: float = 0.10, output_mask: np.ndarray | None = None
) -> np.ndarray:
    """(T,) bool, for rows holding a corruption: every corrupted keypoint is back within
    ``tol * size`` of the original (and present in the output). False for clean rows."""
    ok = relative_error(original, output, size) <= tol
    if output_mask is not None:
        ok &= output_mask
    return corrupted.any(axis=1) & (ok | ~corrupted).all(axis=1)


def restored_share(
    original, output, corrupted, size, tol: float = 0.10, output_mask: np.ndarray | None = None
) -> float:
    """Share of corrupted rows restored (see :func:`restored_frames`); NaN without corruption."""
    rows = corrupted.any(axis=1)
    if not rows.any():
        return float("nan")
    return float(restored_frames(original, output, corrupted, size, tol, output_mask)[rows].mean())


def damage(original, output, good, size, tol: float = 0.05) -> float:
    """Share of good keypoints (annotated, not corrupted, and present in the output: pass
    ``mask & ~corrupted & output_mask``) that the method moved by more than ``tol * size``."""
    return _mean(relative_error(original, output, size) > tol, good)


def mean_error(original, output, which, size) -> float:
    """Mean distance to the original over the ``which`` keypoints, in % of size."""
    return 100.0 * _mean(relative_error(original, output, size), which)


def lost_keypoints(original_mask, output_mask) -> int:
    """Annotated keypoints of the original that are missing in the output."""
    return int((np.asarray(original_mask) & ~np.asarray(output_mask)).sum())


def accelerations(xy, mask, frames) -> tuple[np.ndarray, np.ndarray]:
    """Second differences x[t+1] - 2 x[t] + x[t-1] over three consecutive frames (rows across a
    frame gap are left out), (T-2, K, 2), and where they are valid, (T-2, K)."""
    xy = np.asarray(xy, float)
    frames = np.asarray(frames)
    if len(frames) < 3:
        return np.zeros((0,) + xy.shape[1:]), np.zeros((0, xy.shape[1]), bool)
    consecutive = (frames[1:-1] - frames[:-2] == 1) & (frames[2:] - frames[1:-1] == 1)
    valid = consecutive[:, None] & mask[:-2] & mask[1:-1] & mask[2:]
    acc = np.where(valid[..., None], xy[2:] - 2 * xy[1:-1] + xy[:-2], 0.0)
    return acc, valid


def mean_acceleration(xy, mask, frames) -> float:
    """Mean norm of the second difference, px / frame^2, consecutive frames only."""
    acc, valid = accelerations(xy, mask, frames)
    return _mean(np.linalg.norm(acc, axis=-1), valid)


def jitter_ratio(before, after, mask, frames) -> float:
    """Mean acceleration after / before, on the same keypoints and frames (< 1: smoother);
    NaN when there is nothing to compare (no consecutive triple, or no motion before)."""
    b = mean_acceleration(before, mask, frames)
    return mean_acceleration(after, mask, frames) / b if b > 0 else float("nan")


def mean_displacement(before, after, mask, size) -> float:
    """How far the method moved the ``mask`` keypoints on average, in % of size."""
    return mean_error(before, after, mask, size)


# --------------------------------------------------------------------------- motion capture


def mpjpe(pred, gt, mask=None) -> float:
    """Mean per-joint position error, in the unit of the inputs (pixels here)."""
    d = np.linalg.norm(np.asarray(pred, float) - np.asarray(gt, float), axis=-1)
    return _mean(d, np.ones(d.shape, bool) if mask is None else np.asarray(mask))


def pck(pred, gt, size, threshold: float = 0.05, mask=None) -> float:
    """Percentage of correct keypoints: share within ``threshold * size`` of the ground truth."""
    ok = relative_error(gt, pred, size) <= threshold
    return _mean(ok, np.ones(ok.shape, bool) if mask is None else np.asarray(mask))


def acceleration_error(pred, gt, frames, mask=None) -> float:
    """SmoothNet's Accel: mean norm of the difference between predicted and true second
    differences, px / frame^2, over triples of consecutive frames."""
    mask = np.ones(np.shape(gt)[:2], bool) if mask is None else np.asarray(mask)
    ap, valid = accelerations(pred, mask, frames)
    ag, _ = accelerations(gt, mask, frames)
    return _mean(np.linalg.norm(ap - ag, axis=-1), valid)


# --------------------------------------------------------------------------- OKS AP


def oks_sigmas(names) -> np.ndarray:
    """Per keypoint OKS sigma: COCO's by name, :data:`EXTRA_SIGMAS`, else :data:`DEFAULT_SIGMA`."""
    return np.array([COCO_SIGMAS.get(n, EXTRA_SIGMAS.get(n, DEFAULT_SIGMA)) for n in names])


def _clean_annotation(ann: dict, index: int) -> dict | None:
    kp = np.asarray(ann.get("keypoints") or [], float).reshape(-1, 3)
    vis = kp[:, 2] > 0
    if not vis.any():
        return None
    box = ann.get("bbox")
    if not box or len(box) != 4 or box[2] <= 0 or box[3] <= 0:
        lo, hi = kp[vis, :2].min(axis=0), kp[vis, :2].max(axis=0)
        box = [float(lo[0]), float(lo[1]), float(hi[0] - lo[0]), float(hi[1] - lo[1])]
    area = ann.get("area") or float(box[2] * box[3]) or 1.0
    return {
        "id": index + 1,
        "image_id": ann["image_id"],
        "category_id": ann.get("category_id", 1),
        "keypoints": kp.ravel().tolist(),
        "num_keypoints": int(vis.sum()),
        "bbox": [float(b) for b in box],
        "area": float(area),
        "iscrowd": int(ann.get("iscrowd", 0)),
        "score": float(ann.get("score", 1.0)),
    }


def oks_ap(original: dict, output, names=None) -> dict[str, float]:
    """OKS-based AP/AR (pycocotools COCOeval, iouType 'keypoints') of ``output`` (a document
    like ``original`` or a list of annotations) against the ``original`` document as ground
    truth. Annotations without an annotated keypoint are left out on both sides; missing
    ``area``/``bbox``/``num_keypoints`` are computed (area = box w * h, box from the
    keypoints); output annotations score 1 unless they carry a ``score``. ``names`` defaults to
    the keypoint names of the first keypoint category. Returns :data:`AP_NAMES` -> value."""
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    categories = [c for c in original["categories"] if c.get("keypoints")]
    if names is None:
        names = categories[0]["keypoints"]
    cat_ids = {c["id"] for c in categories}
    default_cat = categories[0]["id"]

    def clean(anns):
        out = []
        for ann in anns:
            ann = dict(ann, category_id=ann.get("category_id", default_cat))
            if ann["category_id"] in cat_ids:
                a = _clean_annotation(ann, len(out))
                if a is not None:
                    out.append(a)
        return out

    gt = COCO()
    gt.dataset = {
        "images": [{"id": im["id"]} for im in original["images"]],
        "annotations": clean(original["annotations"]),
        "categories": copy.deepcopy(categories),
    }
    dt_anns = clean(output["annotations"] if isinstance(output, dict) else output)
    with contextlib.redirect_stdout(io.StringIO()):
        gt.createIndex()
        if not dt_anns:
            return {k: 0.0 for k in AP_NAMES}
        dt = gt.loadRes(dt_anns)
        ev = COCOeval(gt, dt, "keypoints")
        ev.params.kpt_oks_sigmas = oks_sigmas(names)
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    return {k: float(v) for k, v in zip(AP_NAMES, ev.stats)}
