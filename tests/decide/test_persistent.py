import numpy as np


def test_sample_running_median_ignores_a_run_of_8_and_the_gaps():
    from jarfix.decide.persistent import sample_running_median

    g = 120
    observed = np.zeros((g, 2), bool)
    observed[::4, 0] = True  # a sample every 4th frame
    observed[:, 1] = True
    values = np.where(observed, np.arange(g, dtype=float)[:, None] * 0.01, np.nan)
    values[[0, 4, 8, 12, 16, 20, 24, 28], 0] += 100.0  # 8 wrong samples in a row, at the start
    values[50:58, 1] += 100.0
    med = sample_running_median(values, observed, 17)
    assert np.isnan(med[~observed]).all()
    assert np.abs(med[observed[:, 0], 0]).max() < 3  # the shifted window at the start stays right
    assert np.abs(med[:, 1] - np.arange(g) * 0.01).max() < 0.1
