import numpy as np


def test_roughness_runs_are_counted_over_labelled_samples():
    from jarfix.trajectory import run_totals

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
