"""The settings of a run, with every default in one place (the command's options are built from them)."""

from __future__ import annotations

from dataclasses import dataclass

DEFAULT_FPS = 30.0  # PoseTrack and Penn Action videos are about 25-30 fps
# the lowest --fps: a frame every 100 s (a time-lapse). Frames further apart in time are too far apart for any
# method to smooth (the filters' motion models then trust each frame alone), and near 1e-100 their arithmetic
# overflows
MIN_FPS = 0.01
DEFAULT_WINDOW = 100  # frames: the shipped refiner's window; also the reach of pass 2's re-refined stretches
MAX_WINDOW = 100_000  # frames: the longest --window and --stride (no video's window; its arrays would not fit)
# pixels: a frame image the report crops is decoded whole; larger ones (a decompression bomb) are skipped with a
# note. 8K video is 33 million; PIL warns from 89 million
MAX_IMAGE_PIXELS = 90_000_000
# a track's segment is split further where its frame grid would exceed this many frames per pose: twice
# PoseTrack's labelling of every 4th frame (the widest of any track under ../shared/data: 3.5)
GRID_FRAMES_PER_POSE = 8
# bytes: the command reads a larger annotation file without its parsed document, its peak memory about 3 to 4
# times its size instead of 8-10 (jarfix.adapters.jsonlarge; docs/speed.md)
LARGE_READ_BYTES = 64 << 20
DEFAULT_STRIDE = 50  # half the window: as accurate as 10 on synthetic and real tracks, 5x faster (docs/model.md)


@dataclass
class Settings:
    method: str = "jar"
    mode: str = "fix"
    fps: float | None = None
    window: int | None = None
    stride: int | None = None
    device: str = "cpu"
    threads: int | None = None  # torch threads of the refiner (--device cuda); None: the cores not already busy
    angle_kind: str = "absolute"  # or "relative" (to the parent limb): measured in docs/pipeline.md
    # None: the shipped BiGRU-Attention refiner; else an object with ``window`` and
    # ``__call__(angles, observed) -> refined`` on (N, T) arrays, e.g. the SmoothNet baseline for comparisons
    # (jarfix.research.baselines.smoothnet.SmoothNetRefiner)
    refiner: object | None = None
    root: str | None = None  # base point of the kinematic tree; None: the nose where annotated, else the torso
    min_poses: int = 4  # shorter tracks are left unchanged: too little motion to judge (4: docs/pipeline.md)
    outlier_threshold: float = 0.08  # fraction of person size (see docs/pipeline.md)
    outlier_threshold_alone: float = 0.2  # this far from its prediction, trajectory evidence is not needed
    temporal_threshold: float = 0.05  # ... and this far from its own running median (both must hold)
    temporal_window: int = 13  # frames of that running median
    temporal_threshold_alone: float = 0.12  # this far from its running median, the joint-angle model is not needed
    accept_ratio: float = 0.3  # a correction must make the trajectory this much less rough
    swap_accept_ratio: float = 1.0  # a swap back must not make the two trajectories rougher
    adaptive: float = 4.0  # thresholds rise to this many times a keypoint's median distance in the track
    # frames: a wrong keypoint whose own trajectory has no good sample within this span around it
    # (or none beyond it, at a track's ends) is rebuilt from its parent and limb (jarfix.decide.skeletal); 0: never
    skeleton_gap: int = 8
    swap_margin: float = 0.04  # fraction of person size a swap must explain better
    smooth_cap: float = 0.03  # fix mode moves good keypoints at most this fraction of person size
    # fix mode applies a correction (outlier, swap) only at this confidence or above (its probability of
    # repairing a real error, jarfix.decide.confidence); the others are listed as suggestions. 0: apply all
    apply_threshold: float = 0.5
    # set by a profile (jarfix.profiles; the defaults are the annotations profile's)
    profile: str = "annotations"
    final_smoothing: float | None = (
        None  # detector: smooth every keypoint (jarfix.decide.detector); None: capped jitter step
    )
    confidence_floor: float = 0.0  # detector confidences below this are weak evidence (0: confidences unused)
    prediction_weight: float = 0.0  # final smoothing: weight of the joint-angle prediction (0: off; docs/pipeline.md)
    refiner_weights: str = "refiner"  # the shipped refiner's weights: jarfix/weights/<name>.npz (.pt for torch)

    @property
    def frame_rate(self) -> float:
        """``fps``, or DEFAULT_FPS where not given."""
        return self.fps or DEFAULT_FPS
