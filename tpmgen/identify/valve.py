"""The valve and the loop latency from the pressure logs: full-open area, spool natural
frequency and damping, and plant.latency_s, by output-error least squares on short windows.

Why windows and not one multiple-shooting NLP: the spool's state is not measured, and the
valve's dead zone, flow function and stroke limit put kinks into the pressure rates on which
IPOPT cycled. Here the spool is simulated from the logged command alone (its dynamics do not
depend on the pressures), so every window starts with a burn-in of BURN_IN periods in which
the spool forgets its guessed start (at the target of the held command, at rest); then the
pressures start from their measured values and the twin's pressure rates are integrated over
SCORED periods, driven by the measured motion (cubic Hermite between encoder samples); the
residual is the predicted minus the measured pressure at each of those samples. All windows
are integrated at once (numpy arrays), on the plant's sub-step grid, cut at the instant the
delayed command switches (t_k + L: the latency's fraction of a period moves that cut, as in
the twin's plant), so the cost is continuous in L. scipy's trust-region least squares solves
the four parameters from the best point of a coarse latency grid.

Formulas: tpmgen.symbolic.twin.plant_derivative (eq 20 with the valve and the leakage), the
spool's rows included, lambdified; nothing retyped.
"""

from __future__ import annotations

import math

import numpy as np
import sympy as sp

from tpmgen.identify.numerics import (_correlation_time, _hermite, cluster_covariance, cluster_jackknife,
                                     t_quantile_975)
from tpmgen.symbolic import pneumatics as pn
from tpmgen.symbolic import twin

KEYS = ("valve.full_open_area_m2", "valve.natural_frequency_hz", "valve.damping_ratio", "plant.latency_s")
BURN_IN = 5                 # periods: the spool's guessed start decays (>= 5 time constants on the default rig)
SCORED = 4                  # periods scored per window, from measured pressures
MAX_WINDOWS = 200           # over all axes and logs (the CLI default; about 1 s of CPU per 10 windows)
MAX_LATENCY_PERIODS = 2.2   # the search covers latencies 0 .. 2.2 control periods (11 ms at 200 Hz)
MIN_WINDOWS = 20
LATENCY_GRID_PERIODS = 0.5  # the coarse latency grid that starts the search (the cost is smooth in between)


def _rates(rig):
    free = (pn.w, pn.f_v, pn.zeta_v)
    values = {**pn.constants(rig), **twin.constants(rig)}
    consts = {s: v for s, v in values.items() if s not in free}
    exprs = [e.subs(consts) for e in twin.plant_derivative()[2:6]]
    args = (pn.x1, pn.x2, pn.x3, pn.x4, pn.spool, pn.spool_velocity, pn.volts, *free)
    f = sp.lambdify(args, exprs, "numpy")
    g = sp.lambdify(args, exprs[2:], "numpy")      # the spool's rows alone (the burn-in)

    def rates(y, x1, x2, v, theta, spool_only=False):
        if spool_only:
            out = [np.zeros_like(v), np.zeros_like(v), *g(x1, x2, y[0], y[1], y[2], y[3], v, *theta)]
        else:
            out = f(x1, x2, y[0], y[1], y[2], y[3], v, *theta)
        return np.array([np.broadcast_to(np.asarray(o, dtype=float), v.shape) for o in out])
    return rates


def _casadi_rates(rig, w):
    """The same rates as a casadi Function mapped over w windows (a few microseconds per call
    where the lambdified numpy one costs a millisecond)."""
    from tpmgen.identify import models

    fm = models.pneumatic_rates(rig, list(KEYS[:3])).map(max(w, 1))
    spool = _rates(rig)

    def rates(y, x1, x2, v, theta, spool_only=False):
        if spool_only:       # the spool's rows do not depend on the pressures or the motion
            return spool(y, v, v, v, theta, True)
        th = np.tile(np.asarray(theta, dtype=float)[:, None], (1, max(w, 1)))
        return np.array(fm(y, x1[None, :], x2[None, :], v[None, :], th))
    return rates




class Windows:
    """The scored windows of the logs: per window the log, axis and first sample."""

    def __init__(self, rig, logs, max_windows=MAX_WINDOWS):
        self.rig = rig
        self.period = rig.control_period_s
        self.substeps = rig.sampling.plant_substeps
        centre, dz = rig.valve.voltage_centre_v, rig.valve.dead_zone_v
        lead = int(math.ceil(MAX_LATENCY_PERIODS)) + 2
        span = BURN_IN + SCORED
        cands = []
        for lg in logs:
            n = lg.t.size
            for a in range(3):
                v = lg.volts[:, a]
                for k0 in range(lead, n - span - 1, span):
                    # the valve open somewhere in the window or just before it: the pressures respond
                    if np.any(np.abs(v[k0 - lead:k0 + span] - centre) > 2 * dz):
                        cands.append((lg, a, k0))
        if len(cands) > max_windows:
            pick = np.linspace(0, len(cands) - 1, max_windows).round().astype(int)
            cands = [cands[i] for i in pick]
        self.items = cands
        w = len(cands)
        self._rates = None
        self.size = w
        if not w:
            return
        # Per window and period: the commands (for every whole delay 0..lead-1) and the motion
        # at the RK4 stage points of every sub-step (fine grid: 2 per sub-step).
        h = 1.0 / self.substeps
        stages = np.arange(2 * self.substeps + 1) * h / 2               # fractions of a period
        self.volts = np.empty((w, span + lead))
        self.x1 = np.empty((w, span, stages.size))
        self.x2 = np.empty((w, span, stages.size))
        self.pa = np.empty((w, SCORED + 1))
        self.pb = np.empty((w, SCORED + 1))
        for i, (lg, a, k0) in enumerate(cands):
            self.volts[i] = lg.volts[k0 - lead:k0 + span, a]
            u = (np.arange(k0, k0 + span)[:, None] + stages[None, :]).ravel()
            x1, x2 = _hermite(lg.x[:, a], u)
            self.x1[i] = x1.reshape(span, -1)
            self.x2[i] = x2.reshape(span, -1) / self.period
            self.pa[i] = lg.pa[k0 + BURN_IN:k0 + span + 1, a]
            self.pb[i] = lg.pb[k0 + BURN_IN:k0 + span + 1, a]
        self.lead = lead
        self.stages = stages

    def simulate(self, area, freq, damping, latency):
        """Predicted (P_a, P_b) at the scored samples, (W, SCORED) each."""
        T, m = self.period, self.substeps
        theta = (area, freq, damping)
        n_delay = int(math.floor(latency / T + 1e-9))
        frac = latency / T - n_delay                     # the switch inside the period
        w = self.size
        # The command in force at t_k0 (before the switch of period k0): V[k0 - n_delay - 1].
        col = (lambda k: self.lead + k - n_delay)       # column of V[k0 + k - n_delay]
        v0 = self.volts[:, col(0) - 1]
        y = np.zeros((4, w))
        y[2] = np.clip(spool_target(self.rig, v0), -1.0, 1.0)
        y[0], y[1] = self.pa[:, 0], self.pb[:, 0]
        out_a, out_b = np.empty((w, SCORED)), np.empty((w, SCORED))
        for k in range(BURN_IN + SCORED):
            if k == BURN_IN:
                y[0], y[1] = self.pa[:, 0], self.pb[:, 0]
            v_old, v_new = self.volts[:, col(k) - 1], self.volts[:, col(k)]
            cuts = sorted(set([j / m for j in range(m + 1)] + ([frac] if 0.0 < frac < 1.0 else [])))
            for a, b in zip(cuts[:-1], cuts[1:]):
                volt = v_new if a >= frac - 1e-12 else v_old
                d = (b - a) * T
                # motion at a, (a+b)/2, b: from the fine grid (linear between its points)
                spool_only = k < BURN_IN
                pts = [(None, None) if spool_only else (self._at(k, s, 1), self._at(k, s, 2))
                       for s in (a, 0.5 * (a + b), b)]
                f = (lambda yy, p: self.rates(yy, p[0], p[1], volt, theta, spool_only))
                k1 = f(y, pts[0])
                k2 = f(y + d / 2 * k1, pts[1])
                k3 = f(y + d / 2 * k2, pts[1])
                k4 = f(y + d * k3, pts[2])
                y = y + d / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
                # the spool's stroke [-1, 1] (tpmgen.model.plant.spool_stroke_limit)
                hi, lo = y[2] > 1.0, y[2] < -1.0
                y[3] = np.where(hi, np.minimum(y[3], 0.0), np.where(lo, np.maximum(y[3], 0.0), y[3]))
                y[2] = np.clip(y[2], -1.0, 1.0)
            if k >= BURN_IN:
                out_a[:, k - BURN_IN], out_b[:, k - BURN_IN] = y[0], y[1]
        return out_a, out_b

    @property
    def rates(self):
        if self._rates is None:         # built on first use (sympy and casadi take a second or two)
            self._rates = _casadi_rates(self.rig, self.size)
        return self._rates

    def _at(self, k, s, which):
        grid = self.x1 if which == 1 else self.x2
        pos = s * 2 * self.substeps
        j = min(int(math.floor(pos + 1e-9)), grid.shape[2] - 2)
        t = pos - j
        return grid[:, k, j] * (1 - t) + grid[:, k, j + 1] * t

    def residual(self, area, freq, damping, latency, sigma_p):
        pa, pb = self.simulate(area, freq, damping, latency)
        return np.concatenate([((pa - self.pa[:, 1:]) / sigma_p).ravel(), ((pb - self.pb[:, 1:]) / sigma_p).ravel()])


_TARGET = {}


def spool_target(rig, volts):
    key = id(rig)
    if key not in _TARGET:
        _TARGET[key] = sp.lambdify(pn.volts, pn.spool_command().subs(pn.constants(rig)), "numpy")
    f = _TARGET[key]
    return np.array([float(f(v)) for v in np.asarray(volts, dtype=float)])


def fit(rig, logs, sigma_p, progress=None, max_windows=MAX_WINDOWS):
    """(estimates {key: (value, half-width 95 %)}, detail) or (None, reason)."""
    from scipy.optimize import least_squares

    progress = progress or (lambda s: None)
    win = Windows(rig, logs, max_windows)
    if win.size < MIN_WINDOWS:
        return None, f"{win.size} windows with the valve open (at least {MIN_WINDOWS} needed)"
    T = rig.control_period_s
    base = np.array([rig.valve.full_open_area_m2, rig.valve.natural_frequency_hz, rig.valve.damping_ratio])

    def unpack(z):
        return (*(base * np.exp(z[:3])), z[3] * T)

    def res(z):
        return win.residual(*unpack(z), sigma_p)

    grid = np.arange(0.0, MAX_LATENCY_PERIODS + 1e-9, LATENCY_GRID_PERIODS)
    costs = [float(np.sum(res(np.array([0.0, 0.0, 0.0, g])) ** 2)) for g in grid]
    g0 = float(grid[int(np.argmin(costs))])
    progress(f"identify fit: valve and latency on {win.size} windows, latency grid best {g0 * T * 1e3:.1f} ms")
    sol = least_squares(res, np.array([0.0, 0.0, 0.0, g0]), method="trf", x_scale=np.array([0.1, 0.1, 0.1, 0.05]),
                        bounds=([-2.3, -2.3, -2.3, 0.0], [2.3, 2.3, 1.6, MAX_LATENCY_PERIODS]),
                        diff_step=np.array([1e-4, 1e-4, 1e-4, 1e-3]), xtol=1e-6, ftol=1e-7, max_nfev=40)
    z = sol.x
    r = sol.fun
    jac = sol.jac
    dof = max(1, r.size - 4)
    s2 = float(r @ r) / dof
    try:
        inv = np.linalg.inv(jac.T @ jac)
        cov_fisher = s2 * inv * _correlation_time(r)
        # Cluster-robust: each window's residuals one cluster (correlated inside, by the
        # window's shared start and the model error along it), the windows independent.
        labels = np.tile(np.repeat(np.arange(win.size), SCORED), 2)
        cov_windows, n_clusters = cluster_covariance(-inv @ jac.T, r, labels)
        cov_jack, _ = cluster_jackknife(-inv @ jac.T, r, labels, jac.T @ jac)
        var = np.maximum(np.diag(cov_fisher), np.diag(cov_jack))
        quantile = t_quantile_975(n_clusters - 1)
    except np.linalg.LinAlgError:
        cov_fisher = cov_windows = cov_jack = np.full((4, 4), np.inf)
        var, quantile = np.full(4, np.inf), 1.96
    values = unpack(z)
    # d value / d z: value for the log-scaled three, T for the latency
    dvdz = np.array([values[0], values[1], values[2], T])
    half = quantile * np.sqrt(np.maximum(var, 0.0)) * dvdz
    half_fisher = 1.96 * np.sqrt(np.maximum(np.diag(cov_fisher), 0.0)) * dvdz
    half_windows = quantile * np.sqrt(np.maximum(np.diag(cov_windows), 0.0)) * dvdz
    half_jack = quantile * np.sqrt(np.maximum(np.diag(cov_jack), 0.0)) * dvdz
    out = {k: (float(v), float(hw)) for k, v, hw in zip(KEYS, values, half)}
    detail = {"windows": win.size, "njev": int(sol.njev or 0), "status": int(sol.status), "rms_residual_pa": float(np.sqrt(np.mean(r ** 2))) * sigma_p,
              "nfev": int(sol.nfev), "latency_grid_best_s": g0 * T, "at_bound": bool(np.any(sol.active_mask != 0)),
              "half_width_fisher": dict(zip(KEYS, map(float, half_fisher))),
              "half_width_windows": dict(zip(KEYS, map(float, half_windows))),
              "half_width_jackknife": dict(zip(KEYS, map(float, half_jack)))}
    # The fitted model's pressures at the scored samples, per window (for --plot).
    pa, pb = win.simulate(*values)
    detail["prediction"] = [(lg, a, np.arange(k0 + BURN_IN + 1, k0 + BURN_IN + SCORED + 1), pa[i], pb[i])
                            for i, (lg, a, k0) in enumerate(win.items)]
    return out, detail
