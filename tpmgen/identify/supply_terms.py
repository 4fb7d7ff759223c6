"""The supply droop as a known term of the fit (tpmgen.symbolic.supply, docs/twin.md "Supply droop").

The rig file's regulator and line (`supply.regulator_conductance_kg_per_s_pa` G_r,
`supply.line_volume_m3` V_s) feed the three valves from the set pressure; the supply pressure at
the valves P_s follows P_s' = k R T_s / V_s (G_r (P_set - P_s) - m_tot), m_tot the three valves'
supply-side flows. The log has no supply column, but every term of m_tot is computable from it:
each valve's spool from its logged command (delayed by the latency, the spool's own linear
rows), the chamber pressures from the readings (the sensors' terms taken out). So P_s is
predicted over the whole log, at every plant sub-step's start (where the plant evaluates the
draw and holds P_s over the sub-step), for given valve parameters and latency.

Nothing retyped: the flow is supply.supply_flow, the update supply.supply_update (affine in the
line pressure and the draw: its coefficients evaluated from the expression), the spool the rows of
pneumatics.spool_rates (affine in its state at a held command: their matrix evaluated from them),
discretised exactly over a sub-step. Approximations: the spool's stroke limit is applied to the
position only (a second-order spool overshoots +-1 by a few percent before the stop), the sub-step
in which the delayed command switches takes the time-weighted mean of the two commands' rows, the
chamber pressures are linear between samples, P_s is taken at the sub-step's start where the plant
holds its prediction for the sub-step's middle (they differ by the draw over h/2, pascals), and P_s enters its own draw by a fixed point (three
passes: the draw's dependence on P_s over G_r is the droop's fraction of P_s, a few percent).
"""

from __future__ import annotations

import functools

import numpy as np
import sympy as sp

FIXED_POINT_PASSES = 3


def active(rig) -> bool:
    return float(rig.supply.regulator_conductance_kg_per_s_pa) > 0.0


def describe(rig) -> str:
    if not active(rig):
        return ""
    return (f"the supply droop (regulator {float(rig.supply.regulator_conductance_kg_per_s_pa):g} kg/(s Pa), "
            f"line {float(rig.supply.line_volume_m3):g} m^3)")


@functools.lru_cache(maxsize=8)
def _functions(rig):
    from tpmgen.symbolic import pneumatics as pn
    from tpmgen.symbolic import supply as su
    from tpmgen.symbolic import twin

    values = {**pn.constants(rig), **twin.constants(rig)}
    free = {pn.w, pn.P_s, pn.f_v, pn.zeta_v}
    consts = {s: v for s, v in values.items() if s not in free}
    flow = sp.lambdify((pn.spool, pn.x3, pn.x4, pn.P_s, pn.w), su.supply_flow().subs(consts), "numpy")
    h = rig.control_period_s / rig.sampling.plant_substeps
    upd = su.supply_update().subs({**{s: v for s, v in values.items() if s is not pn.P_s},
                                   su.conductance: float(rig.supply.regulator_conductance_kg_per_s_pa),
                                   su.line_volume: float(rig.supply.line_volume_m3), su.step: h,
                                   pn.P_s: float(rig.pneumatics.supply_pressure_pa)})
    line, draw = su.line_pressure, su.draw
    coeff = tuple(float(c) for c in (sp.diff(upd, line), sp.diff(upd, draw), upd.subs({line: 0.0, draw: 0.0})))
    rows = sp.lambdify((pn.spool, pn.spool_velocity, pn.volts, pn.f_v, pn.zeta_v),
                       [e.subs(consts) for e in pn.spool_rates()], "numpy")
    target = sp.lambdify(pn.volts, pn.spool_command().subs(values), "numpy")
    return flow, coeff, rows, target


def _spool(rig, volts, freq, damping, latency):
    """The spool position at every sub-step's start (n_samples * substeps,) from one axis's logged
    commands, the command V_k in force over [t_k + L, t_(k+1) + L), at rest at the centre first."""
    from scipy.linalg import expm
    from scipy.signal import lfilter, ss2tf

    _, _, rows, target = _functions(rig)
    T, m = rig.control_period_s, rig.sampling.plant_substeps
    h = T / m
    rate = (lambda s, v, V: np.array([np.broadcast_to(np.asarray(r, dtype=float), np.shape(V))
                                      for r in rows(s, v, V, freq, damping)]))
    # Affine rows at a held command: z' = A z + b(V), A from the rows themselves.
    # The commands before the log's first row: the valve's centre (the plant starts at rest, its
    # spool centred, with the centre queued for the latency).
    centre = float(rig.valve.voltage_centre_v)
    b = rate(0.0, 0.0, np.r_[centre, volts])                          # (2, 1 + n): column 0 the centre
    A = np.column_stack([rate(1.0, 0.0, np.array([centre]))[:, 0] - b[:, 0], rate(0.0, 1.0, np.array([centre]))[:, 0] - b[:, 0]])
    big = np.zeros((4, 4))
    big[:2, :2], big[:2, 2:] = A * h, np.eye(2) * h
    E = expm(big)
    Phi, Gam = E[:2, :2], E[:2, 2:]
    n = volts.size * m
    start = np.arange(n) * h - latency                                 # sub-step starts, in command time
    j = np.floor(start / T + 1e-12).astype(int)
    after = np.clip((start + h - (j + 1) * T) / h, 0.0, 1.0)         # the fraction after the next switch
    jc, jn = np.clip(j, -1, volts.size - 1) + 1, np.clip(j + 1, -1, volts.size - 1) + 1
    b0 = b[:, :1]
    u = (1.0 - after) * b[:, jc] + after * b[:, jn] - b0              # the rows' input beyond the start's
    pos = np.full(n, float(np.clip(target(centre), -1.0, 1.0)))
    for i in range(2):
        num, den = ss2tf(Phi, Gam[:, i:i + 1], np.array([[1.0, 0.0]]), np.zeros((1, 1)))
        # z_(n+1) = Phi z_n + Gam u_n: the position at sub-step n's start is the response to u up to n-1
        pos[1:] += lfilter(num[0], den, u[i])[:-1]
    return np.clip(pos, -1.0, 1.0)


def line_pressure(rig, lg, area, freq, damping, latency) -> np.ndarray:
    """P_s (Pa) at every plant sub-step's start, (n_samples, substeps), of the log ``lg`` whose
    pressures are the chamber pressures (the sensors' terms taken out); the set pressure
    throughout on a rig without the droop."""
    from scipy.signal import lfilter

    m = rig.sampling.plant_substeps
    n = lg.t.size
    p_set = float(rig.pneumatics.supply_pressure_pa)
    if not active(rig):
        return np.full((n, m), p_set)
    flow, (c_line, c_draw, c_0), _, _ = _functions(rig)
    u = np.arange(n * m) / m
    k = np.minimum(np.floor(u).astype(int), n - 2)
    t = (u - k)[:, None]
    pa = lg.pa[k] * (1 - t) + lg.pa[k + 1] * t
    pb = lg.pb[k] * (1 - t) + lg.pb[k + 1] * t
    spools = np.column_stack([_spool(rig, lg.volts[:, a], freq, damping, latency) for a in range(3)])
    ps = np.full(n * m, p_set)
    for _ in range(FIXED_POINT_PASSES):
        with np.errstate(invalid="ignore"):     # numpy evaluates every branch of the flow function
            draw = np.sum(np.broadcast_to(flow(spools, pa, pb, ps[:, None], area), spools.shape), axis=1)
        # P_(n+1) = c_line P_n + c_draw m_n + c_0, from the settled value at the first draw
        p0 = (c_draw * draw[0] + c_0) / (1.0 - c_line)
        nxt, _ = lfilter([1.0], [1.0, -c_line], c_draw * draw + c_0, zi=[c_line * p0])
        ps = np.r_[p0, nxt[:-1]]
    return ps.reshape(n, m)
