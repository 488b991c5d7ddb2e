"""The confidence model's trees: fitted by scikit-learn (jarfix.research.training.forest), evaluated by
fix mode in numpy (jarfix.numerics.forest.forest_logit) with the same result."""

import numpy as np
import pytest

pytest.importorskip("sklearn")

from jarfix.numerics.forest import forest_logit  # noqa: E402
from jarfix.research.training import forest  # noqa: E402


def test_the_exported_trees_predict_what_scikit_learn_predicts_missing_values_included():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(3000, 6))
    x[rng.random(x.shape) < 0.05] = np.nan
    y = (np.nan_to_num(x[:, 0]) + np.nan_to_num(x[:, 1]) ** 2 > 1).astype(float)
    model = forest.fit(x, y, np.ones(len(y)), max_iter=40)
    trees = forest.export(model)
    assert trees["feature"].shape[0] == model.n_iter_
    fresh = rng.normal(size=(500, 6))
    fresh[rng.random(fresh.shape) < 0.05] = np.nan
    for rows in (x, fresh):
        assert np.allclose(forest_logit(rows, trees), model.decision_function(rows), atol=1e-12)
    assert forest_logit(np.zeros((0, 6)), trees).shape == (0,)
