"""Gradient-boosted trees evaluated in numpy: the confidence model's first stage (jarfix.decide.confidence),
fitted by scikit-learn at training time only (jarfix.research.training.forest)."""

from __future__ import annotations

import numpy as np


def forest_logit(x: np.ndarray, trees: dict[str, np.ndarray]) -> np.ndarray:
    """(R,) the raw prediction (the sum of the leaves and the baseline) of gradient-boosted trees for the rows
    of ``x`` (R, F): every tree at once, one level of depth per step. ``trees``: the arrays of
    jarfix.research.training.forest.export (``feature``, ``threshold``, ``missing_left``, ``left``, ``right``,
    ``value``: (trees, nodes); ``depth``, ``baseline``)."""
    x = np.asarray(x, float)
    feature, threshold, missing = trees["feature"], trees["threshold"], trees["missing_left"]
    tree = np.arange(feature.shape[0])[None, :]
    row = np.arange(len(x))[:, None]
    node = np.zeros((len(x), feature.shape[0]), np.int64)
    for _ in range(int(trees["depth"])):
        v = x[row, feature[tree, node]]
        left = np.where(np.isnan(v), missing[tree, node], v <= threshold[tree, node])
        node = np.where(left, trees["left"][tree, node], trees["right"][tree, node])
    return trees["value"][tree, node].sum(axis=1) + float(trees["baseline"])
