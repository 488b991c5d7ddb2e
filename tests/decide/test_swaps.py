import numpy as np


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
