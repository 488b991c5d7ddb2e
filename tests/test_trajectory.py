import numpy as np
import pytest


def test_roughness_runs_are_counted_over_labelled_samples():
    from jarfix.numerics.trajectory import run_totals

    observed = np.zeros(40, bool)
    observed[::4] = True
    selected = np.zeros(40, bool)
    selected[[12, 16, 20]] = True  # one run of 3 labelled samples, 8 frames apart at its ends
    values = np.ones(40)
    totals = run_totals(values, selected, margin=1, observed=observed)
    # one run from the sample before (8) to the sample after (24): 17 frames
    assert (totals[[12, 16, 20]] == 17).all() and (totals[~selected] == 0).all()
    dense = run_totals(values, selected, margin=1)  # without observed: three runs of one frame
    assert (dense[[12, 16, 20]] == 3).all()


def test_running_median_is_scipys_median_filter():
    from scipy.ndimage import median_filter

    from jarfix.numerics.trajectory import running_median

    rng = np.random.default_rng(0)
    for n in (1, 2, 3, 5, 8, 40):
        for window in (1, 2, 3, 5, 13, 17):
            for mode in ("nearest", "mirror"):
                values = rng.normal(size=(n, 3, 2))
                values[n // 2] = values[0]  # ties
                expected = median_filter(values, size=(window, 1, 1), mode=mode)
                assert np.array_equal(running_median(values, window, mode), expected), (n, window, mode)
            if n >= window:  # the windows shifted inside at the ends: scipy's there, held to the ends
                inside = median_filter(values, size=(window, 1, 1), mode="nearest")
                inside = inside[np.clip(np.arange(n) - window // 2, 0, n - window) + window // 2]
                assert np.array_equal(running_median(values, window, "inside"), inside), (n, window)
    with_nan = rng.normal(size=(9, 2))
    with_nan[3, 1] = np.nan
    assert np.array_equal(
        running_median(with_nan, 3), median_filter(with_nan, size=(3, 1), mode="nearest"), equal_nan=True
    )


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # huge values overflow, all-NaN columns: in both
def test_cheaper_equivalents_give_numpys_bits():
    from jarfix.numerics.trajectory import nanmedian, take_rows, vector_length, zero_nans

    rng = np.random.default_rng(1)
    v = rng.normal(size=(30, 5, 2)) * 10.0 ** rng.integers(-200, 200, size=(30, 5, 1))
    v[3, 1] = np.nan
    assert np.array_equal(vector_length(v), np.linalg.norm(v, axis=-1), equal_nan=True)
    assert np.array_equal(zero_nans(v), np.nan_to_num(v))
    v[4, 2, 0], v[5, 0, 1] = np.inf, -np.inf
    assert np.array_equal(zero_nans(v), np.nan_to_num(v))
    rows = rng.integers(0, 30, size=(7, 5))
    assert np.array_equal(take_rows(v, rows), np.take_along_axis(v, rows[..., None], axis=0), equal_nan=True)
    assert take_rows(np.zeros((30, 0)), np.zeros((30, 0), int)).shape == (30, 0)  # no columns
    rows3 = rng.integers(0, 30, size=(7, 5, 2))
    assert np.array_equal(take_rows(v, rows3), np.take_along_axis(v, rows3, axis=0), equal_nan=True)
    for axis in range(-3, 3):
        assert np.array_equal(nanmedian(v, axis), np.nanmedian(v, axis=axis), equal_nan=True)
    sizes = rng.normal(100, 30, size=41)
    sizes[rng.random(41) < 0.3] = np.nan
    assert float(nanmedian(sizes, axis=0)) == float(np.nanmedian(sizes))  # jarfix.tracks.track_size


def test_move_axis_is_numpys_moveaxis():
    from jarfix.numerics.trajectory import move_axis

    rng = np.random.default_rng(2)
    for nd in range(1, 5):
        a = rng.normal(size=tuple(range(2, 2 + nd)))
        for source in range(-nd, nd):
            for destination in range(-nd, nd):
                moved, expected = move_axis(a, source, destination), np.moveaxis(a, source, destination)
                assert moved.shape == expected.shape and moved.strides == expected.strides
                assert np.shares_memory(moved, a) and np.array_equal(moved, expected)


def test_trajectory_median_recomputes_only_the_changed_keypoints():
    from jarfix.numerics.trajectory import trajectory_median

    rng = np.random.default_rng(2)
    xy, mask = rng.normal(size=(40, 6, 2)), rng.random((40, 6)) < 0.8
    before = trajectory_median(xy, mask, 13)
    moved, mask2 = xy.copy(), mask.copy()
    moved[5:9, 2] += 3.0
    mask2[10:12, 4] = False
    changed = np.isin(np.arange(6), [2, 4])
    assert np.array_equal(trajectory_median(moved, mask2, 13, before, changed), trajectory_median(moved, mask2, 13))


def test_runs_and_dilation_are_scipys_label_and_binary_dilation():
    from scipy.ndimage import binary_dilation, label

    from jarfix.numerics.trajectory import column_runs, dilated, numbered_runs

    rng = np.random.default_rng(0)
    for g in (1, 2, 7, 60, 250):
        for p in (0.0, 0.02, 0.3, 1.0):
            selected = rng.random((g, 5)) < p
            for reach in (0, 1, 4, 50, 300):
                assert (dilated(selected, reach) == binary_dilation(selected, np.ones((2 * reach + 1, 1), bool))).all()
            numbered, n = label(selected[:, 0])
            mine, m = numbered_runs(selected[:, 0])
            assert m == n and (mine == numbered).all()
            # column_runs lists label's regions along axis 0, in label's order
            regions, n = label(selected, structure=[[0, 1, 0]] * 3)
            expected = []
            for r in range(1, n + 1):
                rows, cols = np.nonzero(regions == r)
                expected.append((rows.min(), cols[0], rows.max() + 1))
            assert column_runs(selected) == expected
