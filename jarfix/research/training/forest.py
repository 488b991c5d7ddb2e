"""Gradient-boosted trees for the confidence of fix mode's corrections (scripts/fit_confidence.py): fitted
with scikit-learn's HistGradientBoostingClassifier (``pip install jarfix[train]``) and exported as plain
arrays that jarfix.numerics.forest.forest_logit evaluates in numpy, so that fix mode needs no scikit-learn."""

from __future__ import annotations

import numpy as np

PARAMS = {"max_iter": 150, "learning_rate": 0.1, "max_leaf_nodes": 31, "l2_regularization": 1.0}


def fit(x: np.ndarray, y: np.ndarray, weight: np.ndarray, seed: int = 0, **params):
    """A HistGradientBoostingClassifier of ``y`` (0/1) on ``x``, weighted (PARAMS, updated by ``params``)."""
    from sklearn.ensemble import HistGradientBoostingClassifier  # training only

    model = HistGradientBoostingClassifier(**{**PARAMS, **params}, random_state=seed)
    return model.fit(x, y, sample_weight=weight)


def export(model) -> dict[str, np.ndarray]:
    """The fitted trees of a binary HistGradientBoostingClassifier as (trees, nodes) arrays, padded alike:
    ``feature``, ``threshold`` (a sample goes left where its feature is at most the threshold),
    ``missing_left`` (where a NaN goes), ``left``, ``right`` (a leaf points to itself), ``value`` (the
    leaves'), and ``depth`` and ``baseline`` (the raw prediction before the first tree)."""
    trees = [p[0].nodes for p in model._predictors]  # scikit-learn keeps no public accessor of the trees
    size = max(len(t) for t in trees)
    out = {
        "feature": np.zeros((len(trees), size), np.int16),
        "threshold": np.full((len(trees), size), np.inf),
        "missing_left": np.zeros((len(trees), size), bool),
        "left": np.tile(np.arange(size, dtype=np.int32), (len(trees), 1)),
        "value": np.zeros((len(trees), size)),
    }
    out["right"] = out["left"].copy()
    for i, nodes in enumerate(trees):
        n, leaf = len(nodes), nodes["is_leaf"].astype(bool)
        inner = ~leaf
        out["feature"][i, :n][inner] = nodes["feature_idx"][inner]
        out["threshold"][i, :n][inner] = nodes["num_threshold"][inner]
        out["missing_left"][i, :n][inner] = nodes["missing_go_to_left"][inner].astype(bool)
        out["left"][i, :n][inner] = nodes["left"][inner]
        out["right"][i, :n][inner] = nodes["right"][inner]
        out["value"][i, :n][leaf] = nodes["value"][leaf]
    out["depth"] = np.array(max(int(t["depth"].max()) for t in trees))
    out["baseline"] = np.array(float(np.ravel(model._baseline_prediction)[0]))
    return out
