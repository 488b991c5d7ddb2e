"""Profiles: the fix-mode settings for one kind of input, as one named bundle.

- ``annotations`` (human annotations): most keypoints are right; change only what is wrong, and
  smooth the rest by at most a few % of the person's size (annotation noise).
- ``detector`` (pose-estimator output): every keypoint is noisy. Outliers and swaps are found
  and fixed as for annotations (with the looser acceptance measured for detector output), the
  detector's per-keypoint confidence is used (a keypoint below ``confidence_floor`` is weak
  evidence: unobserved for the refiner and the first suspect), the refiner trained on detector
  noise judges the angles, and every keypoint then goes through a confidence-weighted smoother
  whose strength follows each keypoint's own noise level (:mod:`jarfix.decide.detector`), not capped.

The profile of a file is chosen from the file itself (:func:`choose`) unless the user names one;
the options a user sets explicitly override the profile's values. The measurements behind the
values: docs/pipeline.md.
"""

from __future__ import annotations

from dataclasses import fields, replace

from jarfix.settings import Settings
from jarfix.tracks import AnnotationSet

AUTO = "auto"
PROFILES: dict[str, dict] = {  # name: the Settings fields it sets (the rest keep their defaults)
    "annotations": {},
    "detector": {
        "accept_ratio": 0.9,  # detector outliers sit in jitter: a correction need not remove 70 % of the roughness
        "swap_margin": 0.08,  # a swap must explain the pose better than the detector's jitter does
        "final_smoothing": 4e-4,  # Whittaker smoother of all keypoints (jarfix.decide.detector.final_smoothing)
        # below this detector confidence a keypoint is weak evidence (OpenPose's and Pose2Sim's own cut)
        "confidence_floor": 0.1,
        "refiner_weights": "refiner_detector",  # trained on detector-like noise (scripts/train.py --noise detector)
        "apply_threshold": 0.0,  # the confidence model is fitted on human annotations: every correction applied
    },
}
CHOICES = (AUTO, *PROFILES)


def choose(annset: AnnotationSet, requested: str = AUTO) -> tuple[str, str]:
    """The profile for a file, and why (one phrase for the summary and the report)."""
    if requested != AUTO:
        return requested, f"--profile {requested}"
    if not annset.tracks:
        return "annotations", "no tracks: nothing to refine"
    if isinstance(annset.document, list):
        return "detector", "a COCO results list"
    if annset.confidences == "pose scores":
        return "detector", "detector scores ('score') on the annotations"
    if annset.confidences:
        return "detector", f"per-keypoint confidences ({annset.confidences})"
    return "annotations", "annotation flags without detector scores"


def settings_for(base: Settings, profile: str, explicit: dict | None = None) -> Settings:
    """``base`` with the profile's values, then the options the user set (``explicit``) on top."""
    if profile not in PROFILES:
        raise ValueError(f"unknown profile {profile!r}; choose from {', '.join(PROFILES)}")
    names = {f.name for f in fields(Settings)}
    changes = {**PROFILES[profile], **(explicit or {})}
    unknown = set(changes) - names
    if unknown:
        raise ValueError(f"not a setting: {', '.join(sorted(unknown))}")
    return replace(base, profile=profile, **changes)
