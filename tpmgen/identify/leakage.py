"""Leakage and dead volume from the pressures at rest (the valve closed, the piston still).

With the spool inside the valve's overlap (|s_v| <= d: no flow through the orifices) and the
piston stuck (x2 = 0, the volume constant) eq 20's pressure rates reduce to the leakage's
(tpmgen.symbolic.twin.leakage_rates, lambdified: nothing retyped):

    P_a' = -k R T_a (K_ab (P_a - P_b) + K_e (P_a - P_e) + K_n (2 P_a - P_s - P_e)) / (A (x1 + Delta))
    P_b' =  k R T_b (K_ab (P_a - P_b) - K_e (P_b - P_e) - K_n (2 P_b - P_s - P_e)) / (A (l - x1 + Delta))

linear in the three leakage coefficients (piston K_ab, atmosphere K_e, the valve's null
leakage K_n) at a given dead length Delta. A rest window: REST_SAMPLES or more samples with
the encoder still and the logged command inside 0.9 of the dead zone, from SETTLE periods
before it on (the latency and the spool's lag). Per window the slope of each pressure (a
straight-line fit, its standard error from the sensor noise) is the measured rate at the
window's mean pressures. Weighted least squares gives the coefficients at each Delta of a
grid, the estimate at the profile's best Delta; their intervals are the delete-one-window
jackknife's (or the residuals' variance, whichever is wider), Student's t, joined over Delta's
profile interval (Delta scales them through x1 + Delta). Few windows give wide intervals and
the "not identified" flag, never a confident number.

Delta is profiled (the cost over a grid, the interval where it rises by 3.84 times the
residual variance) but reported as not identified, the base rig's value kept: the rates
depend on it only through x1 + Delta with x1 several times Delta over the plan's holds, so a
small model error moves it; on the default twin (Delta 30 mm) the profile's interval did not
hold it twice (docs/identify.md, bench/results/identify/README.md).
"""

from __future__ import annotations

import math

import numpy as np
import sympy as sp

from tpmgen.identify.numerics import cluster_jackknife, t_quantile_975
from tpmgen.symbolic import pneumatics as pn
from tpmgen.symbolic import twin

LEAK_KEYS = ("cylinder.piston_leak_kg_per_s_pa", "cylinder.atmosphere_leak_kg_per_s_pa",
             "valve.null_leakage_kg_per_s_pa")
DEAD_KEY = "pneumatics.dead_length_m"
KEYS = (*LEAK_KEYS, DEAD_KEY)
REST_SAMPLES = 10          # a rest window's length (control periods)
SETTLE = 4                 # periods of the command inside the dead zone before a window starts
MIN_WINDOWS = 6
DEAD_GRID = np.geomspace(0.1, 10.0, 41)     # Delta / the base rig's, profiled


def _rate_functions(rig):
    """(P_a', P_b') of the leakage as numpy functions of (x1, P_a, P_b, K_ab, K_e, K_n, Delta, P_s),
    P_s the supply pressure at the valve (the null leakage draws from it)."""
    free = (twin.leak_piston, twin.leak_atmosphere, twin.leak_null, pn.Delta, pn.P_s)
    consts = {s: v for s, v in {**pn.constants(rig), **twin.constants(rig)}.items() if s not in free}
    exprs = [e.subs(consts) for e in twin.leakage_rates()]
    return sp.lambdify((pn.x1, pn.x3, pn.x4, *free), exprs, "numpy")


def rest_windows(rig, logs):
    """[(log, axis, k0, k1)] of the rest windows."""
    centre, dz = rig.valve.voltage_centre_v, rig.valve.dead_zone_v
    res = rig.sensors.encoder_resolution_m
    stroke = rig.geometry.stroke_m
    out = []
    for lg in logs:
        if not lg.has_pressures:
            continue
        for a in range(3):
            closed = np.abs(lg.volts[:, a] - centre) < 0.9 * dz
            x = lg.x[:, a]
            still = np.r_[False, np.abs(np.diff(x)) < 0.5 * res]
            ok = closed & still & (x > 2e-3) & (x < stroke - 2e-3)
            k, n = SETTLE, x.size
            while k < n:
                if ok[k] and np.all(closed[k - SETTLE:k]):
                    j = k
                    while j < n and ok[j] and abs(x[j] - x[k]) < 0.5 * res:
                        j += 1
                    if j - k >= REST_SAMPLES:
                        out.append((lg, a, k, j))
                    k = j + 1
                else:
                    k += 1
    return out


def fit(rig, logs, sigma_p, valve=None):
    """({key: (value, lo, hi)}, detail) or (None, reason): the three coefficients at the profile's
    Delta, and Delta's profile (its caller reports it as not identified). ``valve``: (area,
    frequency, damping, latency) for the supply droop's known term (tpmgen.identify.supply_terms:
    the supply pressure at the valves over each rest window, the other valves drawing); None or a
    rig without the droop: the set pressure."""
    wins = rest_windows(rig, logs)
    if len(wins) < MIN_WINDOWS:
        return None, {"rest_windows": len(wins), "reason": f"{len(wins)} rest windows (the valve inside its "
                      f"dead zone and the piston still for >= {REST_SAMPLES} samples; at least {MIN_WINDOWS} "
                      "needed)"}
    from tpmgen.identify import supply_terms

    f = _rate_functions(rig)
    T = rig.control_period_s
    line = {}
    if valve is not None and supply_terms.active(rig):
        for lg, *_ in wins:
            if id(lg) not in line:
                line[id(lg)] = supply_terms.line_pressure(rig, lg, *valve)
    p_set = float(rig.pneumatics.supply_pressure_pa)
    supply = []
    rows = []
    for lg, a, k0, k1 in wins:
        supply += [float(np.mean(line[id(lg)][k0:k1])) if id(lg) in line else p_set] * 2
        t = (np.arange(k0, k1) - 0.5 * (k0 + k1 - 1)) * T
        n = t.size
        se = sigma_p / math.sqrt(float(t @ t))              # the slope's standard error
        for p in (lg.pa[k0:k1, a], lg.pb[k0:k1, a]):
            rows.append((float(np.polyfit(t, p, 1)[0]), se))
        rows[-2] += (float(lg.x[k0, a]), float(np.mean(lg.pa[k0:k1, a])), float(np.mean(lg.pb[k0:k1, a])))
        rows[-1] += rows[-2][2:]
        assert n >= REST_SAMPLES
    meas = np.array([r[0] for r in rows])
    se = np.array([r[1] for r in rows])
    x1 = np.array([r[2] for r in rows])
    pa = np.array([r[3] for r in rows])
    pb = np.array([r[4] for r in rows])
    chamber = np.tile([0, 1], len(wins))
    ps = np.array(supply)
    scale = 1e-11                                          # coefficients in units of 1e-11 kg/(s Pa)
    base_dead = float(rig.pneumatics.dead_length_m)

    def design(dead):
        cols = []
        for j in range(3):
            unit = [0.0, 0.0, 0.0]
            unit[j] = scale
            ra, rb = f(x1, pa, pb, *unit, dead, ps)
            cols.append(np.where(chamber == 0, np.broadcast_to(ra, x1.shape), np.broadcast_to(rb, x1.shape)))
        return np.column_stack(cols) / se[:, None]

    y = meas / se

    def solve(g):
        X = design(g * base_dead)
        coef, *_ = np.linalg.lstsq(X, y, rcond=None)
        coef = np.maximum(coef, 0.0)                       # leakage coefficients are nonnegative
        r = y - X @ coef
        return float(r @ r), coef, X, r

    # The profile over Delta: a coarse grid, then a fine one over the coarse interval.
    coarse = [solve(g)[0] for g in DEAD_GRID]
    i = int(np.argmin(coarse))
    dof = max(1, y.size - 4)
    s2 = coarse[i] / dof
    near = [j for j, c in enumerate(coarse) if c - coarse[i] <= 3.84 * s2]
    lo_g, hi_g = DEAD_GRID[max(0, min(near) - 1)], DEAD_GRID[min(len(DEAD_GRID) - 1, max(near) + 1)]
    fine = np.geomspace(lo_g, hi_g, 201)
    sols = [solve(g) for g in fine]
    costs = [c[0] for c in sols]
    i = int(np.argmin(costs))
    _, coef, X, r = sols[i]
    s2 = costs[i] / dof
    inside = [g for g, c in zip(fine, costs) if c - costs[i] <= 3.84 * s2]
    dead = fine[i] * base_dead
    dead_lo, dead_hi = min(inside) * base_dead, max(inside) * base_dead
    edge = bool(min(inside) <= DEAD_GRID[0] * 1.0001 or max(inside) >= DEAD_GRID[-1] * 0.9999)
    # The coefficients at the profile's best Delta (the joint least squares), their interval
    # the jackknife's at each Delta of the profile's interval, joined: Delta's uncertainty
    # (it scales the coefficients through x1 + Delta) widens them.
    def interval(g):
        _, coef, X, r = solve(g)
        s2g = float(r @ r) / dof
        inv = np.linalg.pinv(X.T @ X)
        labels = np.repeat(np.arange(len(wins)), 2)
        cov_w, n_clusters = cluster_jackknife(inv @ X.T, r, labels, X.T @ X)
        var = np.maximum(np.diag(cov_w), s2g * np.diag(inv))
        half = t_quantile_975(n_clusters - 1) * np.sqrt(np.maximum(var, 0.0))
        return coef, coef - half, coef + half

    best, lo, hi = interval(fine[i])
    for g in (min(inside), max(inside)):
        _, lo_g, hi_g = interval(g)
        lo, hi = np.minimum(lo, lo_g), np.maximum(hi, hi_g)
    out = {}
    for key, c, a, b in zip(LEAK_KEYS, best, lo, hi):
        out[key] = (float(c * scale), max(0.0, float(a * scale)), float(b * scale))
    out[DEAD_KEY] = (float(dead), float(dead_lo), float(dead_hi))
    detail = {"rest_windows": len(wins), "positions_m": [float(min(x1)), float(max(x1))],
              "rms_rate_residual_pa_per_s": float(np.sqrt(np.mean((r * se) ** 2))),
              "dead_length_at_grid_edge": bool(edge),
              # d ln(rate) / d ln(Delta) = -Delta / (x1 + Delta) (chamber A; B likewise from the other end):
              # how much the rest rates say about Delta against the coefficients' one-for-one scale
              "dead_length_rate_sensitivity": float(np.median(
                  np.where(chamber == 0, base_dead / (x1 + base_dead),
                           base_dead / (rig.geometry.stroke_m - x1 + base_dead))))}
    return out, detail
