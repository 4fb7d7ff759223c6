"""The structure of the simulated plant that every backend shares: the friction modes of
eq 24 held over an integration, the events an integration step locates (friction, valve
dead-zone edges, end-stop contact and release), their bounds and tolerances, and the rest state. The reference plant
(tpmgen.reference.plant) and the C plant (templates/tpm_plant.c.j2, from
tpmgen.model.formulas.plant_blocks) both follow it."""

from __future__ import annotations

import numpy as np
import sympy as sp

from tpmgen.errors import InputError
from tpmgen.symbolic import friction as fr
from tpmgen.symbolic import pneumatics as pn

N_ACTUATORS = 3
N_PLANT_STATES = 6          # x1, x2, P_a, P_b, s_v, ds_v
MAX_EVENTS = 6              # per actuator and sub-step (friction and valve kinks together)
EVENT_ITERATIONS = 30       # Illinois steps per event; typically < 10 reach the tolerance
EVENT_TIME_TOLERANCE = 1e-12   # bracket width, as a fraction of the sub-step
# The coupled plant's work states (three actuators each) in the C plant's scratch: the
# sub-step's state, k1, end and event state; RK4's k2, k3, k4 and stage; the first edge's
# state, the velocity-zero probe, regula falsi's trial state; the twelfth is spare (the
# holding forces take the net forces alone, not a full evaluation of the rates).
COUPLED_WORK_STATES = 12


def event_time_tolerance(precision: str = "double") -> float:
    """EVENT_TIME_TOLERANCE, or 16 ulps of the sub-step where the precision cannot resolve it
    (float: 1e-12 of a step is below an event time's resolution, so a bracket could never
    shrink to it and the point just past an edge's root would round back onto the root)."""
    eps = float(np.finfo(np.float32 if precision == "float" else np.float64).eps)
    return max(EVENT_TIME_TOLERANCE, 16.0 * eps)

SIGMA = sp.Symbol("sigma", real=True)   # friction mode: +-1 moving that way, 0 stuck


def mode_derivative() -> tuple[sp.Expr, ...]:
    """plant_derivative() in one friction mode of eq 24, held over an integration.

    sigma = +-1: moving, sign(x2) replaced by sigma and the x2 = 0 branches dropped (at
    x2 = 0 this is the breakaway acceleration when sigma = sign(A (P_a - P_b)));
    sigma = 0: stuck, x1' = x2' = 0 and the pressures and spool at x2 = 0."""
    x2 = pn.x2
    full = pn.plant_derivative()
    moving = [e.replace(lambda q: isinstance(q, sp.Equality) and x2 in q.free_symbols, lambda q: sp.false)
              .subs(sp.sign(x2), SIGMA) for e in full]
    if any(e.has(sp.Eq) or e.has(sp.sign(x2)) for e in moving) or not moving[1].has(SIGMA):
        raise InputError("mode_derivative: plant_derivative() no longer has the sign(x2) / Eq(x2, 0) form")
    # The twin's friction map (tpmgen.symbolic.friction) while it is on; off, eq 24's own expression.
    moving[1] = sp.Piecewise((fr.moving_acceleration(SIGMA), fr.map_on()), (moving[1], True))
    stuck = [sp.Integer(0), sp.Integer(0)] + [e.xreplace({x2: sp.Integer(0)}) for e in full[2:]]
    return tuple(m if m == s else sp.Piecewise((s, sp.Eq(SIGMA, 0)), (m, True)) for m, s in zip(moving, stuck))


def breakaway_direction() -> sp.Expr:
    """sign(A (P_a - P_b)): the direction a stuck piston breaks away in (eq 24)."""
    return sp.sign(pn.applied_force())


def dead_zone_edges() -> tuple[sp.Expr, sp.Expr]:
    """s_v - d and s_v + d: zero where the spool is on an edge of the valve's dead zone (the
    opening's kinks; with d = 0 both are the valve branch switch at s_v = 0)."""
    d = pn.dead_zone_fraction()
    return pn.spool - d, pn.spool + d


STEP = sp.Symbol("h", positive=True)          # time into an RK4 step from its start
SPOOL_RATE = sp.Symbol("k1_s", real=True)      # the spool's rate at the step's start (RK4's k1)
SPOOL_ACCELERATION = sp.Symbol("k1_ds", real=True)   # the spool rate's rate there (second order)


def _rk4_affine_spool(rates, start) -> sp.Expr:
    """The spool after an RK4 step of length h of an affine system x' = rates(x) from start
    (the spool first), as a polynomial in h."""
    k1 = rates(start)
    k2 = rates([x + STEP / 2 * k for x, k in zip(start, k1)])
    k3 = rates([x + STEP / 2 * k for x, k in zip(start, k2)])
    k4 = rates([x + STEP * k for x, k in zip(start, k3)])
    return start[0] + sp.horner(sp.expand(STEP / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])), STEP)


def spool_edges_along_step() -> tuple[sp.Expr, ...]:
    """dead_zone_edges() at the spool that an RK4 step of length h from s_v gives, both edges,
    then their slopes in h.

    While the voltage is held the spool's rates are affine in (s_v, ds_v) (spool_rates: the
    lag, or the second-order spool), so RK4's stages give the spool as a polynomial in h
    (quartic; the exact solution's Taylor polynomial) with the start's rates k1 (k1_s, and
    k1_ds for the second order) as its only inputs: an edge crossing is a root of it, found
    by Newton's method without RK4 partial steps of the whole state."""
    lag = pn.spool_rate(pn.volts, pn.spool)
    slope = sp.diff(lag, pn.spool)
    second = pn.spool_acceleration_second_order(pn.volts, pn.spool, pn.spool_velocity)
    d_s, d_v = sp.diff(second, pn.spool), sp.diff(second, pn.spool_velocity)
    if (slope.free_symbols | d_s.free_symbols | d_v.free_symbols) & {pn.spool, pn.spool_velocity, pn.volts,
                                                                     *pn.STATE}:
        raise InputError("spool_edges_along_step: the spool rates are no longer affine in the spool")
    s0 = pn.spool
    first_order = _rk4_affine_spool(lambda x: [SPOOL_RATE + slope * (x[0] - s0)], [s0])
    # s' = ds, ds' affine: deviations from the start's rates (k1_s = ds_v there).
    second_order = _rk4_affine_spool(
        lambda x: [SPOOL_RATE + x[1], SPOOL_ACCELERATION + d_s * (x[0] - s0) + d_v * x[1]], [s0, sp.Integer(0)])
    spool_h = sp.Piecewise((second_order, pn.f_v > 0), (first_order, True))
    edges = [e.subs(pn.spool, spool_h) for e in dead_zone_edges()]
    return (*edges, *[sp.diff(e, STEP) for e in edges])


def spool_stroke_limit(position: float, velocity: float) -> tuple[float, float]:
    """The spool's stroke [-1, 1] after a sub-step: a spool past a limit is put on it and its
    velocity outwards stops (a lag never leaves the stroke)."""
    if position > 1.0:
        return 1.0, (0.0 if velocity > 0.0 else velocity)
    if position < -1.0:
        return -1.0, (0.0 if velocity < 0.0 else velocity)
    return position, velocity


REST_PRESSURE = (pn.P_s + pn.P_e) / 2     # both chambers at rest (initial_state)


def stop_gap() -> sp.Expr:
    """The distance of a piston moving in the direction sigma = +-1 to the end stop it moves
    towards: l - x1 moving out, x1 moving in (<= 0: in contact)."""
    return sp.Piecewise((pn.l - pn.x1, SIGMA > 0), (pn.x1, True))


def stop_side(position: float, stroke: float) -> float:
    """fr.stop_side of a piston at ``position``: +1 on the lower end stop (x1 = 0, put there
    exactly), -1 on the upper (x1 = l), 0 between them."""
    if position <= 0.0:
        return 1.0
    if position >= stroke:
        return -1.0
    return 0.0


def stop_contact(position: float, velocity: float, stroke: float, restitution: float) -> tuple[float, float]:
    """A piston at or past the end stop it moved into (an end_stop_contact event, or a step
    left past it): on the stop, its speed into the stop reversed times the restitution."""
    if position < 0.0 or (position == 0.0 and velocity < 0.0):
        return 0.0, (-restitution * velocity if velocity < 0.0 else velocity)
    if position > stroke or (position == stroke and velocity > 0.0):
        return stroke, (-restitution * velocity if velocity > 0.0 else velocity)
    return position, velocity


# ----------------------------------------------------------------------------- events
# The events an integration step locates, declared once: the reference plant (one actuator,
# tpmgen.reference.plant) and the coupled plant (three as one system, tpmgen.reference.coupling)
# run next_event below; the C plant (templates/tpm_plant.c.j2) runs it operation for operation,
# its event kinds rendered from EVENT_KINDS.
REGULA_FALSI = "regula_falsi"     # Illinois regula falsi on RK4 partial steps from the step's start
SPOOL_NEWTON = "spool_newton"     # Newton on the spool's RK4 polynomial (spool_edges_along_step), kept in its bracket


class PlantEvent(tuple):
    """(name, kind, counted as, located by, when it has happened)."""
    __slots__ = ()

    def __new__(cls, name, kind, counted, located_by, reached):
        return super().__new__(cls, (name, kind, counted, located_by, reached))

    name = property(lambda self: self[0])
    kind = property(lambda self: self[1])       # the event value it shares (EVENT_KINDS)
    counted = property(lambda self: self[2])    # the plant's events counter: "friction" or "valve"
    located_by = property(lambda self: self[3])
    reached = property(lambda self: self[4])


EVENTS = (
    PlantEvent("velocity_zero", "friction", "friction", REGULA_FALSI,
               "a moving piston (sigma = +-1) at or through zero velocity: sigma x2 <= 0; x2 is then set to 0 "
               "and eq 24 decides what follows"),
    PlantEvent("breakaway", "friction", "friction", REGULA_FALSI,
               "a stuck piston whose stick margin (its breakaway force minus the force it holds) is below 0"),
    PlantEvent("dead_zone_low", "edge_low", "valve", SPOOL_NEWTON,
               "the spool through s_v = d (dead_zone_edges()[0] changes sign)"),
    PlantEvent("dead_zone_high", "edge_high", "valve", SPOOL_NEWTON,
               "the spool through s_v = -d (dead_zone_edges()[1] changes sign)"),
    PlantEvent("end_stop_contact", "end_stop", "friction", REGULA_FALSI,
               "a moving piston at or past the end stop it moves towards: stop_gap() <= 0; x1 is then put on the "
               "stop and x2 reversed times end_stop_restitution (stop_contact)"),
    PlantEvent("end_stop_release", "friction", "friction", REGULA_FALSI,
               "a piston at rest against an end stop (stop_side) whose stop margin (friction.stop_margin: the "
               "stop takes any force into it) is below 0: it leaves the stop"),
)
# One event value per kind: the friction events share theirs (> 0 while every mode holds:
# sigma x2 moving, the stick margin stuck; the least over the actuators of a system), each
# dead-zone edge its signed distance, the end-stop contact the least stop_gap() of the moving
# pistons. The C plant's EVENT_<KIND> codes, in this order.
EVENT_KINDS = tuple(dict.fromkeys(e.kind for e in EVENTS))
EDGE_KINDS = tuple(k for k in EVENT_KINDS if k.startswith("edge_"))     # in the order of dead_zone_edges()
# What next_event reports: the event that ends the partial step.
FRICTION, END_STOP, EDGE = "friction", "end_stop", "edge"


def locate_event(advance, value, reached, start, end, h):
    """Illinois regula falsi for the event in (0, h] between ``start`` (value > 0) and ``end``
    (reached): ``advance(t)`` the state an RK4 partial step of t from the step's start gives.
    At most EVENT_ITERATIONS trial steps; the bracket closes to EVENT_TIME_TOLERANCE h.
    Returns (tau, the state at tau) with the event reached."""
    a, b = 0.0, h
    ga, gb = value(start), value(end)
    at_b = end
    side = 0
    for _ in range(EVENT_ITERATIONS):
        if gb == 0.0 or b - a <= EVENT_TIME_TOLERANCE * h:
            break
        if ga > 0.0 and gb < ga:
            c = b - gb * (b - a) / (gb - ga)
        else:
            c = 0.5 * (a + b)
        if not (a < c and c < b):
            c = 0.5 * (a + b)
            if not (a < c and c < b):
                break
        at_c = advance(c)
        gc = value(at_c)
        if reached(at_c):
            b, gb, at_b = c, gc, at_c
            if side == -1:
                ga = 0.5 * ga
            side = -1
        else:
            a, ga = c, gc
            if side == 1:
                gb = 0.5 * gb
            side = 1
    return b, at_b


def edge_root(along, h, g_a) -> float:
    """When a spool reaches a dead-zone edge in (0, h]: Newton's method on ``along(t)`` =
    (signed edge value, its slope) of the spool's RK4 polynomial, kept in its bracket; ``g_a``
    > 0 the signed value at the start."""
    a, b = 0.0, h
    g_b = along(h)[0]
    t = h * g_a / (g_a - g_b) if g_a > 0.0 and g_b <= 0.0 else 0.5 * h
    for _ in range(EVENT_ITERATIONS):
        g, slope = along(t)
        if g == 0.0:
            break           # on the root (else the bracket's end, b = t, sends Newton to bisection)
        if g > 0.0:
            a = t
        else:
            b = t
        step = t - g / slope if slope != 0.0 else 0.5 * (a + b)
        if not (a < step and step < b):
            step = 0.5 * (a + b)
        done = abs(step - t) <= EVENT_TIME_TOLERANCE * h
        t = step
        if done:
            break
    return t


def next_event(system, start, k1, h, end):
    """The first event of a step start -> end of length h, of one actuator or of a system of
    them: (tau, state at tau, FRICTION | END_STOP | EDGE) or None.

    ``system`` gives: ``actuators(state)`` the per-actuator states (x1, x2, P_a, P_b, s_v,
    ds_v) of a state, ``sigmas`` the modes, ``advance(t)`` the RK4 partial step of t from
    start, ``edges(s_v)`` the dead-zone edge values, ``edge_along(s, k1_s, j)`` the along
    function of edge j for edge_root, ``friction_value(state)`` and ``friction_reached(state)``,
    ``stop_value(state)`` and ``stop_reached(state)`` (the end-stop contact), and ``fallback()``
    called when rounding leaves an edge's partial step short of it.

    The order (EVENTS): the first dead-zone edge any spool reaches (its root from the spool's
    polynomial, the state just past it by one partial step, regula falsi when rounding leaves
    it short); then an end-stop contact before that horizon (regula falsi), the new horizon;
    then a friction event before the horizon (regula falsi); then a decelerating
    piston that passes zero and comes back within the step, which its ends do not show: a
    probe at twice the earliest linear zero."""
    parts, k1_parts, end_parts = system.actuators(start), system.actuators(k1), system.actuators(end)
    first = None            # (root, actuator, edge, sign)
    for i, (s, k, e) in enumerate(zip(parts, k1_parts, end_parts)):
        e0, e1 = system.edges(s[4]), system.edges(e[4])
        for j in range(len(EDGE_KINDS)):
            z0, z1 = float(e0[j]), float(e1[j])
            if z0 == 0.0 or ((z0 > 0.0) == (z1 > 0.0) and z1 != 0.0):
                continue            # not crossed (a start on the edge is no crossing)
            sign = 1.0 if z0 > 0.0 else -1.0
            t = edge_root(system.edge_along(s, k, j, sign), h, sign * z0)
            if first is None or t < first[0]:
                first = (t, i, j, sign)
    horizon, at = h, end
    if first is not None:
        _, i, j, sign = first
        horizon = first[0] + EVENT_TIME_TOLERANCE * h

        def value(st):
            return sign * float(system.edges(system.actuators(st)[i][4])[j])

        if not horizon < h:
            horizon, at = h, end
        else:
            at = system.advance(horizon)
            if not value(at) <= 0.0:
                system.fallback()
                horizon, at = locate_event(system.advance, value, lambda st: value(st) <= 0.0, start, end, h)
    stop = system.stop_reached(at)
    if stop:
        horizon, at = locate_event(system.advance, system.stop_value, system.stop_reached, start, at, horizon)
    if system.friction_reached(at):
        tau, at = locate_event(system.advance, system.friction_value, system.friction_reached, start, at, horizon)
        return tau, at, FRICTION
    zeros = [-s[1] / k[1] for s, k, sg in zip(parts, k1_parts, system.sigmas) if sg != 0.0 and sg * k[1] < 0.0]
    zeros = [t for t in zeros if t > 0.0 and 2.0 * t < horizon]
    if zeros:
        t0 = min(zeros)
        probe = system.advance(2.0 * t0)
        if system.friction_reached(probe):
            tau, at = locate_event(system.advance, system.friction_value, system.friction_reached, start, probe,
                                   2.0 * t0)
            return tau, at, FRICTION
    if stop:
        return horizon, at, END_STOP
    return (horizon, at, EDGE) if first is not None else None
