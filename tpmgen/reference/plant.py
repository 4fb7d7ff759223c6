"""The simulated manipulator: three actuators integrated at a fixed step, with located events.

Per actuator the state is (x1, x2, P_a, P_b, s_v, ds_v): eq 20 with stick-slip friction
(eq 24), the spool's first-order lag or (valve.natural_frequency_hz) its second-order
dynamics, and its dead zone (tpmgen.symbolic.pneumatics.plant_derivative).
The command voltage is held over one control period, split into ``sampling.plant_substeps``
classical Runge-Kutta 4 sub-steps.

Each RK4 step integrates one friction mode of eq 24 (``mode_derivative``): moving in the
direction sigma (sign(x2) held at sigma, so the right-hand side stays smooth while the
velocity passes zero) or stuck (x1, x2 frozen). The mode follows from the state (``mode``):
x2 != 0 moves; x2 = 0 sticks while |A (P_a - P_b)| <= K_s, else breaks away in the
direction of the force. Events inside a sub-step are located, not left to the grid
(declared once in tpmgen.model.plant.EVENTS and located by its next_event, which the coupled
plant and the C plant follow too):
- friction: moving and x2 at or through zero (x2 is then set to exactly 0 and eq 24 decides:
  stick or reverse), or stuck and |A (P_a - P_b)| > K_s (breakaway);
- valve kinks: the spool through an edge of the dead zone, s_v = +-d (the opening u is not
  differentiable there, which costs RK4 its order);
- end stops: a moving piston reaching the stroke end it moves towards (x1 = 0 or l): it is put
  on the stop and its speed reversed times ``end_stop_restitution``; a piston at rest against
  a stop stays stuck while the stop margin holds (the stop takes any force into it, friction up
  to the breakaway force away from it), and leaves when the force away exceeds it.
When a step ends past an event, the event time is found, the state is taken there by an RK4
partial step from the step's start, and the rest of the sub-step is integrated from it. A
friction event's time comes from Illinois regula falsi on RK4 partial steps (at most
``EVENT_ITERATIONS``); a dead-zone edge's from Newton's method on the spool alone, which RK4
moves along a polynomial in the step length (spool_edges_along_step), then one partial step; at most ``MAX_EVENTS`` per actuator and
sub-step, so the worst-case time is bounded. After the sub-step, the end stops once more (a
piston past one when the events ran out is put back on the end and its speed into the end is
reversed times ``end_stop_restitution``), and a spool past its stroke [-1, 1] is put on the limit with its
velocity outwards stopped (tpmgen.model.plant.spool_stroke_limit).

Measurements: the encoder rounds x1 to its resolution (halves up); pressures get seeded
Gaussian noise (tpmgen.reference.noise, reproduced bit for bit by the C plant).
The generated C plant (templates/tpm_plant.c.j2) runs this algorithm operation for operation;
the formulas here are the C plant's own blocks (tpmgen.model.formulas.plant_blocks),
lambdified for scalars with the C's operations (tpmgen.model.numeric.ScalarPrinter:
math's functions, the platform's libm, as the C uses; powers as the C prints them; only the
taken branch of a Piecewise is evaluated), with the rig's parameters passed at run time as
the C passes tpm_plant_params: in double the two plants give the same bits.
"""

from __future__ import annotations

import numpy as np

from tpmgen.errors import InputError
from tpmgen.model import numeric
from tpmgen.model.plant import (EVENT_ITERATIONS, EVENT_TIME_TOLERANCE, MAX_EVENTS,  # noqa: F401 (the plant's limits)
                                 END_STOP, FRICTION, N_ACTUATORS, N_PLANT_STATES, edge_root, event_time_tolerance,
                                 locate_event, next_event, spool_stroke_limit, stop_contact, stop_side)
from tpmgen.reference.kinematics import kinematics
from tpmgen.reference.noise import GaussianNoise
from tpmgen.reference.plant_blocks import bound_functions as _bound_functions
from tpmgen.symbolic import friction
from tpmgen.symbolic import pneumatics as pn
from tpmgen.symbolic import sensors


def initial_state(rig, pistons_m=None) -> np.ndarray:
    """At rest, spool centred, both chambers at the mean of supply and exhaust pressure."""
    if pistons_m is None:
        pistons_m = kinematics(rig).ik(np.asarray(rig.geometry.home_m))
    pistons_m = np.asarray(pistons_m, dtype=float)
    p0 = 0.5 * (rig.pneumatics.supply_pressure_pa + rig.pneumatics.exhaust_pressure_pa)
    state = np.zeros((N_ACTUATORS, N_PLANT_STATES))
    state[:, 0] = pistons_m
    state[:, 2] = p0
    state[:, 3] = p0
    return state


def _functions(rig, axis: int = 0):
    """The mode rates, stick margin, breakaway direction and dead-zone edges of a rig: the C
    plant's own blocks (tpmgen.model.formulas.plant_blocks), evaluated with its
    operations, and the rig's physical parameters passed as the C passes tpm_plant_params,
    so that the double C plant gives the same bits. Per axis, the friction map's values
    (tpmgen.symbolic.friction.axis_constants), as the C plant sets them per actuator."""
    return _bound_functions(rig, tuple(sorted(friction.axis_constants(rig, axis).items())))


class _OneActuator:
    """One actuator's step as tpmgen.model.plant.next_event sees a system."""
    __slots__ = ("plant", "start", "k1", "volts", "sigma", "sigmas")

    def __init__(self, plant, start, k1, volts, sigma):
        self.plant, self.start, self.k1, self.volts, self.sigma = plant, start, k1, volts, sigma
        self.sigmas = (sigma,)

    @staticmethod
    def actuators(state):
        return (state,)

    def advance(self, t):
        return self.plant._rk4(self.start, self.k1, self.volts, self.sigma, t)

    def edges(self, spool):
        return self.plant._edges_fn(spool)

    def edge_along(self, s, k1, j, sign):
        return self.plant._edge_along(s, k1, j, sign)

    def friction_value(self, state):
        return self.plant._friction_value(state, self.sigma)

    def friction_reached(self, state):
        return self.plant._friction_event(state, self.sigma)

    def stop_value(self, state):
        return self.plant._stop_value(state, self.sigma)

    def stop_reached(self, state):
        return self.sigma != 0.0 and self.plant._stop_value(state, self.sigma) <= 0.0

    def fallback(self):
        self.plant.edge_fallbacks += 1


class Plant:
    """Three simulated actuators; ``step(volts)`` advances one control period."""

    def __init__(self, rig, seed: int = 0, pistons_m=None, noise: bool = True):
        self.rig = rig
        self.dt_s = rig.control_period_s / rig.sampling.plant_substeps
        self.substeps = rig.sampling.plant_substeps
        self.stroke_m = rig.geometry.stroke_m
        self.restitution = rig.pneumatics.end_stop_restitution
        self.encoder_m = rig.sensors.encoder_resolution_m
        self.pressure_noise_pa = rig.sensors.pressure_noise_std_pa if noise else 0.0
        # Sensor effects of the twin (sensors.encoder_jitter_counts, sensors.pressure_offset_pa).
        self.encoder_jitter_m = (float(rig.sensors.encoder_jitter_counts) * float(rig.sensors.encoder_resolution_m)
                                 if noise else 0.0)
        self.pressure_offset_pa = float(rig.sensors.pressure_offset_pa)
        self.state = initial_state(rig, pistons_m)
        self._encoder = numeric.lambdify(sensors.position, sensors.encoder_reading().subs(sensors.constants(rig)))
        self._pressure = numeric.lambdify(sensors.pressure, sensors.pressure_reading().subs(sensors.constants(rig)))
        (self._rates_fn, self._stick_fn, self._edges_fn, self._edges_along_fn, split_fn,
         self._leak_fn, self._supply_flow_fn, self._supply_update_fn, self._sensor_fn,
         self._sample_lag_fn, self._stop_margin_fn, self._stop_gap_fn, self._supply_ramp_fn) = _functions(rig)
        # The pressure sensors' lag (sensors.pressure_bandwidth_hz; tpmgen.symbolic.sensor_dynamics).
        self.sensor_lag = float(rig.sensors.pressure_bandwidth_hz) > 0.0
        self.sensed_pa = [[float(self.state[i, 2]), float(self.state[i, 3])] for i in range(N_ACTUATORS)]
        # Sample-timing jitter (sensors.sample_jitter_s): what the sensors see at each sub-step's end.
        self.sample_jitter = float(rig.sensors.sample_jitter_s) > 0.0
        self.snapshots = [self._snapshot() for _ in range(self.substeps)]
        # Supply droop (supply.regulator_conductance_kg_per_s_pa; tpmgen.symbolic.supply): the
        # supply pressure at the valves, a state; without it the set pressure, constant.
        self.supply_pa = float(rig.pneumatics.supply_pressure_pa)
        self.supply_droop = float(rig.supply.regulator_conductance_kg_per_s_pa) > 0.0
        self._init_latency(rig, split_fn)
        # The friction map per axis: each actuator's rates and stick test (_use_axis).
        self._axis_functions = [(lambda f: (f[0], f[1], f[10]))(_functions(rig, i)) for i in range(N_ACTUATORS)]
        # platform.mass_kg / payload.mass_kg: the three actuators integrated together
        # (tpmgen.reference.coupling); absent, each alone as below.
        self.coupling = None
        if rig.platform.mass_kg + rig.payload.mass_kg > 0.0:
            from tpmgen.reference.coupling import CoupledDynamics

            self.coupling = CoupledDynamics(self)
        self.noise = GaussianNoise(seed)
        self.time_s = 0.0
        self.events = {"friction": 0, "valve": 0}   # located events so far (all actuators)
        self.edge_fallbacks = 0    # edge crossings Newton's root left to regula falsi

    def _init_latency(self, rig, split_fn) -> None:
        """The loop latency's queue of commands (valve centred before the first) and its split
        into whole plant steps and a fraction of one (tpmgen.symbolic.twin.latency_split)."""
        from tpmgen.model.formulas import MAX_LATENCY_S, command_queue_length, plant_parameter_values

        latency = float(plant_parameter_values(rig)["latency_s"])   # with the tubes' transport delay
        if not (0.0 <= latency <= MAX_LATENCY_S):
            raise InputError(f"plant.latency_s: got {latency!r} s (with the tubes' transport delay); expected a value "
                             f"in [0, {MAX_LATENCY_S}]")
        whole, fraction = split_fn(self.dt_s, event_time_tolerance("double"))   # latency_s: bound
        self.latency_steps = int(whole)
        self.latency_fraction = float(fraction)
        queue = command_queue_length(rig)
        if not (0 <= self.latency_steps < (queue - 1) * self.substeps):
            raise InputError(f"plant.latency_s: got {latency!r} s; the command queue holds {queue - 2} periods")
        self.commands = [[float(rig.valve.voltage_centre_v)] * N_ACTUATORS for _ in range(queue)]

    # ------------------------------------------------------------- one actuator, scalars
    def _use_axis(self, i: int) -> None:
        self._rates_fn, self._stick_fn, self._stop_margin_fn = self._axis_functions[i]

    def _rates(self, s, volts, sigma):
        """The mode's rates plus the cylinder's leakage (twin; + 0.0 keeps them when off)."""
        r = [float(r) for r in self._rates_fn(s[0], s[1], s[2], s[3], s[4], s[5], volts, sigma, self.supply_pa)]
        leak = self._leak_fn(s[0], s[2], s[3], self.supply_pa)   # cylinder and valve null leakage
        r[2] = r[2] + float(leak[0])
        r[3] = r[3] + float(leak[1])
        return r

    def mode(self, s) -> float:
        """eq 24's mode at a state: sign(x2), or 0 (stuck), or the breakaway direction; against
        an end stop, stuck while the stop margin holds, else away from the stop."""
        if s[1] != 0.0:
            return 1.0 if s[1] > 0.0 else -1.0
        side = stop_side(s[0], self.stroke_m)
        if side != 0.0:
            return 0.0 if float(self._stop_margin_fn(s[2], s[3], side)[0]) >= 0.0 else side
        margin, direction = self._stick_fn(s[2], s[3])
        return 0.0 if margin >= 0.0 else float(direction)

    def _rk4(self, s, k1, volts, sigma, h):
        """One classical RK4 step of length h from s, whose rates k1 are known."""
        half_h = 0.5 * h
        n = N_PLANT_STATES
        k2 = self._rates([s[j] + half_h * k1[j] for j in range(n)], volts, sigma)
        k3 = self._rates([s[j] + half_h * k2[j] for j in range(n)], volts, sigma)
        k4 = self._rates([s[j] + h * k3[j] for j in range(n)], volts, sigma)
        sixth_h = h / 6.0
        return [s[j] + sixth_h * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]) for j in range(n)]

    def _friction_value(self, s, sigma) -> float:
        """> 0 while the mode holds: sigma x2 moving, the stick margin when stuck (the stop
        margin against an end stop)."""
        if sigma != 0.0:
            return sigma * s[1]
        side = stop_side(s[0], self.stroke_m)
        if side != 0.0:
            return float(self._stop_margin_fn(s[2], s[3], side)[0])
        return float(self._stick_fn(s[2], s[3])[0])

    def _friction_event(self, s, sigma) -> bool:
        return sigma * s[1] <= 0.0 if sigma != 0.0 else self._friction_value(s, sigma) < 0.0

    def _stop_value(self, s, sigma) -> float:
        """The distance to the end stop a moving piston moves towards (<= 0: contact)."""
        return float(self._stop_gap_fn(s[0], sigma)[0])

    def _edge_along(self, s, k1, j, sign):
        """Edge j's signed value and slope along the spool's RK4 polynomial from s (edge_root's)."""
        def along(t):
            e = self._edges_along_fn(t, s[4], k1[4], k1[5])
            return sign * float(e[j]), sign * float(e[2 + j])
        return along

    def _locate(self, s, k1, volts, sigma, h, end, value, event):
        """tpmgen.model.plant.locate_event on this actuator's RK4 partial steps from s."""
        return locate_event(lambda t: self._rk4(s, k1, volts, sigma, t), value, event, s, end, h)

    def _edge_root(self, s, k1, h, j, sign, g_a) -> float:
        """tpmgen.model.plant.edge_root of edge j along this actuator's spool polynomial."""
        return edge_root(self._edge_along(s, k1, j, sign), h, g_a)

    def _next_event(self, s, k1, volts, sigma, h, end):
        """The first event in the step s -> end of length h: (tau, state, is_friction) or None
        (tpmgen.model.plant.next_event, on this one actuator)."""
        return next_event(_OneActuator(self, s, k1, volts, sigma), s, k1, h, end)

    def _substep_actuator(self, s, volts, h):
        for n in range(MAX_EVENTS + 1):
            sigma = self.mode(s)
            k1 = self._rates(s, volts, sigma)
            end = self._rk4(s, k1, volts, sigma, h)
            if n == MAX_EVENTS:
                break
            found = self._next_event(s, k1, volts, sigma, h, end)
            if found is None:
                break
            tau, s, kind = found
            self.events["valve" if kind not in (FRICTION, END_STOP) else "friction"] += 1
            if kind == FRICTION and sigma != 0.0:
                s[1] = 0.0          # the velocity zero: eq 24 decides what follows
            elif kind == END_STOP:
                s[0], s[1] = stop_contact(s[0], s[1], self.stroke_m, self.restitution)
            h = h - tau
            if not h > 0.0:
                end = s
                break
        if end[0] < 0.0:
            end[0] = 0.0
            if end[1] < 0.0:
                end[1] = -self.restitution * end[1]
        elif end[0] > self.stroke_m:
            end[0] = self.stroke_m
            if end[1] > 0.0:
                end[1] = -self.restitution * end[1]
        end[4], end[5] = spool_stroke_limit(end[4], end[5])
        return end

    def substep(self, volts: np.ndarray, h: float | None = None) -> None:
        """One sub-step of h (default dt_s) at held voltages at the valves for each actuator:
        RK4 in its mode with the events located, then the end stops."""
        h = self.dt_s if h is None else float(h)
        if self.coupling is not None:
            self.state = np.array(self.coupling.substep(self.state.tolist(), [float(v) for v in volts], h))
            return
        new = np.empty_like(self.state)
        for i in range(N_ACTUATORS):
            self._use_axis(i)
            new[i] = self._substep_actuator([float(x) for x in self.state[i]], float(volts[i]), h)
        self.state = new

    def step(self, volts) -> None:
        """Advances one control period with the command voltages (3,) sent now: they reach the
        valves after the loop latency (plant.latency_s), the earlier commands held until then."""
        v = np.asarray(volts, dtype=float)
        if v.shape != (N_ACTUATORS,) or not np.all(np.isfinite(v)):
            raise InputError(f"volts: expected 3 finite voltages, got {volts!r}")
        self.commands = [[float(x) for x in v]] + self.commands[:-1]
        periods, within = divmod(self.latency_steps, self.substeps)
        h = self.dt_s
        first = self.latency_fraction * h
        old, new = self.commands[periods + 1], self.commands[periods]
        for k in range(self.substeps):
            # The supply to second order (tpmgen.symbolic.supply): the draw at the sub-step's start,
            # the supply predicted to the sub-step's middle and held there over it.
            if self.supply_droop:
                supply_start = self.supply_pa
                draw = self._supply_draw()
                self.supply_pa = float(self._supply_update_fn(supply_start, draw, 0.5 * h)[0])
            chambers_start = self.state[:, 2:4].copy()
            if self.coupling is not None:
                S = self.state.tolist()
                if k < within:
                    S = self.coupling.substep(S, old, h)
                elif k == within and self.latency_fraction > 0.0:
                    S = self.coupling.substep(S, old, first)
                    S = self.coupling.substep(S, new, h - first)
                else:
                    S = self.coupling.substep(S, new, h)
                state = np.array(S)
            else:
                state = np.empty_like(self.state)
                for i in range(N_ACTUATORS):
                    self._use_axis(i)
                    s = [float(x) for x in self.state[i]]
                    if k < within:
                        s = self._substep_actuator(s, old[i], h)
                    elif k == within and self.latency_fraction > 0.0:
                        s = self._substep_actuator(s, old[i], first)
                        s = self._substep_actuator(s, new[i], h - first)
                    else:
                        s = self._substep_actuator(s, new[i], h)
                    state[i] = s
            self.state = state
            if self.supply_droop:
                # the draw at the end (the supply extrapolated through the middle), then the exact
                # update over the sub-step with the draw linear from start to end
                draw_end = self._supply_draw(2.0 * self.supply_pa - supply_start)
                self.supply_pa = float(self._supply_ramp_fn(supply_start, draw, draw_end, h)[0])
            if self.sensor_lag:
                for i in range(N_ACTUATORS):
                    for j in range(2):
                        self.sensed_pa[i][j] = float(self._sensor_fn(self.sensed_pa[i][j], float(chambers_start[i, j]),
                                                                     float(self.state[i, 2 + j]), h)[0])
            if self.sample_jitter:
                self.snapshots[k] = self._snapshot()
        self.time_s += self.rig.control_period_s

    def _supply_draw(self, supply_pa: float | None = None) -> float:
        """The three valves' mass flow from the supply (kg/s) at the supply pressure
        ``supply_pa`` (default the plant's), summed A, B, C."""
        supply_pa = self.supply_pa if supply_pa is None else supply_pa
        total = 0.0
        for i in range(N_ACTUATORS):
            s = self.state[i]
            total = total + float(self._supply_flow_fn(float(s[2]), float(s[3]), float(s[4]), supply_pa)[0])
        return total

    def _snapshot(self) -> list:
        """x1 and the pressures the sensors see (lagged or not), per actuator."""
        return [[float(self.state[i, 0]), *(self.sensed_pa[i] if self.sensor_lag else
                                             (float(self.state[i, 2]), float(self.state[i, 3])))]
                for i in range(N_ACTUATORS)]

    def measure(self) -> np.ndarray:
        """(3, 3): encoder position (m, rounded to the resolution), P_a and P_b (Pa, with noise,
        rounded to the conversion step)."""
        out = np.empty((N_ACTUATORS, 3))
        seen = None
        if self.sample_jitter:      # read early by whole sub-steps (a draw only when on)
            lag = float(self._sample_lag_fn(self.noise.normal(), self.dt_s, float(self.substeps))[0])
            seen = self.snapshots[self.substeps - 1 - int(lag)]
        for i in range(N_ACTUATORS):
            # The jitter draws from the noise stream only when on (as the C plant).
            x = self.state[i, 0] if seen is None else seen[i][0]
            if self.encoder_jitter_m > 0.0:
                x = x + self.encoder_jitter_m * self.noise.normal()
            out[i, 0] = self._encoder(x)
            for j in (2, 3):
                sensed = self.sensed_pa[i][j - 2] if self.sensor_lag else self.state[i, j]
                if seen is not None:
                    sensed = seen[i][j - 1]
                out[i, j - 1] = self._pressure(sensed + self.pressure_offset_pa
                                               + self.pressure_noise_pa * self.noise.normal())
        return out
