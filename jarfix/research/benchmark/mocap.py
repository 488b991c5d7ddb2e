"""Clean motion capture seen by virtual cameras: 2D tracks with exact ground truth.

The CMU motion-capture trials retargeted to a CC rig (``shared/data/mocap_cmu_bvh``: 60 fps,
frame 0 skipped) are read with a small BVH parser (:func:`parse_bvh`; forward kinematics
vectorised over frames in :func:`forward_kinematics`), mapped to the COCO-17 keypoints
(:func:`coco_keypoints`), and projected by seeded random pinhole cameras (:func:`random_camera`,
:func:`project`) into 1920x1080 images with the person 300-600 px tall (less where the subject
travels far: over the 32 clips the median person size is 170-580 px, 360 px typical).
:func:`detector_noise` then adds what a detector does: Gaussian jitter per joint (COCO's OKS
sigmas times the person size) plus the outliers and swaps of :mod:`jarfix.research.benchmark.corruption`.

No BVH library is used: the PyPI ones are either object-per-frame (slow) or pull in plotting
stacks, and a BVH file is a small text format.
"""

from __future__ import annotations

import dataclasses
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from jarfix.numerics.trajectory import running_median
from jarfix.research.benchmark.corruption import DEFAULT_PROTOCOL, Corruption, corrupt_tracks
from jarfix.research.benchmark.metrics import COCO_SIGMAS
from jarfix.tracks import COCO17, COCO_SKELETON, Layout, Track

COCO_LAYOUT = Layout(COCO17, COCO_SKELETON)
FPS = 60.0
DATA = Path(__file__).resolve().parents[4] / "shared" / "data" / "mocap_cmu_bvh"

# COCO name -> CC rig joint (CC's L/R are the character's own left/right, like COCO's)
CC_JOINTS = {
    "left_shoulder": "CC_Base_L_Upperarm",
    "right_shoulder": "CC_Base_R_Upperarm",
    "left_elbow": "CC_Base_L_Forearm",
    "right_elbow": "CC_Base_R_Forearm",
    "left_wrist": "CC_Base_L_Hand",
    "right_wrist": "CC_Base_R_Hand",
    "left_hip": "CC_Base_L_Thigh",
    "right_hip": "CC_Base_R_Thigh",
    "left_knee": "CC_Base_L_Calf",
    "right_knee": "CC_Base_R_Calf",
    "left_ankle": "CC_Base_L_Foot",
    "right_ankle": "CC_Base_R_Foot",
    "left_eye": "CC_Base_L_Eye",
    "right_eye": "CC_Base_R_Eye",
}
HEAD, NECK = "CC_Base_Head", "CC_Base_NeckTwist01"


@dataclass
class BVH:
    """A parsed BVH file. Joints are in file order (a parent before its children); End Sites are
    joints named ``<parent>_End`` without channels."""

    names: list[str]
    parents: np.ndarray  # (J,), -1 for the root
    offsets: np.ndarray  # (J, 3)
    channels: list[list[str]]  # per joint, e.g. ["Xposition", ..., "Zrotation", ...]
    motion: np.ndarray  # (F, total channels)
    frame_time: float


def parse_bvh(text: str) -> BVH:
    """Parse the text of a BVH file (HIERARCHY and MOTION sections)."""
    tokens = text.split()
    names, parents, offsets, channels = [], [], [], []
    stack: list[int] = []
    i = 0
    pending: int | None = None  # the joint whose "{" comes next
    while i < len(tokens):
        tok = tokens[i]
        if tok in ("ROOT", "JOINT"):
            pending = len(names)
            names.append(tokens[i + 1])
            parents.append(stack[-1] if stack else -1)
            offsets.append(np.zeros(3))
            channels.append([])
            i += 2
        elif tok == "End":  # "End Site"
            pending = len(names)
            names.append(names[stack[-1]] + "_End")
            parents.append(stack[-1])
            offsets.append(np.zeros(3))
            channels.append([])
            i += 2
        elif tok == "{":
            stack.append(pending)
            i += 1
        elif tok == "}":
            stack.pop()
            i += 1
        elif tok == "OFFSET":
            offsets[stack[-1]] = np.array(tokens[i + 1 : i + 4], float)
            i += 4
        elif tok == "CHANNELS":
            n = int(tokens[i + 1])
            channels[stack[-1]] = tokens[i + 2 : i + 2 + n]
            i += 2 + n
        elif tok == "MOTION":
            break
        else:
            i += 1  # HIERARCHY, "Site"
    if i >= len(tokens):
        raise ValueError("no MOTION section")
    n_frames = int(tokens[i + 2])  # MOTION Frames: n Frame Time: dt
    frame_time = float(tokens[i + 5])
    n_channels = sum(len(c) for c in channels)
    values = np.array(tokens[i + 6 : i + 6 + n_frames * n_channels], float)
    if len(values) != n_frames * n_channels:
        raise ValueError(f"expected {n_frames} frames of {n_channels} channels")
    return BVH(names, np.array(parents), np.array(offsets), channels, values.reshape(n_frames, n_channels), frame_time)


def _rotation(axis: str, degrees: np.ndarray) -> np.ndarray:
    """(F, 3, 3) rotations about the x, y or z axis."""
    a = np.radians(degrees)
    c, s = np.cos(a), np.sin(a)
    one, zero = np.ones_like(a), np.zeros_like(a)
    rows = {
        "X": [[one, zero, zero], [zero, c, -s], [zero, s, c]],
        "Y": [[c, zero, s], [zero, one, zero], [-s, zero, c]],
        "Z": [[c, -s, zero], [s, c, zero], [zero, zero, one]],
    }[axis]
    return np.moveaxis(np.array(rows), -1, 0)


def forward_kinematics(bvh: BVH) -> np.ndarray:
    """World positions of all joints, (F, J, 3). A joint's local transform is its OFFSET
    (plus any position channels) and its rotation channels composed in file order
    (``Zrotation Yrotation Xrotation`` -> Rz @ Ry @ Rx, the BVH convention)."""
    F = len(bvh.motion)
    J = len(bvh.names)
    pos = np.zeros((F, J, 3))
    rot = np.zeros((F, J, 3, 3))
    col = 0
    for j in range(J):
        local_t = np.broadcast_to(bvh.offsets[j], (F, 3)).copy()
        local_r = np.broadcast_to(np.eye(3), (F, 3, 3)).copy()
        for name in bvh.channels[j]:
            v = bvh.motion[:, col]
            col += 1
            axis, kind = name[0].upper(), name[1:].lower()
            if kind == "position":
                local_t[:, "XYZ".index(axis)] += v
            else:
                local_r = local_r @ _rotation(axis, v)
        p = bvh.parents[j]
        if p < 0:
            pos[:, j], rot[:, j] = local_t, local_r
        else:
            pos[:, j] = pos[:, p] + np.einsum("fij,fj->fi", rot[:, p], local_t)
            rot[:, j] = rot[:, p] @ local_r
    return pos


def coco_keypoints(positions: np.ndarray, names: list[str]) -> np.ndarray:
    """(F, 17, 3) COCO keypoints from CC rig joint positions (F, J, 3). Eyes, shoulders, elbows,
    wrists, hips, knees and ankles are rig joints (the eye joints are the eyeball centres). The
    rig has no nose or ears; they are placed from the head frame (up: neck -> head joint;
    side: right eye -> left eye; forward: perpendicular to both) in units of the eye distance
    d (about 6.5 cm): nose 0.5 d ahead of and 0.6 d below the eyes' midpoint, each ear 0.7 d
    outwards, 1.2 d behind and 0.2 d below its eye (proportions of an average head)."""
    index = {n: i for i, n in enumerate(names)}
    out = np.zeros(positions.shape[:1] + (17, 3))
    for k, name in enumerate(COCO17):
        if name in CC_JOINTS:
            out[:, k] = positions[:, index[CC_JOINTS[name]]]
    left, right = out[:, COCO17.index("left_eye")], out[:, COCO17.index("right_eye")]
    d = np.linalg.norm(left - right, axis=-1, keepdims=True)
    up = _unit(positions[:, index[HEAD]] - positions[:, index[NECK]])
    side = _unit(left - right)
    side = _unit(side - up * np.sum(side * up, -1, keepdims=True))
    forward = np.cross(side, up)  # right-handed: left x up = forward
    out[:, COCO17.index("nose")] = (left + right) / 2 + d * (0.5 * forward - 0.6 * up)
    out[:, COCO17.index("left_ear")] = left + d * (0.7 * side - 1.2 * forward - 0.2 * up)
    out[:, COCO17.index("right_ear")] = right + d * (-0.7 * side - 1.2 * forward - 0.2 * up)
    return out


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


# --------------------------------------------------------------------------- cameras


@dataclass
class Camera:
    """A pinhole camera: x_cam = R @ (X - center); pixel = f * x_cam[:2] / x_cam[2] + principal."""

    R: np.ndarray  # (3, 3) rows: image right, image down, viewing direction
    center: np.ndarray  # (3,)
    focal: float
    principal: np.ndarray  # (2,)
    image_size: tuple[int, int] = (1920, 1080)


def project(points: np.ndarray, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (..., 2) and depth (...) of world points (..., 3)."""
    cam = (points - camera.center) @ camera.R.T
    depth = cam[..., 2]
    return camera.focal * cam[..., :2] / depth[..., None] + camera.principal, depth


def up_axis(keypoints: np.ndarray) -> np.ndarray:
    """The world's up direction: the mean hips -> shoulders direction, snapped to an axis."""
    hips = keypoints[:, [11, 12]].mean(axis=1)
    shoulders = keypoints[:, [5, 6]].mean(axis=1)
    d = (shoulders - hips).mean(axis=0)
    up = np.zeros(3)
    up[np.argmax(np.abs(d))] = np.sign(d[np.argmax(np.abs(d))])
    return up


def random_camera(
    keypoints: np.ndarray,
    rng: np.random.Generator,
    image_size=(1920, 1080),
    height_px=(300.0, 600.0),
    focal_px=(1000.0, 2200.0),
    pitch_deg=(-5.0, 20.0),
) -> Camera:
    """A camera aimed at the subject's mean position (F, 17, 3 world keypoints) from a random yaw
    all around, a slight pitch (positive: looking down), a focal length drawn from
    ``focal_px``, at the distance that makes the subject's median head-to-foot extent
    ``height_px`` tall (drawn uniformly; the extent runs from the ankles to the eyes). The
    camera then backs off, making the person smaller, until the subject never comes closer
    than 3/4 of that distance and the whole clip stays in the image."""
    up = up_axis(keypoints)
    stature = max(float(np.median(np.ptp(keypoints @ up, axis=1))), 1e-6)
    focal = rng.uniform(*focal_px)
    distance = focal * stature / rng.uniform(*height_px)
    yaw, pitch = rng.uniform(0, 2 * np.pi), np.radians(rng.uniform(*pitch_deg))

    a = np.eye(3)[np.argmin(np.abs(up))]  # a horizontal reference axis
    b = np.cross(up, a)
    horizontal = np.cos(yaw) * a + np.sin(yaw) * b  # from the camera towards the subject
    view = _unit(np.cos(pitch) * horizontal - np.sin(pitch) * up)
    right = _unit(np.cross(view, up))
    R = np.stack([right, np.cross(view, right), view])  # image right, image down, forward

    target = keypoints.reshape(-1, 3).mean(axis=0)
    nearest = ((keypoints.reshape(-1, 3) - target) @ view).min()  # < 0: towards the camera
    distance = max(distance, 4 * -nearest)
    principal = np.array(image_size, float) / 2
    camera = Camera(R, target - distance * view, focal, principal, tuple(image_size))
    for _ in range(30):  # back off until the whole clip is in the image
        xy, _ = project(keypoints, camera)
        if (xy >= 0).all() and (xy <= principal * 2).all():
            break
        distance *= 1.1
        camera.center = target - distance * view
    return camera


# --------------------------------------------------------------------------- tracks


def bvh_files(folder: str | Path = DATA) -> list[Path]:
    return sorted(Path(folder).glob("*.bvh"))


def clip_keypoints(path: str | Path, skip_frames: int = 1) -> np.ndarray:
    """(F, 17, 3) world COCO keypoints (cm, y up for the CC files) of one BVH file, without its
    first ``skip_frames`` (frame 0 is documented as a T-pose; in these files it is an ordinary
    pose, continuous with frame 1, and is skipped all the same)."""
    bvh = parse_bvh(Path(path).read_text())
    return coco_keypoints(forward_kinematics(bvh), bvh.names)[skip_frames:]


def glitches(world: np.ndarray, window: int = 9, threshold: float = 0.08) -> np.ndarray:
    """(F, 17) bool: keypoints more than ``threshold`` statures off their running median over
    ``window`` frames. These are the retargeting glitches of the CC files (a knee flipping away
    for 1-4 frames, in some dance clips: about 0.03 % of all keypoints); smooth fast motion stays
    well below (none flagged in the walk, run, jump and swordplay clips)."""
    up = up_axis(world)
    stature = max(float(np.median(np.ptp(world @ up, axis=1))), 1e-6)
    med = running_median(world, window)
    return np.linalg.norm(world - med, axis=-1) > threshold * stature


def mocap_tracks(
    paths=None, seed: int = 0, cameras: int = 1, max_frames: int | None = None, image_size=(1920, 1080)
) -> list[Track]:
    """Clean 2D tracks: every BVH file (default: all of the shared folder) seen by ``cameras``
    seeded random cameras (camera c of a file depends on the seed and the file name only).
    ``video`` is "<file stem>/cam<i>", frames count from 0 at 60 fps,
    keypoints annotated (v = 2) except :func:`glitches` (v = 0, coordinates 0: no trustworthy
    ground truth there), ``annotations`` are -1 (no document behind them)."""
    paths = bvh_files() if paths is None else [Path(p) for p in paths]
    tracks = []
    for path in paths:
        world = clip_keypoints(path)
        if max_frames is not None:
            world = world[:max_frames]
        bad = glitches(world)
        for c in range(cameras):
            rng = np.random.default_rng([seed, zlib.crc32(path.stem.encode()), c])
            camera = random_camera(world, rng, image_size)
            xy, _ = project(world, camera)
            kp = np.concatenate([xy, np.full(xy.shape[:2] + (1,), 2.0)], axis=-1)
            kp[bad] = 0.0
            tracks.append(Track(f"{path.stem}/cam{c}", 1, np.arange(len(kp)), kp, np.full(len(kp), -1), COCO_LAYOUT))
    return tracks


def detector_noise(
    tracks: list[Track], seed: int = 0, jitter: float = 0.5, rate: float = 0.05, protocol: str = DEFAULT_PROTOCOL
) -> tuple[list[Track], list[Corruption]]:
    """Detector-like copies of clean tracks: Gaussian jitter with a standard deviation per
    coordinate of ``jitter * sigma_k * size`` (COCO's OKS sigma of the joint, the person's
    box size per frame; 0.5 because COCO's sigmas are relative to sqrt(area), about half of
    max(w, h) for a person), then the outliers and swaps of :func:`corrupt_tracks` at ``rate`` (its ``protocol``).
    The records mark the corrupted keypoints (jitter is everywhere and not marked)."""
    sigma = np.array([COCO_SIGMAS[n] for n in COCO17])
    jittered = []
    for i, t in enumerate(tracks):
        rng = np.random.default_rng([seed, i, 1])
        size = t.person_size()
        noise = rng.normal(size=t.xy.shape) * (jitter * sigma[None, :, None] * size[:, None, None])
        kp = t.keypoints.copy()
        kp[..., :2] += np.where(t.mask[..., None], noise, 0.0)
        jittered.append(dataclasses.replace(t, keypoints=kp))
    return corrupt_tracks(jittered, seed=seed, rate=rate, protocol=protocol)
