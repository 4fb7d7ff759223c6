"""The supervisor (docs/safety.md): in the C (double and float) and the reference alike, a
sample outside the rig's physics latches a fault and puts out the safe state in that same
step; the fault holds until a reset, after which control resumes as from a fresh start;
set_gains refuses gains outside the one gains table and leaves the state as it was."""

from __future__ import annotations

import ctypes
import json
import math

import numpy as np
import pytest

from tpmgen.errors import InputError
from tpmgen.reference.controller import Controller
from tpmgen.reference.kinematics import kinematics
from tpmgen.reference.plant import Plant
from tpmgen.symbolic import controller as sc
from tpmgen.symbolic import supervisor as ss

from test_equivalence_controller import sine_reference


def _warm(fw, rig, law="ait2fc-stfsmc", steps=30, seed=5):
    """A C and a reference controller run side by side on the reference plant for ``steps``."""
    ref_ctrl = Controller(rig, law)
    fw_ctrl = fw.controller(law)
    q0 = kinematics(rig).ik(np.asarray(rig.geometry.home_m))
    plant = fw.plant(q0, seed)          # the C plant: the measurements' source only
    for k in range(steps):
        ref = sine_reference(q0, k * rig.control_period_s, amplitude_m=0.01, omega=1.0)
        meas = plant.measure()
        v = ref_ctrl.step(ref, meas)
        fw_ctrl.step(ref, meas)
        plant.step(v)
    assert ref_ctrl.fault == 0 and fw_ctrl.fault == 0
    return ref_ctrl, fw_ctrl, plant, q0


def _step_both(ref_ctrl, fw_ctrl, ref, meas):
    """One step of each; the volts (the safe ones where a step raised on a non-finite input)."""
    out = []
    for ctrl in (ref_ctrl, fw_ctrl):
        try:
            out.append(np.asarray(ctrl.step(ref, meas), dtype=float))
        except InputError:
            out.append(None)
    return out


def _bad_values(rig, position: int) -> list[float]:
    """Values outside the physics for one of the 21 inputs (12 reference, 9 measurement)."""
    common = [math.nan, math.inf, -math.inf, 1e308, -1e308, 3e38]
    if position < 12:
        # x_d outside the stroke; its rates past their limits (1 m/s, 20 m/s^2, 2000 m/s^3)
        return common + [[-0.01, rig.geometry.stroke_m + 0.01], [1.5, -75.0], [25.0, -1250.0],
                         [2500.0, -5000.0]][position % 4]
    col = (position - 12) % 3
    if col == 0:
        return common + [rig.geometry.stroke_m + 0.05, -0.05]
    return common + [0.0, -1.0, 2.0e6, 1.0e3]


@pytest.mark.parametrize("position", range(21))
def test_any_single_out_of_range_sample_latches_the_safe_state(fw, rig, position):
    """Every input, every class of bad value: the safe voltages and a latched fault in that
    step (the reference's fault in double, a fault in float), held until reset(); after
    it the C runs as a fresh controller (bit for bit with the reference in double)."""
    centre = rig.valve.voltage_centre_v
    for bad in _bad_values(rig, position):
        ref_ctrl, fw_ctrl, plant, q0 = _warm(fw, rig)
        k = 30
        ref = sine_reference(q0, k * rig.control_period_s, amplitude_m=0.01, omega=1.0)
        meas = plant.measure()
        if position < 12:
            ref[position // 4, position % 4] = bad
        else:
            meas[(position - 12) // 3, (position - 12) % 3] = bad
        v_ref, v_fw = _step_both(ref_ctrl, fw_ctrl, ref, meas)
        assert fw_ctrl.fault != 0, (position, bad)
        assert ref_ctrl.fault != 0, (position, bad)
        if fw.precision == "double":
            assert (fw_ctrl.fault, fw_ctrl.fault_actuator, fw_ctrl.fault_step) == \
                (ref_ctrl.fault, ref_ctrl.fault_actuator, ref_ctrl.fault_step)
        for v in (v_ref, v_fw):
            assert v is None or np.all(v == centre)
        volts_c = np.asarray(fw_ctrl.step_status(ref, meas)[1])
        assert np.all(volts_c == centre)                       # the C wrote the safe state
        # Latched: good samples do not clear it.
        good = sine_reference(q0, (k + 1) * rig.control_period_s, amplitude_m=0.01, omega=1.0)
        assert np.all(fw_ctrl.step(good, plant.measure()) == centre) and fw_ctrl.fault != 0
        # A reset clears it and reinitialises the state: the same as a fresh controller.
        fw_ctrl.reset()
        ref_ctrl.reset()
        fresh = fw.controller("ait2fc-stfsmc")
        assert fw_ctrl.fault == 0 and ref_ctrl.fault == 0
        for j in range(5):
            r = sine_reference(q0, (k + 2 + j) * rig.control_period_s, amplitude_m=0.01, omega=1.0)
            m = plant.measure()
            a, b, c = fw_ctrl.step(r, m), fresh.step(r, m), ref_ctrl.step(r, m)
            assert np.array_equal(a, b)
            if fw.precision == "double":
                assert np.array_equal(a, c)
            plant.step(c)
        assert fw_ctrl.fault == 0


def test_an_absurd_sample_never_reaches_the_state(fw_double, rig):
    """The issue's 1e308 encoder sample: before, it poisoned the filters for good; now the
    state is exactly what it was before that step."""
    _, fw_ctrl, plant, q0 = _warm(fw_double, rig)
    before = ctypes.string_at(ctypes.addressof(fw_ctrl.struct), ctypes.sizeof(fw_ctrl.struct))
    meas = plant.measure()
    meas[0, 0] = 1e308
    status, volts = fw_ctrl.step_status(sine_reference(q0, 0.15, amplitude_m=0.01, omega=1.0), meas)
    assert status == "TPM_E_FAULT" and fw_ctrl.fault_name == "TPM_FAULT_POSITION_RANGE"
    assert np.all(volts == rig.valve.voltage_centre_v)
    after_ctrl = fw_double.structs["tpm_controller"].from_buffer_copy(
        ctypes.string_at(ctypes.addressof(fw_ctrl.struct), ctypes.sizeof(fw_ctrl.struct)))
    snapshot = fw_double.structs["tpm_controller"].from_buffer_copy(before)
    for name in ("x_prev", "v_prev", "a_prev", "alpha_l", "alpha_r", "rho", "a_corr"):
        assert np.array_equal(np.ctypeslib.as_array(getattr(after_ctrl, name)),
                              np.ctypeslib.as_array(getattr(snapshot, name))), name


# Detected within the run, and a slow drift (the residual filter and the counters run for
# every step of it), in both alike.
FAULTS_IN_THE_LOOP = ("encoder_frozen", "encoder_spike_10mm", "encoder_dropout", "encoder_nan",
                      "pressure_stuck_low", "setpoint_outside_workspace", "pressure_drift",
                      "encoder_small_offset_step", "pressure_frozen")


@pytest.mark.parametrize("name", FAULTS_IN_THE_LOOP)
def test_c_and_reference_supervisors_agree_in_the_loop(fw_double, rig, name):
    """Faults injected into the measurement or the reference of the reference plant's loop:
    the C and the reference give the same volts every step and latch the same fault at the
    same step."""
    from tpmgen.sim import faults

    scen = {s.name: s for s in faults.SCENARIOS}[name]
    inj = scen.make()
    T = rig.control_period_s
    k0 = 60
    _, refs = faults._path_references(rig, "square", 1.5)
    loop = faults.Loop(fw_double, rig, k0)
    ref_ctrl = Controller(rig)
    fw_ctrl = fw_double.controller()
    plant = Plant(rig, seed=3, pistons_m=refs[0, :, 0])
    for k in range(refs.shape[0]):
        meas = plant.measure()
        if inj.sensor:
            meas = inj.sensor(k, meas, loop)
        ref = inj.reference(k, refs[k], loop) if inj.reference else refs[k]
        v_ref, v_fw = _step_both(ref_ctrl, fw_ctrl, ref, meas)
        assert (v_ref is None) == (v_fw is None)
        if v_ref is not None:
            assert np.array_equal(v_ref, v_fw), k
        plant.step(v_ref if v_ref is not None else np.full(3, rig.valve.voltage_centre_v))
    assert (fw_ctrl.fault, fw_ctrl.fault_actuator, fw_ctrl.fault_step) == \
        (ref_ctrl.fault, ref_ctrl.fault_actuator, ref_ctrl.fault_step)
    if name != "pressure_drift":       # the drift may or may not pass a bound within the run
        assert fw_ctrl.fault != 0 and fw_ctrl.fault_step >= k0
    del T


def test_watchdog_and_link_timeout(fw, rig):
    """Once armed: a step without its tick, two ticks without a step, or no link activity for
    longer than the timeout latch their faults (the C and the reference alike)."""
    lim = ss.limit_values(rig)
    for case in ("missed", "overrun", "stalled", "link"):
        ref_ctrl, fw_ctrl, plant, q0 = _warm(fw, rig, steps=5)
        saw = []
        # The measurements of the plant the C controller drives (a sample stream the chamber
        # model accepts); the reference gets the same ones.
        meas_seq = []
        for ctrl in (fw_ctrl, ref_ctrl):
            for k in range(40):
                r = sine_reference(q0, (5 + k) * rig.control_period_s, amplitude_m=0.01, omega=1.0)
                ticks = 1
                if k == 10 and case == "missed":
                    ticks = 0
                if k == 10 and case in ("overrun", "stalled"):
                    ticks = 2
                safe = None
                for _ in range(ticks):
                    safe = ctrl.tick()
                if case != "link" or k < 10:
                    ctrl.link_alive()
                if case == "stalled" and k == 10:
                    assert safe is not None and np.all(np.asarray(safe) == rig.valve.voltage_centre_v)
                    break
                if ctrl is fw_ctrl:
                    meas_seq.append(plant.measure())
                volts = ctrl.step(r, meas_seq[k])
                if ctrl is fw_ctrl:
                    plant.step(np.asarray(volts, dtype=float))
                if ctrl.fault:
                    break
            saw.append((ss.FAULT_NAMES[ctrl.fault], k))
        expect = {"missed": ("TPM_FAULT_WATCHDOG", 10), "overrun": ("TPM_FAULT_WATCHDOG", 10),
                  "stalled": ("TPM_FAULT_WATCHDOG", 10),
                  "link": ("TPM_FAULT_LINK_TIMEOUT", 10 + int(lim["LINK_TIMEOUT_STEPS"]) - 1)}[case]
        assert saw == [expect, expect], case


def test_unarmed_watchdog_and_link_change_nothing(fw_double, rig):
    """A host that never ticks (tpm_sim_run, the tests above) runs as before the supervisor."""
    ref_ctrl, fw_ctrl, _, _ = _warm(fw_double, rig, steps=50)
    assert fw_ctrl.struct.supervisor.watchdog_armed == 0 and fw_ctrl.struct.supervisor.link_armed == 0


# ---------------------------------------------------------------- set_gains against the gains table

def _garbage(rng, lo, hi):
    kinds = rng.integers(0, 8)
    return [math.nan, math.inf, -math.inf, -abs(rng.normal()) * 10.0 ** rng.integers(-30, 30),
            10.0 ** rng.uniform(-40, 38), rng.uniform(lo, hi) if math.isfinite(hi - lo) else 1.0,
            0.0, hi * (1 + 10.0 ** rng.uniform(-6, 3))][kinds]


def test_set_gains_accepts_exactly_the_gains_table(fw, rig):
    """Random gain sets, each gain valid or garbage (NaN, inf, negative, tiny, huge, just past
    a bound): the C accepts a set exactly when every gain lies in its GAIN_RANGES entry (and
    w_l <= w_u), answers TPM_E_GAINS otherwise with the controller's bytes untouched, and an
    accepted set steps to finite voltages."""
    rng = np.random.default_rng(17)
    names = list(sc.GAIN_RANGES)
    ctrl = fw.controller("ait2fc-stfsmc")
    _, (volts,) = fw.call("tpm_controller_step", ctrl.struct, np.zeros((3, 4)) + 0.1,
                          np.array([[0.1, 3e5, 3e5]] * 3))
    defaults = fw.default_gains()
    accepted = rejected = 0
    for trial in range(3000):
        g = fw.default_gains()
        for n in names:
            if rng.random() < (0.5 if trial % 2 else 0.03):
                lo, hi, _, _ = sc.GAIN_RANGES[n]
                setattr(g, n, _garbage(rng, lo, hi))
        values = {n: float(getattr(g, n)) for n in names}
        expected_ok = not sc.gains_problems(values)
        before = ctypes.string_at(ctypes.addressof(ctrl.struct), ctypes.sizeof(ctrl.struct))
        status, _ = fw.call("tpm_controller_set_gains", ctrl.struct, g)
        name = fw.status_names[status]
        if fw.precision == "double":
            assert (name == "TPM_OK") == expected_ok, (values, sc.gains_problems(values))
        if name == "TPM_OK":
            accepted += 1
            assert expected_ok or fw.precision == "float", values
            probe = fw.controller("ait2fc-stfsmc", g)
            for law in ("ait2fc-stfsmc", "pid", "smc"):
                p = fw.controller(law, g)
                for _ in range(3):
                    _, v = p.step_status(np.array([[0.145, 0.01, 0.1, 1.0]] * 3),
                                         np.array([[0.1449, 3.1e5, 2.9e5]] * 3))
                # no inf or NaN reaches the state or the output (the supervisor's state check)
                assert np.all(np.isfinite(v)) and p.fault_name != "TPM_FAULT_STATE", (law, values)
            del probe
            fw.call("tpm_controller_set_gains", ctrl.struct, defaults)
        else:
            rejected += 1
            assert name == "TPM_E_GAINS"
            after = ctypes.string_at(ctypes.addressof(ctrl.struct), ctypes.sizeof(ctrl.struct))
            assert after == before
    assert accepted > 50 and rejected > 1000, (accepted, rejected)


def test_m0_that_would_square_to_zero_is_rejected(fw, rig):
    """M0^2 is a divisor (eq 48): an M0 whose square underflows (float) is outside the table."""
    for m0 in (1e-30, 1e-20, 0.0, 0.5):
        g = fw.default_gains()
        g.M0 = m0
        with pytest.raises(InputError, match="TPM_E_GAINS"):
            fw.controller("ait2fc-stfsmc", g)
    ref = Controller(rig)
    with pytest.raises(InputError, match="M0"):
        ref.set_gains({sc.M0: 1e-30})


def test_reference_set_gains_rejects_and_keeps_the_state(rig):
    ctrl = Controller(rig)
    before = dict(ctrl.gains)
    with pytest.raises(InputError, match="phi"):
        ctrl.set_gains({sc.phi: -1.0, sc.c1: 10.0})
    assert ctrl.gains == before


# ---------------------------------------------------------------- the fault campaign

def test_fault_campaign_scenarios(fw_double, rig):
    """A few scenarios of the campaign, each detected with its expected fault; the class and
    count of scenarios the campaign offers."""
    from tpmgen.sim import faults

    assert len(faults.SCENARIOS) >= 15
    by = {s.name: s for s in faults.SCENARIOS}
    expected = {"encoder_nan": "TPM_FAULT_NONFINITE", "encoder_spike_absurd": "TPM_FAULT_POSITION_RANGE",
                "missed_tick": "TPM_FAULT_WATCHDOG", "host_link_lost": "TPM_FAULT_LINK_TIMEOUT",
                "setpoint_outside_workspace": "TPM_FAULT_REFERENCE_RANGE"}
    for name, code in expected.items():
        r = faults.run_scenario(fw_double, rig, by[name])
        assert r["detected"] and r["fault_name"] == code, r
        assert r["detection_latency_s"] <= 0.05 and r["safe_state"], r
        assert r["max_end_stop_speed_m_s"] <= 0.05
        assert set(r) >= {"name", "detected", "detection_latency_s", "fault_code", "safe_state",
                          "max_end_stop_speed_m_s", "final_position_error_m"}


def test_faults_cli_json(capsys):
    from tpmgen.cli import main

    assert main(["faults", "--scenario", "encoder_dropout", "--draws", "0", "--json", "--quiet"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"scenarios", "false_trips"}
    (s,) = out["scenarios"]
    assert s["name"] == "encoder_dropout" and s["detected"] is True
    assert out["false_trips"] == 0
    assert main(["faults", "--scenario", "nope", "--quiet"]) == 2
    assert "nope" in capsys.readouterr().err


FROZEN_ON_THE_TUNED_TWIN = pytest.mark.xfail(
    strict=True, reason="with the tuned gains on the twin the frozen encoder is caught after 300 ms, by the volume "
    "check: the slide moves under a net force below breakaway, which a slide stuck by its static friction also "
    "shows, and the volume its motion takes stays within the flow's gain error and the dead zone while the "
    "command is small (docs/safety.md)")


@pytest.mark.parametrize("name,codes", [
    ("encoder_small_offset_step", {"TPM_FAULT_PRESSURE_INCONSISTENT"}),
    pytest.param("encoder_frozen", {"TPM_FAULT_SENSOR_FROZEN", "TPM_FAULT_VOLUME_INCONSISTENT"},
                 marks=FROZEN_ON_THE_TUNED_TWIN),
    # A jam is the mechanism still while the force says move: the stall check, the breakaway
    # counter or the one-sample force balance, whichever sees it first.
    ("mechanical_jam", {"TPM_FAULT_SENSOR_FROZEN", "TPM_FAULT_PRESSURE_INCONSISTENT"})])
def test_sensor_and_jam_faults_are_caught_within_50_ms(fw_double, rig, name, codes):
    """The one-sample force balance (a 2 mm encoder step, below the one-sample motion bound),
    and the breakaway force counted while the encoder stays still (a frozen encoder, a jam):
    each within 50 ms on the twin."""
    from tpmgen.sim import faults

    r = faults.run_scenario(fw_double, rig, {s.name: s for s in faults.SCENARIOS}[name])
    assert r["detected"] and r["fault_name"] in codes, r
    assert r["detection_latency_s"] <= 0.05 and r["safe_state"], r



def test_a_stale_pressure_reading_on_any_chamber_is_caught_within_50_ms(fw_double, rig):
    """Each of the six chamber readings held from the onset (the square on the twin, the
    campaign's loop): the run of identical readings the sensor's noise makes improbable
    (TPM_SUP_P_STALE_STEPS) latches SENSOR_FROZEN within 50 ms, on that actuator."""
    from tpmgen.sim import faults

    lim = ss.limit_values(rig)
    assert lim["P_STALE_STEPS"] * rig.control_period_s <= 0.05
    T = rig.control_period_s
    k0 = int(round(faults.ONSET_S / T))
    _, refs = faults._path_references(rig, "square", faults.ONSET_S + 0.1)
    for axis in range(3):
        for column in (1, 2):
            inj = faults.Injection(sensor=faults._on_axis(faults._held, axis=axis, column=column))
            logs = faults.run_loop(fw_double, rig, "ait2fc-stfsmc", refs, inj, k0)
            assert logs["fault_name"] == "TPM_FAULT_SENSOR_FROZEN", (axis, column, logs["fault_name"])
            assert logs["first_fault_k"] >= k0 and (logs["first_fault_k"] - k0) * T <= 0.05 + 1e-12, \
                (axis, column, logs["first_fault_k"])


def test_stale_pressure_count_follows_the_noise(rig):
    """The stale-reading length is derived from the rig's noise and the reading's step: a
    noisier sensor needs fewer repeats, a sensor whose noise is below its step none (never)."""
    import dataclasses

    def with_noise(sigma):
        return dataclasses.replace(rig, sensors=dataclasses.replace(rig.sensors, pressure_noise_std_pa=sigma))

    n = [ss.limit_values(with_noise(s))["P_STALE_STEPS"] for s in (200.0, 500.0, 1500.0)]
    assert n[0] > n[1] > n[2] >= 2
    assert ss.limit_values(with_noise(0.0))["P_STALE_STEPS"] == ss.STALE_NEVER
    # p^n below the allowed rate per sample, p^(n-1) not (the smallest such n)
    sigma = ss.STALE_NOISE_FLOOR * rig.sensors.pressure_noise_std_pa
    p = rig.sensors.pressure_resolution_pa / (math.sqrt(2 * math.pi) * sigma)
    per_sample = ss.STALE_RATE_PER_HOUR * rig.control_period_s / (6 * 3600)
    k = ss.limit_values(rig)["P_STALE_STEPS"]
    assert p ** k <= per_sample < p ** (k - 1)
