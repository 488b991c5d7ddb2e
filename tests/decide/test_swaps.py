import numpy as np
import pytest


def test_fix_swaps_swaps_back_against_a_reference_and_leaves_excluded_keypoints():
    from jarfix.decide.swaps import fix_swaps

    reference = np.zeros((4, 2, 2))
    reference[:, 1] = [10.0, 0.0]  # keypoint 0 at x=0, its mirror 1 at x=10
    xy = reference.copy()
    xy[1] = xy[1, ::-1]  # frame 1 swapped
    xy[2] = xy[2, ::-1]  # frame 2 swapped, but excluded
    mask = np.ones((4, 2), bool)
    exclude = np.zeros((4, 2), bool)
    exclude[2] = True
    groups = [np.array([[0, 1]])]
    got = fix_swaps(xy, mask, reference, groups, margin=1.0, exclude=exclude)
    assert got.tolist() == [[False, False], [True, True], [False, False], [False, False]]
    np.testing.assert_array_equal(xy[1], reference[1])
    np.testing.assert_array_equal(xy[2], reference[2, ::-1])  # untouched


def _walking_pair(samples=40, seed=0):
    """A left/right pair (keypoints 0 and 1 of a two-keypoint layout) 20 px apart, moving smoothly."""
    from jarfix.tracks import Layout

    rng = np.random.default_rng(seed)
    t = np.arange(samples, dtype=float)
    left = np.stack([3.0 * t, 5 * np.sin(t / 6)], axis=-1) + rng.normal(0, 0.3, (samples, 2))
    right = left + [0.0, 20.0] + rng.normal(0, 0.3, (samples, 2))
    layout = Layout(names=("left_wrist", "right_wrist"), skeleton=((0, 1),))
    return np.stack([left, right], axis=1), np.ones((samples, 2), bool), layout


@pytest.mark.parametrize("rows", [slice(10, 17), slice(0, 3), slice(35, 40)])  # middle, track start, track end
def test_jump_swaps_finds_a_swap_run_by_the_jumps_that_begin_and_end_it(rows):
    from jarfix.decide.swaps import jump_swaps

    xy, mask, layout = _walking_pair()
    xy[rows] = xy[rows, ::-1]
    got = jump_swaps(xy, mask, layout, size=100.0)
    want = np.zeros(mask.shape, bool)
    want[rows] = True
    np.testing.assert_array_equal(got, want)


def test_jump_swaps_leaves_long_stretches_and_smooth_crossings_alone():
    from jarfix.decide.swaps import JUMP_RUN, jump_swaps

    xy, mask, layout = _walking_pair()
    long = xy.copy()
    long[10 : 11 + JUMP_RUN] = long[10 : 11 + JUMP_RUN, ::-1]  # one sample longer than a slip
    assert not jump_swaps(long, mask, layout, size=100.0).any()
    crossing = xy.copy()
    crossing[:, 1, 1] = crossing[:, 0, 1] + np.linspace(20, -20, len(xy))  # the right one passes the left
    assert not jump_swaps(crossing, mask, layout, size=100.0).any()
    half = xy.copy()
    half[20:] = half[20:, ::-1]  # as long one way as the other: no telling which is wrong
    assert not jump_swaps(half, mask, layout, size=100.0).any()


def test_jump_swaps_counts_labelled_samples_only():
    from jarfix.decide.swaps import jump_swaps

    xy, mask, layout = _walking_pair()
    mask[1::2] = False  # every other frame unlabelled
    xy[~mask] = np.nan
    xy[20:27] = xy[20:27, ::-1]  # frames 20-26: 4 labelled samples
    got = jump_swaps(xy, mask, layout, size=100.0)
    np.testing.assert_array_equal(np.flatnonzero(got[:, 0]), [20, 22, 24, 26])


def test_overshooting_swaps_swaps_back_a_run_and_undoes_the_earlier_swaps_that_carry_it_on():
    from jarfix.decide.swaps import jump_swaps, overshooting_swaps

    truth, mask, layout = _walking_pair()
    labels = truth.copy()
    labels[34:] = labels[34:, ::-1]  # the last 6 samples labelled the wrong way round
    swapped = np.zeros(mask.shape, bool)
    swapped[31:34] = True  # an earlier swap carried the run on over the 3 good samples before it
    swapped[10:12] = True  # ... and one elsewhere, not beside the run
    now = np.where(swapped[..., None], labels[:, ::-1], labels)
    found = jump_swaps(labels, mask, layout, size=100.0)
    np.testing.assert_array_equal(np.flatnonzero(found[:, 0]), np.arange(34, 40))
    toggle = overshooting_swaps(found, swapped, mask, layout)
    np.testing.assert_array_equal(np.flatnonzero(toggle[:, 0]), np.arange(31, 40))  # the run, and the overshoot undone
    assert (toggle[:, 0] == toggle[:, 1]).all()
    fixed = np.where(toggle[..., None], now[:, ::-1], now)
    np.testing.assert_array_equal(fixed[12:], truth[12:])


def test_overshooting_swaps_keeps_what_is_already_swapped_inside_the_run():
    from jarfix.decide.swaps import jump_swaps, overshooting_swaps

    truth, mask, layout = _walking_pair()
    labels = truth.copy()
    labels[15:20] = labels[15:20, ::-1]
    swapped = np.zeros(mask.shape, bool)
    swapped[15:17] = True  # the first part of the run already swapped back
    toggle = overshooting_swaps(jump_swaps(labels, mask, layout, size=100.0), swapped, mask, layout)
    np.testing.assert_array_equal(np.flatnonzero(toggle[:, 0]), [17, 18, 19])
    assert not overshooting_swaps(np.zeros(mask.shape, bool), swapped, mask, layout).any()


def test_bracketing_swaps_moves_swaps_made_either_side_of_a_run_onto_the_run():
    from jarfix.decide.swaps import bracketing_swaps

    truth, mask, layout = _walking_pair()
    swapped = np.zeros(mask.shape, bool)
    swapped[[14, 19]] = True  # a reconstruction that lagged the run 15-18 crossed over beside it
    swapped[30:34] = True  # a long run: left alone
    swapped[36] = True  # ... and the one after it too
    toggle = bracketing_swaps(swapped, mask, layout)
    np.testing.assert_array_equal(np.flatnonzero(toggle[:, 0]), np.arange(14, 20))
    assert (toggle[:, 0] == toggle[:, 1]).all()
    far = np.zeros(mask.shape, bool)
    far[[5, 25]] = True  # too far apart to bracket one run
    assert not bracketing_swaps(far, mask, layout).any()
