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


def _walking_place(g: int, k: int = 3) -> np.ndarray:
    """(g, k, 2) places in the pose that move slowly and smoothly (pixels, size about 100)."""
    t = np.arange(g, dtype=float)[:, None]
    return np.stack([10 * np.sin(t / 15 + np.arange(k)), 5 * np.cos(t / 20 + np.arange(k))], axis=-1)


def test_paired_jumps_finds_a_run_of_8_labelled_samples_and_nothing_else():
    from jarfix.decide.persistent import paired_jumps

    g = 200
    place = _walking_place(g)
    mask = np.zeros((g, 3), bool)
    mask[::4] = True  # sparsely labelled: a run of 8 samples spans 29 frames
    mask[:, 2] = True
    wrong = np.zeros((g, 3), bool)
    wrong[np.flatnonzero(mask[:, 0])[10:18], 0] = True
    wrong[100:106, 2] = True
    place[wrong] += [25.0, -10.0]
    place[np.flatnonzero(wrong[:, 0]), 0] += np.linspace(0, 4, 8)[:, None]  # the error drifts a little
    found = paired_jumps(place, mask, threshold=10.0)
    assert (found == wrong).all()
    assert not (found & ~mask).any()


def test_paired_jumps_needs_opposite_jumps_and_a_quiet_run():
    from jarfix.decide.persistent import paired_jumps

    g = 60
    mask = np.ones((g, 3), bool)
    place = _walking_place(g)
    place[20:, 0] += [30.0, 0.0]  # a step that stays: no exit jump
    place[30:, 1] += [30.0, 0.0]
    place[34:, 1] += [-30.0, 45.0]  # leaves at a right angle: not the opposite jump
    place[30:36, 2] += [60.0, 0.0]
    place[32:36, 2] += [[0.0, 40.0], [0.0, 27.0], [0.0, 13.0], [0.0, 0.0]]  # one large jump inside the run
    assert not paired_jumps(place, mask, threshold=20.0).any()
    assert paired_jumps(place, mask, threshold=20.0, quiet=1.0)[30:36, 2].all()


def test_paired_jumps_threshold_rises_with_a_keypoints_usual_jumps():
    from jarfix.decide.persistent import paired_jumps

    g = 80
    mask = np.ones((g, 1), bool)
    fast = np.zeros((g, 1, 2))
    fast[:, 0, 0] = 12.0 * (np.arange(g) % 2)  # jumps by 12 px every frame (a shaking wrist)
    fast[40:44, 0, 1] += 20.0  # a 20 px run: below 4 x the usual 12 px jump
    assert not paired_jumps(fast, mask, threshold=10.0, adaptive=4.0).any()
    assert paired_jumps(
        np.zeros((g, 1, 2)) + np.where(np.arange(g)[:, None, None] // 4 == 10, 20.0, 0.0),
        mask,
        threshold=10.0,
        adaptive=4.0,
    )[40:44].all()


def _wrist_run():
    """A COCO pose drifting 30 px over 90 frames (size 100), and a copy with a wrist 12 % of the size off
    over frames 40-42: (clean, with the run, mask, kinematic tree)."""
    from jarfix.angles.skeleton import build_tree
    from jarfix.research.benchmark.mocap import COCO_LAYOUT

    g, k = 90, COCO_LAYOUT.num_keypoints
    rng = np.random.default_rng(0)
    base = rng.uniform(0, 100, (k, 2))
    clean = base + np.linspace(0, 30, g)[:, None, None] + rng.normal(0, 0.3, (g, k, 2))
    mask = np.ones((g, k), bool)
    xy = clean.copy()
    xy[40:43, 9] += [12.0, 0.0]
    return clean, xy, mask, build_tree(COCO_LAYOUT, annotated=mask)


def test_persistent_and_jump_candidates_find_the_wrist_run():
    from jarfix.decide.outliers import jump_candidates, persistent_candidates
    from jarfix.decide.persistent import persistent_evidence
    from jarfix.settings import Settings

    _, xy, mask, tree = _wrist_run()
    evidence = persistent_evidence(xy, mask, tree)
    found = persistent_candidates(evidence, mask, 100.0, Settings()) | jump_candidates(
        evidence, mask, 100.0, Settings()
    )
    assert found[40:43, 9].all()
    assert found.sum() == 3


def test_paired_jumps_are_judged_leniently_only_where_the_prediction_disagrees():
    # the same wrist run as above: a candidate by its paired jumps either way; judged as persistent
    # evidence (the lenient roughness test) only where its joint-angle prediction is elsewhere
    from jarfix.angles.decomposition import decompose
    from jarfix.decide.outliers import candidates, jump_candidates
    from jarfix.decide.persistent import persistent_evidence
    from jarfix.refine.analysis import Analysis
    from jarfix.settings import Settings

    clean, xy, mask, tree = _wrist_run()
    evidence = persistent_evidence(xy, mask, tree)
    assert jump_candidates(evidence, mask, 100.0, Settings())[40:43, 9].all()

    def predicting(points):  # an analysis whose predictions are ``points`` exactly
        dec = decompose(points, mask, tree)
        return Analysis(tree, dec.angles, dec.lengths, dec.base, points.copy(), dec)

    median = xy.copy()
    for points, lenient in ((clean, True), (xy, False)):
        found, _, persistent = candidates(xy, mask, predicting(points), median, 100.0, Settings(), evidence)
        assert found[40:43, 9].all()
        assert persistent[40:43, 9].tolist() == [lenient] * 3


def test_a_replacement_beyond_the_last_good_sample_goes_a_share_of_the_way_to_the_typical_place():
    from jarfix.decide.persistent import TYPICAL_SHARE, towards_typical_place

    g, k = 12, 2
    mask = np.ones((g, k), bool)
    mask[5, 1] = False  # not annotated: left alone
    gaps = np.zeros((g, k), bool)
    gaps[:3, 0] = True  # a run at the start: before the first good sample
    gaps[6:8, 0] = True  # in the middle: bridged by its own trajectory, left alone
    gaps[9:, 1] = True  # a run at the end, one typical place unknown
    replacement = np.zeros((g, k, 2))
    typical = np.full((g, k, 2), 8.0)
    typical[10, 1] = np.nan
    out = towards_typical_place(mask, gaps, replacement, typical)
    moved = np.zeros((g, k), bool)
    moved[:3, 0] = moved[9, 1] = moved[11, 1] = True
    np.testing.assert_allclose(out[moved], 8.0 * TYPICAL_SHARE)
    np.testing.assert_array_equal(out[~moved], 0.0)
    np.testing.assert_array_equal(towards_typical_place(mask, gaps, replacement, typical, share=0.0), replacement)


def test_held_to_base_works_on_a_sparse_track_whose_base_point_is_unknown_between_labels():
    from jarfix.decide.persistent import held_to_base

    g = 13
    mask = np.zeros((g, 1), bool)
    mask[::4] = True  # labelled every 4th frame: 0, 4, 8, 12
    base = np.stack([np.arange(g, dtype=float) * 10, np.zeros(g)], axis=-1)  # walking right, 10 px a frame
    base[~mask[:, 0]] = np.nan  # unknown between the labels
    xy = np.where(mask[..., None], base[:, None] + [5.0, 2.0], np.nan)
    gaps = np.zeros((g, 1), bool)
    gaps[8:] = True  # the last two labelled samples wrong
    xy[8:] += 40.0
    replacement = np.zeros((g, 1, 2))
    out = held_to_base(xy, mask, gaps, replacement, base)
    np.testing.assert_allclose(out[[8, 12], 0], base[[8, 12]] + [5.0, 2.0])  # moved on with the person
    np.testing.assert_array_equal(out[[9, 10, 11]], 0.0)  # unlabelled frames, no base point: left alone
    np.testing.assert_array_equal(out[:8], 0.0)
