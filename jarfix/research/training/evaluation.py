"""What scripts/train.py and scripts/compare_models.py share: error in degrees², the Savitzky-Golay
reference, batched forward passes, and real limb-angle tracks from ../shared/data (needs torch)."""

from __future__ import annotations

import glob
import json
import os
from pathlib import Path

import numpy as np
import torch
from scipy.signal import savgol_filter

DATA = Path(os.environ.get("JARFIX_DATA", Path(__file__).resolve().parents[4] / "shared" / "data"))
RAD2 = (180 / np.pi) ** 2
SG_GRID = [(w, o) for w in (5, 7, 9, 11, 15, 21, 31) for o in (1, 2, 3) if o < w - 1]


def odd_at_most(w, n):
    return min(w, n if n % 2 else n - 1)


def mse_deg2(a, b, mask=None):
    d = (np.asarray(a, float) - np.asarray(b, float)) ** 2 * RAD2
    return float(d[mask].mean() if mask is not None else d.mean())


def savgol(x, window, order):
    return savgol_filter(x, window, order, axis=-1, mode="interp")


def pick_savgol(noisy, clean):
    """The Savitzky-Golay (window, order) of SG_GRID with the lowest MSE on a validation set."""
    scores = {(w, o): mse_deg2(savgol(noisy, w, o), clean) for w, o in SG_GRID}
    return min(scores, key=scores.get), scores


def predict_windows(model, x, obs, device="cpu", batch=2048):
    out = []
    with torch.inference_mode():
        for i in range(0, len(x), batch):
            out.append(
                model(
                    torch.from_numpy(x[i : i + batch]).to(device),
                    torch.from_numpy(obs[i : i + batch].astype(np.float32)).to(device),
                )
                .cpu()
                .numpy()
            )
    return np.concatenate(out)


def limb_angles(xy, vis, edges):
    """(T, K, 2), (T, K) -> per edge (parent, child): unwrapped atan2 of child-parent, observed mask."""
    out = []
    for a, b in edges:
        v = xy[:, b] - xy[:, a]
        ok = vis[:, a] & vis[:, b] & (np.hypot(v[:, 0], v[:, 1]) > 1e-6)
        ang = np.full(len(xy), np.nan)
        if ok.sum() >= 2:
            ang[ok] = np.unwrap(np.arctan2(v[ok, 1], v[ok, 0]))
        out.append((ang, ok))
    return out


def angles_via_module(xy, vis, layout):
    """Limb angles from jarfix.angles (absolute kind) if that module is importable, else None."""
    try:
        from jarfix.angles.decomposition import decompose
        from jarfix.angles.skeleton import build_tree
    except Exception:
        return None
    dec = decompose(xy, vis, build_tree(layout), kind="absolute")
    return [(dec.angles[:, i], dec.angle_mask[:, i]) for i in range(dec.angles.shape[1])]


def real_angle_tracks(kind="penn", data=DATA, min_len=20, use_module=True):
    """List of (angles (T,), observed (T,)) absolute limb angle tracks from the shared real data."""
    tracks = []
    if kind == "penn":
        files = sorted(glob.glob(str(data / "penn_action" / "dev" / "*.json")))
    else:
        files = sorted(glob.glob(str(data / "bonn_posetrack18" / kind / "*.json")))
    for f in files:
        doc = json.loads(Path(f).read_text())
        cat = doc["categories"][0]
        from jarfix.tracks import Layout

        layout = Layout.from_category(cat)
        edges = [(a - 1, b - 1) for a, b in cat["skeleton"]]
        if kind == "penn":
            edges = [(a, b) for a, b in edges if (a, b) not in ((1, 2), (7, 8))]  # keep limbs
        else:
            edges = [(a, b) for a, b in edges if a > 0 and b > 0 and a not in (3, 4) and b not in (3, 4)]
        images = sorted(doc["images"], key=lambda im: im.get("frame_id", im["id"]))
        order = {im["id"]: i for i, im in enumerate(images)}
        labeled = np.array([im.get("is_labeled", True) for im in images])
        k = len(cat["keypoints"])
        by_track = {}
        for ann in doc["annotations"]:
            if ann.get("keypoints") and ann["image_id"] in order:
                by_track.setdefault(ann.get("track_id", 0), []).append(ann)
        for anns in by_track.values():
            rows = np.array([order[a["image_id"]] for a in anns])
            lo, hi = rows.min(), rows.max() + 1
            xy = np.zeros((hi - lo, k, 2))
            vis = np.zeros((hi - lo, k), bool)
            kp = np.array([a["keypoints"] for a in anns], float).reshape(len(anns), k, 3)
            xy[rows - lo] = kp[..., :2]
            vis[rows - lo] = kp[..., 2] > 0
            vis &= labeled[lo:hi, None]
            if hi - lo < min_len:
                continue
            limbs = angles_via_module(xy, vis, layout) if use_module else None
            for ang, ok in limbs if limbs is not None else limb_angles(xy, vis, edges):
                if ok.sum() >= min_len:
                    tracks.append((ang, ok))
    return tracks


def refine_by_length(model, seqs, obs, stride, device):
    """refine_angles on a list of 1-D tracks, batching tracks of equal length together."""
    from jarfix.refine.windows import refine_angles

    out = [None] * len(seqs)
    lengths = np.array([len(a) for a in seqs])
    for L in np.unique(lengths):
        idx = np.flatnonzero(lengths == L)
        r = refine_angles(
            np.stack([seqs[i] for i in idx]),
            None if obs is None else np.stack([obs[i] for i in idx]),
            model=model,
            stride=stride,
            device=device,
        )
        for j, i in enumerate(idx):
            out[i] = r.angles[j]
    return out
