"""Detector-like noise for the refiner's synthetic training windows (``SynthConfig.detector()``):
what a pose estimator does to limb angles, as opposed to the annotation noise of
:func:`jarfix.research.training.synth.corrupt`."""

from __future__ import annotations

import numpy as np

from jarfix.research.training.signals import DEG, loguniform, smooth_noise

# Detector noise, in limb-angle terms: a keypoint jitter of s (fraction of the person's size) on a
# limb of length l (same unit) moves its angle by about sqrt(2) * s / l radians. COCO-like
# detectors jitter 1-5 % of the size on limbs of 10-30 % of it: 3-40 degrees; wrists and ankles,
# the end of the forearm and lower leg, the most (their OKS sigmas are among the largest per
# limb length).
DETECTOR_JITTER_DEG = (2.0, 20.0)  # log-uniform per window: sigma of the white jitter
DETECTOR_DISTAL = (0.4, 1.5)  # share of windows that are a distal limb, and their jitter factor
DETECTOR_DRIFT_DEG = (0.3, 4.0)  # log-uniform: a slow error (the detector's bias wanders with the pose)
DETECTOR_FAILURE_RATE = (0.0, 0.04)  # uniform per window: frames where a failure starts
DETECTOR_FAILURE_DEG = (20.0, 150.0)  # size of a failure (the keypoint jumps to another limb or away)
DETECTOR_FAILURE_FRAMES = (1, 6)  # its length
DETECTOR_FAILURE_LOW_CONFIDENCE = 0.7  # share of failed samples the detector reports with low confidence
DETECTOR_FALSE_LOW_CONFIDENCE = 0.03  # share of good samples reported with low confidence all the same


def corrupt_detector(rng: np.random.Generator, clean: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Detector-like noise on clean (n, window) angles: white jitter on every sample (heavier on a
    share of windows, the wrists and ankles), a slow drift, and brief failures of 1-6 frames whose
    samples mostly come with low confidence. Returns the noisy angles and the (n, window) mask of
    low-confidence samples (which the pipeline hands to the refiner as unobserved)."""
    n, w = clean.shape
    sigma = loguniform(rng, *DETECTOR_JITTER_DEG, n)
    sigma = np.where(rng.random(n) < DETECTOR_DISTAL[0], sigma * DETECTOR_DISTAL[1], sigma) * DEG
    drift = loguniform(rng, *DETECTOR_DRIFT_DEG, n) * DEG
    noisy = (
        clean
        + rng.standard_normal((n, w)) * sigma[:, None]
        + smooth_noise(rng, n, w, loguniform(rng, 0.5, 4.0, n)) * drift[:, None]
    )
    start = rng.random((n, w)) < rng.uniform(*DETECTOR_FAILURE_RATE, (n, 1))
    length = rng.integers(DETECTOR_FAILURE_FRAMES[0], DETECTOR_FAILURE_FRAMES[1] + 1, (n, w))
    offset = rng.uniform(*DETECTOR_FAILURE_DEG, (n, w)) * DEG * rng.choice([-1.0, 1.0], (n, w))
    failed = np.zeros((n, w), bool)
    err = np.zeros((n, w))
    for d in range(DETECTOR_FAILURE_FRAMES[1]):  # each failure holds its offset (plus jitter) for its length
        on = np.zeros((n, w), bool)
        on[:, d:] = start[:, : w - d] & (length[:, : w - d] > d)
        src = np.zeros((n, w))
        src[:, d:] = offset[:, : w - d]
        err = np.where(on & ~failed, src + rng.normal(0, 5, (n, w)) * DEG, err)
        failed |= on
    noisy = noisy + np.where(failed, (err + np.pi) % (2 * np.pi) - np.pi, 0.0)  # never more than pi
    low = (failed & (rng.random((n, w)) < DETECTOR_FAILURE_LOW_CONFIDENCE)) | (
        ~failed & (rng.random((n, w)) < DETECTOR_FALSE_LOW_CONFIDENCE)
    )
    return noisy, low
