"""The interval estimators of tpmgen.identify.numerics against what they stand for: the
linearised delete-one-cluster jackknife against exact delete-one refits of a linear least-squares
problem with clustered, heteroscedastic errors; the sandwich's scores summed per cluster."""

from __future__ import annotations

import numpy as np

from tpmgen.identify.numerics import cluster_covariance, cluster_jackknife, t_quantile_975


def _problem(seed=3, n=240, p=3, clusters=30):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, p))
    labels = rng.permutation(np.repeat(np.arange(clusters), n // clusters))
    shared = rng.normal(size=clusters)[labels]              # correlated inside a cluster
    y = x @ np.arange(1.0, p + 1.0) + rng.normal(size=n) * (1 + np.abs(x[:, 0])) + shared
    info = x.T @ x
    theta = np.linalg.solve(info, x.T @ y)
    return x, y, labels, info, theta, y - x @ theta


def test_linearised_jackknife_is_the_exact_delete_one_cluster_jackknife():
    x, y, labels, info, theta, r = _problem()
    cov, c = cluster_jackknife(np.linalg.solve(info, x.T), r, labels, info)
    moves = np.array([np.linalg.lstsq(x[labels != j], y[labels != j], rcond=None)[0] - theta for j in range(c)])
    centred = moves - moves.mean(axis=0)
    np.testing.assert_allclose(cov, centred.T @ centred * (c - 1) / c, rtol=1e-9, atol=1e-14)


def test_sandwich_sums_the_scores_per_cluster():
    x, y, labels, info, theta, r = _problem(seed=4)
    g = np.linalg.solve(info, x.T)
    cov, c = cluster_covariance(g, r, labels)
    scores = np.array([g[:, labels == j] @ r[labels == j] for j in range(c)])
    np.testing.assert_allclose(cov, scores.T @ scores * c / (c - 1), rtol=1e-12)
    assert abs(t_quantile_975(10**6) - 1.959964) < 1e-5 and abs(t_quantile_975(9) - 2.262157) < 1e-5
