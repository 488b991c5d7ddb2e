import numpy as np
import pytest
from scipy.signal import savgol_filter as scipy_savgol

from jarfix.numerics.savgol import savgol_filter


@pytest.mark.parametrize("shape", [(7,), (12, 3), (100, 13, 2)])
@pytest.mark.parametrize("window,polyorder", [(3, 1), (5, 2), (7, 3), (11, 2), (51, 2)])
def test_equals_scipy_interp_mode(shape, window, polyorder):
    if window > shape[0]:
        pytest.skip("window longer than the signal")
    x = np.random.default_rng(window * 7 + polyorder).normal(size=shape) * 50
    np.testing.assert_allclose(
        savgol_filter(x, window, polyorder), scipy_savgol(x, window, polyorder, axis=0), rtol=0, atol=1e-10
    )


def test_polynomials_of_the_order_pass_unchanged():
    t = np.arange(30, dtype=float)
    x = np.stack([3 - 2 * t + 0.5 * t**2, t], axis=1)
    np.testing.assert_allclose(savgol_filter(x, 9, 2), x, atol=1e-8)


@pytest.mark.parametrize("window,polyorder,length", [(4, 2, 10), (5, 5, 10), (11, 2, 9)])
def test_bad_arguments_raise(window, polyorder, length):
    with pytest.raises(ValueError):
        savgol_filter(np.zeros(length), window, polyorder)
