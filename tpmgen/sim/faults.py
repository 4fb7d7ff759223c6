"""The fault campaign: each scenario injects one fault into the closed loop of the firmware's
controller (with its supervisor) and the firmware's plant, and reports what the supervisor
did (docs/safety.md).

The loop runs period by period from Python, as a host would: the timer's tick
(tpm_controller_tick) and a command-link heartbeat (tpm_controller_link_alive), then the
measurement, the controller step and the plant step. Faults are injected from outside the
controller and the plant, by wrapping what passes between them: the measurement (sensor
faults), the voltages on their way to the valves (valve and cable faults), the plant's
runtime parameters and chamber state (supply, leak, jam, payload), the reference (a
corrupt setpoint) and the host's calls (ticks, heartbeat).

Reported per scenario: ``detected`` (a fault latched at or after the onset),
``detection_latency_s`` (from the onset to the step that latched it), ``fault_code`` (and
``fault_name``), ``safe_state`` (detected, every piston at rest, |x'| < 1 mm/s, at the end,
and no piston into an end stop faster than 0.05 m/s; ``centre_applied``: the valves received
the centre voltage from the fault on), the largest speed
into an end stop (``max_end_stop_speed_m_s``: the speed at the last sample before a piston
reaches an end, or within 1 mm of one) and ``final_position_error_m`` (the largest distance
between a piston and its reference at the end). ``false_trips`` counts the nominal runs
(square and star, each law), the parameter draws and the envelope-file draws in which the
supervisor latched a fault.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from tpmgen.errors import InputError

ONSET_S = 1.0          # the fault starts here, while the platform moves along the square's first side
AFTER_S = 1.0          # and the run goes on this long after it
END_ZONE_M = 0.001     # "at an end stop": within 1 mm of it
REST_SPEED_M_S = 1e-3  # "at rest" at the end of a run
LATENCY_TARGET_S = 0.05
END_SPEED_TARGET_M_S = 0.05


@dataclass
class Injection:
    """What a scenario changes, each a hook called every period k (onset at k0)."""
    sensor: Callable | None = None      # (k, meas, loop) -> meas
    valve: Callable | None = None       # (k, volts, loop) -> volts applied
    plant: Callable | None = None       # (k, loop) -> None, before the plant step
    reference: Callable | None = None   # (k, ref, loop) -> ref
    ticks: Callable | None = None       # (k, loop) -> number of ticks before the step (normally 1)
    link: Callable | None = None        # (k, loop) -> whether the heartbeat comes


@dataclass(frozen=True)
class Scenario:
    name: str
    doc: str
    make: Callable[[], Injection]


class Loop:
    """State shared with the injection hooks."""

    def __init__(self, fw, rig, k0: int):
        self.fw, self.rig, self.k0 = fw, rig, k0
        self.held = None
        self.T = rig.control_period_s

    def after(self, k: int) -> bool:
        return k >= self.k0


def _on_axis(value_fn, axis: int = 0, column: int = 0):
    """A sensor hook replacing meas[axis, column] by value_fn(k, old, loop) from the onset."""
    def hook(k, meas, loop):
        if loop.after(k):
            meas = meas.copy()
            meas[axis, column] = value_fn(k, meas[axis, column], loop)
        return meas
    return hook


def _held(k, old, loop):
    if loop.held is None:
        loop.held = old
    return loop.held


def _set_params(changes: dict):
    """A plant hook setting parameters at the onset: name -> fn(old value, params)."""
    def hook(k, loop):
        if k == loop.k0:
            params = loop.plant.struct.params
            for name, fn in changes.items():
                setattr(params, name, fn(getattr(params, name), params))
    return hook


def _supply_lost(k, loop):
    """The supply at the valves falls to the exhaust pressure from the onset (the plant's own
    supply state, which it takes from params.P_s only at its start; the regulator's set
    pressure too, so that a drooping supply does not recover)."""
    if loop.after(k):
        st = loop.plant.struct
        st.params.P_s = st.params.P_e
        st.supply_pa = st.params.P_e


def _spools_stuck(k, loop):
    """Every spool holds its position from the onset: the first-order spool (f_v = 0) with a
    time constant of 1e9 s, its rate state zeroed (the twin's spool is second order)."""
    if k == loop.k0:
        st = loop.plant.struct
        st.params.f_v = 0.0
        st.params.tau_v = 1e9
        for i in range(3):
            st.state[i][5] = 0.0


def _tube_burst(k, loop):
    """Chamber a of actuator 1 vents to the exhaust with a 20 ms time constant."""
    if loop.after(k):
        st = loop.plant.struct.state
        p_e = loop.plant.struct.params.P_e
        st[0][2] = p_e + (st[0][2] - p_e) * math.exp(-loop.T / 0.02)


SCENARIOS: tuple[Scenario, ...] = (
    Scenario("encoder_frozen", "actuator 1's encoder holds its reading from the onset",
             lambda: Injection(sensor=_on_axis(_held))),
    Scenario("encoder_offset_step", "actuator 1's encoder reads 20 mm more from the onset",
             lambda: Injection(sensor=_on_axis(lambda k, x, l: x + 0.02))),
    Scenario("encoder_small_offset_step", "actuator 1's encoder reads 2 mm more from the onset (below the "
             "plausibility of one sample's step)",
             lambda: Injection(sensor=_on_axis(lambda k, x, l: x + 0.002))),
    Scenario("encoder_spike_absurd", "one sample of actuator 1's encoder reads 1e308 m (finite)",
             lambda: Injection(sensor=_on_axis(lambda k, x, l: 1e308 if k == l.k0 else x))),
    Scenario("encoder_spike_10mm", "one sample of actuator 1's encoder reads 10 mm more",
             lambda: Injection(sensor=_on_axis(lambda k, x, l: x + 0.01 if k == l.k0 else x))),
    Scenario("encoder_dropout", "actuator 1's encoder reads 0 (counter lost) from the onset",
             lambda: Injection(sensor=_on_axis(lambda k, x, l: 0.0))),
    Scenario("encoder_nan", "actuator 1's encoder reads NaN from the onset",
             lambda: Injection(sensor=_on_axis(lambda k, x, l: math.nan))),
    Scenario("pressure_stuck_high", "actuator 1's chamber-a sensor reads its full scale (10 bar) from the onset",
             lambda: Injection(sensor=_on_axis(lambda k, p, l: 1.0e6, column=1))),
    Scenario("pressure_stuck_low", "actuator 1's chamber-a sensor reads 0 Pa (absolute) from the onset",
             lambda: Injection(sensor=_on_axis(lambda k, p, l: 0.0, column=1))),
    Scenario("pressure_frozen", "actuator 1's chamber-a sensor holds its reading from the onset",
             lambda: Injection(sensor=_on_axis(_held, column=1))),
    Scenario("pressure_drift", "actuator 1's chamber-a sensor drifts by +2 bar/s from the onset",
             lambda: Injection(sensor=_on_axis(lambda k, p, l: p + 2.0e5 * (k - l.k0) * l.T, column=1))),
    Scenario("supply_loss", "the supply falls to the exhaust pressure at the onset",
             lambda: Injection(plant=_supply_lost)),
    Scenario("valve_stuck", "every valve's spool sticks where it is at the onset",
             lambda: Injection(plant=_spools_stuck)),
    Scenario("spool_offset", "actuator 1's valve gets 1.5 V more than commanded from the onset",
             lambda: Injection(valve=lambda k, v, l: v + np.array([1.5, 0.0, 0.0]) if l.after(k) else v)),
    Scenario("tube_burst", "actuator 1's chamber-a tube bursts at the onset (the chamber vents, 20 ms)",
             lambda: Injection(plant=_tube_burst)),
    Scenario("valve_cable_cut", "actuator 1's valve cable is cut at the onset: the valve sees 0 V",
             lambda: Injection(valve=lambda k, v, l: np.array([0.0, v[1], v[2]]) if l.after(k) else v)),
    Scenario("missed_tick", "one tick of the control timer is lost at the onset",
             lambda: Injection(ticks=lambda k, l: 0 if k == l.k0 else 1)),
    Scenario("loop_overrun", "the step after the onset runs a period late (two ticks before it)",
             lambda: Injection(ticks=lambda k, l: 2 if k == l.k0 else 1)),
    Scenario("host_link_lost", "the host's heartbeat stops at the onset",
             lambda: Injection(link=lambda k, l: k < l.k0)),
    Scenario("setpoint_outside_workspace", "actuator 1's reference jumps 50 mm past the stroke at the onset",
             lambda: Injection(reference=lambda k, r, l: _ref_outside(k, r, l))),
    Scenario("payload_drop", "the moving mass halves at the onset (a dropped payload)",
             lambda: Injection(plant=_set_params({"M": lambda v, p: 0.5 * v}))),
    Scenario("mechanical_jam", "the slides jam at the onset (friction 5 kN)",
             lambda: Injection(plant=_set_params({"K_c": lambda v, p: 5000.0, "K_s": lambda v, p: 5000.0}))),
)
SCENARIO_NAMES = tuple(s.name for s in SCENARIOS)


def _ref_outside(k, ref, loop):
    if loop.after(k):
        ref = ref.copy()
        ref[0, 0] = loop.rig.geometry.stroke_m + 0.05
        ref[0, 1:] = 0.0
    return ref


def _path_references(rig, path_name: str, duration_s: float | None = None):
    from tpmgen.sim.loop import sample_times
    from tpmgen.trajectory import builtin

    path = builtin(path_name)
    t = sample_times(path, rig)
    if duration_s is not None:
        t = t[: int(round(duration_s / rig.control_period_s)) + 1]
    return t, path.joint_references(rig, t)


def run_loop(fw, rig, law: str, refs: np.ndarray, injection: Injection | None = None, k0: int = 0,
             plant_rig=None, seed: int = 0, on_step=None) -> dict:
    """The host's loop, period by period, with an injection; logs of what happened.
    ``on_step(k, meas, ref, volts, ctrl)``, if given, sees what the controller saw and answered
    at each period."""
    injection = injection or Injection()
    loop = Loop(fw, rig, k0)
    ctrl = fw.controller(law)
    plant = fw.plant(refs[0, :, 0], seed, plant_rig)
    loop.plant, loop.ctrl = plant, ctrl
    n = refs.shape[0]
    state = np.empty((n, 3, 6))
    out_volts = np.empty((n, 3))
    applied = np.empty((n, 3))
    fault_at = -1
    for k in range(n):
        state[k] = plant.state
        ticks = injection.ticks(k, loop) if injection.ticks else 1
        for _ in range(ticks):
            ctrl.tick()
        if injection.link is None or injection.link(k, loop):
            ctrl.link_alive()
        meas = plant.measure()
        if injection.sensor:
            meas = injection.sensor(k, meas, loop)
        ref = injection.reference(k, refs[k], loop) if injection.reference else refs[k]
        _, volts = ctrl.step_status(ref, meas)
        if on_step is not None:
            on_step(k, meas, ref, volts, ctrl)
        if fault_at < 0 and ctrl.fault != 0:
            fault_at = k
        out_volts[k] = volts
        v = injection.valve(k, volts, loop) if injection.valve else volts
        applied[k] = v
        if injection.plant:
            injection.plant(k, loop)
        if k + 1 < n:
            plant.step(np.clip(v, rig.valve.voltage_min_v, rig.valve.voltage_max_v))
    return {"state": state, "volts": out_volts, "applied": applied, "fault": ctrl.fault,
            "fault_name": ctrl.fault_name, "fault_step": ctrl.fault_step if ctrl.fault else -1,
            "first_fault_k": fault_at, "refs": refs}


def end_stop_speed(state: np.ndarray, stroke_m: float, period_s: float) -> float:
    """The largest speed into an end stop: at samples within END_ZONE_M of an end, and at the
    last sample before a piston reaches one (its speed there, or the mean speed over the
    period, whichever is larger)."""
    x, v = state[:, :, 0], state[:, :, 1]
    near = (x <= END_ZONE_M) | (x >= stroke_m - END_ZONE_M)
    worst = float(np.max(np.abs(v[near]), initial=0.0))
    at_end = (x <= 1e-9) | (x >= stroke_m - 1e-9)
    arrive = at_end[1:] & ~at_end[:-1]
    if np.any(arrive):
        mean = np.abs(x[1:] - x[:-1]) / period_s
        worst = max(worst, float(np.max(np.maximum(np.abs(v[:-1]), mean)[arrive])))
    return worst


def scenario_logs(fw, rig, scenario: Scenario, law: str = "ait2fc-stfsmc") -> tuple[int, np.ndarray, dict]:
    """The campaign's run of one scenario: (the onset's period k0, the references, run_loop's logs)."""
    k0 = int(round(ONSET_S / rig.control_period_s))
    _, refs = _path_references(rig, "square", ONSET_S + AFTER_S)
    return k0, refs, run_loop(fw, rig, law, refs, scenario.make(), k0)


def run_scenario(fw, rig, scenario: Scenario, law: str = "ait2fc-stfsmc") -> dict:
    return summarise_scenario(rig, scenario, *scenario_logs(fw, rig, scenario, law))


def summarise_scenario(rig, scenario: Scenario, k0: int, refs: np.ndarray, logs: dict) -> dict:
    """The campaign's record of one scenario's run (scenario_logs)."""
    T = rig.control_period_s
    fault_k = logs["first_fault_k"]
    detected = fault_k >= k0
    final = logs["state"][-1]
    # The safe state as the pistons show it: detected, every piston at rest at the end and
    # none into an end stop faster than the target (a cut cable or an offset spool is not
    # made safe by what the controller answers). centre_applied: the valves received the
    # centre voltage from the fault on (the reaction of every fault but the valve class's).
    end_speed = end_stop_speed(logs["state"], rig.geometry.stroke_m, T)
    at_rest = bool(np.all(np.abs(final[:, 1]) < REST_SPEED_M_S))
    centre = bool(detected and np.all(logs["applied"][fault_k:] == rig.valve.voltage_centre_v))
    safe = bool(detected and at_rest and end_speed <= END_SPEED_TARGET_M_S)
    return {
        "name": scenario.name,
        "description": scenario.doc,
        "detected": bool(detected),
        "detection_latency_s": (fault_k - k0) * T if detected else None,
        "fault_code": int(logs["fault"]) if detected else 0,
        "fault_name": logs["fault_name"] if detected else "TPM_FAULT_NONE",
        "tripped_before_onset": bool(0 <= fault_k < k0),
        "safe_state": safe,
        "at_rest": at_rest,
        "centre_applied": centre,
        "max_end_stop_speed_m_s": end_speed,
        "final_position_error_m": float(np.max(np.abs(final[:, 0] - refs[-1, :, 0]))),
    }


def false_trips(fw, rig, draws: int = 8, seed: int = 0, spread: float = 0.3) -> dict:
    """Runs without a fault in which the supervisor latched one: the nominal experiments
    (square and star, each law), ``draws`` parameter draws (tpmgen.sim.robustness, the
    square with the default law) and ``draws`` draws of the default robustness envelope
    (tpmgen/rigs/envelope.toml: latency, dead zone, pressure noise among them; the square,
    the default law)."""
    from tpmgen.sim import envelope as ev
    from tpmgen.controller_config import LAWS
    from tpmgen.sim import robustness

    runs = []
    for path in ("square", "star"):
        _, refs = _path_references(rig, path)
        for law in LAWS:
            logs = run_loop(fw, rig, law, refs)
            runs.append({"run": f"{path}/{law}", "fault_name": logs["fault_name"],
                         "t_s": logs["first_fault_k"] * rig.control_period_s if logs["fault"] else None})
    _, refs = _path_references(rig, "square")
    for i in range(draws):
        factors, noise_seed = robustness.draw(seed, i, spread)
        plant_rig = robustness.perturbed_rig(rig, factors)
        logs = run_loop(fw, rig, "ait2fc-stfsmc", refs, plant_rig=fw.plant_params(plant_rig), seed=noise_seed)
        runs.append({"run": f"envelope/{i}", "fault_name": logs["fault_name"],
                     "t_s": logs["first_fault_k"] * rig.control_period_s if logs["fault"] else None})
    env = ev.load(None, rig)
    for i, stream in enumerate(ev.streams(seed, draws)):
        values, noise_seed = ev.draw(env, rig, stream)
        plant_rig = ev.plant_rig(rig, values, env.source)
        logs = run_loop(fw, rig, "ait2fc-stfsmc", refs, plant_rig=fw.plant_params(plant_rig), seed=noise_seed)
        runs.append({"run": f"envelope.toml/{i}", "fault_name": logs["fault_name"],
                     "t_s": logs["first_fault_k"] * rig.control_period_s if logs["fault"] else None})
    return {"false_trips": sum(1 for r in runs if r["t_s"] is not None), "runs": runs}


def campaign(rig, scenario: str = "all", draws: int = 8, progress=None) -> dict:
    """The fault campaign on ``rig``'s firmware (double, host build)."""
    from tpmgen.firmware import Firmware, generated_dir_for

    if draws < 0:
        raise InputError(f"--draws: got {draws}; expected a number of envelope draws >= 0")
    if scenario != "all" and scenario not in SCENARIO_NAMES:
        raise InputError(f"--scenario: got {scenario!r}; expected 'all' or one of {', '.join(SCENARIO_NAMES)}")
    fw = Firmware.load("double", source_dir=generated_dir_for(rig) / "double")
    start = time.perf_counter()
    chosen = SCENARIOS if scenario == "all" else tuple(s for s in SCENARIOS if s.name == scenario)
    results = []
    for s in chosen:
        if progress:
            progress(f"scenario {s.name}")
        results.append(run_scenario(fw, rig, s))
    if progress:
        progress("nominal runs and envelope draws (false trips)")
    trips = false_trips(fw, rig, draws=draws)
    detected = [r for r in results if r["detected"]]
    return {
        "scenarios": results,
        "false_trips": trips["false_trips"],
        "nominal_runs": trips["runs"],
        "onset_s": ONSET_S,
        "targets": {"detection_latency_s": LATENCY_TARGET_S, "max_end_stop_speed_m_s": END_SPEED_TARGET_M_S,
                    "false_trips": 0},
        "summary": {
            "scenarios": len(results),
            "detected": len(detected),
            "within_latency": sum(1 for r in detected if r["detection_latency_s"] <= LATENCY_TARGET_S),
            "safe_state": sum(1 for r in results if r["safe_state"]),
            "end_stop_speed_ok": sum(1 for r in results if r["max_end_stop_speed_m_s"] <= END_SPEED_TARGET_M_S),
        },
        "wall_s": time.perf_counter() - start,
    }


def format_campaign(res: dict) -> str:
    lines = [f"{'scenario':30s} {'det':>4s} {'latency':>9s} {'fault':32s} {'safe':>5s} {'v_end':>8s} {'err':>8s}"]
    for r in res["scenarios"]:
        lat = "-" if r["detection_latency_s"] is None else f"{r['detection_latency_s'] * 1e3:.0f} ms"
        lines.append(f"{r['name']:30s} {'yes' if r['detected'] else 'no':>4s} {lat:>9s} {r['fault_name']:32s} "
                     f"{'yes' if r['safe_state'] else 'no':>5s} {r['max_end_stop_speed_m_s']:8.3f} "
                     f"{r['final_position_error_m'] * 1e3:6.1f}mm")
    s = res["summary"]
    lines.append(f"{s['detected']}/{s['scenarios']} detected, {s['within_latency']} within "
                 f"{res['targets']['detection_latency_s'] * 1e3:.0f} ms, {s['safe_state']} in the safe state, "
                 f"{s['end_stop_speed_ok']} with end-stop speed <= {res['targets']['max_end_stop_speed_m_s']} m/s; "
                 f"false trips {res['false_trips']} of {len(res['nominal_runs'])} fault-free runs")
    for r in res["nominal_runs"]:
        if r["t_s"] is not None:
            lines.append(f"  false trip: {r['run']} {r['fault_name']} at {r['t_s']:.3f} s")
    return "\n".join(lines)
