"""Small numerical helpers the identification's fits share: cubic Hermite interpolation of
sampled signals and the residuals' correlation time."""

from __future__ import annotations

import numpy as np


def _hermite(y, u):
    """Cubic Hermite interpolation of samples y (N,) (unit spacing, central-difference slopes)
    at fractional indices u: (value, derivative per sample)."""
    y = np.asarray(y, dtype=float)
    n = y.size
    m = np.empty(n)
    m[1:-1] = 0.5 * (y[2:] - y[:-2])
    m[0], m[-1] = y[1] - y[0], y[-1] - y[-2]
    k = np.clip(np.floor(u).astype(int), 0, n - 2)
    s = u - k
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    val = h00 * y[k] + h10 * m[k] + h01 * y[k + 1] + h11 * m[k + 1]
    d00, d10, d01, d11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
    der = d00 * y[k] + d10 * m[k] + d01 * y[k + 1] + d11 * m[k + 1]
    return val, der


def _correlation_time(r, max_lag: int = 50) -> float:
    """1 + 2 sum of the residuals' autocorrelations (to the first below 0.05): the factor by
    which correlated residuals (model error along a run, not white noise) shrink the number of
    independent samples, and so widen the Fisher interval."""
    r = np.asarray(r, dtype=float) - np.mean(r)
    var = float(r @ r)
    if var <= 0.0 or r.size < 10:
        return 1.0
    total = 1.0
    for lag in range(1, min(max_lag, r.size // 4)):
        rho = float(r[:-lag] @ r[lag:]) / var
        if rho < 0.05:
            break
        total += 2.0 * rho
    return total


def cluster_covariance(influence, r, clusters):
    """Cluster-robust (sandwich) covariance of a least-squares estimate whose linear response
    to the residuals is d theta = influence @ d r (influence (n_theta, n_r)): residuals inside a
    cluster (one run of motion, one pressure window) may be correlated in any way, clusters are
    taken as independent. Returns (cov, clusters' count); the small-sample factor c / (c - 1)
    is applied (the interval then uses Student's t with c - 1 degrees of freedom)."""
    influence = np.asarray(influence, dtype=float)
    r = np.asarray(r, dtype=float).ravel()
    clusters = np.asarray(clusters).ravel()
    labels, inverse = np.unique(clusters, return_inverse=True)
    c = labels.size
    scores = np.zeros((c, influence.shape[0]))
    np.add.at(scores, inverse, (influence * r[None, :]).T)
    cov = scores.T @ scores * (c / max(c - 1, 1))
    return 0.5 * (cov + cov.T), c


def t_quantile_975(dof: int) -> float:
    """The two-sided 95 % quantile of Student's t with ``dof`` degrees of freedom."""
    from scipy.stats import t

    return float(t.ppf(0.975, max(int(dof), 1)))


def cluster_jackknife(influence, r, clusters, information):
    """Delete-one-cluster jackknife covariance of a least-squares estimate, linearised: with the
    information I = sum_c J_c^T J_c (J_c: cluster c's Jacobian with its own local unknowns
    eliminated) and influence = I^-1 J^T, leaving cluster c out moves the estimate by
    (I - I_c)^-1 J_c^T r_c, where J_c^T = I influence_c and I_c = J_c^T J_c. Unlike
    cluster_covariance this sees the leverage of a few clusters that carry most of the
    information (the one-way runs with the largest accelerations). Returns (cov, clusters)."""
    influence = np.asarray(influence, dtype=float)
    r = np.asarray(r, dtype=float).ravel()
    info = np.asarray(information, dtype=float)
    labels, inverse = np.unique(np.asarray(clusters).ravel(), return_inverse=True)
    c = labels.size
    p = influence.shape[0]
    jt = influence                                                           # (p, n_r)
    moves = np.zeros((c, p))
    order = np.argsort(inverse, kind="stable")
    bounds = np.searchsorted(inverse[order], np.arange(c + 1))
    for j in range(c):
        idx = order[bounds[j]:bounds[j + 1]]
        jc_t = info @ jt[:, idx]                 # J_c^T (p, n_c)
        info_c = jc_t @ jc_t.T
        try:
            moves[j] = np.linalg.solve(info - info_c, jc_t @ r[idx])
        except np.linalg.LinAlgError:
            moves[j] = np.inf
    centred = moves - moves.mean(axis=0)
    cov = centred.T @ centred * ((c - 1) / max(c, 1))
    return 0.5 * (cov + cov.T), c
