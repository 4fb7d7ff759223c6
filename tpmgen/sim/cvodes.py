"""An independent integration of the plant: the symbolic ODE through casadi's CVODES.

``to_casadi`` converts the sympy expressions of ``tpmgen.symbolic.pneumatics.plant_derivative``
(the operations they use: +, *, pow, sqrt, exp/log/expm1/log1p, Piecewise, Abs, sign,
Min/Max, relationals, And/Or/Not) into casadi expressions; nothing is retyped.

``integrate_profile`` integrates the three actuators over a voltage profile held per control
period, with CVODES (BDF, tight tolerances, a small maximum step) between events, and the
events of eq 24 located by bisection to ~1e-13 s instead of on a step grid:
- a moving piston whose velocity reaches zero: it restarts at that instant with x2 = 0
  exactly, where eq 24 decides (stuck while |A (P_a - P_b)| <= K_s, else breakaway);
- a stuck piston that breaks away: restarted just after the breakaway instant.
Events are looked for on a detection grid (the plant's sub-step, 0.5 ms, by default): a
velocity zero crossed and re-crossed within one grid interval would be missed. A control
period without events is one CVODES integration with output on that grid. The stroke end stops are not modelled here: profiles must keep the pistons inside,
and a second-order spool (valve.natural_frequency_hz) inside its stroke [-1, 1] (its limit
is not modelled either).
The valve's command saturation changes only at control period boundaries, where the
integration restarts anyway; the dead zone is a kink (continuous), which CVODES steps over.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import sympy as sp

from tpmgen.errors import InputError

# States are scaled to order 1 for the tolerances: pressures in bar.
STATE_SCALE = np.array([1.0, 1.0, 1e5, 1e5, 1.0, 1e2])
DEFAULT_RTOL = 1e-11
DEFAULT_ATOL = 1e-12          # on the scaled state: 1e-12 m, 1e-12 m/s, 1e-7 Pa
DEFAULT_MAX_STEP_S = 5e-5
BISECTION_WIDTH_S = 1e-13


def to_casadi(expr: sp.Expr, symbols: dict, _memo: dict | None = None):
    """A casadi expression of a sympy expression; ``symbols`` maps sympy Symbols to casadi ones."""
    import casadi as ca

    memo = {} if _memo is None else _memo
    if expr in memo:
        return memo[expr]

    def rec(e):
        return to_casadi(e, symbols, memo)

    def sx(v):
        return v if isinstance(v, (ca.SX, ca.MX)) else ca.SX(float(v))

    if isinstance(expr, sp.Symbol):
        if expr not in symbols:
            raise InputError(f"to_casadi: no casadi symbol for {expr}")
        out = symbols[expr]
    elif expr is sp.true or isinstance(expr, sp.logic.boolalg.BooleanTrue):
        out = ca.SX(1.0)
    elif expr is sp.false or isinstance(expr, sp.logic.boolalg.BooleanFalse):
        out = ca.SX(0.0)
    elif expr.is_Number or isinstance(expr, sp.NumberSymbol) or (not expr.free_symbols and expr.is_number):
        out = ca.SX(float(expr))      # a constant (cos(pi/6) of a rotated rig, too)
    elif isinstance(expr, sp.Add):
        out = sx(0.0)
        for a in expr.args:
            out = out + rec(a)
    elif isinstance(expr, sp.Mul):
        out = sx(1.0)
        for a in expr.args:
            out = out * rec(a)
    elif isinstance(expr, sp.Pow):
        base, ex = expr.args
        if ex == sp.Rational(1, 2):
            out = ca.sqrt(rec(base))
        elif ex == sp.Rational(-1, 2):
            out = 1.0 / ca.sqrt(rec(base))
        elif ex == -1:
            out = 1.0 / rec(base)
        elif ex.is_Number:
            out = ca.constpow(rec(base), float(ex))
        else:
            out = ca.power(rec(base), rec(ex))
    elif isinstance(expr, (sp.exp, sp.log)) or type(expr).__name__ in ("expm1", "log1p"):
        # exp/log and the accurate expm1/log1p forms the flow function may use
        fn = {"exp": ca.exp, "log": ca.log, "expm1": ca.expm1, "log1p": ca.log1p}[type(expr).__name__]
        out = fn(rec(expr.args[0]))
    elif isinstance(expr, sp.Abs):
        out = ca.fabs(rec(expr.args[0]))
    elif isinstance(expr, sp.sign):
        out = ca.sign(rec(expr.args[0]))
    elif isinstance(expr, (sp.Min, sp.Max)):
        fn = ca.fmin if isinstance(expr, sp.Min) else ca.fmax
        args = [rec(a) for a in expr.args]
        out = args[0]
        for a in args[1:]:
            out = fn(out, a)
    elif isinstance(expr, sp.Piecewise):
        pairs = list(expr.args)
        last_e, last_c = pairs[-1]
        out = rec(last_e) if last_c == sp.true else ca.SX(float("nan"))
        start = len(pairs) - 1 if last_c == sp.true else len(pairs)
        for e, c in reversed(pairs[:start]):
            out = ca.if_else(rec(c), rec(e), out)
    elif isinstance(expr, sp.StrictLessThan):
        out = sx(rec(expr.lhs)) < sx(rec(expr.rhs))
    elif isinstance(expr, sp.LessThan):
        out = sx(rec(expr.lhs)) <= sx(rec(expr.rhs))
    elif isinstance(expr, sp.StrictGreaterThan):
        out = sx(rec(expr.lhs)) > sx(rec(expr.rhs))
    elif isinstance(expr, sp.GreaterThan):
        out = sx(rec(expr.lhs)) >= sx(rec(expr.rhs))
    elif isinstance(expr, sp.Equality):
        out = sx(rec(expr.lhs)) == sx(rec(expr.rhs))
    elif isinstance(expr, sp.Unequality):
        out = sx(rec(expr.lhs)) != sx(rec(expr.rhs))
    elif isinstance(expr, sp.And):
        args = [rec(a) for a in expr.args]
        out = args[0]
        for a in args[1:]:
            out = ca.logic_and(out, a)
    elif isinstance(expr, sp.Or):
        args = [rec(a) for a in expr.args]
        out = args[0]
        for a in args[1:]:
            out = ca.logic_or(out, a)
    elif isinstance(expr, sp.Not):
        out = ca.logic_not(rec(expr.args[0]))
    else:
        raise InputError(f"to_casadi: unsupported operation {type(expr).__name__} in {expr}")
    memo[expr] = out
    return out


@functools.lru_cache(maxsize=8)
def plant_functions(rig):
    """casadi Functions of one actuator's modes, (state (6,), volts, sigma) -> state' (6,),
    and the stick test (state) -> 1 while |A (P_a - P_b)| <= K_s, all from the symbolic plant.

    ``moving``: plant_derivative() off x2 = 0, with sign(x2) replaced by sigma, the direction
    of motion held over an interval, so that it stays smooth while the velocity crosses zero;
    ``stuck``: eq 24's stuck case (x1, x2 frozen; pressures and spool as plant_derivative()
    gives them at x2 = 0)."""
    import casadi as ca

    from tpmgen.symbolic import pneumatics as pn

    from tpmgen.symbolic import twin as tw

    consts = {**pn.constants(rig), **tw.constants(rig)}
    x = ca.SX.sym("x", 6)
    v = ca.SX.sym("V")
    sigma = ca.SX.sym("sigma")
    sig_sym = sp.Symbol("sigma", real=True)
    symbols = {s: x[i] for i, s in enumerate(pn.PLANT_STATE)}
    symbols[pn.volts] = v
    symbols[sig_sym] = sigma
    x2 = pn.PLANT_STATE[1]
    exprs = tw.plant_derivative()      # eq 20, 24, the valve and the twin's leakage

    def off_zero(e):
        e = e.replace(lambda q: isinstance(q, sp.Equality) and x2 in q.free_symbols, lambda q: sp.false)
        return e.subs(sp.sign(x2), sig_sym)

    moving_exprs = [off_zero(e) for e in exprs]
    if not any(e.has(sig_sym) for e in moving_exprs) or any(e.has(sp.Eq) for e in moving_exprs):
        raise InputError("plant_functions: plant_derivative() no longer has the expected sign(x2) / Eq(x2, 0) form")
    stuck_exprs = [sp.Integer(0), sp.Integer(0)] + [e.subs(x2, 0) for e in exprs[2:]]
    moving_exprs = [e.subs(consts) for e in moving_exprs]
    stuck_exprs = [e.subs(consts) for e in stuck_exprs]
    memo: dict = {}

    def fn(name, es):
        return ca.Function(name, [x, v, sigma], [ca.vertcat(*[to_casadi(e, symbols, memo) for e in es])])

    stick = ca.Function("sticks", [x], [to_casadi(pn.stick_condition().subs(consts), symbols, memo)])
    return fn("plant_moving", moving_exprs), fn("plant_stuck", stuck_exprs), stick


class CvodesActuator:
    """CVODES over tau in [0, 1] of dz/dtau = h f(z) (z the scaled state): one integrator
    per mode serves every interval length h."""

    def __init__(self, rig, rtol=DEFAULT_RTOL, atol=DEFAULT_ATOL, max_step_s=DEFAULT_MAX_STEP_S):
        import casadi as ca

        z = ca.SX.sym("z", 6)
        p = ca.SX.sym("p", 3)            # volts, h, sigma
        scale = ca.DM(STATE_SCALE)
        moving, stuck, self._stick = plant_functions(rig)
        self._dae = {mode: {"x": z, "p": p, "ode": p[1] * fn(z * scale, p[0], p[2]) / scale}
                     for mode, fn in (("moving", moving), ("stuck", stuck))}
        self.max_step_s = max_step_s
        self._opts = {"abstol": atol, "reltol": rtol, "max_num_steps": 200000}
        self._cache = {}
        self.calls = 0

    def _integrator(self, mode: str, n_max_steps: int):
        import casadi as ca

        key = (mode, n_max_steps)
        if key not in self._cache:   # max_step_size is in tau: one integrator per interval class
            opts = dict(self._opts, max_step_size=1.0 / n_max_steps)
            self._cache[key] = ca.integrator(f"cv_{mode}", "cvodes", self._dae[mode], 0.0, 1.0, opts)
        return self._cache[key]

    def advance_grid(self, state: np.ndarray, volts: float, h: float, sigma: float | None, m: int) -> np.ndarray:
        """(m, 6): the states at h/m, 2h/m, ..., h, from one CVODES integration."""
        import casadi as ca

        mode = "stuck" if sigma is None else "moving"
        n = 1 << int(np.ceil(np.log2(max(1, int(np.ceil(h / self.max_step_s))))))
        key = (mode, n, m)
        if key not in self._cache:
            opts = dict(self._opts, max_step_size=1.0 / n)
            grid = [j / m for j in range(1, m + 1)]
            self._cache[key] = ca.integrator(f"cv_{mode}_grid", "cvodes", self._dae[mode], 0.0, grid, opts)
        self.calls += 1
        res = self._cache[key](x0=state / STATE_SCALE, p=[volts, h, 0.0 if sigma is None else sigma])
        return np.asarray(res["xf"]).T * STATE_SCALE

    def sticks(self, state: np.ndarray) -> bool:
        return bool(float(self._stick(state)) != 0.0)

    def advance(self, state: np.ndarray, volts: float, h: float, sigma: float | None) -> np.ndarray:
        """The unscaled state after h seconds at a held voltage: moving in direction sigma
        (+-1), or stuck (sigma None)."""
        if h <= 0.0:
            return state.copy()
        n = max(1, int(np.ceil(h / self.max_step_s)))
        n = 1 << int(np.ceil(np.log2(n)))
        self.calls += 1
        mode = "stuck" if sigma is None else "moving"
        res = self._integrator(mode, n)(x0=state / STATE_SCALE, p=[volts, h, 0.0 if sigma is None else sigma])
        return np.asarray(res["xf"]).ravel() * STATE_SCALE


def _bisect(pred, h: float) -> tuple[float, float]:
    """(lo, hi) with pred(lo) false and pred(hi) true, hi - lo <= BISECTION_WIDTH_S; pred(h) is true."""
    lo, hi = 0.0, h
    while hi - lo > BISECTION_WIDTH_S:
        mid = 0.5 * (lo + hi)
        if pred(mid):
            hi = mid
        else:
            lo = mid
    return lo, hi


def valve_segments(rig, volts: np.ndarray, latency_s: float | None = None):
    """The voltages at the valves for commands (N, 3) sent at the control instants: per
    period k, a list of (duration s, volts (3,)) with the loop latency L (plant.latency_s)
    applied. Written from the definition (the command sent at t_j reaches the valve at
    t_j + L; before the first, the valve is centred), independently of the plant's split."""
    volts = np.asarray(volts, dtype=float)
    ts = rig.control_period_s
    latency = float(rig.plant.latency_s if latency_s is None else latency_s)
    whole = int(math.floor(latency / ts + 1e-9))
    offset = latency - whole * ts
    if offset < 1e-12:
        offset = 0.0
    centre = np.full(3, rig.valve.voltage_centre_v)

    def sent(j):
        return volts[j] if j >= 0 else centre

    out = []
    for k in range(volts.shape[0]):
        if offset > 0.0:
            out.append([(offset, sent(k - whole - 1)), (ts - offset, sent(k - whole))])
        else:
            out.append([(ts, sent(k - whole))])
    return out


def integrate_profile(rig, volts: np.ndarray, initial_state: np.ndarray, detect_s: float | None = None,
                      rtol=DEFAULT_RTOL, atol=DEFAULT_ATOL, max_step_s=DEFAULT_MAX_STEP_S,
                      latency_s: float | None = None):
    """States (N+1, 3, 6) at the control instants for commands (N, 3) sent per period, reaching
    the valves after the rig's loop latency (valve_segments; ``latency_s`` overrides it).

    Returns (states, events, calls): events a list of (time s, actuator, kind), calls the
    number of CVODES integrations."""
    volts = np.asarray(volts, dtype=float)
    ts = rig.control_period_s
    detect_s = ts / rig.sampling.plant_substeps if detect_s is None else detect_s
    act = CvodesActuator(rig, rtol, atol, max_step_s)
    n = volts.shape[0]
    segments = valve_segments(rig, volts, latency_s)
    out = np.empty((n + 1, 3, 6))
    out[0] = initial_state
    events = []

    def force_sign(s):
        return float(np.sign(s[2] - s[3]))

    for i in range(3):
        s = np.array(initial_state[i], dtype=float)
        if s[1] != 0.0:
            sigma = float(np.sign(s[1]))
        else:
            sigma = None if act.sticks(s) else force_sign(s)
        for k in range(n):
            t = k * ts
            for duration, seg_volts in segments[k]:
                v = float(seg_volts[i])
                end = t + duration
                m = max(1, int(round(duration / detect_s)))
                # the whole segment in one integration when no event happens in it
                grid = act.advance_grid(s, v, duration, sigma, m)
                if sigma is not None:
                    calm = np.all(grid[:, 1] * sigma > 0.0)
                else:
                    calm = all(act.sticks(g) for g in grid)
                if calm:
                    s = grid[-1]
                    t = end
                    continue
                while end - t > 1e-15:
                    h = min(detect_s, end - t)
                    new = act.advance(s, v, h, sigma)
                    if sigma is not None and new[1] * sigma <= 0.0:
                        # velocity reached zero: locate it, then eq 24 decides
                        lo, _ = _bisect(lambda d: act.advance(s, v, d, sigma)[1] * sigma <= 0.0, h)
                        s = act.advance(s, v, lo, sigma)
                        s[1] = 0.0
                        t += lo
                        sigma = None if act.sticks(s) else force_sign(s)
                        events.append((t, i, "stick" if sigma is None else "reversal"))
                        continue
                    if sigma is None and not act.sticks(new):
                        _, hi = _bisect(lambda d: not act.sticks(act.advance(s, v, d, None)), h)
                        s = act.advance(s, v, hi, None)
                        t += hi
                        sigma = force_sign(s)
                        events.append((t, i, "breakaway"))
                        continue
                    s = new
                    t += h
                t = end
            out[k + 1, i] = s
    return out, events, act.calls
