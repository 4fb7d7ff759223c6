"""The mechanism's coupling (platform.mass_kg, payload.mass_kg) against an independent
Lagrangian of the whole TPM, and its invariants.

The Lagrangian here is written in the platform's coordinates P = (x, y, z), with the sliders
q_i(P) from the inverse kinematics typed from the paper's eq 5-9 (not the implementation's
Jacobian): L = m/2 sum q_i'^2 + m_P/2 |P'|^2 - m_P g z, the sliders' forces entering as the
generalised force (dq/dP)^T F. sympy differentiates it; the slider accelerations follow from
q'' = (dq/dP) P'' + P'^T (d^2 q_i / dP^2) P'.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest
import sympy as sp

from tpmgen.config import ConfigError, parse_rig, shipped_rig_text
from tpmgen.reference.kinematics import kinematics
from tpmgen.reference.plant import Plant
from tpmgen.symbolic import coupling as sc
from tpmgen.symbolic import kinematics as sk

G = 9.80665


def _rig(platform=0.0, payload=0.0, **pneumatics):
    rig = parse_rig(shipped_rig_text("ideal"))
    rig = dataclasses.replace(rig, platform=dataclasses.replace(rig.platform, mass_kg=platform),
                              payload=dataclasses.replace(rig.payload, mass_kg=payload))
    if pneumatics:
        rig = dataclasses.replace(rig, pneumatics=dataclasses.replace(rig.pneumatics, **pneumatics))
    return rig


@functools.lru_cache(maxsize=4)
def _lagrangian(link, radius, offset):
    """q''(P, P', F, m, m_P) of the TPM's Lagrangian in the platform's coordinates."""
    x, y, z, vx, vy, vz = sp.symbols("x y z vx vy vz", real=True)
    F = sp.symbols("F1:4", real=True)
    m, mp = sp.symbols("m mp", positive=True)
    P, V = sp.Matrix([x, y, z]), sp.Matrix([vx, vy, vz])
    q = []
    for beta in (0, 2 * sp.pi / 3, 4 * sp.pi / 3):
        cb, sb = sp.cos(beta), sp.sin(beta)
        U = (x + radius * cb) * cb + (y + radius * sb) * sb                      # eq 6
        Vv = (x + radius * cb) ** 2 + (y + radius * sb) ** 2 + z ** 2 - link ** 2  # eq 7
        q.append(U + sp.sqrt(U ** 2 - Vv) - offset)                               # eq 9
    Jq = sp.Matrix(q).jacobian(P)
    qdot = Jq * V
    T = m / 2 * (qdot.T * qdot)[0] + mp / 2 * (V.T * V)[0]
    L = T - mp * G * z
    # Euler-Lagrange: d/dt dL/dV - dL/dP = Jq^T F, with d/dt dL/dV = H P'' + (d(dL/dV)/dP) V.
    dLdV = sp.Matrix([sp.diff(L, v) for v in V])
    H = dLdV.jacobian(V)
    rhs = Jq.T * sp.Matrix(F) - dLdV.jacobian(P) * V + sp.Matrix([sp.diff(L, c) for c in P])
    args = (x, y, z, vx, vy, vz, *F, m, mp)
    fH = sp.lambdify(args, H, "numpy")
    frhs = sp.lambdify(args, rhs, "numpy")
    fJ = sp.lambdify((x, y, z), Jq, "numpy")
    hess = [sp.lambdify((x, y, z, vx, vy, vz), (V.T * sp.hessian(qi, P) * V)[0], "numpy") for qi in q]

    def accelerations(pose, pose_rate, forces, slider_mass, carried):
        a = (*pose, *pose_rate, *forces, slider_mass, carried)
        pdd = np.linalg.solve(np.asarray(fH(*a), float), np.asarray(frhs(*a), float).ravel())
        J = np.asarray(fJ(*pose), float)
        return J @ pdd + np.array([h(*pose, *pose_rate) for h in hess])

    def slider_rates(pose, pose_rate):
        return np.asarray(fJ(*pose), float) @ np.asarray(pose_rate, float)

    return accelerations, slider_rates


def _implementation(rig):
    steps, acc, hold = sc.accelerations(rig.geometry.actuator_angles_deg)
    consts = {**sk.constants(rig), sc.gravity: G}
    return sp.lambdify(sc.inputs(), [*acc, *hold], "math", cse=sc.lambdify_args(steps, (), consts))


def test_coupled_accelerations_match_an_independent_lagrangian():
    rig = _rig(platform=1.8, payload=0.7)
    g = rig.geometry
    lagrangian, slider_rates = _lagrangian(g.link_length_m, g.platform_radius_m, g.joint_offset_m)
    impl = _implementation(rig)
    kin = kinematics(rig)
    rng = np.random.default_rng(7)
    worst = 0.0
    tried = 0
    while tried < 200:
        pose = np.array([rng.uniform(-0.12, 0.12), rng.uniform(-0.12, 0.12), rng.uniform(-0.72, -0.60)])
        q, problem = kin.ik_checked(pose)
        if problem is not None:
            continue
        tried += 1
        pose_rate = rng.uniform(-0.8, 0.8, 3)
        v = slider_rates(pose, pose_rate)
        F = rng.uniform(-150.0, 150.0, 3)
        m, mp = rng.uniform(0.5, 4.0), rng.uniform(0.2, 5.0)
        expected = lagrangian(pose, pose_rate, F, m, mp)
        got = np.array(impl(*pose, *q, *v, *F, *F, 0.0, 0.0, 0.0, m, mp)[:3])
        scale = max(1.0, np.max(np.abs(expected)))
        worst = max(worst, float(np.max(np.abs(got - expected)) / scale))
    assert worst < 1e-9, worst


def test_stuck_slider_row_and_holding_force():
    """A stuck slider has q_i'' = 0; the others then follow the Lagrangian with that slider
    held, and the holding force closes its row of the balance."""
    rig = _rig(platform=2.0)
    impl = _implementation(rig)
    pose = np.array([0.03, -0.02, -0.65])
    q = kinematics(rig).ik(pose)
    v = np.array([0.0, 0.2, -0.1])
    F = np.array([10.0, -40.0, 25.0])
    Fp = np.array([12.0, -30.0, 20.0])
    out = impl(*pose, *q, *v, *F, *Fp, 1.0, 0.0, 0.0, 3.0, 2.0)
    assert out[0] == 0.0
    # Slider 1's holding force: with q1'' = 0 the balance of the free system gives, for a
    # friction force f on slider 1, the same q2'', q3'' when F1 = Fp1 - hold.
    free = impl(*pose, *q, *v, Fp[0] - out[3], F[1], F[2], *Fp, 0.0, 0.0, 0.0, 3.0, 2.0)
    assert abs(free[0]) < 1e-9
    assert np.allclose(free[1:3], out[1:3], rtol=1e-9, atol=1e-9)


def test_static_platform_weight_reflected_onto_the_sliders():
    """At rest the sliders' holding forces carry the weight: sum_i F_i dq_i = m_P g dz for
    any virtual displacement (virtual work), checked on dz alone at home."""
    rig = _rig(platform=2.5)
    impl = _implementation(rig)
    pose = np.asarray(rig.geometry.home_m)
    q = kinematics(rig).ik(pose)
    out = impl(*pose, *q, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 3.0, 2.5)
    hold = np.array(out[3:])
    kin = kinematics(rig)
    dz = 1e-6
    dq = (kin.ik(pose + [0, 0, dz]) - kin.ik(pose - [0, 0, dz])) / 2
    # The friction holds -hold; the links push the sliders with the weight's share.
    assert np.dot(-hold, dq) == pytest.approx(2.5 * G * dz, rel=1e-6)
    assert np.allclose(hold, hold[0], rtol=1e-9)      # symmetric at home


def _energy(rig, state):
    kin = kinematics(rig)
    pose = kin.fk(state[:, 0])
    h = 1e-7
    J = np.column_stack([(kin.fk(state[:, 0] + h * e) - kin.fk(state[:, 0] - h * e)) / (2 * h) for e in np.eye(3)])
    pose_rate = J @ state[:, 1]
    m = rig.pneumatics.moving_mass_kg
    mp = rig.platform.mass_kg + rig.payload.mass_kg
    k = rig.pneumatics.specific_heat_ratio
    A, l, d = rig.piston_area_m2, rig.geometry.stroke_m, rig.pneumatics.dead_length_m
    gas = np.sum(A * (state[:, 2] * (state[:, 0] + d) + state[:, 3] * (l - state[:, 0] + d))) / (k - 1)
    return 0.5 * m * np.sum(state[:, 1] ** 2) + 0.5 * mp * pose_rate @ pose_rate + mp * G * pose[2] + gas


def test_energy_is_conserved_without_friction_and_flows():
    """Friction off, valves closed (centred inside the dead zone), no leakage: the sliders,
    the platform and the gas springs exchange energy only; the coupled plant keeps the total
    (kinetic + platform's potential + P V / (k - 1) of the six chambers)."""
    rig = _rig(platform=2.0, payload=1.0, viscous_friction_n_s_per_m=0.0, coulomb_friction_n=0.0,
               static_friction_n=0.0)
    q0 = kinematics(rig).ik(np.asarray(rig.geometry.home_m)) + np.array([0.01, -0.005, 0.0])
    plant = Plant(rig, seed=0, pistons_m=q0, noise=False)
    plant.state[:, 2] = [3.3e5, 3.6e5, 3.5e5]     # unequal springs set it swinging
    plant.state[:, 3] = [3.6e5, 3.4e5, 3.5e5]
    plant.state[:, 1] = [0.05, -0.02, 0.01]
    e0 = _energy(rig, plant.state)
    centre = [rig.valve.voltage_centre_v] * 3
    worst, kinetic = 0.0, 0.0
    for _ in range(40):                # 0.2 s
        plant.step(centre)
        worst = max(worst, abs(_energy(rig, plant.state) - e0))
        kinetic = max(kinetic, 0.5 * rig.pneumatics.moving_mass_kg * float(np.sum(plant.state[:, 1] ** 2)))
    assert np.ptp(plant.state[:, 0]) > 1e-3 and kinetic > 0.01          # it moved
    # Measured: 1.8e-10 J against 0.08 J of sliders' kinetic energy (RK4 and the finite-
    # difference Jacobian of this check); a missing velocity-product term costs percents.
    assert worst < 1e-6 * kinetic, (worst, kinetic)


def test_falls_under_gravity_with_the_lagrangian_acceleration():
    """Valves closed, gas at equal pressures, friction off: the platform starts from rest and
    the sliders' first accelerations are the Lagrangian's with F = 0."""
    rig = _rig(platform=3.0, viscous_friction_n_s_per_m=0.0, coulomb_friction_n=0.0, static_friction_n=0.0)
    pose = np.array([0.02, 0.01, -0.66])
    q = kinematics(rig).ik(pose)
    plant = Plant(rig, seed=0, pistons_m=q, noise=False)
    g = rig.geometry
    lagrangian, _ = _lagrangian(g.link_length_m, g.platform_radius_m, g.joint_offset_m)
    expected = lagrangian(pose, np.zeros(3), np.zeros(3), rig.pneumatics.moving_mass_kg, 3.0)
    h = 1e-4
    plant.substep(np.full(3, rig.valve.voltage_centre_v), h)
    got = 2 * (plant.state[:, 0] - q) / h ** 2
    assert np.allclose(got, expected, rtol=1e-3), (got, expected)
    assert np.max(np.abs(expected)) > 0.1


def test_sticks_when_the_weight_is_within_breakaway_and_slides_beyond():
    rig = _rig(platform=1.0)
    q = kinematics(rig).ik(np.asarray(rig.geometry.home_m))
    plant = Plant(rig, seed=0, pistons_m=q, noise=False)
    for _ in range(20):
        plant.step([rig.valve.voltage_centre_v] * 3)
    assert np.array_equal(plant.state[:, 0], q)
    heavy = _rig(platform=60.0)
    plant = Plant(heavy, seed=0, pistons_m=q, noise=False)
    for _ in range(20):
        plant.step([heavy.valve.voltage_centre_v] * 3)
    assert np.all(plant.state[:, 0] != q)


def test_without_the_keys_the_plant_is_the_decoupled_one():
    rig = _rig()
    assert Plant(rig).coupling is None
    assert Plant(_rig(payload=0.5)).coupling is not None


@pytest.mark.parametrize("table,value,expect", [
    ("platform", "-1.0", "platform.mass_kg"), ("payload", "500.0", "payload.mass_kg"),
    ("payload", "\"heavy\"", "payload.mass_kg")])
def test_bad_mass_keys_are_refused(table, value, expect):
    text = shipped_rig_text("ideal") + f"\n[{table}]\nmass_kg = {value}\n"
    with pytest.raises(ConfigError, match=expect):
        parse_rig(text, "rig.toml")
    with pytest.raises(ConfigError, match="unknown|not a key|mass_g"):
        parse_rig(shipped_rig_text("ideal") + "\n[platform]\nmass_g = 1.0\n", "rig.toml")


def _weight_share(rig, mass_kg):
    """The force each slider's friction holds at home under the carried weight, by virtual work
    on the inverse kinematics (symmetric at home): 3 F dq = m_P g dz."""
    kin = kinematics(rig)
    pose = np.asarray(rig.geometry.home_m)
    dz = 1e-6
    dq = (kin.ik(pose + [0, 0, dz]) - kin.ik(pose - [0, 0, dz])) / 2
    return mass_kg * G * dz / (3.0 * abs(float(dq[0])))


@pytest.mark.oracle("b:plant_coupled_stick_expr", by="breakaway under the weight at the documented static force")
@pytest.mark.parametrize("factor, seal, holds", [(0.6, 1.01, True), (0.6, 0.99, False)])
def test_coupled_breakaway_is_the_friction_maps_force(factor, seal, holds):
    """At rest at home under the weight, each slider sticks while its axis's breakaway force
    F_S = factor K_s + K_seal (P_a + P_b - 2 P_e) (docs/twin.md, typed here) carries the weight's
    share, and slides beyond: the axis factor, then the seal load making up the rest (seal: its
    share of the missing force at the rest pressures): 1 % either side of the threshold."""
    mass = 4.0
    rig = _rig(platform=mass)
    share = _weight_share(rig, mass)
    k_s = share                    # the static friction equal to the weight's share
    p = rig.pneumatics
    gauge = 2 * 0.5 * (p.supply_pressure_pa + p.exhaust_pressure_pa) - 2 * p.exhaust_pressure_pa
    seal_load = seal * (1.0 - factor) * k_s / gauge
    rig = dataclasses.replace(
        rig, pneumatics=dataclasses.replace(p, static_friction_n=k_s, coulomb_friction_n=0.5 * k_s),
        friction=dataclasses.replace(rig.friction, axis_factor=(factor,) * 3, seal_load_n_per_pa=(seal_load,) * 3,
                                     stribeck_velocity_m_per_s=(0.01,) * 3))
    q = kinematics(rig).ik(np.asarray(rig.geometry.home_m))
    plant = Plant(rig, seed=0, pistons_m=q, noise=False)
    for _ in range(4):
        plant.step([rig.valve.voltage_centre_v] * 3)
    assert np.array_equal(plant.state[:, 0], q) == holds
    if not holds:
        assert np.all(plant.state[:, 0] < q)       # the weight pulls the sliders outwards-down together
        assert np.allclose(plant.state[:, 0], plant.state[0, 0])


def test_coupled_supply_droop_is_the_decoupled_one_while_stuck():
    """The valves closed (centred, null leakage on), the sliders held by friction under the
    weight: the coupled plant's supply follows the same droop as the decoupled plant's (checked
    against the regulator's exponential in tests/test_twin_supply.py), bit for bit, and droops."""
    def with_droop(rig):
        return dataclasses.replace(
            rig, supply=dataclasses.replace(rig.supply, regulator_conductance_kg_per_s_pa=4e-8, line_volume_m3=3e-4),
            valve=dataclasses.replace(rig.valve, null_leakage_kg_per_s_pa=5e-11))

    coupled, decoupled = with_droop(_rig(platform=1.0)), with_droop(_rig())
    q = kinematics(coupled).ik(np.asarray(coupled.geometry.home_m))
    a = Plant(coupled, seed=0, pistons_m=q, noise=False)
    b = Plant(decoupled, seed=0, pistons_m=q, noise=False)
    assert a.coupling is not None and b.coupling is None
    for _ in range(6):
        a.step([coupled.valve.voltage_centre_v] * 3)
        b.step([coupled.valve.voltage_centre_v] * 3)
        assert a.supply_pa == b.supply_pa
    np.testing.assert_array_equal(a.state, b.state)
    assert a.supply_pa < coupled.pneumatics.supply_pressure_pa


@pytest.mark.oracle("b:plant_coupled_accelerations_expr", by="casadi CVODES on the coupled right-hand side")
def test_coupled_plant_against_cvodes():
    """The coupled plant (one RK4 step over the three actuators, 2 kHz) against CVODES at tight
    tolerances on the coupled right-hand side assembled here from the symbolic layer (each
    actuator's eq 20 / 24 rates, the forward kinematics, the 3x3 solve), the sliders moving in
    their directions throughout (no friction event), 40 ms of held commands. Measured 6.5e-11 m
    over 60 ms;
    CVODES with 0.5 kg less payload than the plant is 1.7 mm off."""
    import casadi as ca

    from tpmgen.model.formulas import position_kinematics_blocks
    from tpmgen.sim import cvodes

    rig = _rig(platform=1.5, payload=0.5)
    m, mp = rig.pneumatics.moving_mass_kg, 1.5 + 0.5
    moving, _, _ = cvodes.plant_functions(rig)       # each actuator with its own mass M
    X, V, S = ca.SX.sym("X", 18), ca.SX.sym("V", 3), ca.SX.sym("S", 3)
    rates = [moving(X[6 * i:6 * i + 6], V[i], S[i]) for i in range(3)]
    symbols = {sc.pistons[i]: X[6 * i] for i in range(3)}
    symbols.update({sc.velocities[i]: X[6 * i + 1] for i in range(3)})
    symbols.update({sc.forces[i]: m * rates[i][1] for i in range(3)})      # the net force
    fixed = {**{s: 0 for s in (*sc.stuck, *sc.pressure_forces)}, sc.slider_mass: m, sc.carried_mass: mp}
    fk = position_kinematics_blocks(rig)[1]
    memo: dict = {}
    for k in range(3):
        symbols[sk.POSE[k]] = cvodes.to_casadi(fk.outputs[3 + k], symbols, memo)
    steps, acc, _ = sc.accelerations(rig.geometry.actuator_angles_deg)
    consts = {**sk.constants(rig), sc.gravity: G, **fixed}
    for sym, expr in steps:
        symbols[sym] = cvodes.to_casadi(expr.subs(consts), symbols, memo)
    ode = ca.vertcat(*[ca.vertcat(rates[i][0], cvodes.to_casadi(acc[i].subs(consts), symbols, memo), rates[i][2:6])
                       for i in range(3)])
    scale = np.tile(cvodes.STATE_SCALE, 3)
    z, p = ca.SX.sym("z", 18), ca.SX.sym("p", 7)      # volts, h, sigmas
    f = ca.Function("f", [X, V, S], [ode])
    dae = {"x": z, "p": p, "ode": p[3] * f(z * ca.DM(scale), p[0:3], p[4:7]) / ca.DM(scale)}
    period = rig.control_period_s
    integrate = ca.integrator("coupled", "cvodes", dae, 0.0, 1.0,
                              {"abstol": 1e-12, "reltol": 1e-11, "max_step_size": 0.05, "max_num_steps": 200000})
    q0 = kinematics(rig).ik(np.asarray(rig.geometry.home_m))
    plant = Plant(rig, seed=0, pistons_m=q0, noise=False)
    centre = rig.valve.voltage_centre_v
    push = np.array([1.0, -1.0, 1.0])
    for _ in range(6):                  # from rest to moving: the breakaways happen here
        plant.step(centre + 1.3 * push)
    sigmas = np.sign(plant.state[:, 1])
    assert np.all(sigmas == push)
    x = plant.state.ravel().copy()
    events = dict(plant.events)
    worst = 0.0
    for k in range(8):
        volts = centre + push * (1.2 + 0.3 * np.sin(0.7 * k + np.arange(3)))
        plant.step(volts)
        res = integrate(x0=x / scale, p=[*volts, period, *sigmas])
        x = np.asarray(res["xf"]).ravel() * scale
        worst = max(worst, float(np.max(np.abs(x.reshape(3, 6)[:, 0] - plant.state[:, 0]))))
    assert plant.events["friction"] == events["friction"] and np.all(np.sign(plant.state[:, 1]) == sigmas)
    assert worst < 1e-8, worst


@pytest.mark.oracle("b:plant_net_force_expr", by="the friction map typed from docs/twin.md; the mode rates' x2'")
def test_net_force_block_is_the_mode_rates_x2(rig):
    """The C plant's coupled holding forces take each moving slider's net force from its own
    block: at random states and modes it is the mode rates' x2' (unit mass) exactly, and the
    pressure force minus the friction map typed from docs/twin.md (relative 1e-12)."""
    import math

    from tpmgen.model import numeric
    from tpmgen.model.formulas import plant_parameter_values
    from tpmgen.reference.plant_blocks import shared_blocks
    from tpmgen.symbolic import friction

    blocks, called = shared_blocks(rig)
    rng = np.random.default_rng(11)
    for axis in range(3):
        values = {**plant_parameter_values(rig), **friction.axis_constants(rig, axis), "M": 1.0}
        net = numeric.block_function(blocks["plant_net_force_expr"], scalar=True,
                                     bound={k: v for k, v in values.items()
                                            if k in {s.name for s in blocks["plant_net_force_expr"].inputs}})
        rates = numeric.block_function(blocks["plant_mode_rates_expr"], scalar=True, functions=called,
                                       bound={k: v for k, v in values.items()
                                              if k in {s.name for s in blocks["plant_mode_rates_expr"].inputs}})
        for _ in range(60):
            x1, x2 = rng.uniform(0.05, 0.25), rng.uniform(-0.05, 0.05)
            pa, pb = rng.uniform(1.5e5, 6.0e5, 2)
            sigma = float(rng.choice([-1.0, 0.0, 1.0]))
            got = float(net(x2, pa, pb, sigma)[0])
            assert got == float(rates(x1, x2, pa, pb, 0.3, 0.0, 5.0, sigma)[1])
            p, f = rig.pneumatics, rig.friction
            factor = f.axis_factor[axis]
            load = f.seal_load_n_per_pa[axis] * (pa + pb - 2 * p.exhaust_pressure_pa)
            f_c, f_s = factor * p.coulomb_friction_n + load, factor * p.static_friction_n + load
            v_s = f.stribeck_velocity_m_per_s[axis]
            friction_n = sigma * (f_c + (f_s - f_c) * math.exp(-(x2 / v_s) ** 2)) \
                + factor * p.viscous_friction_n_s_per_m * x2
            want = 0.0 if sigma == 0.0 else rig.piston_area_m2 * (pa - pb) - friction_n
            assert got == pytest.approx(want, rel=1e-12, abs=1e-9)
