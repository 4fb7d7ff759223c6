"""Parameter estimation from logs: casadi + IPOPT by multiple shooting on the symbolic plant.

With the chamber pressures logged the axis splits into two sub-models that the logs connect:
- mechanics: eq 20's force balance with eq 24's friction, driven by the measured applied force
  A (P_a - P_b), observed through the encoder: the moving mass, viscous and Coulomb friction,
  fitted on the intervals where the piston moves one way (the moving mode sigma = +-1 of
  tpmgen.model.plant.mode_derivative); the static friction from the applied force at each
  breakaway of a stuck piston;
- the valve (area, spool frequency and damping) and the loop latency: tpmgen.identify.valve
  (output-error least squares of the pressures on short windows, the spool simulated from the
  logged command). The multiple-shooting pressure model below (_solve_pneumatics,
  _latency_search) is kept but not called: IPOPT cycled on the valve's kinks and the spool's
  stroke limit.
Rows from a latched fault on (the log's fault column) are left out, with a warning.
Multiple shooting: every logged sample is a node with the sub-model's state as unknowns,
continuity between nodes as constraints (RK4 on the plant's sub-step grid in between), the
parameters shared; IPOPT solves it. Confidence intervals: the Gauss-Newton Fisher information
at the optimum with the residual variance (the parameters' block of the inverse KKT matrix of
the constrained least-squares problem). Static friction: the spread of the breakaway forces.

Without pressure columns the sub-models cannot be separated (the force is not observed): the
fit estimates the reduced set REDUCED_KEYS only (the latency, from the command to the first
motion) and says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from tpmgen.errors import InputError
from tpmgen.identify import misfit, models
from tpmgen.identify import sensor_terms as known_sensors
from tpmgen.identify import supply_terms as known_supply
from tpmgen.identify.numerics import (_correlation_time, _hermite, cluster_covariance, cluster_jackknife,
                                     t_quantile_975)

PNEUMATIC_KEYS = ("valve.full_open_area_m2", "valve.natural_frequency_hz", "valve.damping_ratio")
MECHANICAL_KEYS = models.MECHANICAL_KEYS
STATIC_KEY = "pneumatics.static_friction_n"
LATENCY_KEY = "plant.latency_s"
LEAK_KEYS = ("cylinder.piston_leak_kg_per_s_pa", "cylinder.atmosphere_leak_kg_per_s_pa",
             "valve.null_leakage_kg_per_s_pa")
DEAD_KEY = "pneumatics.dead_length_m"
ALL_KEYS = (*MECHANICAL_KEYS, STATIC_KEY, *PNEUMATIC_KEYS, LATENCY_KEY, *LEAK_KEYS, DEAD_KEY)
REDUCED_KEYS = (LATENCY_KEY,)
UNITS = {"pneumatics.moving_mass_kg": "kg", "pneumatics.viscous_friction_n_s_per_m": "N s/m",
         "pneumatics.coulomb_friction_n": "N", STATIC_KEY: "N", "valve.full_open_area_m2": "m^2",
         "valve.natural_frequency_hz": "Hz", "valve.damping_ratio": "1", "valve.null_leakage_kg_per_s_pa": "kg/(s Pa)",
         LATENCY_KEY: "s", "cylinder.piston_leak_kg_per_s_pa": "kg/(s Pa)",
         "cylinder.atmosphere_leak_kg_per_s_pa": "kg/(s Pa)", DEAD_KEY: "m"}
# Search bounds as factors of the base rig's value (a physical range for the rest).
FACTOR_BOUNDS = {"pneumatics.moving_mass_kg": (0.1, 10.0), "pneumatics.viscous_friction_n_s_per_m": (0.0, 20.0),
                 "pneumatics.coulomb_friction_n": (0.0, 20.0), "valve.full_open_area_m2": (0.1, 10.0),
                 "valve.natural_frequency_hz": (0.1, 10.0), "valve.damping_ratio": (0.05, 5.0),
                 "valve.null_leakage_kg_per_s_pa": (0.0, 50.0)}
WIDE_RELATIVE_CI = 0.25        # a 95 % half-width above this share of the value: warned as poorly identified
HOLD_BACK = 0.25               # the last quarter of every log is held back for validation
STROKE_END_MARGIN_M = 2e-3     # samples this close to a stroke end are left out (end stops)
MIN_CHAIN = 4                  # shortest run of usable samples the mechanics fit takes
LATENCY_SEARCH_NODES = 600    # per axis: the latency search runs on at most this many samples
MIN_BREAKAWAYS = 3


@dataclass
class Estimate:
    value: float
    ci95: tuple[float, float]
    unit: str
    identified: bool = True
    note: str = ""


@dataclass
class FitResult:
    parameters: dict[str, list[Estimate]]          # key -> one estimate (shared) or three (per axis)
    fit_nrmse: float
    validation_nrmse: float
    nrmse_detail: dict = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    reduced: bool = False
    wall_s: float = 0.0
    plot_data: dict = field(default_factory=dict)
    model_check: dict = field(default_factory=dict)    # tpmgen.identify.misfit.check: does the model fit?


def _nominal(rig, key):
    section, name = key.split(".")
    return float(getattr(getattr(rig, section), name))


# --------------------------------------------------------------------------- interpolation


def _pieces(period, substeps, switch):
    """The interval [0, T] cut on the plant's sub-step grid and at the command switch:
    [(start, length, new_command)]."""
    h = period / substeps
    cuts = [j * h for j in range(substeps + 1)]
    if all(abs(switch - c) > 1e-9 * period for c in cuts) and 0.0 < switch < period:
        cuts.append(switch)
    cuts = sorted(cuts)
    return [(a, b - a, a >= switch - 1e-9 * period) for a, b in zip(cuts[:-1], cuts[1:])]


def _rk4(f, y, d, *args):
    k1 = f(y, *[a[0] for a in args])
    k2 = f(y + d / 2 * k1, *[a[1] for a in args])
    k3 = f(y + d / 2 * k2, *[a[1] for a in args])
    k4 = f(y + d * k3, *[a[2] for a in args])
    return y + d / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


# --------------------------------------------------------------------------- covariance


def _covariance(residual, constraints, z, w_opt, n_theta):
    """sigma^2 (top-left block of the inverse KKT matrix) of min |r|^2 s.t. g = 0, linearised
    at the optimum (Gauss-Newton), sigma^2 = |r|^2 / (n_r - n_theta); returns (cov, sigma2)."""
    jr = ca.Function("jr", [z], [ca.jacobian(residual, z)])(w_opt)
    jg = ca.Function("jg", [z], [ca.jacobian(constraints, z)])(w_opt)
    r = np.array(ca.Function("r", [z], [residual])(w_opt)).ravel()
    n = z.numel()
    m = constraints.numel()
    h = ca.mtimes(jr.T, jr)
    kkt = ca.vertcat(ca.horzcat(h, jg.T), ca.horzcat(jg, ca.DM(m, m)))
    rhs = ca.DM.zeros(n + m, n_theta)
    for i in range(n_theta):
        rhs[i, i] = 1.0
    sol = np.array(ca.solve(kkt, rhs, "csparse", {}))
    sigma2 = float(r @ r) / max(1, r.size - n_theta)
    cov = sigma2 * sol[:n_theta, :n_theta] * _correlation_time(r)
    # The parameters' linear response to the residuals (d theta = influence @ d r): the rows of
    # the inverse KKT matrix for theta times J_r^T; for the cluster-robust covariance.
    influence = -(jr.sparse() @ sol[:n, :n_theta]).T
    return 0.5 * (cov + cov.T), sigma2, r, np.asarray(influence), sol[:n_theta, :n_theta]


def _solve(nlp, x0, lbx, ubx, max_iter=300, extra=None):
    opts = {**(extra or {}), "ipopt.print_level": int(__import__("os").environ.get("TPM_IPOPT_PRINT", "0")), "print_time": 0, "ipopt.sb": "yes", "ipopt.max_iter": max_iter,
            "ipopt.tol": 1e-10, "ipopt.acceptable_tol": 1e-7,
            "ipopt.mumps_mem_percent": 2000, "ipopt.mumps_pivtol": 1e-8}
    import time as _t
    t0 = _t.perf_counter()
    solver = ca.nlpsol("fit", "ipopt", nlp, opts)
    t1 = _t.perf_counter()
    sol = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=0.0, ubg=0.0)
    stats = solver.stats()
    stats["t_build"] = t1 - t0
    stats["t_solve"] = _t.perf_counter() - t1
    return np.array(sol["x"]).ravel(), float(sol["f"]), stats


# --------------------------------------------------------------------------- layout of theta


class Theta:
    """The fitted parameters' vector: one entry per shared key, three per per-axis key, each
    scaled by the base rig's value (or a unit scale where that is 0)."""

    def __init__(self, rig, keys, per_axis):
        self.keys = list(keys)
        self.index, self.scale, self.lb, self.ub = {}, [], [], []
        for key in self.keys:
            n = 3 if per_axis.get(key) else 1
            self.index[key] = list(range(len(self.scale), len(self.scale) + n))
            nominal = _nominal(rig, key)
            scale = nominal if nominal > 0 else _UNIT_SCALE.get(key, 1.0)
            lo, hi = FACTOR_BOUNDS[key]
            for _ in range(n):
                self.scale.append(scale)
                self.lb.append(lo if nominal > 0 else 0.0)
                self.ub.append(hi if nominal > 0 else 50.0)
        self.size = len(self.scale)
        self.scale = np.array(self.scale)

    def axis(self, th, a):
        """The physical parameters of axis a, in self.keys' order (casadi)."""
        return ca.vertcat(*[th[self.index[k][a if len(self.index[k]) == 3 else 0]] * self.scale[
            self.index[k][a if len(self.index[k]) == 3 else 0]] for k in self.keys])

    def matrix(self, th):
        """(n_keys, 3): the physical parameters of the three axes (casadi)."""
        return ca.horzcat(*[self.axis(th, a) for a in range(3)])

    def estimates(self, th, cov, units=UNITS, quantile=1.96):
        out = {}
        for key in self.keys:
            ests = []
            for i in self.index[key]:
                v = th[i] * self.scale[i]
                sd = math.sqrt(max(cov[i, i], 0.0)) * self.scale[i]
                ests.append(Estimate(v, (v - quantile * sd, v + quantile * sd), units[key]))
            out[key] = ests
        return out


_UNIT_SCALE = {"valve.null_leakage_kg_per_s_pa": 1e-11, "cylinder.piston_leak_kg_per_s_pa": 1e-11,
               "cylinder.atmosphere_leak_kg_per_s_pa": 1e-11, "pneumatics.viscous_friction_n_s_per_m": 10.0,
               "pneumatics.coulomb_friction_n": 5.0}


# --------------------------------------------------------------------------- pneumatics


P_SCALE = 1e5
DS_SCALE = 100.0


@dataclass
class Chain:
    """A run of consecutive samples of one axis in one log: indices [start, stop)."""
    log: object
    axis: int
    start: int
    stop: int


def _pneumatic_problem(rig, chains, theta: Theta, latency, sigma_p):
    """The multiple-shooting NLP of the pressure sub-model at a fixed latency."""
    period = rig.control_period_s
    substeps = rig.sampling.plant_substeps
    n_delay = int(math.floor(latency / period + 1e-9))
    switch = latency - n_delay * period
    pieces = _pieces(period, substeps, switch)
    rates = models.pneumatic_rates(rig, theta.keys)
    scale = ca.DM([P_SCALE, P_SCALE, 1.0, DS_SCALE])

    # One interval as a function of its start state, the stage values of (x1, x2), the commands.
    zs = ca.SX.sym("z", 4)
    npts = 3 * len(pieces)
    x1s, x2s = ca.SX.sym("x1", npts), ca.SX.sym("x2", npts)
    v_old, v_new = ca.SX.sym("v_old"), ca.SX.sym("v_new")
    ph = ca.SX.sym("p", len(theta.keys))
    y = zs * scale
    for j, (_, d, new) in enumerate(pieces):
        volt = v_new if new else v_old
        f = (lambda s, a, b: rates(s, a, b, volt, ph))
        y = _rk4(f, y, d, [x1s[3 * j], x1s[3 * j + 1], x1s[3 * j + 2]], [x2s[3 * j], x2s[3 * j + 1], x2s[3 * j + 2]])
        # the spool's stroke [-1, 1] (tpmgen.model.plant.spool_stroke_limit)
        s, ds = y[2], y[3]
        ds = ca.if_else(s > 1.0, ca.fmin(ds, 0.0), ca.if_else(s < -1.0, ca.fmax(ds, 0.0), ds))
        s = ca.fmin(1.0, ca.fmax(-1.0, s))
        y = ca.vertcat(y[0], y[1], s, ds)
    step = ca.Function("interval", [zs, x1s, x2s, v_old, v_new, ph], [y / scale])

    offsets = np.array([[a, a + d / 2, a + d] for a, d, _ in pieces]).ravel() / period
    th = ca.MX.sym("theta", theta.size)
    col, frm, to, x1s_all, x2s_all, vo, vn, axis_of, meas, init, meta = 0, [], [], [], [], [], [], [], [], [], []
    for c in chains:
        lg, a = c.log, c.axis
        k0 = c.start + n_delay + 1
        nodes = np.arange(k0, c.stop)
        if nodes.size < 3:
            continue
        n = nodes.size
        ks = nodes[:-1]
        u = (ks[:, None] + offsets[None, :]).ravel()
        x1v, x2v = _hermite(lg.x[:, a], u)
        x1s_all.append(x1v.reshape(n - 1, npts))
        x2s_all.append(x2v.reshape(n - 1, npts) / period)
        V = lg.volts[:, a]
        vo.append(V[ks - n_delay - 1])
        vn.append(V[ks - n_delay])
        frm.append(col + np.arange(n - 1))
        to.append(col + np.arange(1, n))
        axis_of.append(np.full(n - 1, a))
        pa, pb = lg.pa[nodes, a], lg.pb[nodes, a]
        meas.append(np.vstack([pa, pb]))
        s0 = models.spool_target(rig, V[nodes - n_delay - 1])
        init.append(np.vstack([pa / P_SCALE, pb / P_SCALE, s0, np.zeros(n)]))
        meta.append((c, nodes))
        col += n
    if not meta:
        raise InputError("identify fit: the logs are too short for the pressure model (fewer than 3 samples "
                         "after the latency)")
    Z = ca.MX.sym("z", 4, col)
    frm, to = np.concatenate(frm).tolist(), np.concatenate(to).tolist()
    m = len(frm)
    pm = theta.matrix(th)[:, np.concatenate(axis_of).tolist()]
    pred = step.map(m, "serial")(Z[:, frm], ca.DM(np.vstack(x1s_all).T), ca.DM(np.vstack(x2s_all).T),
                                 ca.DM(np.concatenate(vo)).T, ca.DM(np.concatenate(vn)).T, pm)
    g = ca.vec(Z[:, to] - pred)
    mm = np.hstack(meas)
    r = ca.vec((Z[0:2, :] * P_SCALE - ca.DM(mm)) / sigma_p)
    z = ca.vertcat(th, ca.vec(Z))
    x0 = [np.hstack(init).T.ravel()]
    lbz = [np.tile([0.05, 0.05, -1.0, -1e3], col)]
    ubz = [np.tile([20.0, 20.0, 1.0, 1e3], col)]
    return {"z": z, "r": r, "g": g, "x0": np.concatenate([np.ones(theta.size), *x0]),
            "lbx": np.concatenate([theta.lb, *lbz]), "ubx": np.concatenate([theta.ub, *ubz]), "meta": meta,
            "theta": th}


def _solve_pneumatics(rig, chains, theta, latency, sigma_p, warm=None, covariance=False):
    prob = _pneumatic_problem(rig, chains, theta, latency, sigma_p)
    nlp = {"x": prob["z"], "f": ca.sumsqr(prob["r"]), "g": prob["g"]}
    x0 = prob["x0"]
    if warm is not None:
        x0[:theta.size] = warm
    w, cost, stats = _solve(nlp, x0, prob["lbx"], prob["ubx"], max_iter=100,
                            extra={"ipopt.hessian_approximation": "limited-memory", "ipopt.mu_strategy": "adaptive"})
    out = {"w": w, "cost": cost, "stats": stats, "theta": w[:theta.size], "prob": prob}
    if covariance:
        cov, sigma2, r, _, _ = _covariance(prob["r"], prob["g"], prob["z"], w, theta.size)
        out.update(cov=cov, sigma2=sigma2, residual=r)
    return out


def _window(chains, nodes_per_axis):
    """The first chains of each axis, up to nodes_per_axis samples (the latency search's data)."""
    out, used = [], {}
    for c in chains:
        left = nodes_per_axis - used.get(c.axis, 0)
        if left <= 10:
            continue
        stop = min(c.stop, c.start + left)
        out.append(Chain(c.log, c.axis, c.start, stop))
        used[c.axis] = used.get(c.axis, 0) + stop - c.start
    return out


def _latency_search(rig, chains, theta, sigma_p, progress):
    """Coarse grid over [0, 4 T] in half periods, then golden-section refinement to 0.02 ms."""
    period = rig.control_period_s
    grid = np.arange(0.0, 4 * period + 1e-12, period / 2)
    win = _window(chains, LATENCY_SEARCH_NODES)
    costs, warm = [], None
    for L in grid:
        sol = _solve_pneumatics(rig, win, theta, float(L), sigma_p, warm)
        costs.append(sol["cost"])
        progress(f"identify fit: latency {L * 1e3:.2f} ms: cost {sol['cost']:.4g}")
    i = int(np.argmin(costs))
    a, b = grid[max(0, i - 1)], grid[min(len(grid) - 1, i + 1)]
    memo = {}

    def J(L):
        key = round(L, 12)
        if key not in memo:
            memo[key] = _solve_pneumatics(rig, win, theta, float(L), sigma_p)["cost"]
        return memo[key]

    g = (math.sqrt(5) - 1) / 2
    c, d = b - g * (b - a), a + g * (b - a)
    while b - a > 2e-5:
        if J(c) < J(d):
            b, d = d, c
            c = b - g * (b - a)
        else:
            a, c = c, d
            d = a + g * (b - a)
    return 0.5 * (a + b)


# --------------------------------------------------------------------------- mechanics


def _moving_chains(lg, a, usable, resolution):
    """Runs of samples over which the piston moves one way (sigma = +-1 fixed): every step of at
    least 2 encoder counts in the same direction, one sample of margin at either end."""
    x = lg.x[:, a]
    dx = np.diff(x)
    step_ok = np.abs(dx) >= 2.0 * resolution - 1e-12
    sign = np.sign(dx)
    good = np.zeros(dx.size, dtype=bool)
    for k in range(1, dx.size - 1):
        good[k] = (step_ok[k - 1] and step_ok[k] and step_ok[k + 1] and sign[k - 1] == sign[k] == sign[k + 1]
                   and usable[k] and usable[k + 1])
    chains, k = [], 0
    while k < good.size:
        if good[k]:
            j = k
            while j + 1 < good.size and good[j + 1] and sign[j + 1] == sign[k]:
                j += 1
            if j - k + 1 >= MIN_CHAIN - 1:
                chains.append((k, j + 2, float(sign[k])))     # nodes k..j+1
            k = j + 1
        else:
            k += 1
    return chains


MECHANICS_SUBSTEPS = 2          # RK4 steps per period for the (smooth, slow) force balance


def _linear(y, u):
    """Linear interpolation of samples y at fractional indices u (the model-error check's
    alternative to _hermite)."""
    y = np.asarray(y, dtype=float)
    k = np.clip(np.floor(u).astype(int), 0, y.size - 2)
    s = u - k
    return y[k] + s * (y[k + 1] - y[k]), None


def _coupling_inputs(rig, segments):
    """id(log) -> (m_r, f_e) per sample (tpmgen.identify.coupling_terms; zeros when the rig
    carries no platform): the coupled mechanism's known terms of each axis's row."""
    from tpmgen.identify import coupling_terms

    out = {}
    for lg, *_ in segments:
        if id(lg) not in out:
            out[id(lg)] = coupling_terms.terms(rig, lg)
    return out


def _mechanical_problem(rig, segments, theta: Theta, sigma_x, interpolate=None):
    interpolate = interpolate or _hermite
    period = rig.control_period_s
    substeps = MECHANICS_SUBSTEPS
    h = period / substeps
    rate = models.coupled_mechanical_rate(rig)
    xs, vs = 1e-2, 1e-1
    z = ca.SX.sym("z", 2)
    pa, pb = ca.SX.sym("pa", 3 * substeps), ca.SX.sym("pb", 3 * substeps)
    mr, fe = ca.SX.sym("m_r", 3 * substeps), ca.SX.sym("f_e", 3 * substeps)
    sig = ca.SX.sym("sigma")
    ph = ca.SX.sym("p", 3)
    fm = ca.SX.sym("friction_map", 3)
    y = ca.vertcat(z[0] * xs, z[1] * vs)
    for j in range(substeps):
        def f(s, p_a, p_b, m_r, f_e):
            return ca.vertcat(s[1], rate(s[1], p_a, p_b, sig, ph, fm, m_r, f_e))
        stage = (lambda v: [v[3 * j], v[3 * j + 1], v[3 * j + 2]])
        y = _rk4(f, y, h, stage(pa), stage(pb), stage(mr), stage(fe))
    step = ca.Function("interval", [z, pa, pb, sig, ph, fm, mr, fe], [ca.vertcat(y[0] / xs, y[1] / vs)])
    known = _coupling_inputs(rig, segments)
    fmaps = np.array([models.axis_friction(rig, a) for a in range(3)])
    offsets = np.array([[j * h, (j + 0.5) * h, (j + 1) * h] for j in range(substeps)]).ravel() / period
    th = ca.MX.sym("theta", theta.size)
    col, frm, to, pa_all, pb_all, sig_all, axis_of, meas, x0, meta = 0, [], [], [], [], [], [], [], [], []
    mr_all, fe_all = [], []
    for lg, a, k0, k1, sigma in segments:
        nodes = np.arange(k0, k1)
        n = nodes.size
        u = (nodes[:-1, None] + offsets[None, :]).ravel()
        pav, _ = interpolate(lg.pa[:, a], u)
        pbv, _ = interpolate(lg.pb[:, a], u)
        pa_all.append(pav.reshape(n - 1, -1))
        pb_all.append(pbv.reshape(n - 1, -1))
        m_r, f_e = known[id(lg)]
        mr_all.append(_linear(m_r[:, a], u)[0].reshape(n - 1, -1))
        fe_all.append(_linear(f_e[:, a], u)[0].reshape(n - 1, -1))
        sig_all.append(np.full(n - 1, sigma))
        axis_of.append(np.full(n - 1, a))
        frm.append(col + np.arange(n - 1))
        to.append(col + np.arange(1, n))
        xm = lg.x[nodes, a]
        meas.append(xm)
        _, v = _hermite(lg.x[:, a], nodes.astype(float))
        x0.append(np.vstack([xm / xs, v / period / vs]))
        meta.append((lg, a, nodes, sigma))
        col += n
    Z = ca.MX.sym("z", 2, col)
    frm, to = np.concatenate(frm).tolist(), np.concatenate(to).tolist()
    pm = theta.matrix(th)[:, np.concatenate(axis_of).tolist()]
    pred = step.map(len(frm), "serial")(Z[:, frm], ca.DM(np.vstack(pa_all).T), ca.DM(np.vstack(pb_all).T),
                                        ca.DM(np.concatenate(sig_all)).T, pm,
                                        ca.DM(fmaps[np.concatenate(axis_of)].T), ca.DM(np.vstack(mr_all).T),
                                        ca.DM(np.vstack(fe_all).T))
    zz = ca.vertcat(th, ca.vec(Z))
    n_z = 2 * col
    return {"z": zz, "r": ca.vec((Z[0, :] * xs - ca.DM(np.concatenate(meas)).T) / sigma_x),
            "g": ca.vec(Z[:, to] - pred), "x0": np.concatenate([np.ones(theta.size), np.hstack(x0).T.ravel()]),
            "lbx": np.concatenate([theta.lb, -np.inf * np.ones(n_z)]),
            "ubx": np.concatenate([theta.ub, np.inf * np.ones(n_z)]), "meta": meta,
            "run_of": np.concatenate([np.full(k1 - k0, i) for i, (_, _, k0, k1, _) in enumerate(segments)])}


def _solve_mechanics(rig, segments, theta, sigma_x, model_check=False):
    prob = _mechanical_problem(rig, segments, theta, sigma_x)
    nlp = {"x": prob["z"], "f": ca.sumsqr(prob["r"]), "g": prob["g"]}
    w, cost, stats = _solve(nlp, prob["x0"], prob["lbx"], prob["ubx"])
    # The model-error check: the same fit with the pressures interpolated linearly between
    # samples instead of by cubic Hermite; how far the estimates move is a measure of the
    # error the force's interpolation puts into them (not seen by the residuals' variance).
    shift = np.zeros(theta.size)
    if model_check:
        alt = _mechanical_problem(rig, segments, theta, sigma_x, interpolate=_linear)
        w_alt, _, _ = _solve({"x": alt["z"], "f": ca.sumsqr(alt["r"]), "g": alt["g"]}, w, alt["lbx"], alt["ubx"])
        shift = np.abs(w_alt[:theta.size] - w[:theta.size])
    cov_fisher, sigma2, r, influence, p_inv = _covariance(prob["r"], prob["g"], prob["z"], w, theta.size)
    cov_runs, n_runs = cluster_covariance(influence, r, prob["run_of"])
    information = np.linalg.inv(0.5 * (p_inv + p_inv.T))
    cov_jack, _ = cluster_jackknife(influence, r, prob["run_of"], information)
    # The interval: the larger of the widened Fisher and the delete-one-run jackknife variance
    # per parameter, Student's t over the runs (bench_identify_coverage.py measures them).
    cov = _larger_variance(cov_fisher, cov_jack)
    return {"w": w, "theta": w[:theta.size], "cov": cov, "cov_fisher": cov_fisher, "cov_runs": cov_runs,
            "cov_jackknife": cov_jack,
            "model_shift": shift,
            "runs": n_runs, "quantile": t_quantile_975(n_runs - 1), "sigma2": sigma2, "residual": r,
            "prob": prob, "cost": cost}


def _larger_variance(a, b):
    """Covariance with each parameter's variance the larger of a's and b's (the correlations of
    the one with the larger variance)."""
    sa, sb = np.sqrt(np.maximum(np.diag(a), 0.0)), np.sqrt(np.maximum(np.diag(b), 0.0))
    s = np.maximum(sa, sb)
    corr = np.where(sa[:, None] * sa[None, :] >= sb[:, None] * sb[None, :],
                    a / np.maximum(np.outer(sa, sa), 1e-300), b / np.maximum(np.outer(sb, sb), 1e-300))
    np.fill_diagonal(corr, 1.0)
    return corr * np.outer(s, s)


def _breakaways(rig, lg, a, usable, resolution, mass, coulomb, external=None):
    """Applied force at each breakaway of a stuck piston (eq 24: it breaks away once
    |A (P_a - P_b)| exceeds K_s): the piston still for >= 3 samples, then moving one way for
    >= 3 samples. The breakaway instant inside the period is placed from the first sample's
    displacement, d = (|F| - K_c) / M tau^2 / 2; the force there is interpolated."""
    force = models.applied_force(rig)(lg.pa[:, a], lg.pb[:, a])
    if external is not None:        # the coupled mechanism's other terms of the row (coupling_terms.terms)
        force = force - external
    # The axis's friction map: F_S = factor K_s + K_seal (P_a + P_b - 2 P_e), likewise F_C.
    factor = float(rig.friction.axis_factor[a])
    load = models.gauge_load(rig, lg.pa[:, a], lg.pb[:, a], a)
    x = lg.x[:, a]
    dx = np.diff(x)
    still = np.abs(dx) < 0.5 * resolution
    period = rig.control_period_s
    out, stuck_max = [], []
    run = 0
    for k in range(dx.size - 3):
        if still[k]:
            run += 1
            continue
        if run >= 3 and usable[k] and usable[k + 1] and not still[k + 1] and not still[k + 2] \
                and np.sign(dx[k]) == np.sign(dx[k + 1]) == np.sign(dx[k + 2]):
            direction = np.sign(dx[k])
            f0, f1 = force[k] * direction, force[k + 1] * direction
            if f0 > 0 and f1 > 0:
                d = abs(dx[k])
                fb = f0
                for _ in range(5):
                    acc = max((fb - coulomb * factor - load[k]) / mass, 1e-6)
                    tau = min(period, math.sqrt(2.0 * d / acc))
                    fb = f0 + (f1 - f0) * (1.0 - tau / period)
                out.append((fb - load[k]) / factor)              # K_s of the rig file
                stuck_max.append(abs(f1 - f0) / factor)       # the period's bracket of the breakaway force
        run = 0
    return out, stuck_max


# --------------------------------------------------------------------------- validation


def _pressure_nrmse(rig, chains, theta, th_value, latency, sigma_p):
    """Free-run simulation (single shooting from the first sample, spool at its target) of the
    pressure model over each chain: NRMSE of P_a, P_b (RMS error / standard deviation)."""
    prob = _pneumatic_problem(rig, chains, theta, latency, sigma_p)
    errs, spread, sims = [], [], []
    period = rig.control_period_s
    substeps = rig.sampling.plant_substeps
    n_delay = int(math.floor(latency / period + 1e-9))
    pieces = _pieces(period, substeps, latency - n_delay * period)
    rates = models.pneumatic_rates(rig, theta.keys)
    offsets = np.array([[a, a + d / 2, a + d] for a, d, _ in pieces]).ravel() / period
    for c, nodes in prob["meta"]:
        lg, a = c.log, c.axis
        params = np.array([th_value[theta.index[k][a if len(theta.index[k]) == 3 else 0]]
                           * theta.scale[theta.index[k][a if len(theta.index[k]) == 3 else 0]] for k in theta.keys])
        V = lg.volts[:, a]
        y = np.array([lg.pa[nodes[0], a], lg.pb[nodes[0], a], float(models.spool_target(rig, V[nodes[0] - n_delay - 1])), 0.0])
        sim = [y.copy()]
        u = (nodes[:-1, None] + offsets[None, :]).ravel()
        x1v, x2v = _hermite(lg.x[:, a], u)
        x1v, x2v = x1v.reshape(len(nodes) - 1, -1), x2v.reshape(len(nodes) - 1, -1) / period
        for i, k in enumerate(nodes[:-1]):
            for j, (_, d, new) in enumerate(pieces):
                volt = V[k - n_delay] if new else V[k - n_delay - 1]
                f = (lambda s, q, r: np.array(rates(s, q, r, volt, params)).ravel())
                y = _rk4(f, y, d, x1v[i, 3 * j:3 * j + 3], x2v[i, 3 * j:3 * j + 3])
                if y[2] > 1.0:
                    y[2], y[3] = 1.0, min(y[3], 0.0)
                elif y[2] < -1.0:
                    y[2], y[3] = -1.0, max(y[3], 0.0)
            sim.append(y.copy())
        sim = np.array(sim)
        meas = np.column_stack([lg.pa[nodes, a], lg.pb[nodes, a]])
        errs.append(sim[:, :2] - meas)
        spread.append(meas)
        sims.append((lg.path, a, lg.t[nodes], meas, sim[:, :2]))
    e, m = np.vstack(errs), np.vstack(spread)
    return float(np.mean(np.sqrt(np.mean(e**2, axis=0)) / np.std(m, axis=0))), sims


def _free_run_step(rig):
    """One control period of the mechanics' free run (MECHANICS_SUBSTEPS RK4 steps of the coupled
    row, as _mechanical_problem integrates it, unscaled) as one casadi Function: f(y (2), P_a, P_b,
    m_r, f_e at the stages (3 per step each), sigma, [M, K_f, K_c], friction map) -> y."""
    substeps = MECHANICS_SUBSTEPS
    h = rig.control_period_s / substeps
    rate = models.coupled_mechanical_rate(rig)
    y0 = ca.SX.sym("y", 2)
    pa, pb = ca.SX.sym("pa", 3 * substeps), ca.SX.sym("pb", 3 * substeps)
    mr, fe = ca.SX.sym("m_r", 3 * substeps), ca.SX.sym("f_e", 3 * substeps)
    sig, ph, fm = ca.SX.sym("sigma"), ca.SX.sym("p", 3), ca.SX.sym("friction_map", 3)
    y = y0
    for j in range(substeps):
        def f(s, p_a, p_b, m_r, f_e):
            return ca.vertcat(s[1], rate(s[1], p_a, p_b, sig, ph, fm, m_r, f_e))
        stage = (lambda v: [v[3 * j], v[3 * j + 1], v[3 * j + 2]])
        y = _rk4(f, y, h, stage(pa), stage(pb), stage(mr), stage(fe))
    return ca.Function("free_run_period", [y0, pa, pb, mr, fe, sig, ph, fm], [y])


def _position_nrmse(rig, segments, theta, th_value, sims=None):
    """Free-run simulation of the mechanics over each moving run from its first two samples,
    driven by the measured pressures: NRMSE of the position change along the runs."""
    period = rig.control_period_s
    substeps = MECHANICS_SUBSTEPS
    h = period / substeps
    step = _free_run_step(rig)
    known = _coupling_inputs(rig, segments)
    offsets = np.array([[j * h, (j + 0.5) * h, (j + 1) * h] for j in range(substeps)]).ravel() / period
    errs, travel = [], []
    for lg, a, k0, k1, sigma in segments:
        params = np.array([th_value[theta.index[k][a if len(theta.index[k]) == 3 else 0]]
                           * theta.scale[theta.index[k][a if len(theta.index[k]) == 3 else 0]] for k in theta.keys])
        nodes = np.arange(k0, k1)
        fm = models.axis_friction(rig, a)
        _, v0 = _hermite(lg.x[:, a], np.array([float(k0)]))
        y = np.array([lg.x[k0, a], v0[0] / period])
        sim = [y[0]]
        u = (nodes[:-1, None] + offsets[None, :]).ravel()
        width = offsets.size
        pav = _hermite(lg.pa[:, a], u)[0].reshape(-1, width)
        pbv = _hermite(lg.pb[:, a], u)[0].reshape(-1, width)
        mrv = _linear(known[id(lg)][0][:, a], u)[0].reshape(-1, width)
        fev = _linear(known[id(lg)][1][:, a], u)[0].reshape(-1, width)
        for i in range(nodes.size - 1):
            y = np.array(step(y, pav[i], pbv[i], mrv[i], fev[i], sigma, params, fm)).ravel()
            sim.append(y[0])
        meas = lg.x[nodes, a]
        if sims is not None:
            sims.append((lg, a, nodes, np.array(sim)))
        errs.append(np.array(sim) - meas)
        travel.append(meas - meas[0])
    if not errs:
        return float("nan")
    e, d = np.concatenate(errs), np.concatenate(travel)
    return float(np.sqrt(np.mean(e**2)) / max(np.sqrt(np.mean(d**2)), 1e-12))


# --------------------------------------------------------------------------- the fit


def per_axis_keys(rig_text: str) -> dict[str, bool]:
    """Which keys the base rig file gives per axis (a 3-list) rather than shared (a scalar)."""
    import tomllib

    data = tomllib.loads(rig_text) if rig_text else {}
    out = {}
    for key in ALL_KEYS:
        section, name = key.split(".")
        out[key] = isinstance(data.get(section, {}).get(name), list)
    return out


def _usable(rig, lg, a):
    x = lg.x[:, a]
    ok = (x > STROKE_END_MARGIN_M) & (x < rig.geometry.stroke_m - STROKE_END_MARGIN_M)
    return ok


MAX_MECHANICS_SAMPLES = 3000   # the mechanics fit takes runs spread over the logs up to this many samples


def _spread(segments, budget):
    """Every k-th run, so that the chosen ones span all the logs, up to ``budget`` samples."""
    total = sum(k1 - k0 for _, _, k0, k1, _ in segments)
    if total <= budget:
        return segments
    step = total / budget
    out, acc, nxt = [], 0.0, 0.0
    for seg in segments:
        if acc >= nxt:
            out.append(seg)
            nxt += step * (seg[3] - seg[2])
        acc += seg[3] - seg[2]
    return out


def fit(rig, logs, per_axis=None, progress=None, max_samples=MAX_MECHANICS_SAMPLES,
        valve_windows=None, sensor_terms=True, supply_terms=True, free_start=True) -> FitResult:
    """Estimates the rig's parameters from ``logs`` (tpmgen.identify.logs.Log); ``rig`` is the
    base rig (its values start the search and fill what the logs cannot give).
    ``valve_windows``: how many pressure windows the valve and latency fit takes (default
    tpmgen.identify.valve.MAX_WINDOWS; 0 leaves those keys at the base rig's values).
    ``sensor_terms``: the rig's pressure-sensor offset and lag taken out of the readings
    (tpmgen.identify.sensor_terms; False: the readings taken as the chamber pressures).
    ``supply_terms``: the rig's supply droop as a known term of the valve windows and the leakage
    (tpmgen.identify.supply_terms; False: the set pressure at the valves). ``free_start``: each
    valve window's chamber start fitted to its scored readings (False: the lag's inverse of its
    start reading)."""
    import time

    start = time.perf_counter()
    progress = progress or (lambda s: None)
    per_axis = per_axis or {}
    warnings: list[str] = []
    logs = before_faults(logs, warnings)
    readings = logs
    if sensor_terms:
        # The offset off every reading; the lag inverted for the mechanics and the leakage, and
        # modelled forward in the valve's windows (which score the readings themselves).
        readings = [known_sensors.chamber_pressures(rig, lg, lag=False) for lg in logs]
        logs = [known_sensors.chamber_pressures(rig, lg) for lg in logs]
    if not all(lg.has_pressures for lg in logs):
        return _fit_reduced(rig, logs, per_axis, progress, start, warnings)
    resolution = rig.sensors.encoder_resolution_m
    sigma_p = max(rig.sensors.pressure_noise_std_pa, rig.sensors.pressure_resolution_pa / math.sqrt(12), 50.0)
    sigma_x = max(resolution / math.sqrt(12), 1e-9)

    fit_chains, val_chains, fit_seg, val_seg, breaks = [], [], [], [], {a: ([], []) for a in range(3)}
    for lg in logs:
        n = lg.t.size
        cut = int(round(n * (1.0 - HOLD_BACK)))
        for a in range(3):
            fit_chains.append(Chain(lg, a, 0, cut))
            if n - cut >= 20:
                val_chains.append(Chain(lg, a, cut, n))
            usable = _usable(rig, lg, a)
            for k0, k1, s in _moving_chains(lg, a, usable, resolution):
                (fit_seg if k1 <= cut else val_seg if k0 >= cut else fit_seg).append((lg, a, k0, k1, s))

    # Mechanics.
    fit_seg = _spread(fit_seg, max_samples)
    val_seg = _spread(val_seg, max(200, max_samples // 3))
    mech = Theta(rig, MECHANICAL_KEYS, per_axis)
    params: dict[str, list[Estimate]] = {}
    if not fit_seg:
        warnings.append("the logs have no run of one-way motion: the mass and the friction are not identified "
                        "(the base rig's values are kept)")
        m_sol = None
        for key in MECHANICAL_KEYS:
            params[key] = _unidentified(rig, key, mech)
    else:
        progress(f"identify fit: mechanics on {sum(k1 - k0 for _, _, k0, k1, _ in fit_seg)} samples")
        m_sol = _solve_mechanics(rig, fit_seg, mech, sigma_x)
        params.update(mech.estimates(m_sol["theta"], m_sol["cov"], quantile=m_sol["quantile"]))

    # Static friction from the breakaways (all of every log: events are few).
    ks = []
    for a in range(3):
        masses = params["pneumatics.moving_mass_kg"]
        coul = params["pneumatics.coulomb_friction_n"]
        m_a = masses[a if len(masses) == 3 else 0].value
        c_a = coul[a if len(coul) == 3 else 0].value
        ev, stuck = [], []
        known = _coupling_inputs(rig, [(lg,) for lg in logs])
        for lg in logs:
            m_r, f_e = known[id(lg)]
            e, s = _breakaways(rig, lg, a, _usable(rig, lg, a), resolution, m_a + float(np.median(m_r[:, a])), c_a,
                               f_e[:, a])
            ev += e
            stuck += s
        breaks[a] = (ev, stuck)
    ks = _static_estimates(rig, breaks, per_axis.get(STATIC_KEY, False), sigma_p, warnings)
    params[STATIC_KEY] = ks

    # The valve and the latency: output-error least squares of the pressures on short windows
    # (tpmgen.identify.valve; the multiple-shooting pressure model above cycled in IPOPT).
    valve_detail = _valve_and_latency(rig, [lg.slice(0, int(round(lg.t.size * (1.0 - HOLD_BACK)))) for lg in readings],
                                      per_axis, sigma_p, params, warnings, progress, valve_windows, sensor_terms,
                                      supply_terms, free_start)
    leak_detail = _leakage(rig, [lg.slice(0, int(round(lg.t.size * (1.0 - HOLD_BACK)))) for lg in logs], sigma_p,
                           params, warnings, supply_terms)
    sims_fit, sims_val = [], []
    fit_x = _position_nrmse(rig, fit_seg, mech, m_sol["theta"], sims_fit) if m_sol else float("nan")
    val_x = _position_nrmse(rig, val_seg, mech, m_sol["theta"], sims_val) if m_sol and val_seg else float("nan")
    plot_data = {"logs": readings, "position_fit": sims_fit, "position_validation": sims_val,
                 "pressure": valve_detail.pop("prediction", [])}
    detail = {"position": {"fit": fit_x, "validation": val_x},
              "breakaways_per_axis": [len(breaks[a][0]) for a in range(3)],
              "mechanics_samples": int(sum(k1 - k0 for _, _, k0, k1, _ in fit_seg)),
              "validation_samples": int(sum(k1 - k0 for _, _, k0, k1, _ in val_seg)),
              "valve": valve_detail, "leakage": leak_detail,
              "known_terms": {"coupling_carried_mass_kg": float(rig.platform.mass_kg) + float(rig.payload.mass_kg),
                              "pressure_sensors": known_sensors.describe(rig) if sensor_terms else "",
                              "supply": known_supply.describe(rig) if supply_terms else ""}}
    if m_sol:
        # The two variance estimates behind the mechanics' intervals (95 % half-widths).
        sd = (lambda cov, i: math.sqrt(max(cov[i, i], 0.0)) * mech.scale[i])
        detail["mechanics_half_widths"] = {
            "runs": m_sol["runs"],
            "fisher": {k: [1.96 * sd(m_sol["cov_fisher"], i) for i in mech.index[k]] for k in mech.keys},
            "clusters": {k: [m_sol["quantile"] * sd(m_sol["cov_runs"], i) for i in mech.index[k]] for k in mech.keys},
            "jackknife": {k: [m_sol["quantile"] * sd(m_sol["cov_jackknife"], i) for i in mech.index[k]]
                          for k in mech.keys},
            "shift": {k: [float(m_sol["model_shift"][i]) * mech.scale[i] for i in mech.index[k]] for k in mech.keys}}
        # The encoder residuals of the fit against the noise it assumed (sigma_x): the model check's input.
        detail["mechanics_residual"] = {"rms_over_sigma": math.sqrt(m_sol["sigma2"]), "sigma_m": sigma_x,
                                        "samples": int(m_sol["residual"].size),
                                        "correlation_time": float(_correlation_time(m_sol["residual"]))}
    _flag_wide(params, warnings, {LATENCY_KEY: rig.control_period_s, **{k: LEAK_FLOOR for k in LEAK_KEYS}})
    masses, viscous = params["pneumatics.moving_mass_kg"], params["pneumatics.viscous_friction_n_s_per_m"]
    pick = (lambda ests, a: ests[a if len(ests) == 3 else 0].value)
    m_r = {a: float(np.median([np.median(m[:, a]) for m, _ in _coupling_inputs(rig, fit_seg).values()]))
           if fit_seg else 0.0 for a in range(3)}
    # The damping the noise sees: the fitted viscous friction (times the axis's factor) over the
    # mass the axis moves (its own and the platform's reflected share).
    damping = (lambda a: (pick(masses, a) + m_r[a], pick(viscous, a) * float(rig.friction.axis_factor[a])))
    spread = _parameter_spread(rig, val_seg, mech, m_sol, sims_val) if m_sol and val_seg else 0.0
    model_check = misfit.check(rig, detail, val_x, [(lg, a, np.arange(k0, k1)) for lg, a, k0, k1, _ in fit_seg],
                               [(lg, a, nodes) for lg, a, nodes, _ in sims_val], damping, sigma_p, sigma_x,
                               parameter_nrmse=spread)
    if not model_check["explained"]:
        warnings.append(model_check["message"])
    return FitResult(params, fit_x, val_x, detail, warnings, False, time.perf_counter() - start, plot_data,
                     model_check)


def _parameter_spread(rig, segments, theta, m_sol, sims):
    """The held-back free runs' NRMSE that the mechanics' own uncertainty gives a right model:
    the runs' sensitivity to each fitted parameter (a step of one standard deviation of the
    intervals' covariance) propagated with the covariance's correlations; RMS over the nodes,
    over the RMS travel (as _position_nrmse)."""
    cov = np.asarray(m_sol["cov"], dtype=float)
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    if not np.all(np.isfinite(sd)) or not sd.any():
        return 0.0
    corr = cov / np.outer(np.where(sd > 0, sd, 1.0), np.where(sd > 0, sd, 1.0))
    base = np.concatenate([s for *_, s in sims])
    cols = []
    for i in range(theta.size):
        step = np.array(m_sol["theta"], dtype=float)
        step[i] += sd[i]
        out: list = []
        _position_nrmse(rig, segments, theta, step, out)
        cols.append(np.concatenate([s for *_, s in out]) - base)
    J = np.column_stack(cols)
    var = np.einsum("ni,ij,nj->n", J, corr, J)
    travel = np.concatenate([lg.x[nodes, a] - lg.x[nodes[0], a] for lg, a, nodes, _ in sims])
    return float(math.sqrt(max(np.mean(var), 0.0)) / max(math.sqrt(np.mean(travel**2)), 1e-12))


def _valve_and_latency(rig, logs, per_axis, sigma_p, params, warnings, progress, windows, sensor_lag=True,
                       supply=True, free_start=True):
    from tpmgen.identify import valve

    n_of = (lambda key: 3 if per_axis.get(key) else 1)
    keep = (lambda why: [params.__setitem__(key, _unidentified(
        rig, key, Theta(rig, [key], per_axis) if key in FACTOR_BOUNDS else None)) for key in valve.KEYS])
    if windows == 0:
        keep("")
        warnings.append("the valve (" + ", ".join(PNEUMATIC_KEYS) + ") and plant.latency_s are not estimated "
                        "(no pressure windows asked for): the base rig's values are kept")
        return {}
    est, detail = valve.fit(rig, logs, sigma_p, progress, valve.MAX_WINDOWS if windows is None else windows,
                            sensor_lag, supply, free_start)
    if est is None:
        keep(detail)
        warnings.append(f"the valve and plant.latency_s are not identified: {detail}; run the plan's steps")
        return {"reason": detail}
    for key, (v, lo, hi) in est.items():
        e = Estimate(v, (lo, hi), UNITS[key])
        if n_of(key) == 3:
            e.note = "fitted jointly over the three axes"
        params[key] = [e] * n_of(key) if n_of(key) == 1 else [Estimate(v, (lo, hi), UNITS[key], True, e.note)
                                                                for _ in range(3)]
    if detail.get("at_bound"):
        warnings.append("the valve and latency fit ended at a search bound: its estimates are doubtful")
    return detail


LEAK_FLOOR = 1e-11     # kg/(s Pa): a leakage interval narrower than a quarter of this around 0 is a bound at 0


def _leakage(rig, logs, sigma_p, params, warnings, supply=True):
    """Leakage from the pressures at rest (tpmgen.identify.leakage); the dead length reported
    from its profile but not identified (its doc says why)."""
    from tpmgen.identify import leakage

    keys = ("valve.full_open_area_m2", "valve.natural_frequency_hz", "valve.damping_ratio", LATENCY_KEY)
    # The supply droop's draw at the valve and latency fitted (else the base rig's).
    valve = tuple(params[k][0].value if k in params else _nominal(rig, k) for k in keys)
    est, detail = leakage.fit(rig, logs, sigma_p, valve if supply else None)
    if est is None:
        for key in (*LEAK_KEYS, DEAD_KEY):
            params[key] = _unidentified(rig, key, None)
        warnings.append(f"the leakage ({', '.join(LEAK_KEYS)}) is not identified: {detail['reason']}; the base "
                        "rig's values are kept")
        return detail
    for key in LEAK_KEYS:
        v, lo, hi = est[key]
        if lo <= 0.0:       # consistent with none: written as 0 (off), the bound in the note
            params[key] = [Estimate(0.0, (0.0, hi), UNITS[key], True, f"consistent with no leakage: below {hi:.3g}")]
        else:
            params[key] = [Estimate(v, (lo, hi), UNITS[key])]
    v, lo, hi = est[DEAD_KEY]
    base_dead = _nominal(rig, DEAD_KEY)
    sens = detail["dead_length_rate_sensitivity"]
    why = (f"not identifiable from these logs: the rest windows' profile gives {v:.4g} m [{lo:.4g}, {hi:.4g}], but "
           f"the rest rates depend on it only through x1 + Delta (a {sens * 10:.2g} % change of the rates per 10 % "
           "of Delta at these positions), so a model error of a few percent in the rates moves it beyond that "
           f"interval; the base rig's value {base_dead:.4g} m is kept")
    params[DEAD_KEY] = [Estimate(base_dead, (min(lo, 0.1 * base_dead), max(hi, 10 * base_dead)), "m", False, why)]
    warnings.append(f"{DEAD_KEY}: {why}")
    detail["dead_length_profile_m"] = [v, lo, hi]
    return detail


def _unidentified(rig, key, theta):
    v = _nominal(rig, key)
    lo, hi = FACTOR_BOUNDS.get(key, (0.0, 10.0 if key != LATENCY_KEY else 0.1 / max(v, 1e-9)))
    scale = v if v > 0 else _UNIT_SCALE.get(key, 1.0)
    n = len(theta.index.get(key, [0])) if theta is not None else 1
    return [Estimate(v, (lo * scale, hi * scale), UNITS[key], False, "not identified: the base rig's value")] * n


def _static_estimates(rig, breaks, per_axis, sigma_p, warnings):
    noise = math.sqrt(2.0) * sigma_p * rig.piston_area_m2

    def one(ev, where, brackets):
        ev = np.asarray(ev, dtype=float)
        if ev.size < MIN_BREAKAWAYS:
            warnings.append(f"static friction{where}: {ev.size} breakaways in the logs (at least {MIN_BREAKAWAYS} "
                            "needed; run the plan's slow ramps): not identified, the base rig's value is kept")
            v = rig.pneumatics.static_friction_n
            return Estimate(v, (0.0, 10.0 * max(v, 1.0)), "N", False, "not identified: the base rig's value")
        v = float(np.median(ev))
        # The spread over the breakaways, and the placement of the instant inside its period
        # (systematic: half the median bracket, not averaged down).
        placement = 0.5 * float(np.median(brackets))
        sd = math.sqrt(float(np.var(ev, ddof=1)) / ev.size + noise**2 / ev.size + placement**2)
        return Estimate(v, (v - 1.96 * sd, v + 1.96 * sd), "N")

    if per_axis:
        return [one(breaks[a][0], f" (axis {a + 1})", breaks[a][1]) for a in range(3)]
    return [one([e for a in range(3) for e in breaks[a][0]], "", [b for a in range(3) for b in breaks[a][1]])]


def _flag_wide(params, warnings, floors=None):
    """floors: key -> the scale below which a value's interval is judged absolutely (a latency
    near 0 is identified when its interval is narrow against the control period)."""
    floors = floors or {}
    for key, ests in params.items():
        for i, e in enumerate(ests):
            if not e.identified:
                continue
            half = 0.5 * (e.ci95[1] - e.ci95[0])
            scale = max(abs(e.value), floors.get(key, 0.0))
            if not math.isfinite(half) or half > WIDE_RELATIVE_CI * max(scale, 1e-300):
                where = f" (axis {i + 1})" if len(ests) == 3 else ""
                e.identified = False
                e.note = "poorly identified by these logs"
                warnings.append(f"{key}{where}: poorly identified by these logs (95 % interval "
                                f"[{e.ci95[0]:.4g}, {e.ci95[1]:.4g}] {e.unit} around {e.value:.4g}); run the plan's "
                                "experiments for longer")


def before_faults(logs, warnings):
    """Each log cut before its first row with a latched fault (from there on the valves get
    the safe state, not the law's command: not the rig's response to the logged command), with
    a warning; a log that faults within its first MIN_ROWS rows is left out."""
    from tpmgen.identify.logs import MIN_ROWS

    out = []
    for lg in logs:
        k = lg.first_fault_row()
        if k < 0:
            out.append(lg)
            continue
        code = int(lg.fault[k])
        if k < MIN_ROWS:
            warnings.append(f"{lg.path}: fault {code} latched at row {k + 2} (t = {lg.t[k]:.6g} s), before "
                            f"{MIN_ROWS} samples: the log is left out of the fit")
            continue
        warnings.append(f"{lg.path}: fault {code} latched at row {k + 2} (t = {lg.t[k]:.6g} s): the "
                        f"{lg.t.size - k} rows from there on (the safe state) are left out of the fit")
        out.append(lg.slice(0, k))
    if not out:
        raise InputError("identify fit: every log latches a fault within its first "
                         f"{MIN_ROWS} samples; nothing to fit")
    return out


def _fit_reduced(rig, logs, per_axis, progress, start, warnings_before=()):
    """Without pressures: the latency from the command to the first motion after a hold (the
    piston's response starts one latency plus the valve's lag after the command leaves the
    dead zone), the rest kept from the base rig and marked as not identified."""
    import time

    warnings = [*warnings_before, "the logs have no pressure columns (pa_<i>_pa, pb_<i>_pa): the reduced set "
                f"{', '.join(REDUCED_KEYS)} is estimated; the mass, friction and valve parameters need the "
                "pressures and keep the base rig's values"]
    params = {}
    for key in ALL_KEYS:
        if key in REDUCED_KEYS:
            continue
        th = Theta(rig, [key], per_axis) if key in FACTOR_BOUNDS else None
        params[key] = _unidentified(rig, key, th) if th else _unidentified(rig, key, Theta(rig, [], {}))
    delays = _motion_delays(rig, logs)
    if len(delays) < 3:
        warnings.append("plant.latency_s: fewer than 3 command steps after a hold: not identified")
        v = rig.plant.latency_s
        params[LATENCY_KEY] = [Estimate(v, (0.0, 0.1), "s", False, "not identified")]
    else:
        d = np.asarray(delays)
        v = float(np.median(d))
        period = rig.control_period_s
        params[LATENCY_KEY] = [Estimate(v, (max(0.0, v - period), v + period), "s", False,
                                        "upper bound: includes the valve's lag, to one control period")]
        warnings.append("plant.latency_s: from the first motion alone it includes the valve's lag and the time "
                        "to overcome friction (an upper bound, to one control period)")
    return FitResult(params, float("nan"), float("nan"), {}, warnings, True, time.perf_counter() - start)


def _motion_delays(rig, logs):
    """Time from a command leaving the valve's dead zone after a still period to the first
    encoder count of motion."""
    centre, dz = rig.valve.voltage_centre_v, rig.valve.dead_zone_v
    res = rig.sensors.encoder_resolution_m
    out = []
    for lg in logs:
        for a in range(3):
            x, v = lg.x[:, a], lg.volts[:, a]
            k = 5
            while k < x.size - 1:
                still = np.all(np.abs(np.diff(x[k - 5:k + 1])) < 0.5 * res)
                if still and abs(v[k] - centre) > dz and abs(v[k - 1] - centre) <= dz:
                    j = k
                    while j < x.size - 1 and abs(x[j + 1] - x[k]) < 0.5 * res:
                        j += 1
                    if j < x.size - 1:
                        out.append((j + 1 - k) * rig.control_period_s)
                    k = j + 1
                else:
                    k += 1
    return out
