"""Synthetic joint-angle training windows (paper Sections III-B and III-C), plus extensions.

Everything here works on plain numpy arrays, in **radians**, shaped (batch, window).

* :func:`fit_fourier` / :func:`fit_normative` fit the 8th-order Fourier series of eq. (8) by least
  squares to normative gait curves and give per-joint coefficient ranges.  The ranges are stored in
  ``jarfix/weights/fourier_ranges.json`` (``python -m jarfix.research.training.synth --fit DIR`` recomputes them), so
  the generator needs no external data.
* :func:`generate` draws clean windows (a mixture of Fourier gait curves as in the paper and of the
  extensions listed in docs/model.md), corrupts them with jitter and outliers as in Section III-C,
  drops samples (``observed`` flag) and fills the gaps by linear interpolation.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from jarfix.numerics.trajectory import fill_missing
from jarfix.research.training.detector_noise import corrupt_detector
from jarfix.research.training.signals import DEG, loguniform, smooth_noise

ORDER = 8
RANGES_FILE = "fourier_ranges.json"

# --------------------------------------------------------------------------- Fourier fitting


def fourier_design(phase: np.ndarray, order: int = ORDER) -> np.ndarray:
    """Design matrix [1, cos(2πkφ), ..., sin(2πkφ), ...] for phase φ in cycles (eq. 8 with m/T = φ)."""
    k = np.arange(1, order + 1)
    ang = 2 * np.pi * np.asarray(phase, float)[..., None] * k
    return np.concatenate([np.ones_like(ang[..., :1]), np.cos(ang), np.sin(ang)], axis=-1)


def fit_fourier(percent: np.ndarray, values: np.ndarray, order: int = ORDER) -> np.ndarray:
    """Least-squares coefficients [a0, a1..a8, b1..b8] of one cycle sampled at ``percent`` (0..100)."""
    A = fourier_design(np.asarray(percent, float) / 100.0, order)
    coef, *_ = np.linalg.lstsq(A, np.asarray(values, float), rcond=None)
    return coef


def fourier_eval(coef: np.ndarray, phase: np.ndarray) -> np.ndarray:
    """θ(φ) for coefficients (..., 17) and phase (..., n) in cycles; broadcasting over the batch."""
    order = (coef.shape[-1] - 1) // 2
    k = np.arange(1, order + 1)
    ang = 2 * np.pi * phase[..., None] * k  # (..., n, order)
    a, b = coef[..., None, 1 : order + 1], coef[..., None, order + 1 :]
    return coef[..., :1] + (a * np.cos(ang) + b * np.sin(ang)).sum(-1)


_JOINTS = (
    ("Pelvi", "pelvis"),
    ("Hip", "hip"),
    ("Knee", "knee"),
    ("Ankle", "ankle"),
    ("DorsiPlan", "ankle"),
    ("Foot", "foot"),
    ("ForeFoot", "foot"),
    ("Thorax", "thorax"),
    ("Spine", "spine"),
    ("Head", "head"),
    ("Neck", "neck"),
    ("Shoulder", "shoulder"),
    ("Elbow", "elbow"),
    ("Wrist", "wrist"),
)


def _joint_of(name: str) -> str | None:
    if "Moment" in name or "Power" in name:
        return None
    for prefix, joint in _JOINTS:
        if name.startswith(prefix):
            return joint
    return None


def _read_gcd(path: Path) -> dict[str, np.ndarray]:
    """Vicon GCD: ``!Name n`` headers followed by rows of 'mean sd'; returns name -> (samples, 2)."""
    out, name, rows = {}, None, []
    for line in path.read_text().splitlines() + ["!end"]:
        if line.startswith("!") or line.startswith("$"):
            if name and len(rows) > 10:
                out[name] = np.array(rows, float)
            name, rows = (line[1:].split()[0] if line.startswith("!") else None), []
        elif name:
            try:
                rows.append([float(v) for v in line.split()[:2]])
            except ValueError:  # blank lines, the DOS end-of-file byte
                pass
    return out


def normative_curves(data_dir: str | Path):
    """Yield (source, joint, percent, values in degrees) for every angle curve (mean, mean±SD)."""
    data_dir = Path(data_dir)
    for fname in ("Schwartz2008.json", "CGM23.json"):
        path = data_dir / fname
        if not path.exists():
            continue
        doc = json.loads(path.read_text())
        for model, speeds in doc.items():
            if model == "metadata" or not isinstance(speeds, dict):
                continue
            for speed, quantities in speeds.items():
                if not isinstance(quantities, dict):
                    continue
                for qname, planes in quantities.items():
                    joint = _joint_of(qname)
                    if joint is None:
                        continue
                    for plane, rows in planes.items():
                        arr = np.array(rows, float)
                        pct, lo, hi = arr[:, 0], arr[:, 1], arr[:, 2]
                        if pct.max() <= 1.0 + 1e-9:
                            pct = pct * 100
                        if np.ptp(pct) < 50:  # indexed by sample, not percent
                            pct = np.linspace(0, 100, len(pct))
                        for kind, vals in (("mean", (lo + hi) / 2), ("lo", lo), ("hi", hi)):
                            yield f"{model}/{speed}/{qname}/{plane}/{kind}", joint, pct, vals
    path = data_dir / "normal.gcd"
    if path.exists():
        for name, arr in _read_gcd(path).items():
            joint = _joint_of(re.sub(r"^(Left|Right)", "", name))
            if joint is None:
                continue
            pct = np.linspace(0, 100, len(arr))
            mean, sd = arr[:, 0], arr[:, 1]
            for kind, vals in (("mean", mean), ("lo", mean - sd), ("hi", mean + sd)):
                yield f"gcd/{name}/{kind}", joint, pct, vals


def fit_normative(data_dir: str | Path) -> dict:
    """Fit every normative curve; per joint the [min, max] of each coefficient (degrees) + templates."""
    per_joint: dict[str, list[np.ndarray]] = {}
    templates, rmse = [], []
    for source, joint, pct, vals in normative_curves(data_dir):
        if np.ptp(vals) < 1e-6:  # empty placeholder curves (all zeros)
            continue
        # the cycle is periodic: drop the duplicated 100 % sample before fitting
        keep = pct < 100 - 1e-9 if np.isclose(pct[-1], 100) else slice(None)
        coef = fit_fourier(pct[keep], vals[keep])
        rmse.append(np.sqrt(np.mean((fourier_eval(coef, pct / 100) - vals) ** 2)))
        per_joint.setdefault(joint, []).append(coef)
        if source.endswith("/mean"):
            templates.append({"joint": joint, "source": source[:-5], "coef": np.round(coef, 4).tolist()})
    joints = {}
    for joint, coefs in sorted(per_joint.items()):
        c = np.array(coefs)
        joints[joint] = {
            "n_curves": len(c),
            "min": np.round(c.min(0), 4).tolist(),
            "max": np.round(c.max(0), 4).tolist(),
        }
    return {
        "description": "8th-order Fourier series (eq. 8) fitted by least squares to normative gait angle "
        "curves (mean, mean-SD, mean+SD); coefficients in degrees, phase in cycles, "
        "order [a0, a1..a8, b1..b8]",
        "order": ORDER,
        "unit": "degree",
        "fit_rmse_deg_median": float(np.median(rmse)),
        "fit_rmse_deg_max": float(np.max(rmse)),
        "joints": joints,
        "templates": templates,
    }


def load_ranges() -> dict:
    """The shipped fitted ranges (jarfix/weights/fourier_ranges.json)."""
    text = resources.files("jarfix").joinpath("weights", RANGES_FILE).read_text()
    return json.loads(text)


# --------------------------------------------------------------------------- generator


@dataclass
class SynthConfig:
    """Knobs of the generator; defaults are the mixture used for training (see docs/model.md)."""

    window: int = 100
    # mixture weights of the clean-motion families
    p_paper: float = 0.25  # Fourier gait curve, T = 100 frames, as in the paper
    p_warp: float = 0.25  # Fourier curve with random period, time warping, holds, scale
    p_spline: float = 0.30  # smooth random (non-periodic) motion
    p_static: float = 0.20  # still segments joined by quick smooth moves
    p_rotation: float = 0.10  # extra linear drift (whole-body rotation), added on top of any family
    jitter_3sigma_deg: float = 45.0  # 3σ of the jitter is below this (paper)
    p_small_jitter: float = 0.5  # share of windows with annotation-level jitter (σ 0.2-4°)
    outlier_rate: float = 0.05  # share of erroneous frames (paper: 5 %)
    outlier_rate_spread: bool = True  # draw the rate per window in [0, 2*rate] (mean = rate)
    outlier_3sigma_deg: float = 135.0  # 3σ of the outlier noise is up to this (paper)
    secondary_3sigma: float = 6.0  # count of secondary abnormal frames ~ |N(0, σ)|, 3σ < 6
    p_missing: float = 0.6  # share of windows with missing samples
    p_persistent: float = 0.0  # share of windows with runs of constant-offset outliers
    persistent_max_run: int = 8  # ... of 1 to this many consecutive observed samples
    paper_only: bool = False  # only the paper's data: Fourier, T=100, nothing missing
    noise: str = "annotation"  # or "detector": jarfix.research.training.detector_noise (every sample jittered)

    @classmethod
    def paper(cls, window: int = 100) -> SynthConfig:
        return cls(
            window=window,
            p_paper=1.0,
            p_warp=0,
            p_spline=0,
            p_static=0,
            p_rotation=0,
            p_small_jitter=0.0,
            outlier_rate_spread=False,
            p_missing=0.0,
            paper_only=True,
        )

    @classmethod
    def detector(cls, window: int = 100) -> SynthConfig:
        """The mixture of clean motions with detector noise (jarfix.research.training.detector_noise); fewer
        missing-sample windows (a detector sees every frame, but drops low-confidence points)."""
        return cls(window=window, p_missing=0.3, noise="detector")


def _fourier_coefs(rng, ranges: dict, n: int) -> np.ndarray:
    """Template coefficients with a0, a1, b1, a2, b2 redrawn uniformly within the joint's ranges."""
    temps = ranges["templates"]
    idx = rng.integers(0, len(temps), n)
    coef = np.array([t["coef"] for t in temps])[idx]  # (n, 17) degrees
    lo = np.array([ranges["joints"][t["joint"]]["min"] for t in temps])[idx]
    hi = np.array([ranges["joints"][t["joint"]]["max"] for t in temps])[idx]
    for j in (0, 1, 1 + ORDER, 2, 2 + ORDER):  # a0, a1, b1, a2, b2
        coef[:, j] = rng.uniform(lo[:, j], hi[:, j])
    return coef * DEG


def _paper_family(rng, ranges, n, w):
    # two cycles of 100 frames, a 100-frame window at one of the stride-1 offsets 0..100
    offset = rng.integers(0, max(2 * 100 - w, 0) + 1, n)  # (periodic: longer windows just continue)
    phase = (offset[:, None] + np.arange(w)[None]) / 100.0
    return fourier_eval(_fourier_coefs(rng, ranges, n), phase)


def _warp_family(rng, ranges, n, w):
    coef = _fourier_coefs(rng, ranges, n)
    coef[:, 1:] *= loguniform(rng, 0.3, 3.0, n)[:, None]  # amplitude (other joints, views)
    period = loguniform(rng, 15, 250, n)  # frames per cycle (30 fps video: ~30 for walking)
    rate = np.exp(
        0.5 * smooth_noise(rng, n, w, loguniform(rng, 0.3, 3, n)) * rng.uniform(0, 1, (n, 1))
    )  # time warping: speed changes within the window
    hold = smooth_noise(rng, n, w, loguniform(rng, 0.5, 3, n)) > rng.uniform(0.5, 3, (n, 1))
    rate = np.where(hold & (rng.random((n, 1)) < 0.3), 0.0, rate)  # static holds
    phase = rng.random((n, 1)) + np.cumsum(rate, 1) / period[:, None]
    return fourier_eval(coef, phase)


def _spline_family(rng, n, w):
    cutoff = loguniform(rng, 0.3, 8.0, n)  # cycles per window: slow sway .. fast swings
    amp = loguniform(rng, 1.0, 70.0, n)  # std in degrees
    return smooth_noise(rng, n, w, cutoff) * (amp * DEG)[:, None]


def _static_family(rng, n, w):
    # still poses with 0..3 quick moves (smoothstep of random duration and size)
    t = np.arange(w)[None]
    out = np.zeros((n, w))
    for _ in range(3):
        active = rng.random(n) < 0.6
        start = rng.uniform(-10, w, n)[:, None]
        dur = rng.uniform(3, 30, n)[:, None]
        size = rng.normal(0, 60, n)[:, None] * DEG * active[:, None]
        s = np.clip((t - start) / dur, 0, 1)
        out += size * s * s * (3 - 2 * s)
    return out + rng.normal(0, 1, (n, 1)) * DEG * smooth_noise(rng, n, w, np.full(n, 2.0))


def clean_windows(rng: np.random.Generator, n: int, cfg: SynthConfig, ranges: dict) -> np.ndarray:
    """(n, window) clean angle windows in radians (absolute level arbitrary)."""
    w = cfg.window
    p = np.array([cfg.p_paper, cfg.p_warp, cfg.p_spline, cfg.p_static], float)
    counts = rng.multinomial(n, p / p.sum())
    parts = [
        _paper_family(rng, ranges, counts[0], w),
        _warp_family(rng, ranges, counts[1], w),
        _spline_family(rng, counts[2], w),
        _static_family(rng, counts[3], w),
    ]
    x = np.concatenate(parts)[rng.permutation(n)]
    if cfg.p_rotation > 0:  # whole-body rotation: steady drift, σ 1°/frame
        rot = rng.random(n) < cfg.p_rotation
        slope = rng.normal(0, 1, n) * DEG * rot
        x = x + slope[:, None] * np.arange(w)[None]
    x += rng.uniform(-np.pi, np.pi, (n, 1))  # absolute level (the model subtracts the median)
    return x


def corrupt(rng: np.random.Generator, clean: np.ndarray, cfg: SynthConfig) -> np.ndarray:
    """Jitter + outliers with secondary abnormal frames (Section III-C); radians, same shape."""
    n, w = clean.shape
    # jitter: Gaussian white noise, 3σ below 45°; half of the windows at annotation level
    sigma = rng.uniform(0, cfg.jitter_3sigma_deg / 3, n)
    small = rng.random(n) < cfg.p_small_jitter
    sigma = np.where(small, loguniform(rng, 0.2, 4.0, n), sigma) * DEG
    noisy = clean + rng.standard_normal((n, w)) * sigma[:, None]
    # erroneous frames: 5 % of the frames, each with |N(0, 2)| secondary frames before/after
    rate = rng.uniform(0, 2 * cfg.outlier_rate, (n, 1)) if cfg.outlier_rate_spread else cfg.outlier_rate
    primary = rng.random((n, w)) < rate
    out_sigma = rng.uniform(cfg.outlier_3sigma_deg / 9, cfg.outlier_3sigma_deg / 3, (n, w)) * DEG
    value = rng.standard_normal((n, w)) * out_sigma * primary
    count = np.minimum(np.rint(np.abs(rng.normal(0, cfg.secondary_3sigma / 3, (n, w)))), 6) * primary
    before = rng.binomial(count.astype(int), 0.5)
    after = count - before
    err = value.copy()
    for d in range(1, 7):  # propagate each event's offset to its secondary frames (loop over d only)
        u = rng.uniform(0.5, 1.0, (n, w))
        fwd = np.zeros_like(err)
        fwd[:, d:] = np.where(after[:, :-d] >= d, value[:, :-d], 0)
        bwd = np.zeros_like(err)
        bwd[:, :-d] = np.where(before[:, d:] >= d, value[:, d:], 0)
        sec = fwd + bwd
        err = np.where((err == 0) & (sec != 0), sec * u + rng.normal(0, 3, (n, w)) * DEG, err)
    err = (err + np.pi) % (2 * np.pi) - np.pi  # an unwrapped track never jumps more than π
    return noisy + err


def missing_mask(rng: np.random.Generator, n: int, cfg: SynthConfig) -> np.ndarray:
    """(n, window) bool observed mask: all observed, random drops, missing spans, or every 4th frame."""
    w = cfg.window
    obs = np.ones((n, w), bool)
    if cfg.p_missing <= 0:
        return obs
    kind = np.where(rng.random(n) < cfg.p_missing, rng.integers(1, 4, n), 0)
    t = np.arange(w)[None]
    # 1: random samples missing
    drop = rng.random((n, w)) < rng.uniform(0.05, 0.4, (n, 1))
    obs &= ~(drop & (kind == 1)[:, None])
    # 2: 1-3 missing spans of 2-30 frames
    for _ in range(3):
        start = rng.integers(-5, w, (n, 1))
        length = rng.integers(2, 31, (n, 1))
        on = (kind == 2)[:, None] & (rng.random((n, 1)) < 0.7)
        obs &= ~(on & (t >= start) & (t < start + length))
    # 3: PoseTrack style: every 4th frame, with a dense block in ~half of the windows
    phase = rng.integers(0, 4, (n, 1))
    dense_start = rng.integers(-40, w, (n, 1))
    dense = (t >= dense_start) & (t < dense_start + 30) & (rng.random((n, 1)) < 0.5)
    sparse = ((t - phase) % 4 == 0) | dense
    obs &= ~((kind == 3)[:, None] & ~sparse)
    # keep at least two observed samples
    few = obs.sum(1) < 2
    obs[few, 0] = obs[few, -1] = True
    return obs


def persistent_runs(rng: np.random.Generator, noisy: np.ndarray, observed: np.ndarray, cfg: SynthConfig) -> np.ndarray:
    """``noisy`` with, in a ``cfg.p_persistent`` share of the windows, one or two runs of 1 to
    ``cfg.persistent_max_run`` consecutive *observed* samples that carry one offset (20-120 degrees,
    either sign) drifting by a random walk of 2 degrees per sample: a displaced keypoint an annotator
    repeats on the next labelled frames. Radians, same shape."""
    out = noisy.copy()
    for i in np.flatnonzero(rng.random(len(noisy)) < cfg.p_persistent):
        samples = np.flatnonzero(observed[i])
        for _ in range(int(rng.integers(1, 3))):
            length = int(rng.integers(1, cfg.persistent_max_run + 1))
            start = int(rng.integers(0, max(len(samples) - length, 0) + 1))
            run = samples[start : start + length]
            offset = rng.uniform(20, 120) * DEG * rng.choice([-1.0, 1.0])
            out[i, run] += offset + np.cumsum(rng.normal(0, 2 * DEG, len(run)))
    return out


def generate(rng: np.random.Generator | int, n: int, cfg: SynthConfig | None = None, ranges: dict | None = None):
    """``n`` training windows: (noisy_filled, observed, clean), float32/bool arrays (n, window), radians.

    ``noisy_filled`` holds the corrupted angles with unobserved samples linearly interpolated.
    """
    rng = np.random.default_rng(rng)
    cfg = cfg or SynthConfig()
    ranges = ranges or load_ranges()
    clean = clean_windows(rng, n, cfg, ranges)
    if cfg.noise == "detector":
        noisy, low_confidence = corrupt_detector(rng, clean)
        obs = missing_mask(rng, n, cfg) & ~low_confidence
        few = obs.sum(1) < 2
        obs[few, 0] = obs[few, -1] = True
    else:
        noisy = corrupt(rng, clean, cfg)
        obs = missing_mask(rng, n, cfg)
    if cfg.p_persistent > 0:  # after the mask: runs span observed samples, whatever the gaps
        noisy = persistent_runs(rng, noisy, obs, cfg)
    filled = fill_missing(noisy, obs)
    return filled.astype(np.float32), obs, clean.astype(np.float32)


def _main(argv=None):
    import argparse

    ap = argparse.ArgumentParser(description="fit Fourier ranges to normative gait curves")
    ap.add_argument("--fit", required=True, help="folder with Schwartz2008.json, CGM23.json, normal.gcd")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[2] / "weights" / RANGES_FILE))
    args = ap.parse_args(argv)
    ranges = fit_normative(args.fit)
    Path(args.out).write_text(json.dumps(ranges, separators=(",", ":")) + "\n")
    print(
        f"{len(ranges['templates'])} templates, {len(ranges['joints'])} joints, fit RMSE median "
        f"{ranges['fit_rmse_deg_median']:.3f}° max {ranges['fit_rmse_deg_max']:.3f}° -> {args.out}"
    )


if __name__ == "__main__":
    _main()
