"""CVODES on the whole twin: every effect of the plant's integrator, one system of 25 states.

An independent integration of the default rig's plant (docs/twin.md) to hold the fixed-step
plant (tpmgen.reference.plant, RK4 at the sub-step with located events) against. The three
actuators, the supply line and the pressure sensors' lags are one ODE, because the supply droop
and the mechanism coupling tie the actuators together:

    z = (x1, x2, P_a, P_b, s_v, ds_v) x 3, P_s, (y_a, y_b) x 3.

What comes from where:
- eq 20-23 (the chambers' pressure rates with the valve's flows) and the spool (lag or second
  order, the dead zone): tpmgen.symbolic.pneumatics.plant_derivative, converted to casadi by
  tpmgen.sim.cvodes.to_casadi (as the ideal plant's CVODES check), with P_s the supply state;
- the friction map (Stribeck curve, seal load, axis factors), the cylinder's and the valve's
  leakage, the supply ODE P_s' = k R T_s / V_s (G_r (P_set - P_s) - m_tot) and the sensors'
  lag y' = 2 pi f_p (P - y): typed here from docs/twin.md, in continuous time (the fixed-step
  plant holds P_s at its predicted midpoint value over a sub-step and advances it and y by
  exact updates with their inputs linear over the sub-step, a coupling of second order);
- the supply draw m_tot: tpmgen.symbolic.supply.supply_flow (eq 22 / 23 at the supply, plus the
  lands' null leakage; checked against the paper's flows in tests/test_twin_supply.py);
- the mechanism coupling: the 3x3 solve of tpmgen.symbolic.coupling.accelerations (checked
  against an independent Lagrangian in tests/test_twin_coupling.py), the pose from the forward
  kinematics of eq 13-19 (tpmgen.symbolic.kinematics.forward_world);
- the tubes: their volume joins the dead length, their sound travel time the latency (typed);
- the loop latency: tpmgen.sim.cvodes.valve_segments (the voltages at the valves from the
  definition).

The friction events (eq 24 with the map's breakaway force F_S = K_s + K_seal (P_a + P_b - 2 P_e)
and, coupled, the force a stuck slider's friction holds) are located by bisection to ~1e-13 s
on a detection grid, as in tpmgen.sim.cvodes; a velocity zero crossed and re-crossed inside one
grid interval would be missed. Not modelled: the stroke end stops and the spool's stroke limit
(profiles must keep the pistons inside and |s_v| < 1); the measurement effects (encoder
rounding and jitter, pressure offset, noise and rounding, the sample instant's jitter) act on
the readings, not on the integrated states.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from tpmgen.sim.cvodes import STATE_SCALE, to_casadi, valve_segments

N_ACT = 3
N_STATES = 6 * N_ACT + 1 + 2 * N_ACT
SUPPLY = 6 * N_ACT                     # index of P_s in z
SENSED = SUPPLY + 1                     # y_a1, y_b1, y_a2, ...
SCALE = np.concatenate([np.tile(STATE_SCALE, N_ACT), [1e5], np.full(2 * N_ACT, 1e5)])
DEFAULT_RTOL = 1e-10
DEFAULT_ATOL = 1e-12
DEFAULT_MAX_STEP_S = 5e-5
GRAVITY_M_PER_S2 = 9.80665
MAX_EVENTS_PER_PERIOD = 30
EVENT_WIDTH_S = 1e-12          # the events' bracket: x2 then within ~1e-11 m/s of its zero


def _axis(value, i):
    return float(value[i]) if isinstance(value, (tuple, list)) else float(value)


def tube_values(rig) -> tuple[float, float]:
    """(dead length m, latency s) with the valve-to-chamber lines (docs/twin.md, "Tubes"):
    Delta + pi d^2 L / (4 A), and plant.latency_s + L / sqrt(k R T_s)."""
    pnr, tb = rig.pneumatics, rig.tubes
    delta, latency = float(pnr.dead_length_m), float(rig.plant.latency_s)
    if tb.length_m > 0.0:
        delta += math.pi * tb.inner_diameter_m ** 2 * tb.length_m / (4.0 * rig.piston_area_m2)
        latency += tb.length_m / math.sqrt(pnr.specific_heat_ratio * pnr.gas_constant_j_per_kg_k
                                           * pnr.supply_temperature_k)
    return delta, latency


@functools.lru_cache(maxsize=4)
def twin_functions(rig):
    """casadi Functions of the twin: rates(z, volts (3,), sigmas (3,)) -> z' and
    holds(z, sigmas) -> (margins (3,), holding forces (3,)): a slider with sigma_i = 0 is
    stuck (x1' = x2' = 0); its margin F_S - |F_hold| >= 0 keeps it so."""
    import casadi as ca

    from tpmgen.symbolic import pneumatics as pn
    from tpmgen.symbolic import supply as sup
    from tpmgen.symbolic import twin as tw

    pnr, fr = rig.pneumatics, rig.friction
    delta, _ = tube_values(rig)
    consts = dict(pn.constants(rig))
    consts[pn.Delta] = delta
    consts.update({tw.leak_null: rig.valve.null_leakage_kg_per_s_pa})
    del consts[pn.P_s]                                    # the supply is a state
    # the rig's values enter as casadi numbers (no sympy substitution: it is slow on Piecewise)
    numbers = {sym: ca.SX(float(value)) for sym, value in consts.items()}
    z, V, S = ca.SX.sym("z", N_STATES), ca.SX.sym("V", N_ACT), ca.SX.sym("S", N_ACT)
    p_supply = z[SUPPLY]
    k_, R_, T_s, T_c = pnr.specific_heat_ratio, pnr.gas_constant_j_per_kg_k, pnr.supply_temperature_k, \
        pnr.chamber_temperature_k
    A, l, P_e, P_set = rig.piston_area_m2, rig.geometry.stroke_m, pnr.exhaust_pressure_pa, pnr.supply_pressure_pa
    K_ab, K_e = rig.cylinder.piston_leak_kg_per_s_pa, rig.cylinder.atmosphere_leak_kg_per_s_pa
    K_n = rig.valve.null_leakage_kg_per_s_pa
    exprs = pn.plant_derivative()
    draw_expr = sup.supply_flow()
    rates, net, applied, static, draw = [], [], [], [], 0.0
    for i in range(N_ACT):
        x = z[6 * i:6 * i + 6]
        x1, x2, pa, pb = x[0], x[1], x[2], x[3]
        symbols = {**numbers, **{s: x[j] for j, s in enumerate(pn.PLANT_STATE)}}
        symbols[pn.volts] = V[i]
        symbols[pn.P_s] = p_supply
        memo: dict = {}
        r = [None, None] + [to_casadi(e, symbols, memo) for e in exprs[2:]]   # eq 20-23 and the spool
        # leakage (docs/twin.md, "Leakage" and "Valve null leakage"), typed from the page
        out_a = K_ab * (pa - pb) + K_e * (pa - P_e) + K_n * (2 * pa - p_supply - P_e)
        out_b = -K_ab * (pa - pb) + K_e * (pb - P_e) + K_n * (2 * pb - p_supply - P_e)
        r[2] = r[2] - k_ * R_ * T_c * out_a / (A * (x1 + delta))
        r[3] = r[3] - k_ * R_ * T_c * out_b / (A * (l - x1 + delta))
        # the friction map (docs/twin.md, "Friction map"), typed from the page
        factor = _axis(fr.axis_factor, i)
        v_s, k_seal = _axis(fr.stribeck_velocity_m_per_s, i), _axis(fr.seal_load_n_per_pa, i)
        load = k_seal * (pa + pb - 2 * P_e)
        f_c = factor * pnr.coulomb_friction_n + load
        f_s = factor * pnr.static_friction_n + load
        weight = ca.exp(-(x2 / v_s) ** 2) if v_s > 0.0 else 0.0
        f_fr = S[i] * (f_c + (f_s - f_c) * weight) + factor * pnr.viscous_friction_n_s_per_m * x2
        applied.append(A * (pa - pb))
        net.append(applied[-1] - f_fr)
        static.append(f_s)
        rates.append(r)
        draw = draw + to_casadi(draw_expr, symbols, memo)
    moving = [ca.fabs(S[i]) for i in range(N_ACT)]        # 1 moving, 0 stuck
    m_slider = float(pnr.moving_mass_kg)
    carried = float(rig.platform.mass_kg) + float(rig.payload.mass_kg)
    if carried > 0.0:
        acc, hold = _coupled(rig, z, net, applied, moving, m_slider, carried)
    else:
        acc = [net[i] / m_slider for i in range(N_ACT)]
        hold = applied
    out = []
    for i in range(N_ACT):
        r = rates[i]
        out += [moving[i] * z[6 * i + 1], moving[i] * acc[i], r[2], r[3], r[4], r[5]]
    g_reg, v_line = rig.supply.regulator_conductance_kg_per_s_pa, rig.supply.line_volume_m3
    out.append(k_ * R_ * T_s / v_line * (g_reg * (P_set - p_supply) - draw) if g_reg > 0.0 else ca.SX(0.0))
    f_p = float(rig.sensors.pressure_bandwidth_hz)
    for i in range(N_ACT):
        for j in range(2):
            y = z[SENSED + 2 * i + j]
            out.append(2 * math.pi * f_p * (z[6 * i + 2 + j] - y) if f_p > 0.0 else ca.SX(0.0))
    margins = [static[i] - ca.fabs(hold[i]) for i in range(N_ACT)]
    return (ca.Function("twin_rates", [z, V, S], [ca.vertcat(*out)]),
            ca.Function("twin_holds", [z, S], [ca.vertcat(*margins), ca.vertcat(*hold)]))


def _coupled(rig, z, net, applied, moving, m_slider, carried):
    """The coupled accelerations and holding forces (tpmgen.symbolic.coupling.accelerations)."""
    import casadi as ca

    from tpmgen.symbolic import coupling as sc
    from tpmgen.symbolic import kinematics as sk

    consts = {**sk.constants(rig), sc.gravity: GRAVITY_M_PER_S2, sc.slider_mass: m_slider, sc.carried_mass: carried}
    symbols = {sym: ca.SX(float(value)) for sym, value in consts.items()}
    symbols.update({sc.pistons[i]: z[6 * i] for i in range(N_ACT)})
    symbols.update({sc.velocities[i]: z[6 * i + 1] for i in range(N_ACT)})
    symbols.update({sc.forces[i]: net[i] for i in range(N_ACT)})
    symbols.update({sc.pressure_forces[i]: applied[i] for i in range(N_ACT)})
    symbols.update({sc.stuck[i]: 1 - moving[i] for i in range(N_ACT)})
    memo: dict = {}
    # the pose: eq 13-19 (tpmgen.symbolic.kinematics.forward_world) of the sliders' positions
    for q, x1 in zip((sk.Q1, sk.Q2, sk.Q3), sc.pistons):
        symbols[q] = to_casadi(sk.q_from_piston(x1), symbols, memo)
    fk = sk.forward_world(rig.geometry.actuator_angles_deg)
    for k, e in enumerate((fk.x, fk.y, fk.z)):
        symbols[sk.POSE[k]] = to_casadi(e, symbols, memo)
    steps, acc, hold = sc.accelerations(rig.geometry.actuator_angles_deg)
    for sym, expr in steps:
        symbols[sym] = to_casadi(expr, symbols, memo)
    return [to_casadi(a, symbols, memo) for a in acc], [to_casadi(h, symbols, memo) for h in hold]


class TwinSystem:
    """CVODES over tau in [0, 1] of dz/dtau = h f(z) on the scaled state."""

    def __init__(self, rig, rtol=DEFAULT_RTOL, atol=DEFAULT_ATOL, max_step_s=DEFAULT_MAX_STEP_S):
        import casadi as ca

        self.rates, self.holds = twin_functions(rig)
        zs, p = ca.SX.sym("z", N_STATES), ca.SX.sym("p", 2 * N_ACT + 1)     # volts, sigmas, h
        scale = ca.DM(SCALE)
        self._dae = {"x": zs, "p": p,
                     "ode": p[2 * N_ACT] * self.rates(zs * scale, p[:N_ACT], p[N_ACT:2 * N_ACT]) / scale}
        self._opts = {"abstol": atol, "reltol": rtol, "max_num_steps": 200000}
        self.max_step_s = max_step_s
        self._cache: dict = {}
        self.calls = 0

    def advance(self, z, volts, sigmas, h, m: int = 1) -> np.ndarray:
        """(m, N_STATES): the states at h/m, ..., h at held voltages in the modes ``sigmas``."""
        import casadi as ca

        if h <= 0.0:
            return np.array([z])
        n = 1 << int(np.ceil(np.log2(max(1, int(np.ceil(h / self.max_step_s))))))
        key = (n, m)
        if key not in self._cache:
            opts = dict(self._opts, max_step_size=1.0 / n)
            self._cache[key] = ca.integrator("twin", "cvodes", self._dae, 0.0, [j / m for j in range(1, m + 1)], opts)
        self.calls += 1
        res = self._cache[key](x0=z / SCALE, p=[*volts, *sigmas, h])
        out = np.asarray(res["xf"]).T * SCALE
        for i, s in enumerate(sigmas):      # a stuck slider's rates are 0: its x1, x2 exactly kept
            if s == 0.0:                    # (the BDF corrector leaves ~1e-24 there)
                out[:, 6 * i] = z[6 * i]
                out[:, 6 * i + 1] = 0.0
        return out

    def margins(self, z, sigmas) -> np.ndarray:
        return np.asarray(self.holds(z, sigmas)[0]).ravel()

    def modes(self, z) -> list[float]:
        """eq 24 with the map, per slider: sign(x2); at x2 = 0 stuck while F_S - |F_hold| >= 0
        (F_hold with every slider at rest taken as stuck), else away in F_hold's direction."""
        sigmas = [float(np.sign(z[6 * i + 1])) for i in range(N_ACT)]
        if all(s != 0.0 for s in sigmas):
            return sigmas
        margins, hold = (np.asarray(o).ravel() for o in self.holds(z, sigmas))
        for i in range(N_ACT):
            if sigmas[i] == 0.0 and margins[i] < 0.0:
                sigmas[i] = float(np.sign(hold[i]))
        return sigmas

    def event_value(self, z, sigmas) -> float:
        """> 0 while every mode holds: min over sliders of sigma x2 (moving) and of the margin
        (stuck; 0 still holds). The mode ends where it is <= 0 (moving) or < 0 (stuck)."""
        values = [s * z[6 * i + 1] for i, s in enumerate(sigmas) if s != 0.0]
        if any(s == 0.0 for s in sigmas):
            m = self.margins(z, sigmas)
            # a margin of exactly 0 still sticks: nudged so that the value is > 0 there
            values += [m[i] + 1e-300 for i, s in enumerate(sigmas) if s == 0.0]
        return min(values)

    def event(self, z, sigmas) -> bool:
        """A mode ends at z: a moving slider's velocity at or past zero, a stuck one's margin < 0."""
        return self.event_value(z, sigmas) <= 0.0


def _locate(value, h, width=EVENT_WIDTH_S):
    """(lo, hi): value(lo) > 0 >= value(hi) (hi - lo <= width) for a value > 0 at 0 and <= 0
    at h, by Illinois regula falsi (bisection where it stalls)."""
    lo, hi, g_lo, g_hi = 0.0, h, value(0.0), value(h)
    side = 0
    for _ in range(200):
        if hi - lo <= width:
            break
        t = hi - g_hi * (hi - lo) / (g_hi - g_lo) if g_hi != g_lo else 0.5 * (lo + hi)
        if not (lo < t < hi):
            t = 0.5 * (lo + hi)
        # keep the bracket shrinking from both sides
        t = min(max(t, lo + 0.01 * width), hi - 0.01 * width)
        g = value(t)
        if g > 0.0:
            lo, g_lo = t, g
            if side == -1:
                g_hi *= 0.5
            side = -1
        else:
            hi, g_hi = t, g
            if side == 1:
                g_lo *= 0.5
            side = 1
    return lo, hi


def plant_state(plant) -> np.ndarray:
    """z of a tpmgen.reference.plant.Plant now: its actuators' states, the supply at the
    valves, the pressures its sensors see (their lag's states)."""
    z = np.empty(N_STATES)
    z[:SUPPLY] = np.asarray(plant.state, float).ravel()
    z[SUPPLY] = plant.supply_pa
    z[SENSED:] = np.asarray(plant.sensed_pa, float).ravel()
    return z


def integrate_profile(rig, volts, z0, detect_s=None, rtol=DEFAULT_RTOL, atol=DEFAULT_ATOL,
                      max_step_s=DEFAULT_MAX_STEP_S):
    """States (N+1, N_STATES) at the control instants for commands (N, 3) sent per period (the
    loop latency and the tubes' delay applied by valve_segments). Returns (states, events,
    calls): events a list of (time s, slider, kind)."""
    volts = np.asarray(volts, float)
    ts = rig.control_period_s
    detect_s = ts / rig.sampling.plant_substeps if detect_s is None else detect_s
    system = TwinSystem(rig, rtol, atol, max_step_s)
    _, latency = tube_values(rig)
    segments = valve_segments(rig, volts, latency)
    out = np.empty((volts.shape[0] + 1, N_STATES))
    z = np.array(z0, float)
    out[0] = z
    events = []
    located = 0
    sigmas = system.modes(z)
    for k in range(volts.shape[0]):
        t = k * ts
        for duration, v in segments[k]:
            v = [float(x) for x in v]
            end = t + duration
            m = max(1, int(round(duration / detect_s)))
            grid = system.advance(z, v, sigmas, duration, m)
            if not any(system.event(g, sigmas) for g in grid):
                z, t = grid[-1], end
                continue
            while end - t > 1e-15:
                h = min(detect_s, end - t)
                new = system.advance(z, v, sigmas, h)[-1]
                if not system.event(new, sigmas):
                    z, t = new, t + h
                    continue
                _, hi = _locate(lambda d: system.event_value(system.advance(z, v, sigmas, d)[-1], sigmas), h)
                z = system.advance(z, v, sigmas, hi)[-1]
                t += hi
                before = sigmas
                located += 1
                if located > MAX_EVENTS_PER_PERIOD * (k + 1):
                    raise RuntimeError(f"cvodes_twin: more than {MAX_EVENTS_PER_PERIOD} events per period at t = {t} s")
                for i in range(N_ACT):
                    if before[i] != 0.0 and before[i] * z[6 * i + 1] <= 0.0:
                        z[6 * i + 1] = 0.0          # the velocity zero: eq 24 decides
                sigmas = system.modes(z)
                for i in range(N_ACT):
                    if before[i] != sigmas[i]:
                        kind = ("breakaway" if before[i] == 0.0 else "stick" if sigmas[i] == 0.0 else "reversal")
                        events.append((t, i, kind))
            t = end
        out[k + 1] = z
    return out, events, system.calls


def reference_profile(rig, volts, substeps: int | None = None):
    """(states (N+1, N_STATES), friction events) of the fixed-step reference plant (no
    measurement noise) driven open loop by ``volts`` (N, 3), at ``substeps`` plant sub-steps
    per control period (default the rig's). A finer grid retimes the rig's plant (its step,
    its latency's split, its snapshots) rather than building the plant of another rig."""
    from tpmgen.reference.plant import Plant, _functions

    plant = Plant(rig, noise=False)
    if substeps is not None and substeps != plant.substeps:
        plant.substeps = int(substeps)
        plant.dt_s = rig.control_period_s / plant.substeps
        plant._init_latency(rig, _functions(rig)[4])
        plant.snapshots = [plant._snapshot() for _ in range(plant.substeps)]
    out = [plant_state(plant)]
    for v in np.asarray(volts, float):
        plant.step(v)
        out.append(plant_state(plant))
    return np.array(out), plant.events["friction"]


def sine_profile(rig, seconds, amplitude=1.5, hz=(8.0, 10.4, 5.6)):
    """Valve commands (N, 3) around the centre: sines that break the sliders away from rest and
    reverse them (the Stribeck curve passed both ways)."""
    t = np.arange(int(round(seconds / rig.control_period_s))) * rig.control_period_s
    return rig.valve.voltage_centre_v + amplitude * np.sin(2 * np.pi * np.asarray(hz) * t[:, None])
