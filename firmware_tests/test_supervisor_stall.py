"""The supervisor's stall check (docs/safety.md, "The stall check"): with the mechanism held
still, a slider whose chambers push it beyond its static friction, less the carried weight's
share at the measured pose, for STALL_STEPS samples in a row cannot move (a jam)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import fsolve

from tpmgen.model.numeric import formula_function
from tpmgen.reference.controller import Controller
from tpmgen.symbolic import supervisor as ss
from tpmgen.symbolic import supervisor_bounds as sb
from tpmgen.symbolic import supervisor_stall as st

G = 9.80665


def _pose(rig, q):
    """The platform centre closing eq 4's three links (|B_i - A_i| = R1), solved numerically."""
    g = rig.geometry
    units = [np.array([math.cos(math.radians(a)), math.sin(math.radians(a)), 0.0]) for a in g.actuator_angles_deg]

    def residual(p):
        return [np.sum((p + g.platform_radius_m * u - (g.joint_offset_m + qi) * u) ** 2) - g.link_length_m**2
                for u, qi in zip(units, q)]

    return fsolve(residual, np.array(g.home_m), xtol=1e-13)


def _weight_share(rig, q, h=1e-6):
    """m_P g dz_p/dq_i: the weight's generalised force on each slider (virtual work), by central
    differences of the numerically closed pose."""
    m_p = rig.platform.mass_kg + rig.payload.mass_kg
    out = []
    for i in range(3):
        dq = np.zeros(3)
        dq[i] = h
        out.append(m_p * G * (_pose(rig, q + dq)[2] - _pose(rig, q - dq)[2]) / (2 * h))
    return np.array(out)


@pytest.fixture(scope="module")
def stall_fns(rig):
    formulas = ss.supervisor_formulas(rig)
    return formula_function(formulas["supervisor_weight_share"]), formula_function(formulas["supervisor_stall"])


@pytest.mark.parametrize("q,dp", [((0.1, 0.3, 0.22), (1.0e5, -0.5e5, 0.3e5)), ((0.25, 0.25, 0.25), (-1.6e5, 0.0, 1.7e5))])
def test_the_excess_is_the_static_balance_at_the_measured_pose(rig, stall_fns, q, dp):
    """Typed from the equation: F_hold = A (P_a - P_b) - m_P g dz_p/dq_i, excess = |F_hold| -
    (1.4 K_s f_axis,max + K_seal (P_a + P_b - 2 P_e)); the bound is F_noise + F_move at constant
    pressures. The weight pulls every slider toward its lower end (dz_p/dq_i > 0 here)."""
    share_fn, stall_fn = stall_fns
    q = np.array(q)
    pb = np.full(3, 3.0e5)
    pa = pb + np.array(dp)
    share = _weight_share(rig, q)
    assert np.all(share > 0.0)
    printed_share = np.array(share_fn(*q), dtype=float)
    assert printed_share == pytest.approx(share, rel=1e-6)
    brk = sb.breakaway_constants(rig)
    A, pe = rig.piston_area_m2, rig.pneumatics.exhaust_pressure_pa
    hold = A * (pa - pb) - share
    expected = np.abs(hold) - (1.4 * brk["K_s_max"] + brk["K_seal_max"] * (pa + pb - 2 * pe))
    excess, bound = (np.asarray(o, dtype=float) for o in stall_fn(pa, pb, pa, pb, printed_share))
    assert excess == pytest.approx(expected, abs=1e-5)
    assert bound == pytest.approx(np.full(3, sb.pressure_force_noise_n(rig) + st.move_force_n(rig)), rel=1e-12)
    # The chambers swapped (the same seal load): the push reversed, the weight's share not.
    flipped = np.asarray(stall_fn(pb, pa, pb, pa, printed_share)[0], dtype=float)
    assert flipped - excess == pytest.approx(np.abs(-A * (pa - pb) - share) - np.abs(hold), abs=1e-5)
    # The lag term: a force step of dF adds tau_lag dF / T to the bound.
    _, stepped = stall_fn(pa, pb, pb, pb, printed_share)
    assert np.asarray(stepped) - bound == pytest.approx(sb.pressure_lag_s(rig) * A * np.abs(pa - pb)
                                                        / rig.control_period_s, rel=1e-9)


def test_f_move_takes_a_free_slider_out_of_the_band(rig):
    """F_move over the largest moving inertia accelerates a slider through the exit travel in
    STALL_STEPS - 1 periods; the band holds two readings of a still slider at 4.5 sigma."""
    t = (st.STALL_STEPS - 1) * rig.control_period_s
    a = st.move_force_n(rig) / st.effective_mass_kg(rig)
    assert 0.5 * a * t * t == pytest.approx(st.exit_travel_m(rig), rel=1e-12)
    sigma = rig.sensors.encoder_jitter_counts
    assert st.band_counts(rig) == math.floor(2 * (4.5 * sigma + 0.5))
    assert st.effective_mass_kg(rig) > 1.5 * rig.pneumatics.moving_mass_kg


def _held_run(fw_double, rig, wiggle_m=0.0, steps=8):
    """A fresh C and reference controller fed one held sample: the sliders at 0.2 m (the
    reference there), 75 N of chamber force on slider 2 (inside the breakaway count's f_break,
    beyond the stall bound); ``wiggle_m`` moves slider 1's reading every step."""
    x0 = np.full(3, 0.2)
    meas = np.array([[0.2, 3.0e5, 3.0e5]] * 3)
    meas[1, 1] = 3.0e5 + 75.0 / rig.piston_area_m2
    ref = np.zeros((3, 4))
    ref[:, 0] = x0
    c, r = fw_double.controller(), Controller(rig)
    for k in range(steps):
        m = meas.copy()
        m[0, 0] += wiggle_m * (k % 2)
        _, vc = c.step_status(ref, m)
        vr = r.step(ref, m)
        assert np.array_equal(vc, vr), k
    return c, r


def test_a_held_slider_under_force_latches_in_the_c_and_the_reference(fw_double, rig):
    c, r = _held_run(fw_double, rig)
    assert c.fault_name == r.fault_name == "TPM_FAULT_SENSOR_FROZEN"
    assert c.fault_actuator == r.fault_actuator == 1
    # Step 1 anchors the band, steps 2-4 are the three samples in a row.
    assert c.fault_step == r.fault_step == 1 + st.STALL_STEPS


def test_a_slider_leaving_its_band_restarts_the_count(fw_double, rig):
    band = ss.limit_values(rig)["STALL_BAND"]
    c, r = _held_run(fw_double, rig, wiggle_m=round(2 * band / 1e-6) * 1e-6)
    assert c.fault == r.fault == 0


def test_the_jam_latches_within_50_ms_in_the_closed_loop_and_the_reference_agrees(fw_double, rig):
    """The campaign's jam in the C loop: SENSOR_FROZEN within 50 ms, safe state; the same
    measurements through the reference controller give the same volts and the same latch."""
    from tpmgen.sim import faults as fl

    T = rig.control_period_s
    k0 = int(round(fl.ONSET_S / T))
    _, refs = fl._path_references(rig, "square", fl.ONSET_S + 0.1)
    logged = []
    scen = {s.name: s for s in fl.SCENARIOS}["mechanical_jam"]
    logs = fl.run_loop(fw_double, rig, "ait2fc-stfsmc", refs, scen.make(), k0,
                       on_step=lambda k, m, ref, v, ctrl: logged.append((m.copy(), ref.copy(), v.copy())))
    assert logs["fault_name"] == "TPM_FAULT_SENSOR_FROZEN"
    assert 0 <= logs["first_fault_k"] - k0 <= round(0.05 / T)
    ctrl = Controller(rig)
    for k, (m, ref, v) in enumerate(logged[: logs["first_fault_k"] + 1]):
        assert np.array_equal(np.asarray(ctrl.step(ref, m), dtype=float), v), k
    assert ctrl.fault_name == "TPM_FAULT_SENSOR_FROZEN" and ctrl.fault_step == logs["fault_step"]
