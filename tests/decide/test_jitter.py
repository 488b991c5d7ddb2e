"""The jitter step (jarfix.decide.jitter): sparsely labelled stretches stay as labelled."""

import numpy as np

from jarfix.decide.jitter import dense_samples, smooth_jitter
from jarfix.numerics.trajectory import vector_length


def test_sparse_stretches_are_not_smoothed():
    rng = np.random.default_rng(0)
    g = 60
    mask = np.zeros((g, 2), bool)
    mask[::4] = True  # every 4th frame ...
    mask[20:40] = True  # ... and a dense block
    xy = np.cumsum(rng.normal(size=(g, 2, 2)), axis=0) * 3 + 100
    out = smooth_jitter(xy, mask, 30.0, cap=5.0)
    dense = dense_samples(mask)
    assert dense[20:40].all() and not dense[:19].any() and not dense[41:].any()
    np.testing.assert_array_equal(out[mask & ~dense], xy[mask & ~dense])
    assert (vector_length(out - xy)[dense] > 0).mean() > 0.9
