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

import dataclasses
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
START_SHIFT_PA = 1000.0     # the chamber start's shift for its sensitivity (the windows' free start)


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


def _casadi_rates(rig, w, supply=False):
    """The same rates as a casadi Function mapped over w windows (a few microseconds per call
    where the lambdified numpy one costs a millisecond). With ``supply`` the supply pressure at
    the valves is an input (per window; the supply droop), else the rig's set pressure."""
    from tpmgen.identify import models

    fm = models.pneumatic_rates(rig, list(KEYS[:3]), supply_input=supply).map(max(w, 1))
    spool = _rates(rig)

    def rates(y, x1, x2, v, theta, spool_only=False, supply_pa=None):
        if spool_only:       # the spool's rows do not depend on the pressures or the motion
            return spool(y, v, v, v, theta, True)
        th = np.tile(np.asarray(theta, dtype=float)[:, None], (1, max(w, 1)))
        if supply:
            return np.array(fm(y, x1[None, :], x2[None, :], v[None, :], th, supply_pa[None, :]))
        return np.array(fm(y, x1[None, :], x2[None, :], v[None, :], th))
    return rates


class Windows:
    """The scored windows of the logs: per window the log, axis and first sample."""

    def __init__(self, rig, logs, max_windows=MAX_WINDOWS, sensor_lag=True, free_start=True):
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
        self._rates, self._tiled = {}, {}
        self.size = w
        self.free_start = bool(free_start)
        self.supply = None          # (W, periods, sub-steps): the supply pressure at the valves (set_supply)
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
        # The pressure sensors' lag (sensors.pressure_bandwidth_hz; the readings are the logs'):
        # the model's pressures pass the plant's filter once a sub-step (its update linear in the
        # reading and the sub-step's start and end pressures, sensor_terms.substep_update), and the
        # scored values are the filtered ones. The window's chamber pressures start from the
        # readings mapped back (tpmgen.identify.sensor_terms), its filter from the readings.
        from tpmgen.identify import sensor_terms

        self.lag_gain = sensor_terms.substep_gain(rig) if sensor_lag else 0.0
        self.lag_update = sensor_terms.substep_update(rig)
        self.pa0 = np.empty(w)
        self.pb0 = np.empty(w)
        for i, (lg, a, k0) in enumerate(cands):
            self.volts[i] = lg.volts[k0 - lead:k0 + span, a]
            u = (np.arange(k0, k0 + span)[:, None] + stages[None, :]).ravel()
            x1, x2 = _hermite(lg.x[:, a], u)
            self.x1[i] = x1.reshape(span, -1)
            self.x2[i] = x2.reshape(span, -1) / self.period
            self.pa[i] = lg.pa[k0 + BURN_IN:k0 + span + 1, a]
            self.pb[i] = lg.pb[k0 + BURN_IN:k0 + span + 1, a]
            start = max(0, k0 + BURN_IN - 20)
            if self.lag_gain > 0.0:
                self.pa0[i] = sensor_terms.unlag(rig, lg.pa[start:k0 + BURN_IN + 1, a])[-1]
                self.pb0[i] = sensor_terms.unlag(rig, lg.pb[start:k0 + BURN_IN + 1, a])[-1]
        self.lead = lead
        self.stages = stages
        # The chamber pressures the supply's draw is computed from (the readings with the lag's
        # inverse; tpmgen.identify.supply_terms), per log that has a window.
        self._chamber = {}
        for lg, _, _ in cands:
            if id(lg) not in self._chamber:
                back = ((lambda y: np.column_stack([sensor_terms.unlag(rig, y[:, a]) for a in range(3)]))
                        if self.lag_gain > 0.0 else (lambda y: y))
                self._chamber[id(lg)] = dataclasses.replace(lg, pa=back(lg.pa), pb=back(lg.pb))

    def set_supply(self, area, freq, damping, latency):
        """The supply pressure at the valves over every window (the droop, a known term of the
        rig file's regulator and line: tpmgen.identify.supply_terms), predicted from the three
        valves' flows at these valve parameters and latency."""
        from tpmgen.identify import supply_terms

        line = {key: supply_terms.line_pressure(self.rig, lg, area, freq, damping, latency)
                for key, lg in self._chamber.items()}
        span = BURN_IN + SCORED
        self.supply = np.stack([line[id(lg)][k0:k0 + span] for lg, _, k0 in self.items])
        self._tiled = {}

    def simulate(self, area, freq, damping, latency, start_shift_pa=None):
        """Predicted (P_a, P_b) at the scored samples, (W, SCORED) each. With ``start_shift_pa``
        the same windows again, their chamber pressures started that much higher: (P_a, P_b,
        P_a', P_b'), the second pair the shifted start's (one batch: the rates mapped over 2 W)."""
        T, m = self.period, self.substeps
        theta = (area, freq, damping)
        n_delay = int(math.floor(latency / T + 1e-9))
        frac = latency / T - n_delay                     # the switch inside the period
        twice = start_shift_pa is not None
        rep = 2 if twice else 1
        w = self.size * rep
        tile = (lambda a: np.concatenate([a, a]) if twice else a)
        volts, pa_meas, pb_meas = tile(self.volts), tile(self.pa[:, 0]), tile(self.pb[:, 0])
        pa0, pb0 = (self.pa0, self.pb0) if self.lag_gain > 0.0 else (self.pa[:, 0], self.pb[:, 0])
        if twice:
            pa0, pb0 = np.concatenate([pa0, pa0 + start_shift_pa]), np.concatenate([pb0, pb0 + start_shift_pa])
        grids = self._grids(rep)
        # The command in force at t_k0 (before the switch of period k0): V[k0 - n_delay - 1].
        col = (lambda k: self.lead + k - n_delay)       # column of V[k0 + k - n_delay]
        v0 = volts[:, col(0) - 1]
        y = np.zeros((4, w))
        y[2] = np.clip(spool_target(self.rig, v0), -1.0, 1.0)
        y[0], y[1] = pa_meas, pb_meas
        out_a, out_b = np.empty((w, SCORED)), np.empty((w, SCORED))
        g = self.lag_gain
        c_y, c_0, c_1 = self.lag_update
        read_a, read_b = pa_meas.copy(), pb_meas.copy()
        rates = self._rates_for(w)
        cuts = sorted(set([j / m for j in range(m + 1)] + ([frac] if 0.0 < frac < 1.0 else [])))
        for k in range(BURN_IN + SCORED):
            if k == BURN_IN:
                y[0], y[1] = pa0, pb0
                start_a, start_b = y[0].copy(), y[1].copy()
            v_old, v_new = volts[:, col(k) - 1], volts[:, col(k)]
            for a, b in zip(cuts[:-1], cuts[1:]):
                volt = v_new if a >= frac - 1e-12 else v_old
                d = (b - a) * T
                # motion at a, (a+b)/2, b: from the fine grid (linear between its points)
                spool_only = k < BURN_IN
                pts = [(None, None, None) if spool_only else
                       (self._at(grids[0], k, s), self._at(grids[1], k, s), self._supply_at(grids[2], k, a))
                       for s in (a, 0.5 * (a + b), b)]
                f = (lambda yy, p: rates(yy, p[0], p[1], volt, theta, spool_only, p[2]))
                k1 = f(y, pts[0])
                k2 = f(y + d / 2 * k1, pts[1])
                k3 = f(y + d / 2 * k2, pts[1])
                k4 = f(y + d * k3, pts[2])
                y = y + d / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
                # the spool's stroke [-1, 1] (tpmgen.model.plant.spool_stroke_limit)
                hi, lo = y[2] > 1.0, y[2] < -1.0
                y[3] = np.where(hi, np.minimum(y[3], 0.0), np.where(lo, np.maximum(y[3], 0.0), y[3]))
                y[2] = np.clip(y[2], -1.0, 1.0)
                if g > 0.0 and k >= BURN_IN and abs(b * m - round(b * m)) < 1e-9:   # a sub-step's end
                    read_a = c_y * read_a + c_0 * start_a + c_1 * y[0]
                    read_b = c_y * read_b + c_0 * start_b + c_1 * y[1]
                    start_a, start_b = y[0].copy(), y[1].copy()
            if k >= BURN_IN:
                out_a[:, k - BURN_IN], out_b[:, k - BURN_IN] = (read_a, read_b) if g > 0.0 else (y[0], y[1])
        if twice:
            n = self.size
            return out_a[:n], out_b[:n], out_a[n:], out_b[n:]
        return out_a, out_b

    def _grids(self, rep):
        if rep not in self._tiled:
            ps = self.supply if self.supply is not None else np.zeros((self.size, BURN_IN + SCORED, 1))
            self._tiled[rep] = tuple(np.concatenate([a] * rep) for a in (self.x1, self.x2, ps))
        return self._tiled[rep]

    def _supply_at(self, grid, k, s):
        """The supply pressure at the valves held over the sub-step that starts at or before s
        (the plant holds it over a sub-step); None without the droop."""
        if self.supply is None:
            return None
        j = min(int(math.floor(s * self.substeps + 1e-9)), self.substeps - 1)
        return grid[:, k, j]

    def _rates_for(self, w):
        if w not in self._rates:        # built on first use (sympy and casadi take a second or two)
            self._rates[w] = _casadi_rates(self.rig, w, self.supply is not None)
        return self._rates[w]

    def _at(self, grid, k, s):
        pos = s * 2 * self.substeps
        j = min(int(math.floor(pos + 1e-9)), grid.shape[2] - 2)
        t = pos - j
        return grid[:, k, j] * (1 - t) + grid[:, k, j + 1] * t

    def residual(self, area, freq, damping, latency, sigma_p):
        return self.scored(area, freq, damping, latency, sigma_p)[0]

    def scored(self, area, freq, damping, latency, sigma_p):
        """(residuals over sigma_p, predicted P_a, predicted P_b). With free_start each window's
        chamber pressures start where they fit its own scored readings best (linearised: the
        prediction's response to a start shifted by START_SHIFT_PA, one least-squares step per
        window and chamber), not at the lag's inverse of the start reading: that inverse takes
        the pressure as linear over the last period, and where the valve opens it is not (its
        error tau T P'' / 2 reaches kilopascals where the spool's response bends the pressure),
        an error that moves with the spool's parameters and biases them."""
        if not self.free_start:
            pa, pb = self.simulate(area, freq, damping, latency)
        else:
            pa, pb, sa, sb = self.simulate(area, freq, damping, latency, START_SHIFT_PA)
            for pred, shifted, meas in ((pa, sa, self.pa[:, 1:]), (pb, sb, self.pb[:, 1:])):
                sens = (shifted - pred) / START_SHIFT_PA
                r = pred - meas
                shift = -np.sum(sens * r, axis=1) / np.maximum(np.sum(sens * sens, axis=1), 1e-12)
                pred += shift[:, None] * sens
        res = np.concatenate([((pa - self.pa[:, 1:]) / sigma_p).ravel(), ((pb - self.pb[:, 1:]) / sigma_p).ravel()])
        return res, pa, pb


_TARGET = {}


def spool_target(rig, volts):
    # keyed by the voltages spool_command reads: an id() key is reused by a later rig
    va = rig.valve
    key = (float(va.voltage_min_v), float(va.voltage_max_v), float(va.voltage_centre_v))
    if key not in _TARGET:
        _TARGET[key] = sp.lambdify(pn.volts, pn.spool_command().subs(pn.constants(rig)), "numpy")
    f = _TARGET[key]
    return np.array([float(f(v)) for v in np.asarray(volts, dtype=float)])


def fit(rig, logs, sigma_p, progress=None, max_windows=MAX_WINDOWS, sensor_lag=True, supply=True, free_start=True):
    """(estimates {key: (value, 95 % low, 95 % high)}, detail) or (None, reason). ``supply``: the
    rig file's supply droop as a known term (False: the set pressure at the valves);
    ``free_start``: each window's chamber start fitted (False: the lag's inverse of its reading)."""
    from scipy.optimize import least_squares

    from tpmgen.identify import supply_terms

    progress = progress or (lambda s: None)
    win = Windows(rig, logs, max_windows, sensor_lag, free_start)
    if win.size < MIN_WINDOWS:
        return None, f"{win.size} windows with the valve open (at least {MIN_WINDOWS} needed)"
    T = rig.control_period_s
    base = np.array([rig.valve.full_open_area_m2, rig.valve.natural_frequency_hz, rig.valve.damping_ratio])

    def unpack(z):
        return (*(base * np.exp(z[:3])), z[3] * T)

    def res(z):
        return win.residual(*unpack(z), sigma_p)

    droop = supply and supply_terms.active(rig)
    if droop:       # the supply at the valves predicted at the base valve, then at the fit's (a fixed point)
        win.set_supply(*base, float(rig.plant.latency_s))
    grid = np.arange(0.0, MAX_LATENCY_PERIODS + 1e-9, LATENCY_GRID_PERIODS)
    costs = [float(np.sum(res(np.array([0.0, 0.0, 0.0, g])) ** 2)) for g in grid]
    g0 = float(grid[int(np.argmin(costs))])
    progress(f"identify fit: valve and latency on {win.size} windows, latency grid best {g0 * T * 1e3:.1f} ms")
    sol = least_squares(res, np.array([0.0, 0.0, 0.0, g0]), method="trf", x_scale=np.array([0.1, 0.1, 0.1, 0.05]),
                        bounds=([-2.3, -2.3, -2.3, 0.0], [2.3, 2.3, 1.6, MAX_LATENCY_PERIODS]),
                        diff_step=np.array([1e-4, 1e-4, 1e-4, 1e-3]), xtol=1e-6, ftol=1e-7, max_nfev=40)
    if droop:
        win.set_supply(*unpack(sol.x))
        sol = least_squares(res, sol.x, method="trf", x_scale=np.array([0.1, 0.1, 0.1, 0.05]),
                            bounds=([-2.3, -2.3, -2.3, 0.0], [2.3, 2.3, 1.6, MAX_LATENCY_PERIODS]),
                            diff_step=np.array([1e-4, 1e-4, 1e-4, 1e-3]), xtol=1e-6, ftol=1e-7, max_nfev=20)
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
        cov_fisher = cov_windows = cov_jack = inv = np.full((4, 4), np.inf)
        var, quantile = np.full(4, np.inf), 1.96
    # Linearised half-widths in z (log scale for the valve's three, periods for the latency).
    h_lin = quantile * np.sqrt(np.maximum(var, 0.0))
    sd_raw = np.sqrt(np.maximum(np.diag(s2 * inv), 1e-300)) if np.all(np.isfinite(var)) else np.full(4, np.inf)
    prof = _latency_profile(win, res, z, float(r @ r), jac, s2, h_lin, sd_raw, progress)
    z = prof["z"]
    values = unpack(z)
    # The intervals: the projection of the latency profile's confidence region, joined with
    # the linearised interval (in z; exp() for the valve's three, so positive and asymmetric).
    lo_z, hi_z = prof["lo_z"], prof["hi_z"]
    half_fisher_z = 1.96 * np.sqrt(np.maximum(np.diag(cov_fisher), 0.0))
    ends = []
    for i in range(4):
        lo, hi = lo_z[i], hi_z[i]
        if i < 3:
            ends.append((float(base[i] * np.exp(lo)), float(base[i] * np.exp(hi))))
        else:
            ends.append((max(0.0, lo * T), hi * T))
    dvdz = np.array([values[0], values[1], values[2], T])
    half = np.array([0.5 * (b - a) for a, b in ends])
    half_fisher = half_fisher_z * dvdz
    half_windows = quantile * np.sqrt(np.maximum(np.diag(cov_windows), 0.0)) * dvdz
    half_jack = quantile * np.sqrt(np.maximum(np.diag(cov_jack), 0.0)) * dvdz
    half_lin = h_lin * dvdz
    out = {k: (float(v), lo, hi) for k, v, (lo, hi) in zip(KEYS, values, ends)}
    detail = {"windows": win.size, "free_start": win.free_start,
              "supply_droop_rms_pa": (float(np.sqrt(np.mean((float(rig.pneumatics.supply_pressure_pa) - win.supply) ** 2)))
                                      if droop else 0.0), "njev": int(sol.njev or 0), "status": int(sol.status), "rms_residual_pa": float(np.sqrt(np.mean(r ** 2))) * sigma_p,
              "nfev": int(sol.nfev), "latency_grid_best_s": g0 * T, "at_bound": bool(np.any(sol.active_mask != 0)),
              "half_width_fisher": dict(zip(KEYS, map(float, half_fisher))),
              "half_width_windows": dict(zip(KEYS, map(float, half_windows))),
              "half_width_jackknife": dict(zip(KEYS, map(float, half_jack))),
              "half_width_linearised": dict(zip(KEYS, map(float, half_lin))),
              "half_width": dict(zip(KEYS, map(float, half))),
              "latency_profile": prof["table"], "profile_moved_estimate": prof["moved"]}
    # The fitted model's pressures at the scored samples, per window (for --plot).
    _, pa, pb = win.scored(*values, sigma_p)
    detail["prediction"] = [(lg, a, np.arange(k0 + BURN_IN + 1, k0 + BURN_IN + SCORED + 1), pa[i], pb[i])
                            for i, (lg, a, k0) in enumerate(win.items)]
    return out, detail


PROFILE_STEP_PERIODS = (0.03, 0.2)    # the latency profile's step: half the linearised half-width, within these
PROFILE_NFEV = 8                      # evaluations per point (each a Jacobian of 3 more): warm-started, they converge in 2-3
PROFILE_GROWTH = 1.3                  # beyond three steps each step is this much longer than the last


def _latency_profile(win, res, z_opt, cost_opt, jac, s2, h_lin, sd_raw, progress):
    """The profile of the cost over the latency: at each latency of a grid stepping out from the
    optimum the valve's three refitted (warm-started from the neighbour). The latency and the
    spool's lag trade along a curved valley (a delay and a second-order lag look alike at low
    frequency: the lag's group delay 2 zeta / omega_n), which the linearised interval does not
    follow. Each parameter j gets the projection of the region {cost <= min + D_j} onto its axis,
    D_j = s2 (h_j / sd_j)^2 with h_j its linearised 95 % half-width (the wider of Fisher and the
    jackknife) and sd_j its plain Fisher standard deviation: for a linear model this is exactly
    the linearised interval; along a curved valley it follows the valley. The projection at each
    latency L: theta_j(L) +- sqrt((D_j - (cost(L) - min)) [(J^T J)^-1]_jj) (the conditional
    ellipse's extent; J the valve's three columns at L). A profile point better than the
    optimum (the search stopped in a local minimum of the valley) becomes the estimate."""
    from scipy.optimize import least_squares

    z_opt = np.asarray(z_opt, dtype=float)
    finite = bool(np.all(np.isfinite(h_lin)) and np.all(np.isfinite(sd_raw)))
    D = s2 * (h_lin / sd_raw) ** 2 if finite else np.full(4, np.inf)
    d_max = float(np.max(D)) if finite else np.inf
    step = float(np.clip(h_lin[3] / 2.0 if finite else PROFILE_STEP_PERIODS[1], *PROFILE_STEP_PERIODS))
    pts = []     # (latency in periods, z of the three, cost, conditional variances of the three)

    def solve(lat, z3, fallback=None):
        try:
            s = least_squares(lambda q: res(np.array([*q, lat])), z3, method="trf", x_scale=np.full(3, 0.1),
                              bounds=([-2.3, -2.3, -2.3], [2.3, 2.3, 1.6]), diff_step=np.full(3, 1e-4),
                              xtol=1e-5, ftol=1e-5, max_nfev=PROFILE_NFEV)
        except ValueError:
            # the start's residuals not finite (an extrapolated spool too fast for the sub-step
            # grid): from the neighbour's values instead; failing that the walk ends here
            if fallback is not None:
                return solve(lat, fallback)
            return z3, math.inf, np.full(3, np.inf)
        cost = float(s.fun @ s.fun)
        if not math.isfinite(cost):
            return (solve(lat, fallback) if fallback is not None else (z3, math.inf, np.full(3, np.inf)))
        try:
            cvar = np.diag(np.linalg.inv(s.jac.T @ s.jac))
        except np.linalg.LinAlgError:
            cvar = np.full(3, np.inf)
        return s.x, cost, cvar

    try:             # the optimum's conditional variances (the latency held), from the joint fit's Jacobian
        cv0 = np.diag(np.linalg.inv(jac[:, :3].T @ jac[:, :3]))
    except np.linalg.LinAlgError:
        cv0 = np.full(3, np.inf)
    pts.append((z_opt[3], z_opt[:3].copy(), cost_opt, cv0))
    best = cost_opt
    open_ends = []
    for direction in (-1.0, 1.0):
        lat, z3, n, above = z_opt[3], z_opt[:3].copy(), 0, 0
        prev = None          # the last point (latency, z3): the start is extrapolated along the valley
        while finite:
            if (direction < 0 and lat <= 1e-9) or (direction > 0 and lat >= MAX_LATENCY_PERIODS - 1e-9):
                break        # the search bound: its point was the last
            new_lat = lat + direction * step * PROFILE_GROWTH ** max(0, n - 3)     # coarser far out
            n += 1
            new_lat = float(np.clip(new_lat, 0.0, MAX_LATENCY_PERIODS))
            start = z3 if prev is None else np.clip(z3 + (z3 - prev[1]) * (new_lat - lat) / (lat - prev[0]),
                                                   [-2.3, -2.3, -2.3], [2.3, 2.3, 1.6])
            prev = (lat, z3)
            lat = new_lat
            z3, cost, cvar = solve(lat, start, None if prev is None else prev[1])
            if not math.isfinite(cost):
                # the valley not followed further: unless already above the thresholds, the
                # latency's interval is taken open to the search bound on this side
                if pts[-1][2] - min(best, pts[-1][2]) <= d_max or above == 0:
                    open_ends.append(direction)
                break
            pts.append((lat, z3.copy(), cost, cvar))
            best = min(best, cost)
            # two points in a row above every threshold end the walk (one may be an inner
            # solve caught on a kink of the valve's dead zone: the valley can go on behind it)
            above = above + 1 if cost - best > d_max else 0
            if above >= 2:
                break
    pts.sort(key=lambda p: p[0])
    moved = False
    i_best = int(np.argmin([p[2] for p in pts]))
    if pts[i_best][2] < cost_opt - 1e-6 * max(cost_opt, 1.0):
        moved = True
    z_best = np.array([*pts[i_best][1], pts[i_best][0]])
    c_min = pts[i_best][2]
    lo, hi = z_best - h_lin, z_best + h_lin          # never narrower than the linearised interval
    if not finite:
        lo, hi = np.array([-2.3, -2.3, -2.3, 0.0]), np.array([2.3, 2.3, 1.6, MAX_LATENCY_PERIODS])
    lats = np.array([p[0] for p in pts])
    excess = np.array([p[2] - c_min for p in pts])
    for j in range(4):
        if not finite:
            break
        inside = excess <= D[j]
        if j == 3:
            # the latency's own ends, interpolated where the excess crosses D (sqrt: linear near a quadratic minimum)
            idx = np.flatnonzero(inside)
            a, b = idx.min(), idx.max()
            l_lo, l_hi = lats[a], lats[b]
            if a > 0:
                r0, r1 = math.sqrt(max(excess[a], 0.0)), math.sqrt(max(excess[a - 1], 0.0))
                l_lo = lats[a] - (lats[a] - lats[a - 1]) * (math.sqrt(D[j]) - r0) / max(r1 - r0, 1e-300)
            if b < lats.size - 1:
                r0, r1 = math.sqrt(max(excess[b], 0.0)), math.sqrt(max(excess[b + 1], 0.0))
                l_hi = lats[b] + (lats[b + 1] - lats[b]) * (math.sqrt(D[j]) - r0) / max(r1 - r0, 1e-300)
            lo[j], hi[j] = min(lo[j], l_lo), max(hi[j], l_hi)
            continue
        for p, e in zip(pts, excess):
            if e > D[j]:
                continue
            ext = math.sqrt(max(D[j] - e, 0.0) * max(p[3][j], 0.0))
            lo[j], hi[j] = min(lo[j], p[1][j] - ext), max(hi[j], p[1][j] + ext)
    lo[3], hi[3] = max(lo[3], 0.0), min(hi[3], MAX_LATENCY_PERIODS) if finite else hi[3]
    if -1.0 in open_ends:
        lo[3] = 0.0
    if 1.0 in open_ends:
        hi[3] = MAX_LATENCY_PERIODS
    table = [[float(p[0] * win.period), float(p[2] - c_min), *map(float, p[1])] for p in pts]
    progress(f"identify fit: latency profile over {len(pts)} points, "
             f"{lats.min() * win.period * 1e3:.2f}-{lats.max() * win.period * 1e3:.2f} ms")
    return {"z": z_best, "lo_z": lo, "hi_z": hi, "table": table, "moved": moved, "open_ends": open_ends}
