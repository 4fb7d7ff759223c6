"""Verification of the public functions that tpmgen.targets.verify's first stages do not
reach: the IK rates, the fuzzy functions, the gains, the controller (single steps, whole
closed-loop sequences, new gains, the supervisor's tick and link), the closed loop in one
call, the plant's own entry points, the command link and the on-target trajectory.

Every check runs through the binding's ``call``, so on a cross target it runs on the
emulated target (and is compared call by call with the host build as well). Each signal
names the ABI function it verifies (``function``); tests/test_verify_coverage.py fails
when a function of tpmgen.codegen.abi.FUNCTIONS has none.

Tolerances: double is compared to the reference that evaluates the firmware's own blocks
with the same operations (bit-identical, max error 0, except where a tolerance says why);
float against the double reference within bounds derived from single precision's rounding
(docs/verification.md).
"""

from __future__ import annotations

import contextlib

import numpy as np

from tpmgen.codegen import abi
from tpmgen.errors import TpmError
from tpmgen.targets.verify import SignalResult, Tolerance, compare

EXACT = Tolerance(0.0, 0.0)          # integers, statuses and bit-identical outputs: no difference at all

# Float: the ulp of single precision relative to a value (2^-24 rounding per operation).
F_EPS = float(np.finfo(np.float32).eps)

# Position, velocity, acceleration and jerk rows of the quintic and the IK rates: double
# to the reference's own operations; float within 2e-5 m, x10 per derivative (measured to
# 3e-6 m: float positions of ~0.6 m carry 6e-8 m ulps through U^2 - V's cancellation).
RATE_SCALES = (1.0, 10.0, 100.0, 1000.0)

TOLERANCES = {
    "double": {
        "ik_rates": EXACT, "stfsmc_ufs": EXACT, "it2_reduce": Tolerance(1e-15, 0.0),
        "gains_default": EXACT, "plant_params_default": EXACT, "plant_init_state": EXACT,
        "controller_init_state": EXACT,
        # The quintic's clock (t accumulated period by period in C, t = k T in Python) and
        # its powers: ~1e-15 m apart away from segment boundaries.
        "segment_eval": Tolerance(1e-12, 1e-12), "motion_step_cart": Tolerance(1e-9, 0.0),
        "motion_step_ref": Tolerance(1e-9, 0.0), "motion_step_ik_rates": EXACT,
        "command_decode": Tolerance(1e-15, 1e-15),
    },
    "float": {
        "ik_rates": Tolerance((2e-5, 2e-4, 2e-3, 2e-2), 0.0), "stfsmc_ufs": Tolerance(2e-6, 0.0),
        "it2_reduce": Tolerance(1e-6, 0.0),
        # A double value rounded to float once: half an ulp, relative.
        "gains_default": Tolerance(1e-30, F_EPS / 2), "plant_params_default": Tolerance(1e-30, F_EPS / 2),
        "plant_init_state": Tolerance(1e-30, F_EPS / 2), "controller_init_state": EXACT,   # see _controller
        "segment_eval": Tolerance(3e-5, 3e-5), "motion_step_cart": Tolerance(2e-5, 0.0),
        "motion_step_ref": Tolerance(2e-5, 0.0), "motion_step_ik_rates": Tolerance((2e-5, 2e-4, 2e-3, 2e-2), 0.0),
        # (float)n * 1e-6F rounds three times, each by at most 2^-24 relative.
        "command_decode": Tolerance(1e-30, 2 * F_EPS),
    },
}


def _named(result: SignalResult, function: str) -> SignalResult:
    result.function = function
    return result


def _exact(signal: str, function: str, ref, got) -> SignalResult:
    """Integers and statuses: equal or failed (max error is the largest difference)."""
    ref = np.asarray(ref, dtype=float)
    got = np.asarray(got, dtype=float)
    err = np.abs(ref - got)
    worst = float(np.max(err)) if err.size else 0.0
    return _named(SignalResult(signal, int(ref.shape[0]) if ref.ndim else 1, worst, 0.0 if worst == 0 else float("inf"),
                               0.0 if worst == 0 else float("inf"), worst == 0), function)


def _cmp(signal: str, function: str, ref, got, tol: Tolerance) -> SignalResult:
    ref = np.asarray(ref, dtype=float)
    got = np.asarray(got, dtype=float)
    if tol.rel_tol == 0.0 and np.all(np.asarray(tol.abs_tol) == 0.0):
        return _exact(signal, function, ref, got)
    return _named(compare(signal, ref, got, tol), function)


# ---------------------------------------------------------------- controller bounds (float)
# compare_steps' sine (measured): u to 1.2e-4 (AIT2FC-STFSMC, SMC) and 1.2e-6 (PID); the
# output stage on the firmware's own u to 3e-7 V; the volts to 5.8e-4 V, 7.1e-4 V and 2.4e-5 V.
FLOAT_U_BOUND = 1e-3            # the laws' own part (S to 1e-3 m/s^2 and what follows from it)
FLOAT_MAP_BOUND_V = 1e-5        # the output stage in float on the same u: V in [0, 10] V, a few operations


def float_u_bound(rig, law: str, gains: dict | None = None) -> float:
    """The bound on |u_float - u_double| for a law (``gains``: symbol name -> value over the rig's)."""
    from tpmgen.symbolic import controller as sc
    from tpmgen.reference.controller import STICTION_GAIN

    g = {str(k): v for k, v in sc.gain_values(rig).items()}
    g.update(gains or {})
    bound = FLOAT_U_BOUND
    if law == "smc":
        # The SMC's surface S' is as accurate as S (1e-3 m/s^2). N's slope in S' is k_switch /
        # Phi' inside its boundary layer (the switching term) and eta outside (eta S'_delta);
        # their sum bounds both, and u = N / G with G >= M0.
        bound = 1e-3 * (g["k_switch"] / g["phi_smc"] + g["eta"]) / g["M0"]
    # The breakaway preload's slope in the velocity estimate is k |F_t - F_p| / v_win, with
    # |F_t - F_p| <= (1 + kappa) K_s while the piston is held (kappa: the law's estimate's,
    # the SMC's own); v = (x - x_prev) / T in float is off by up to two half-ulps of a
    # position within the stroke over T.
    half_ulp = 2.0 ** -25 * 2.0 ** np.ceil(np.log2(rig.geometry.stroke_m))
    dv = 2 * half_ulp / rig.control_period_s
    kappa = g["kappa_pa_smc"] if law == "smc" else g["kappa_pa"]
    bound += g[str(STICTION_GAIN[law])] * (1 + kappa) * g["fs_est"] * dv / g["v_win"]
    return float(bound)


def float_volts_bound(rig, law: str, gains: dict | None = None) -> float:
    """The bound on |V_float - V_double|: u's bound times the output stage's steepest slope,
    (V_max - V_c)(1 - d + d / b) inside the law's dead-zone blend b, where the compensation
    ramps in (82 V per unit of u for AIT2FC-STFSMC's default b = 0.0019), plus the map's own rounding.
    Loose where b is small; the tight checks are u's and the output stage's on the firmware's
    own u (assert_float_agreement)."""
    from tpmgen.symbolic import controller as sc
    from tpmgen.reference.controller import BLEND_GAIN

    g = {str(k): v for k, v in sc.gain_values(rig).items()}
    g.update(gains or {})
    va = rig.valve
    d = g["dz_frac"]
    volts_per_u = max(va.voltage_max_v - va.voltage_centre_v, va.voltage_centre_v - va.voltage_min_v) \
        * (1.0 - d + d / g[str(BLEND_GAIN[law])])
    return float_u_bound(rig, law, gains) * volts_per_u + FLOAT_MAP_BOUND_V


def _controller_tol(fw, rig, law: str, what: str) -> Tolerance:
    if fw.precision == "double":
        return _exact_or_libm(fw)
    return Tolerance(float_u_bound(rig, law) if what == "u" else float_volts_bound(rig, law), 0.0)


def _sine_reference(q0, t, amplitude_m: float, omega: float = 2.0) -> np.ndarray:
    ref = np.zeros((3, 4))
    scale = np.array([1.0, -1.0, 0.5])
    ref[:, 0] = q0 + amplitude_m * np.sin(omega * t) * scale
    ref[:, 1] = amplitude_m * omega * np.cos(omega * t) * scale
    ref[:, 2] = -amplitude_m * omega**2 * np.sin(omega * t) * scale
    ref[:, 3] = -amplitude_m * omega**3 * np.cos(omega * t) * scale
    return ref


def _amplitude(rig, q0) -> float:
    """A sine amplitude that keeps every piston inside its stroke: 30 mm or less."""
    room = float(min(np.min(q0), np.min(rig.geometry.stroke_m - q0)))
    return max(1e-3, min(0.03, 0.5 * room))


# ---------------------------------------------------------------- the stages
def verify_functions(rig, fw, cases: int, rng: np.random.Generator, seed: int = 1, stage=None) -> list[SignalResult]:
    stage = stage or (lambda name: None)
    results: list[SignalResult] = []
    stage("ik_rates")
    results += _ik_rates(rig, fw, cases, rng)
    stage("fuzzy")
    results += _fuzzy(rig, fw, cases, rng)
    stage("gains and plant parameters")
    results += _defaults(rig, fw, seed)
    stage("controller")
    results += _controller(rig, fw, seed)
    stage("supervisor")
    results += _supervisor(rig, fw, seed)
    stage("closed loop")
    results += _sim_run(rig, fw, seed)
    stage("command link")
    results += _command_link(rig, fw, cases, rng)
    stage("trajectory and cell")
    results += _trajectory(rig, fw, rng, seed)
    return results


def _tol(fw, name: str) -> Tolerance:
    tol = TOLERANCES[fw.precision][name]
    return _exact_or_libm(fw) if tol is EXACT else tol


# On a cross target the double firmware runs on another libm (glibc for ARM, newlib) than the
# reference's: pow, exp and log may differ from the host's in the last bit (TARGET_TOLERANCES'
# reason), so there "bit-identical" becomes 1e-12 relative (the host agreement's bound).
OFF_HOST_DOUBLE = Tolerance(1e-12, 1e-12)


def _exact_or_libm(fw) -> Tolerance:
    from tpmgen.targets.pil import TargetFirmware

    return OFF_HOST_DOUBLE if isinstance(fw, TargetFirmware) and fw.precision == "double" else EXACT


def _ik_rates(rig, fw, cases, rng):
    from tpmgen import trajectory
    from tpmgen.targets.verify import random_poses

    n = max(1, cases // 4)
    p = random_poses(rig, n, rng)
    v, a, j = (rng.normal(0.0, s, (n, 3)) for s in (0.2, 2.0, 20.0))
    want = trajectory._joint_rates(rig)(p, v, a, j)
    got = np.array([fw.ik_rates(p[k], v[k], a[k], j[k]) for k in range(n)])
    return [_cmp("ik_rates", "tpm_ik_rates", want, got, _tol(fw, "ik_rates"))]


def _fuzzy(rig, fw, cases, rng):
    from tpmgen.reference import Reference

    ref = Reference(rig)
    k = np.concatenate([rng.uniform(-1.5, 1.5, cases), np.linspace(-1, 1, 13), [-7.0, 7.0]])
    want = np.array([ref.stfsmc_ufs(x) for x in k])
    got = np.array([fw.stfsmc_ufs(x) for x in k])
    out = [_cmp("stfsmc_ufs", "tpm_stfsmc_ufs", want, got, _tol(fw, "stfsmc_ufs"))]
    m = fw.macros["TPM_N_RULES"]
    rows_ref, rows_fw = [], []
    for i in range(cases):
        upper = rng.uniform(0, 1, m) * (rng.random(m) < 0.7)
        lower = upper * rng.uniform(0, 1, m) * (rng.random(m) < 0.8)
        if i % 10 == 0:
            lower[:] = 0.0
        alpha = np.sort(rng.uniform(-1, 1, (m, 2)), axis=1)
        if fw.precision == "float":     # the inputs as the float firmware holds them
            lower, upper, alpha = (np.asarray(x, dtype=np.float32).astype(float) for x in (lower, upper, alpha))
            lower = np.minimum(lower, upper)
        rows_ref.append(ref.it2_reduce(lower, upper, alpha))
        rows_fw.append(fw.it2_reduce(lower, upper, alpha))
    out.append(_cmp("it2_reduce", "tpm_it2_reduce", np.array(rows_ref), np.array(rows_fw), _tol(fw, "it2_reduce")))
    return out


def _defaults(rig, fw, seed):
    from tpmgen.model.formulas import plant_parameter_values
    from tpmgen.reference.plant import Plant
    from tpmgen.reference.kinematics import kinematics
    from tpmgen.symbolic import controller as sc

    g = fw.default_gains()
    values = {str(k): float(v) for k, v in sc.gain_values(rig).items()}
    names = [n for n, _ in g._fields_]
    want = np.array([values[n] for n in names])
    got = np.array([float(getattr(g, n)) for n in names])
    out = [_cmp("gains_default", "tpm_gains_default", want, got, _tol(fw, "gains_default"))]

    params = fw.structs["tpm_plant_params"]()
    status, _ = fw.call("tpm_plant_params_default", params)
    values = plant_parameter_values(rig)
    names = [n for n, _ in params._fields_ if n in values]
    out.append(_cmp("plant_params_default", "tpm_plant_params_default", [values[n] for n in names] + [0.0],
                    [float(getattr(params, n)) for n in names] + [float(status)], _tol(fw, "plant_params_default")))

    # tpm_plant_init (the rig's parameters) at home: the state, then 0.5 s of stepping.
    q0 = kinematics(rig).ik(np.asarray(rig.geometry.home_m))
    plant = fw.structs["tpm_plant"]()
    status, _ = fw.call("tpm_plant_init", plant, np.asarray(q0, dtype=float), int(seed))
    want_state = Plant(rig, seed=seed).state
    got_state = np.ctypeslib.as_array(plant.state).astype(float)
    out.append(_cmp("plant_init_state", "tpm_plant_init", np.append(want_state.ravel(), 0.0),
                    np.append(got_state.ravel(), float(status)), _tol(fw, "plant_init_state")))
    return out


# The reference's closed-loop sequences by (rig, law, seed, q0, amplitude, steps):
# deterministic, and the same for every precision and target verified in one process.
_SEQUENCES: dict = {}
_SEQUENCES_KEPT = 16


def _reference_sequence(rig, law: str, seed: int, q0, amp, steps: int) -> dict:
    """The reference controller driving the reference plant: 1.2 s of a sine about home, with
    the new gains of _changed_reference_gains after half of it. Each step's reference and
    measurement (what the firmware's controller gets too), volts and u, and the final fault."""
    from tpmgen.reference.controller import Controller
    from tpmgen.reference.plant import Plant

    key = (rig, law, seed, tuple(np.ravel(q0)), tuple(np.ravel(amp)), steps)
    if key not in _SEQUENCES:
        ctrl, plant = Controller(rig, law), Plant(rig, seed=seed)
        refs, meas, volts, u = [], [], [], []
        for k in range(steps):
            if k == steps // 2:
                ctrl.set_gains(_changed_reference_gains(rig, law))
            ref = _sine_reference(q0, k * rig.control_period_s, amp)
            m = plant.measure()
            v = ctrl.step(ref, m)
            plant.step(v)
            refs.append(ref)
            meas.append(m)
            volts.append(v)
            u.append(np.asarray(ctrl.last["u"], dtype=float))
        if len(_SEQUENCES) >= _SEQUENCES_KEPT:
            _SEQUENCES.pop(next(iter(_SEQUENCES)))
        _SEQUENCES[key] = {"ref": refs, "meas": meas, "v": volts, "u": u, "fault": ctrl.fault}
    return _SEQUENCES[key]


def _controller(rig, fw, seed):
    """Per law: a fresh controller's state (tpm_controller_init), single steps from random
    references and measurements on fresh controllers, and a whole closed-loop sequence (the
    reference controller drives the reference plant; the firmware's controller gets the same
    measurements and references at every step), then tpm_controller_set_gains mid-sequence."""
    from tpmgen.controller_config import LAWS
    from tpmgen.reference.controller import Controller
    from tpmgen.reference.kinematics import kinematics

    out = []
    q0 = kinematics(rig).ik(np.asarray(rig.geometry.home_m))
    amp = _amplitude(rig, q0)
    pn = rig.pneumatics
    rng = np.random.default_rng(seed + 17)
    for law in LAWS:
        rc, fw_ctrl = Controller(rig, law), fw.controller(law)
        init_want = np.concatenate([rc.alpha_l.ravel(), rc.alpha_r.ravel(), rc.rho.ravel()]) \
            if law == "ait2fc-stfsmc" else np.zeros(1)
        init_got = np.concatenate([fw_ctrl.alpha_l.ravel(), fw_ctrl.alpha_r.ravel(), fw_ctrl.rho.ravel()]) \
            if law == "ait2fc-stfsmc" else np.array([float(fw_ctrl.fault)])
        init_tol = _tol(fw, "controller_init_state")
        if fw.precision == "float":
            # initial_slope c_i +- spread in float: c_i, the product and the sum each round by half
            # an ulp of a value within |initial_slope| + spread (the weight bound).
            a = rig.controller.ait2fc
            init_tol = Tolerance(1.5 * F_EPS * (abs(a.initial_slope) + a.consequent_spread), 0.0)
        out.append(_cmp(f"controller_init_{law}", "tpm_controller_init", init_want, init_got, init_tol))
        # Single steps: each from a fresh controller, at random pistons, pressures and references.
        singles_ref, singles_fw = [], []
        fc = fw.controller(law)
        for _ in range(40):
            x = rng.uniform(0.05, 0.95, 3) * rig.geometry.stroke_m
            meas = np.column_stack([x, rng.uniform(pn.exhaust_pressure_pa * 1.05, pn.supply_pressure_pa, (3, 2))])
            ref = np.column_stack([x + rng.uniform(-0.01, 0.01, 3), rng.normal(0, 0.05, (3, 3)) * [1, 10, 100]])
            rc.reset()
            fc.reset()                       # tpm_controller_init: a fresh controller
            singles_ref.append(rc.step(ref, meas))
            singles_fw.append(fc.step(ref, meas))
        out.append(_cmp(f"controller_single_step_{law}_v", "tpm_controller_step", singles_ref, singles_fw,
                        _controller_tol(fw, rig, law, "V")))
        # A whole closed-loop sequence: the firmware's controller gets the reference's inputs.
        steps = 2 * int(round(0.6 / rig.control_period_s))
        seq = _reference_sequence(rig, law, seed, q0, amp, steps)
        u_fw, v_fw = [], []
        for k in range(steps):
            if k == steps // 2:
                fw_ctrl.set_gains(_changed_gains(rig, fw, law))
            v_fw.append(fw_ctrl.step(seq["ref"][k], seq["meas"][k]))
            u_fw.append(np.asarray(fw_ctrl.last["u"], dtype=float))
        u_ref, v_ref = seq["u"], seq["v"]
        half = steps // 2
        out.append(_cmp(f"controller_sequence_{law}_u", "tpm_controller_step", u_ref[:half], u_fw[:half],
                        _controller_tol(fw, rig, law, "u")))
        out.append(_cmp(f"controller_sequence_{law}_v", "tpm_controller_step", v_ref[:half], v_fw[:half],
                        _controller_tol(fw, rig, law, "V")))
        out.append(_cmp(f"controller_set_gains_{law}_v", "tpm_controller_set_gains",
                        np.append(np.ravel(v_ref[half:]), seq["fault"]), np.append(np.ravel(v_fw[half:]), fw_ctrl.fault),
                        _controller_tol(fw, rig, law, "V")))
    return out


def _changed_reference_gains(rig, law: str) -> dict:
    """New gains of the law's own surface (30 % stiffer, a 30 % narrower boundary layer),
    symbol -> value."""
    from tpmgen.symbolic import controller as sc

    values = sc.gain_values(rig)
    names = {"smc": ("c1_smc", "phi_smc"), "pid": ("kp", "ki")}.get(law, ("c1", "phi"))
    scale = {names[0]: 1.3, names[1]: 0.7}
    by_name = {str(k): k for k in values}
    return {by_name[n]: s * values[by_name[n]] for n, s in scale.items() if n in by_name}


def _changed_gains(rig, fw, law: str):
    """_changed_reference_gains as the firmware's tpm_gains."""
    g = fw.default_gains()
    for sym, v in _changed_reference_gains(rig, law).items():
        setattr(g, str(sym), float(v))
    return g


def _supervisor(rig, fw, seed):
    """The control timer's tick and the link's activity, scripted alike on both controllers:
    ticked steps with link activity, then the link going quiet (its timeout), then, on a fresh
    controller, ticks without steps (the watchdog). Compared: the fault code after every event
    and the volts that go out."""
    from tpmgen.reference.controller import Controller
    from tpmgen.reference.kinematics import kinematics
    from tpmgen.reference.plant import Plant
    from tpmgen.symbolic import supervisor as ss

    lim = ss.limit_values(rig)
    q0 = kinematics(rig).ik(np.asarray(rig.geometry.home_m))
    ref = np.column_stack([q0, np.zeros((3, 3))])
    plant = Plant(rig, seed=seed)
    meas = plant.measure()
    out = []
    for name, function, script in (
            ("supervisor_link_timeout", "tpm_controller_link_alive",
             ["tick", "alive", "step"] * 10 + ["tick", "step"] * int(lim["LINK_TIMEOUT_STEPS"] + 5)),
            ("supervisor_watchdog", "tpm_controller_tick",
             ["tick", "step"] * 5 + ["tick"] * int(lim["TICKS_MAX"] + 3) + ["step", "tick"])):
        rc, fc = Controller(rig), fw.controller()
        want, got = [], []
        for event in script:
            if event == "tick":
                a, b = rc.tick(), fc.tick()
                want.append(np.full(3, -1.0) if a is None else np.asarray(a, dtype=float))
                got.append(np.full(3, -1.0) if b is None else np.asarray(b, dtype=float))
            elif event == "alive":
                rc.link_alive()
                fc.link_alive()
            else:
                want.append(np.asarray(rc.step(ref, meas), dtype=float))
                status, volts = fc.step_status(ref, meas)
                got.append(np.asarray(volts, dtype=float))
            want.append(np.array([rc.fault, rc.fault_actuator, rc.fault_step], dtype=float))
            got.append(np.array([fc.fault, fc.fault_actuator, fc.fault_step], dtype=float))
        if rc.fault == 0:        # the script's own premise: it must reach the fault it is about
            raise TpmError(f"verify {name}: the scripted events latched no fault in the reference")
        tol = _exact_or_libm(fw) if fw.precision == "double" else Tolerance(float_volts_bound(rig, "ait2fc-stfsmc"), 0.0)
        out.append(_cmp(name, function, np.array(want), np.array(got), tol))
    return out


def _sim_run(rig, fw, seed):
    """tpm_sim_run against its parts: the same loop through tpm_controller_step,
    tpm_plant_measure and tpm_plant_step one call each (same order as tpm_sim_run's doc),
    identical in both precisions; and in double against the reference loop, bit for bit."""
    from tpmgen.reference.controller import Controller
    from tpmgen.reference.kinematics import kinematics
    from tpmgen.reference.plant import Plant

    q0 = kinematics(rig).ik(np.asarray(rig.geometry.home_m))
    amp = _amplitude(rig, q0)
    n = int(round(1.0 / rig.control_period_s))
    refs = np.array([_sine_reference(q0, k * rig.control_period_s, amp) for k in range(n)])
    with _without_host_comparison(fw):
        sim = fw.simulate(refs, seed=seed, pistons_m=q0)
    ctrl, plant = fw.controller(), fw.plant(q0, seed)
    states, volts = [], []
    for k in range(n):
        states.append(plant.state)
        v = ctrl.step(refs[k], plant.measure())
        volts.append(v)
        if k < n - 1:
            plant.step(v)
    out = [_exact("sim_run_vs_steps", "tpm_sim_run", np.concatenate([np.ravel(states), np.ravel(volts)]),
                  np.concatenate([np.ravel(sim["state"]), np.ravel(sim["volts"])]))]
    if fw.precision == "double":
        rc, rp = Controller(rig), Plant(rig, seed=seed, pistons_m=q0)
        states_r, volts_r = [], []
        for k in range(n):
            states_r.append(rp.state.copy())
            v = rc.step(refs[k], rp.measure())
            volts_r.append(v)
            if k < n - 1:
                rp.step(v)
        out.append(_cmp("sim_run_vs_reference", "tpm_sim_run",
                        np.concatenate([np.ravel(states_r), np.ravel(volts_r)]),
                        np.concatenate([np.ravel(sim["state"]), np.ravel(sim["volts"])]), _exact_or_libm(fw)))
    return out


@contextlib.contextmanager
def _without_host_comparison(fw):
    """A closed loop of many steps in one call (tpm_sim_run, tpm_cell_run) on a cross target:
    the loop amplifies the last-bit differences of the two libms (a friction or valve event
    located one step apart, then every state after it), so the host build's run of the same
    call says nothing about the port. Such calls are checked on the target against the same
    loop through their verified parts there (exact), not against the host build."""
    compare_host = getattr(fw, "compare_host", None)
    if compare_host is not None:
        fw.compare_host = False
    try:
        yield
    finally:
        if compare_host is not None:
            fw.compare_host = compare_host


def _inside_targets(rig, n: int, rng) -> np.ndarray:
    from tpmgen.targets.verify import random_poses

    home = np.asarray(rig.geometry.home_m)
    p = random_poses(rig, 4 * n, rng)
    near = p[np.linalg.norm(p - home, axis=1) < 0.5 * np.linalg.norm(p - home, axis=1).max()]
    return (near if len(near) >= n else p)[:n]


def _command_link(rig, fw, cases, rng):
    """tpm_command_decode on valid and corrupted messages against tpmgen.protocol's decoder;
    tpm_motion_init's state; tpm_motion_submit's status, message by message, against the
    protocol's link model (format, sequence, range, capacity, reach)."""
    from tpmgen import protocol as pr

    status_code = {name: value for name, value, _ in abi.STATUS_CODES}
    n = max(20, cases // 20)
    home = np.asarray(rig.geometry.home_m, dtype=float)
    targets = _inside_targets(rig, n, rng)
    fields_ref, fields_fw, status_ref, status_fw = [], [], [], []
    for i, target in enumerate(targets):
        msg = bytearray(pr.encode_move(int(rng.integers(0, 2**32)), target, float(rng.uniform(0.01, 60.0)),
                                       bool(i % 2), epoch=(2654435761 * i) % 2**32))   # not from rng: the later stages keep their draws
        if i % 3 == 1:                       # a corrupted byte or a truncated message
            if i % 2:
                msg[int(rng.integers(0, len(msg)))] ^= 1 << int(rng.integers(0, 8))
            else:
                msg = msg[:int(rng.integers(0, len(msg)))]
        status, cmd = fw.decode_command(bytes(msg))
        try:
            want = pr.decode(bytes(msg))
            want_status = pr.OK
        except pr.VersionError:              # a flipped version byte
            want, want_status = None, pr.E_VERSION
        except Exception:                    # noqa: BLE001 - any other rejection is TPM_E_MESSAGE
            want, want_status = None, pr.E_MESSAGE
        status_ref.append(status_code[want_status])
        status_fw.append(status_code.get(status, -1))
        if want is not None and cmd is not None:
            fields_ref.append([want.epoch, want.seq, pr.TYPE_MOVE, *want.target_m, want.duration_s,
                               int(want.gripper)])
            fields_fw.append([cmd["epoch"], cmd["seq"], cmd["kind"], *cmd["target_m"], cmd["duration_s"],
                              cmd["gripper"]])
    out = [_exact("command_decode_status", "tpm_command_decode", status_ref, status_fw),
           _cmp("command_decode_fields", "tpm_command_decode", fields_ref, fields_fw, _tol(fw, "command_decode"))]

    motion = fw.motion(home)
    s = motion.struct
    got = [*s.hold_m, *s.tail_m, s.count, s.next_seq, s.accepted, s.rejected, s.completed, s.time_s]
    want = [*home, *home, 0, 0, 0, 0, 0, 0.0]
    if fw.precision == "float":
        want = [float(np.float32(v)) for v in want]
    out.append(_exact("motion_init", "tpm_motion_init", want, got))

    model = pr.LinkModel(home, rig.control_period_s, rig=rig)
    far = home + np.array([0.0, 0.0, -5.0])
    status_ref, status_fw = [], []
    seq = 0
    for i in range(3 * pr.QUEUE_CAPACITY):
        kind = i % 6
        target = targets[i % len(targets)]
        duration = float(rng.uniform(0.2, 3.0))
        if kind == 1:
            msg = pr.encode_move(seq + 3, target, duration, False)            # out of order
        elif kind == 2:
            msg = pr.encode_move(seq, far, duration, False)                   # unreachable
        elif kind == 3:
            msg = pr.encode_move(seq, target, 0.5 * rig.control_period_s, False)   # too short
        elif kind == 4:
            msg = bytes(pr.encode_move(seq, target, duration, True))[:-1]     # truncated
        else:
            msg = pr.encode_move(seq, target, duration, bool(i % 4))
        a, b = model.submit(msg), motion.submit(msg)
        if a == pr.OK:
            seq = (seq + 1) % 2**32
        status_ref.append(status_code[a])
        status_fw.append(status_code.get(b, -1))
    status_ref += [model.next_seq, len(model.queue)]
    status_fw += [motion.next_seq, motion.count]
    out.append(_exact("motion_submit_status", "tpm_motion_submit", status_ref, status_fw))
    return out


def _trajectory(rig, fw, rng, seed):
    """tpm_segment_eval against the Python quintic; tpm_motion_step's references along a
    queued path against Path.cartesian and Path.joint_references (away from the segment
    boundaries, where the C clock may fall on either side) and against the IK rates of its own
    Cartesian rows; tpm_cell_run against tpm_sim_run fed the references the queue produced."""
    from tpmgen import protocol as pr
    from tpmgen import trajectory
    from tpmgen.trajectory import Path, Segment

    out = []
    rows_ref, rows_fw = [], []
    for _ in range(200):
        p0, d = rng.uniform(-0.3, 0.3, 3), rng.uniform(-0.3, 0.3, 3)
        T = float(rng.uniform(0.05, 20.0))
        t = float(rng.uniform(-0.2, 1.2)) * T
        path = Path(tuple(p0), (Segment(tuple(p0 + d), T),))
        want = np.array(path.cartesian(min(max(t, 0.0), T)))
        scale = np.array([1.0, 1.0 / T, 1.0 / T**2, 1.0 / T**3])[:, None]
        rows_ref.append(want / np.maximum(1.0, scale))
        rows_fw.append(fw.segment_eval(p0, d, T, t) / np.maximum(1.0, scale))
    out.append(_cmp("segment_eval", "tpm_segment_eval", rows_ref, rows_fw, _tol(fw, "segment_eval")))

    home = np.asarray(rig.geometry.home_m, dtype=float)
    # Targets on the link's 1 um grid, as the messages carry them.
    targets = [pr.decode(pr.encode_move(0, t, 1.0, False)).target_m for t in _inside_targets(rig, 4, rng)]
    home = np.array(pr.decode(pr.encode_move(0, home, 1.0, False)).target_m)
    points = [(tuple(targets[0]), 0.8, False), (tuple(targets[0]), 0.3, True), (tuple(targets[1]), 1.2, True),
              (tuple(home), 1.0, False)]
    ts = rig.control_period_s
    path = Path(tuple(home), tuple(Segment(p, d) for p, d, _ in points))
    motion = fw.motion(home)
    for i, (p, d, g) in enumerate(points):
        motion.submit(pr.encode_move(i, p, d, g))
    n = int(round(path.duration_s / ts)) + 10
    times = np.arange(n) * ts
    cart = np.empty((n, 4, 3))
    refs = np.empty((n, 3, 4))
    for k in range(n):
        cart[k], refs[k], _ = motion.step()
    p, v, a, _j = path.cartesian(times)
    want_refs = path.joint_references(rig, times)
    starts = path.segment_start_times_s
    away = np.min(np.abs(times[:, None] - starts[None, :]), axis=1) > 0.5 * ts
    tol = _tol(fw, "motion_step_cart")
    cart_scale = np.array(RATE_SCALES[:3])
    out.append(_cmp("motion_step_cart", "tpm_motion_step",
                    np.stack([p[away], v[away], a[away]], axis=1) / cart_scale[None, :, None],
                    cart[away, :3] / cart_scale[None, :, None], tol))
    out.append(_cmp("motion_step_ref", "tpm_motion_step", want_refs[away, :, :3] / cart_scale,
                    refs[away, :, :3] / cart_scale, _tol(fw, "motion_step_ref")))
    at_cart = trajectory._joint_rates(rig)(cart[:, 0], cart[:, 1], cart[:, 2], cart[:, 3])
    out.append(_cmp("motion_step_ik_rates", "tpm_motion_step", at_cart, refs, _tol(fw, "motion_step_ik_rates")))

    # tpm_cell_run in two calls, commands submitted between them, against tpm_sim_run on the
    # references the same queue produces: the same C operations, so the same values.
    q0 = fw.ik(home)
    ctrl, plant, motion = fw.controller(), fw.plant(q0, seed=seed), fw.motion(home)
    # On a cross target: checked against the target's own tpm_sim_run (_without_host_comparison).
    with _without_host_comparison(fw):
        first = fw.cell_run(ctrl, plant, motion, 20)
        for i, (pt, d, g) in enumerate(points[:2]):
            motion.submit(pr.encode_move(i, pt, d, g))
        second = fw.cell_run(ctrl, plant, motion, 200)
    cell = {k: np.concatenate([first[k], second[k]]) for k in first}
    queue = fw.motion(home)
    qrefs = []
    for k in range(220):
        if k == 20:
            for i, (pt, d, g) in enumerate(points[:2]):
                queue.submit(pr.encode_move(i, pt, d, g))
        qrefs.append(queue.step()[1])
    with _without_host_comparison(fw):
        sim = fw.simulate(np.array(qrefs), seed=seed, pistons_m=q0)
    out.append(_exact("cell_run_vs_sim_run", "tpm_cell_run",
                      np.concatenate([np.ravel(sim["state"]), np.ravel(sim["volts"])]),
                      np.concatenate([np.ravel(cell["state"]), np.ravel(cell["volts"])])))
    return out


def by_function(signals: list[dict]) -> dict[str, dict]:
    """Per ABI function (in the ABI table's order): its signals, their largest error and
    error/tolerance, and whether all passed; a function without a signal is absent."""
    out = {}
    for fn in abi.FUNCTIONS:
        mine = [s for s in signals if s.get("function") == fn.name]
        if mine:
            out[fn.name] = {"signals": [s["signal"] for s in mine],
                            "max_abs_err": max(s["max_abs_err"] for s in mine),
                            "worst_ratio": max(s["worst_ratio"] for s in mine),
                            "passed": all(s["passed"] for s in mine)}
    return out


def unverified_functions(signals: list[dict]) -> list[str]:
    """The public ABI functions that no signal verifies."""
    covered = {s.get("function") for s in signals}
    return [fn.name for fn in abi.FUNCTIONS if fn.name not in covered]
