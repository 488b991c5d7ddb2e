"""The fixed video-level split of the benchmark data: rules are tuned on ``TUNE``, figures reported on
``VALIDATION``, which no choice of a threshold or rule may look at.

- Penn Action: ``dev/`` (300 videos) is the tuning part; the validation part is every 4th video of
  ``more/`` in sorted order (240 videos, none of them in ``dev/``).
- Bonn PoseTrack (dense and sparse, the same 30 videos): the videos at even positions in sorted order
  are the tuning part, those at odd positions the validation part. Rules chosen before this split
  existed were tuned on all 30, so the Bonn validation figures are not fully independent of them;
  Penn Action's ``more/`` is.
- Motion capture (``mocap_cmu_bvh``): the validation trials are a walk of each subject, the punches,
  the swordplay and four dance trials; the other trials are the tuning part.
"""

from __future__ import annotations

from pathlib import Path

MOCAP_VALIDATION = ("002_01", "002_05", "002_07", "003_02", "005_05", "005_06", "005_07", "005_08")
MOCAP_GROUPS = {
    "walk": ("002_01", "003_02"),
    "punch": ("002_05",),
    "swordplay": ("002_07",),
    "dance": ("005_05", "005_06", "005_07", "005_08"),
}
PENN_MORE_STEP = 4


def penn_action(data: Path, part: str) -> list[Path]:
    """Penn Action's videos of ``part`` (``"tune"`` or ``"validation"``) below ``data``."""
    if part == "tune":
        return sorted((data / "penn_action" / "dev").glob("*.json"))
    _check(part)
    return sorted((data / "penn_action" / "more").glob("*.json"))[::PENN_MORE_STEP]


def bonn(data: Path, density: str, part: str) -> list[Path]:
    """Bonn PoseTrack's videos of ``part`` for ``density`` (``"dense"`` or ``"sparse"``)."""
    files = sorted((data / "bonn_posetrack18" / density).glob("*.json"))
    return files[0::2] if part == "tune" else files[1::2] if _check(part) else []


def mocap(data: Path, part: str) -> list[Path]:
    """The motion-capture trials of ``part``."""
    files = sorted((data / "mocap_cmu_bvh").glob("*.bvh"))
    if part == "tune":
        return [f for f in files if f.stem not in MOCAP_VALIDATION]
    _check(part)
    return [f for f in files if f.stem in MOCAP_VALIDATION]


def _check(part: str) -> bool:
    if part not in ("tune", "validation"):
        raise ValueError(f"part must be 'tune' or 'validation', got {part!r}")
    return True
