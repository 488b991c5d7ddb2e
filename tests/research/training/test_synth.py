import time
from pathlib import Path

import numpy as np
import pytest

from jarfix.numerics.trajectory import fill_missing
from jarfix.research.training import synth

DATA = Path(__file__).resolve().parents[4] / "shared" / "data"
NORMATIVE = DATA / "gait_normative"


def test_fit_fourier_recovers_coefficients():
    rng = np.random.default_rng(1)
    coef = rng.normal(0, 10, 17)
    pct = np.arange(0, 100, 2.0)
    vals = synth.fourier_eval(coef, pct / 100)
    np.testing.assert_allclose(synth.fit_fourier(pct, vals), coef, atol=1e-8)
    # eq. (8) is periodic with period T (one cycle = phase 1)
    np.testing.assert_allclose(
        synth.fourier_eval(coef, np.array([0.3])), synth.fourier_eval(coef, np.array([1.3])), atol=1e-9
    )


def test_shipped_ranges_are_sane():
    r = synth.load_ranges()
    assert r["order"] == 8 and r["fit_rmse_deg_max"] < 2.0
    for joint in ("hip", "knee", "ankle", "pelvis"):
        lo, hi = np.array(r["joints"][joint]["min"]), np.array(r["joints"][joint]["max"])
        assert lo.shape == (17,) and np.all(lo <= hi)
    # knee flexion swings by tens of degrees: the first harmonic must be large somewhere
    knee = r["joints"]["knee"]
    first = [abs(knee[k][i]) for k in ("min", "max") for i in (1, 9)]  # a1, b1
    assert max(first) > 10
    assert all(len(t["coef"]) == 17 for t in r["templates"])


@pytest.mark.skipif(not NORMATIVE.exists(), reason="shared normative data absent")
def test_shipped_ranges_match_a_fresh_fit():
    fresh = synth.fit_normative(NORMATIVE)
    shipped = synth.load_ranges()
    assert fresh["joints"].keys() == shipped["joints"].keys()
    for j, v in fresh["joints"].items():
        np.testing.assert_allclose(v["min"], shipped["joints"][j]["min"], atol=1e-3)
        np.testing.assert_allclose(v["max"], shipped["joints"][j]["max"], atol=1e-3)


def test_generate_is_seeded_and_shaped():
    a = synth.generate(7, 300)
    b = synth.generate(7, 300)
    c = synth.generate(8, 300)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[0], c[0])
    x, obs, clean = a
    assert x.shape == obs.shape == clean.shape == (300, 100)
    assert x.dtype == np.float32 and obs.dtype == bool and np.isfinite(x).all()
    assert 0.5 < obs.mean() < 1.0


def test_generate_is_fast():
    synth.generate(0, 100)
    t = time.perf_counter()
    synth.generate(0, 4000)
    assert time.perf_counter() - t < 2.0  # ~0.3 s on one core


def test_paper_corruption_statistics():
    cfg = synth.SynthConfig.paper()
    rng = np.random.default_rng(0)
    clean = synth.clean_windows(rng, 4000, cfg, synth.load_ranges())
    noisy = synth.corrupt(rng, clean, cfg)
    err = np.degrees(np.abs(noisy - clean))
    assert np.median(err) < 15  # jitter σ up to 15° (3σ < 45°)
    # without jitter only the erroneous frames differ: 5 % primary + |N(0, 2)| secondary each
    quiet = synth.SynthConfig.paper()
    quiet.jitter_3sigma_deg = 0.0
    err = np.degrees(np.abs(synth.corrupt(rng, clean, quiet) - clean))
    frac = (err > 1e-9).mean()
    assert 0.08 < frac < 0.16, frac
    assert err.max() <= 180 + 1e-6  # an unwrapped track never jumps by more than π
    assert np.percentile(err[err > 1e-9], 90) > 40  # outliers: 3σ up to 135°
    # paper windows: period 100 frames, so frame i and i+100 of the 2-cycle sequence agree:
    # range of the clean windows is that of a gait curve (tens of degrees)
    assert 5 < np.median(np.degrees(np.ptp(clean, 1))) < 90
    obs = synth.missing_mask(rng, 10, cfg)
    assert obs.all()


def test_missing_patterns_include_every_fourth_frame():
    cfg = synth.SynthConfig(p_missing=1.0)
    obs = synth.missing_mask(np.random.default_rng(0), 2000, cfg)
    frac = obs.mean(1)
    assert (np.abs(frac - 0.25) < 0.02).any()  # sparse PoseTrack-like windows without dense block
    assert (obs.sum(1) >= 2).all()


def test_fill_missing_is_linear_interpolation():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(50, 40))
    obs = rng.random((50, 40)) < 0.4
    obs[:, 5] = True
    obs[0] = False
    got = fill_missing(x, obs)
    for i in range(1, 50):
        idx = np.flatnonzero(obs[i])
        np.testing.assert_allclose(got[i], np.interp(np.arange(40), idx, x[i, idx]), atol=1e-12)
    assert (got[0] == 0).all()


def test_persistent_runs_span_observed_samples_with_one_drifting_offset():
    rng = np.random.default_rng(0)
    cfg = synth.SynthConfig(p_persistent=1.0)
    noisy = np.zeros((200, 100))
    observed = np.zeros((200, 100), bool)
    observed[:, ::4] = True  # a sample every 4th frame
    out = synth.persistent_runs(rng, noisy, observed, cfg)
    assert (out[~observed] == 0).all()  # only observed samples are changed
    changed = out != 0
    per_window = changed.sum(axis=1)
    assert (per_window >= 1).all() and per_window.max() <= 2 * cfg.persistent_max_run
    steps = []
    for row in out[:50]:
        values = row[observed[0]]
        on = np.flatnonzero(values != 0)
        steps.append(np.abs(np.diff(values[on]))[np.diff(on) == 1])
    assert np.median(np.concatenate(steps)) < 6 * synth.DEG  # one offset per run, drifting by ~2 degrees
    size = np.abs(out[changed])
    assert 50 * synth.DEG < np.median(size) < 90 * synth.DEG  # 20-120 degrees (two runs may overlap)
    # off by default: the generator's output does not change
    a = synth.generate(3, 64, synth.SynthConfig())
    b = synth.generate(3, 64, synth.SynthConfig(p_persistent=0.0))
    assert all(np.array_equal(x, y) for x, y in zip(a, b))


def test_detector_noise_jitters_every_sample_and_marks_failures_low_confidence():
    rng = np.random.default_rng(0)
    cfg = synth.SynthConfig.detector()
    clean = synth.clean_windows(rng, 2000, cfg, synth.load_ranges())
    from jarfix.research.training.detector_noise import corrupt_detector

    noisy, low = corrupt_detector(rng, clean)
    err = np.degrees(np.abs(noisy - clean))
    assert np.median(err) > 1.0  # jitter everywhere, not only on a few windows
    assert 0.001 < (err > 60).mean() < 0.1  # brief failures, a few % of the samples
    big = err > 60
    assert low[big].mean() > 0.5 > low[~big].mean()  # failures mostly come with low confidence
    x, obs, c = synth.generate(1, 100, cfg)
    assert x.shape == obs.shape == c.shape == (100, 100) and (obs.sum(1) >= 2).all()
