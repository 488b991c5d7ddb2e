"""Random signals the synthetic training windows are made of (jarfix.research.training.synth and
jarfix.research.training.detector_noise)."""

from __future__ import annotations

import numpy as np

DEG = np.pi / 180.0


def smooth_noise(rng: np.random.Generator, n: int, length: int, cutoff: np.ndarray) -> np.ndarray:
    """(n, length) zero-mean unit-std smooth noise; ``cutoff`` (n,) in cycles per ``length`` frames."""
    m = 2 * length  # generate longer and crop, so the ends are not forced to be periodic
    spec = np.fft.rfft(rng.standard_normal((n, m)), axis=1)
    f = np.arange(spec.shape[1]) / 2.0  # in cycles per `length`
    spec *= np.exp(-0.5 * (f[None] / cutoff[:, None]) ** 2)
    x = np.fft.irfft(spec, n=m, axis=1)[:, :length]
    x -= x.mean(1, keepdims=True)
    return x / (x.std(1, keepdims=True) + 1e-12)


def loguniform(rng, lo, hi, n):
    return np.exp(rng.uniform(np.log(lo), np.log(hi), n))
