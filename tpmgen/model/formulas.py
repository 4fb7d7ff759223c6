"""The formula blocks of the firmware for one rig, taken from the symbolic layer."""

from __future__ import annotations

import functools

import sympy as sp

from tpmgen.config import SINGULAR_RELATIVE_TOLERANCE
from tpmgen.model import plant as rp
from tpmgen.model.block import Block, StepBlock
from tpmgen.model.plant import EVENT_ITERATIONS, MAX_EVENTS, event_time_tolerance
from tpmgen.symbolic import coupling as sc
from tpmgen.symbolic import friction as fr
from tpmgen.symbolic import kinematics as sk
from tpmgen.symbolic import linearization as sl
from tpmgen.symbolic import pneumatics as pn
from tpmgen.symbolic import sensors as ss
from tpmgen.symbolic import sensor_dynamics as sdyn
from tpmgen.symbolic import supply as sup
from tpmgen.symbolic import tubes
from tpmgen.symbolic import twin as tw


def kinematics_blocks(rig) -> list[Block]:
    consts = sk.constants(rig)
    ik_block, fk_block = position_kinematics_blocks(rig)
    out = [ik_block]
    # tpm_ik_rates: the pose's U^2 - V and x1 from ik_expr; once each U^2 - V has passed its
    # margin (ik_rates_disc_min_m2), its root r, and the rates as functions of r, so that
    # every power of 1/r is bounded where it is evaluated (docs/proof.md).
    discs = sp.symbols("disc_1 disc_2 disc_3", positive=True)
    out.append(Block("ik_root_expr", "eq 9", "r_i = sqrt(U_i^2 - V_i), each U_i^2 - V_i past its margin",
                     discs, tuple(sp.sqrt(d) for d in discs)))
    rates = sk.inverse_rates_from_root(rig.geometry.actuator_angles_deg)
    # Inputs ordered p, v, a, j (x, y, z each), then the actuator's root.
    ordered = (*sk.POSE, *(sk.pose_rates[c][0] for c in range(3)), *(sk.pose_rates[c][1] for c in range(3)),
               *(sk.pose_rates[c][2] for c in range(3)))
    # One block per actuator: the three share few subexpressions, and separate blocks keep
    # the temporaries (and the stack frame) of one actuator at a time.
    # Each takes only the inputs its rates use (actuator 1's, on the x axis, not x_p), in that
    # order; the template passes each by its name.
    for i, per_actuator in enumerate(rates):
        exprs = tuple(e.subs(consts) for e in per_actuator)
        used = set().union(*(e.free_symbols for e in exprs))
        out.append(Block(f"ik_rates_expr_{i + 1}", "eq 9 and its time derivatives",
                         f"actuator {i + 1}: the first three rates of x1, from the pose, its rates and "
                         "r = sqrt(U^2 - V)", tuple(s for s in (*ordered, sk.ROOTS[i]) if s in used), exprs,
                         inline=False))
    out.append(fk_block)
    return out


def _sqrt_of_nonnegative(expr: sp.Expr) -> sp.Expr:
    """expr with each square root of a radicand that can be negative (an unreachable pose) taken
    of max(radicand, 0): the same value wherever the radicand is >= 0, the only poses the callers
    accept (they reject a negative radicand, output alongside), and no sqrt of a negative number
    computed before that check (a domain error: docs/proof.md)."""
    return expr.replace(lambda e: e.is_Pow and e.exp == sp.Rational(1, 2) and not e.base.is_number,
                        lambda e: sp.sqrt(sp.Max(e.base, 0)))


def position_kinematics_blocks(rig) -> tuple[Block, Block]:
    """The inverse (eq 6-9) and forward (eq 13-19) kinematics of the pistons' positions
    (tpm_ik, tpm_fk); the reference evaluates these blocks too (tpmgen.reference.kinematics)."""
    g = rig.geometry
    consts = sk.constants(rig)
    ik = sk.inverse(g.actuator_angles_deg)
    ik_block = Block("ik_expr", "eq 6-9", "U_i^2 - V_i (reachable when >= 0) and piston positions x1_i = D_i - offset",
                     sk.POSE, (*(e.subs(consts) for e in ik.discriminant),
                               *(_sqrt_of_nonnegative(e.subs(consts)) for e in ik.x1)))
    pistons = sp.symbols("q1 q2 q3", real=True)
    fk = sk.forward_world(g.actuator_angles_deg)
    sub = {sk.Q1: sk.q_from_piston(pistons[0]), sk.Q2: sk.q_from_piston(pistons[1]),
           sk.Q3: sk.q_from_piston(pistons[2])}
    scale = sk.singularity_scale()
    exprs = [e.subs(sub).subs(consts) for e in (fk.S, scale, fk.z_radicand, fk.x, fk.y)]
    exprs.append(_sqrt_of_nonnegative(fk.z.subs(sub).subs(consts)))
    fk_block = Block("fk_expr", "eq 13-19 (dependency-free x_p, y_p)",
                     "S, the singularity scale, the eq 19 radicand, then x_p, y_p, z_p", pistons, tuple(exprs))
    return ik_block, fk_block


def pneumatics_blocks(rig) -> list[Block]:
    return [*actuator_blocks(rig), *plant_blocks(rig)]


def flow_subsonic_block(rig) -> Block:
    """eq 21's subsonic branch, a block of its own (actuator_blocks; the reference plant's)."""
    named = named_constants(rig)
    consts = {s: v for s, v in pn.constants(rig).items() if s not in named}
    return Block("flow_subsonic_expr", "eq 21", "f~(pr), the subsonic branch (Cr < pr < 1)",
                 (pn.pr,), (pn.flow_subsonic(pn.pr).subs(consts),), returns=True)


def actuator_blocks(rig) -> list[Block]:
    """eq 20-30 of one actuator (tpm_flow_function, tpm_rpa_deriv, tpm_rpa_FG and the
    controller's model F, G); the reference evaluates these blocks too
    (tpmgen.reference.pneumatics)."""
    consts = pn.constants(rig)
    named = named_constants(rig)
    consts = {s: v for s, v in consts.items() if s not in named}
    F = sl.linearize(True).F.subs(consts)
    G = pn.branch_select(sl.linearize(True).G, sl.linearize(False).G).subs(consts)
    area = tuple(named.items())
    fg = Block("rpa_FG_expr", "eq 29-30 (derived by Lie derivatives)", "F, G", (*pn.STATE, pn.u), (F, G),
               constants=area)
    return [
        # The subsonic branch as a function of its own, called where it is needed: inside a
        # Piecewise it is evaluated only when taken, with its expm1 once.
        flow_subsonic_block(rig),
        Block("flow_expr", "eq 21", "f~(pr) with guards", (pn.pr,),
              (pn.opaque_subsonic(pn.flow_function(pn.pr)).subs(consts),)),
        Block("rpa_deriv_expr", "eq 20, 24", "x1', x2', P_a', P_b'", (*pn.STATE, pn.u),
              tuple(e.subs(consts) for e in pn.actuator_derivative()), constants=area),
        fg,
        *_fg_parts(fg),
    ]


def _fg_parts(fg: Block) -> tuple[Block, Block]:
    """F alone and G alone, each the temporaries of rpa_FG_expr's common-subexpression pass
    that it reads, in their order, and its output in them: the same operations as F and G of
    rpa_FG_expr, bit for bit. The controller takes F first and then G of the one valve branch
    the law's numerator selects, so the other branch's flow functions are not evaluated."""
    from tpmgen.model.block import block_cse

    temps, (F, G) = block_cse(fg.outputs)
    names = {s for s, _ in temps}

    def steps_of(expr):
        needed = sp.sympify(expr).free_symbols & names
        for sym, e in reversed(temps):
            if sym in needed:
                needed |= sp.sympify(e).free_symbols & names
        return tuple((sym, e) for sym, e in temps if sym in needed)

    def block(name, doc, expr):
        steps = steps_of(expr)
        used = set().union(sp.sympify(expr).free_symbols, *(sp.sympify(e).free_symbols for _, e in steps))
        # Only the inputs it reads (G does not read the velocity), in rpa_FG_expr's order.
        return Block(name, fg.equation, doc, tuple(s for s in fg.inputs if s in used), (expr,),
                     constants=fg.constants, steps=steps)

    return (block("rpa_F_expr", "F alone (rpa_FG_expr's operations)", F),
            block("rpa_G_expr", "G alone, of the valve branch u selects (rpa_FG_expr's operations): "
                  "x1, P_a, P_b, u", G))


# The simulated plant's runtime parameters (struct tpm_plant_params, fields named as the
# symbols): everything plant_derivative() uses except the gas (k, R and C0 from them), whose
# values set the flow function's exponents and stay baked in. Then two the templates use.
PLANT_PARAMETERS = (
    (pn.T_s, "K", "supply temperature (pneumatics.supply_temperature_k)"),
    (pn.T_a, "K", "chamber a temperature (pneumatics.chamber_temperature_k)"),
    (pn.T_b, "K", "chamber b temperature (pneumatics.chamber_temperature_k)"),
    (pn.C_d, "1", "discharge coefficient (pneumatics.discharge_coefficient)"),
    (pn.w, "m^2", "full-open orifice area (valve.full_open_area_m2)"),
    (pn.P_s, "Pa", "supply pressure, absolute (pneumatics.supply_pressure_pa)"),
    (pn.P_e, "Pa", "exhaust pressure, absolute (pneumatics.exhaust_pressure_pa)"),
    (pn.A, "m^2", "piston area (from pneumatics.bore_m)"),
    (pn.M, "kg", "moving mass (pneumatics.moving_mass_kg)"),
    (pn.K_f, "N s/m", "viscous friction (pneumatics.viscous_friction_n_s_per_m)"),
    (pn.K_c, "N", "Coulomb friction (pneumatics.coulomb_friction_n)"),
    (pn.K_s, "N", "static friction, breakaway (pneumatics.static_friction_n)"),
    (pn.l, "m", "stroke (geometry.stroke_m)"),
    (pn.Delta, "m", "dead volume as a length of bore (pneumatics.dead_length_m)"),
    (pn.V_min, "V", "lowest command voltage (valve.voltage_min_v)"),
    (pn.V_max, "V", "highest command voltage (valve.voltage_max_v)"),
    (pn.V_c, "V", "voltage that centres the spool (valve.voltage_centre_v)"),
    (pn.V_dz, "V", "dead-zone half-width (valve.dead_zone_v)"),
    (pn.tau_v, "s", "spool time constant (valve.time_constant_s)"),
    (pn.f_v, "Hz", "spool natural frequency (valve.natural_frequency_hz; 0: the first-order lag)"),
    (pn.zeta_v, "1", "spool damping ratio (valve.damping_ratio)"),
    (fr.v_stribeck, "m/s", "Stribeck velocity of the actuator being integrated (the plant sets it from v_s_a/b/c)"),
    (fr.seal_load, "N/Pa", "seal load of the actuator being integrated (the plant sets it from K_seal_a/b/c)"),
)
# Per axis (A, B, C) of the friction map (friction.*; tpmgen.symbolic.friction).
AXIS_SUFFIXES = ("a", "b", "c")
PLANT_AXIS_PARAMETERS = (
    ("v_s", "m/s", "Stribeck velocity (friction.stribeck_velocity_m_per_s; 0: off)"),
    ("K_seal", "N/Pa", "friction per Pa of summed chamber gauge pressure (friction.seal_load_n_per_pa; 0: off)"),
    ("friction_factor", "1", "factor on K_c, K_s and K_f (friction.axis_factor; 1: as given)"),
)
PLANT_EXTRA_PARAMETERS = (
    ("restitution", "1", "speed kept at an end stop (pneumatics.end_stop_restitution)"),
    ("pressure_noise_pa", "Pa", "pressure sensor noise, standard deviation (sensors.pressure_noise_std_pa)"),
    ("latency_s", "s", "loop latency, sensor sampling to valve actuation (plant.latency_s, plus the tubes' "
     "transport delay; 0: off)"),
    ("K_leak_ab", "kg/(s Pa)", "leakage across the piston (cylinder.piston_leak_kg_per_s_pa; 0: off)"),
    ("K_leak_e", "kg/(s Pa)", "leakage of each chamber to the atmosphere (cylinder.atmosphere_leak_kg_per_s_pa)"),
    ("encoder_jitter_m", "m", "encoder jitter, standard deviation (sensors.encoder_jitter_counts x resolution; 0: off)"),
    ("pressure_offset_pa", "Pa", "zero-point offset of the pressure readings (sensors.pressure_offset_pa; 0: off)"),
    ("K_leak_null", "kg/(s Pa)", "leakage of each spool land (valve.null_leakage_kg_per_s_pa; 0: off)"),
    ("G_reg", "kg/(s Pa)", "regulator and line conductance (supply.regulator_conductance_kg_per_s_pa; 0: ideal supply)"),
    ("V_line", "m^3", "supply line volume (supply.line_volume_m3)"),
    ("f_p", "Hz", "pressure sensors' first-order cut-off (sensors.pressure_bandwidth_hz; 0: off)"),
    ("sample_jitter_s", "s", "sampling instant jitter, standard deviation (sensors.sample_jitter_s; 0: off)"),
    ("m_carried", "kg", "platform plus payload carried by the links (platform.mass_kg + payload.mass_kg; 0: the "
     "actuators decoupled)"),
) + tuple((f"{name}_{axis}", unit, f"axis {axis.upper()}: {doc}")
          for name, unit, doc in PLANT_AXIS_PARAMETERS for axis in AXIS_SUFFIXES)
MAX_LATENCY_S = 0.1     # the longest loop latency the plant's command queue holds (plant.latency_s's range)
PLANT_BAKED = (pn.k, pn.R_gas, pn.C0_SYMBOL)


def plant_parameter_values(rig) -> dict[str, float]:
    """tpm_plant_params of a rig, by field name."""
    consts = {**pn.constants(rig), fr.v_stribeck: rig.friction.stribeck_velocity_m_per_s[0],
              fr.seal_load: rig.friction.seal_load_n_per_pa[0]}     # axis A's until the plant sets them
    values = {sym.name: float(consts[sym]) for sym, _, _ in PLANT_PARAMETERS}
    values["restitution"] = float(rig.pneumatics.end_stop_restitution)
    values["pressure_noise_pa"] = float(rig.sensors.pressure_noise_std_pa)
    values["latency_s"] = float(rig.plant.latency_s)
    if rig.tubes.length_m > 0.0:      # the lines' volume and sound travel time (tpmgen.symbolic.tubes)
        values["Delta"], delay = tubes.plant_values(rig)
        values["latency_s"] = values["latency_s"] + delay
    values["K_leak_ab"] = float(rig.cylinder.piston_leak_kg_per_s_pa)
    values["K_leak_e"] = float(rig.cylinder.atmosphere_leak_kg_per_s_pa)
    values["encoder_jitter_m"] = float(rig.sensors.encoder_jitter_counts) * float(rig.sensors.encoder_resolution_m)
    values["pressure_offset_pa"] = float(rig.sensors.pressure_offset_pa)
    values["K_leak_null"] = float(rig.valve.null_leakage_kg_per_s_pa)
    values["G_reg"] = float(rig.supply.regulator_conductance_kg_per_s_pa)
    values["V_line"] = float(rig.supply.line_volume_m3)
    values["f_p"] = float(rig.sensors.pressure_bandwidth_hz)
    values["sample_jitter_s"] = float(rig.sensors.sample_jitter_s)
    values["m_carried"] = sc.carried_mass_kg(rig)
    fric = rig.friction
    for i, axis in enumerate(AXIS_SUFFIXES):
        values[f"v_s_{axis}"] = float(fric.stribeck_velocity_m_per_s[i])
        values[f"K_seal_{axis}"] = float(fric.seal_load_n_per_pa[i])
        values[f"friction_factor_{axis}"] = float(fric.axis_factor[i])
    return values


def command_queue_length(rig) -> int:
    """Commands the plant keeps for its latency: the whole control periods of MAX_LATENCY_S,
    plus the one being replaced and the one replacing it."""
    import math

    return int(math.floor(MAX_LATENCY_S * rig.sampling.control_rate_hz + 1e-9)) + 2


def plant_blocks(rig) -> list[Block]:
    """The fixed-step plant's formulas (tpmgen.model.plant), with its physical parameters
    as inputs (the template passes the fields of tpm_plant_params) and the gas baked in."""
    consts = pn.constants(rig)
    baked = {s: consts[s] for s in PLANT_BAKED}
    # The subsonic flow called (flow_subsonic_expr, which shares its expm1), not printed inline.
    rates = tuple(pn.opaque_subsonic(e).subs(baked) for e in rp.mode_derivative())
    used = set().union(*(e.free_symbols for e in rates))
    params = tuple(sym for sym, _, _ in PLANT_PARAMETERS if sym in used)   # K_s: only the stick test
    dead_zone_params = (pn.V_dz, pn.V_max, pn.V_c, pn.V_min)
    return [
        Block("plant_mode_rates_expr", "eq 20, 24, spool lag and dead zone",
              "x1', x2', P_a', P_b', s_v', ds_v' in friction mode sigma (+-1 moving, 0 stuck)",
              (*pn.PLANT_STATE, pn.volts, rp.SIGMA, *params), rates, cse=False),
        Block("plant_net_force_expr", "eq 24, twin friction map",
              "x2' in friction mode sigma alone (plant_mode_rates_expr's, the same expression): with a unit mass "
              "the net force, all the coupled holding forces need of a slider's rates",
              tuple(sym for sym in (*pn.PLANT_STATE, rp.SIGMA, *params) if sym in rates[1].free_symbols),
              (rates[1],), cse=False),
        Block("plant_stick_expr", "eq 24, twin friction map",
              "K_s + K_seal (P_a + P_b - 2 P_e) - |A (P_a - P_b)| (stuck while >= 0), then the breakaway direction",
              (pn.x3, pn.x4, pn.A, pn.K_s, fr.seal_load, pn.P_e), (fr.stick_margin(), rp.breakaway_direction())),
        Block("plant_stop_margin_expr", "eq 24 at an end stop, twin friction map",
              "K_s + K_seal (P_a + P_b - 2 P_e) - d A (P_a - P_b): a piston at rest against the stop on side d "
              "(+1 lower, -1 upper) stays while >= 0",
              (pn.x3, pn.x4, pn.A, pn.K_s, fr.seal_load, pn.P_e, fr.stop_side), (fr.stop_margin(),)),
        Block("plant_stop_gap_expr", "end stops", "the distance to the end stop a piston moving in sigma moves towards",
              (pn.x1, pn.l, rp.SIGMA), (rp.stop_gap(),)),
        Block("plant_dead_zone_edges_expr", "valve dead zone", "s_v - d and s_v + d: the opening's kinks",
              (pn.spool, *dead_zone_params), rp.dead_zone_edges()),
        Block("plant_spool_edges_along_expr", "valve dead zone",
              "the dead-zone edges at the spool an RK4 step of length h gives, then their slopes in h",
              (rp.STEP, pn.spool, rp.SPOOL_RATE, rp.SPOOL_ACCELERATION, pn.tau_v, pn.f_v, pn.zeta_v,
               *dead_zone_params), rp.spool_edges_along_step()),
        Block("plant_rest_pressure_expr", "", "chamber pressure of the plant at rest",
              (pn.P_s, pn.P_e), (rp.REST_PRESSURE,)),
        Block("plant_leak_rates_expr", "twin: cylinder leakage",
              "P_a', P_b' of the seals' laminar leakage (added to the mode rates)",
              (pn.x1, pn.x3, pn.x4, tw.leak_piston, tw.leak_atmosphere, tw.leak_null, pn.T_a, pn.T_b, pn.A, pn.l,
               pn.Delta, pn.P_e, pn.P_s),
              tuple(e.subs(baked) for e in tw.leakage_rates())),
        Block("plant_supply_flow_expr", "eq 21-23, twin: supply droop",
              "mass flow one valve draws from the supply (open path and the lands' null leakage)",
              (pn.x3, pn.x4, pn.spool, pn.P_s, pn.T_s, pn.C_d, pn.w, tw.leak_null, *dead_zone_params),
              (pn.opaque_subsonic(sup.supply_flow()).subs(baked),), cse=False),
        Block("plant_supply_update_expr", "twin: supply droop",
              "the supply pressure after a step h at a constant draw (the regulator's ODE solved exactly)",
              (sup.line_pressure, sup.draw, pn.P_s, sup.conductance, sup.line_volume, pn.T_s, sup.step),
              (sup.supply_update().subs(baked),)),
        Block("plant_supply_ramp_update_expr", "twin: supply droop",
              "the supply pressure after a step h at a draw linear in time from its start's to its end's "
              "(the regulator's ODE solved exactly)",
              (sup.line_pressure, sup.draw, sup.draw_end, pn.P_s, sup.conductance, sup.line_volume, pn.T_s, sup.step),
              (sup.supply_ramp_update().subs(baked),)),
        Block("plant_sensor_filter_expr", "twin: pressure sensor bandwidth",
              "the pressure sensor's first-order lag after a sub-step h (its input the chamber pressure, linear "
              "over the sub-step)",
              (sdyn.filtered, sdyn.chamber_start, sdyn.chamber, sdyn.bandwidth, sdyn.step), (sdyn.filter_update(),)),
        Block("plant_sample_lag_expr", "twin: sample-timing jitter",
              "whole plant sub-steps the sensors are read early, from a standard normal",
              (sdyn.normal, sdyn.jitter, sdyn.step, sdyn.substeps), (sdyn.sample_lag(),)),
        Block("plant_latency_split_expr", "twin: loop latency",
              "the latency in plant steps: whole steps, then the fraction of one (near-whole delays snapped)",
              (tw.latency, tw.substep, tw.tolerance), tw.latency_split()),
        coupled_accelerations_block(rig),
        Block("plant_coupled_stick_expr", "eq 24 coupled, twin friction map",
              "F_S - |F_hold| (a coupled slider at rest sticks while >= 0), then the breakaway direction",
              (pn.x3, pn.x4, sc.holding_force, pn.K_s, fr.seal_load, pn.P_e),
              (sc.stick_margin(), sc.breakaway_direction())),
        Block("plant_coupled_stop_margin_expr", "eq 24 coupled at an end stop, twin friction map",
              "F_S - d F_hold: a coupled slider at rest against the stop on side d stays while >= 0",
              (pn.x3, pn.x4, sc.holding_force, pn.K_s, fr.seal_load, pn.P_e, fr.stop_side), (sc.stop_margin(),)),
    ]


def coupled_accelerations_block(rig) -> Block:
    """The mechanism coupling (tpmgen.symbolic.coupling): the three sliders' accelerations
    from one 3x3 solve, then the forces stuck sliders' friction holds; printed step by step
    (the symbolic layer's named steps), a function of its own (its frame apart from the caller's)."""
    steps, outputs, inputs = sc.plant_steps(rig)
    return Block("plant_coupled_accelerations_expr", "twin: mechanism coupling (Jacobian, gravity)",
                 "q1'', q2'', q3'' of the coupled sliders, then the holding force of each (meaningful when stuck)",
                 inputs, outputs, inline=False, steps=tuple(steps))


def sensor_blocks(rig) -> list[Block]:
    consts = ss.constants(rig)
    return [
        Block("encoder_expr", "section 2 (1 um encoders)", "encoder reading: x rounded to the resolution",
              (ss.position,), (ss.encoder_reading().subs(consts),)),
        Block("pressure_expr", "section 2 (pressure sensors)", "pressure reading: rounded to the conversion step",
              (ss.pressure,), (ss.pressure_reading().subs(consts),)),
        Block("normal_pair_expr", "", "Box-Muller: two standard normal samples from two uniforms",
              (ss.uniform_1, ss.uniform_2), ss.box_muller()),
    ]


def controller_step_blocks(rig) -> list[StepBlock]:
    """Every per-step formula of the controllers (tpmgen.symbolic.controller), by name."""
    from tpmgen.symbolic import controller as sc

    derived = sc.derived_gains(rig.controller.ait2fc.rules)
    out = []
    from tpmgen.symbolic.supervisor import supervisor_formulas

    for name, f in sorted({**sc.controller_formulas(rig), **supervisor_formulas(rig)}.items()):
        out.append(StepBlock(f.name, f.equation, f.doc, f.inputs, f.gains, f.steps, f.outputs, f.constants,
                             derived))
    # The derived values themselves, computed by tpm_controller_init (printed without hoisting).
    targets = tuple(sp.Symbol(n) for n, _ in derived)
    exprs = [ex for _, ex in derived]
    free = set().union(*(ex.free_symbols for ex in exprs))
    consts = sc.rig_constants(rig)
    gains = tuple(sorted((s for s in free if s not in consts), key=lambda s: s.name))
    out.append(StepBlock("derived_gains", "eq 38, 48, 49, 53 and others",
                         "gain-only sub-expressions of the step formulas, computed once per set of gains",
                         (), gains, tuple(zip(targets, exprs)), targets,
                         tuple((c, float(v)) for c, v in consts.items() if c in free)))
    return out


def controller_constants(rig) -> dict:
    """Numbers the controller templates need: rule count, centres, initial shape."""
    from tpmgen.symbolic import controller as sc
    from tpmgen.symbolic import fuzzy as sf

    from tpmgen.controller_config import rule_base

    a = rig.controller.ait2fc
    rb = rule_base(a)
    gains = sc.gain_values(rig)
    own = {}
    if rb.own:
        # A rule base of its own: per-rule centres and width and height factors.
        own = {"centres": list(rb.centres), "own_layout": True, "upper_factors": list(rb.upper_factors),
               "lower_factors": list(rb.lower_factors), "height_factors": list(rb.height_factors)}
    return {
        "n_rules": a.rules,
        "membership": a.membership,
        "centres": [float(c) for c in sf.rule_centres(a.rules)],
        **own,
        "gains": [{"name": g.name, "value": float(v), "key": sc.GAIN_KEYS.get(g.name, "")}
                  for g, v in gains.items()],
        "smc_estimate": [{"shared": a.name, "own": b.name} for a, b in sc.SMC_ESTIMATE.items()],
        "smooth_own": [{"shared": a.name, "own": b.name} for a, b in sc.SMOOTH_OWN.items()],
    }


def trajectory_blocks(rig) -> list[Block]:
    """The on-target quintic segment (tpmgen.symbolic.trajectory); rig-independent."""
    from tpmgen.symbolic import stop_ramp as sr
    from tpmgen.symbolic import trajectory as st

    del rig
    steps, outputs = st.segment_steps()
    return [Block("quintic_segment_expr", "section 6 (quintic time scaling)",
                  "p, v, a, j (x, y, z each) at t on the segment p0 -> p0 + d of duration T, in the "
                  "normalised time t / T (no libm call)", st.SEGMENT_INPUTS, outputs, steps=steps),
            Block("stop_ramp_expr", "STOP (docs/protocol.md): the planned stop",
                  "p, v, a, j (x, y, z each) at t on the stop ramp p0 + sigma(t) d of duration D (a quartic "
                  "sigma from sigma_0, sigma_1, sigma_2 to rest)", sr.RAMP_INPUTS, sr.ramp_state())]


def all_blocks(rig) -> list[Block]:
    return list(_all_blocks(rig))


@functools.lru_cache(maxsize=8)
def _all_blocks(rig) -> tuple[Block, ...]:
    # Seconds of sympy per rig; generate and check in one process build them once.
    return (*kinematics_blocks(rig), *pneumatics_blocks(rig), *sensor_blocks(rig), *trajectory_blocks(rig))


# Constants derived from the rig, computed once (tpmgen.config.Rig) and named in the C: (macro,
# unit, doc, the symbols that stand for it in the formulas, the gains whose default it is).
NAMED_CONSTANTS = (
    ("TPM_BORE_AREA_M2", "m^2", "piston area, pi bore^2 / 4 (pneumatics.bore_m)", ("A", "A_piston"),
     ("area_est",)),
)


def named_constant_values(rig) -> dict[str, float]:
    """The value of each NAMED_CONSTANTS macro for a rig."""
    return {"TPM_BORE_AREA_M2": rig.piston_area_m2}


def named_constants(rig) -> dict[sp.Symbol, float]:
    """pneumatics' symbols that the blocks keep, to print as NAMED_CONSTANTS macros."""
    values = named_constant_values(rig)
    return {pn.A: values["TPM_BORE_AREA_M2"]}


def constant_macros() -> dict[str, str]:
    """Symbol or gain name -> the macro that names its value in the C."""
    out = {}
    for macro, _, _, symbols, gains in NAMED_CONSTANTS:
        out.update({n: macro for n in (*symbols, *gains)})
    return out


def reach_bound_m(rig) -> float:
    """A bound on |x|, |y| and |z| of every reachable platform centre, with a factor 2 to spare:
    joint A_i lies at D_i = joint_offset + x1_i <= joint_offset + l from the base centre, B_i at
    R1 from A_i, the centre at R2 from B_i, so |p| <= joint_offset + l + R1 + R2."""
    g = rig.geometry
    return 2.0 * (g.joint_offset_m + g.stroke_m + g.link_length_m + g.platform_radius_m)


# tpm_ik_rates' input bounds (tpmgen.reference.ik_rates, templates/tpm_kinematics.c.j2): the
# rates of a quintic segment peak at 15/8 d/T, 10/sqrt(3) d/T^2 and 60 d/T^3 (d the displacement,
# T the duration); the motion queue's segments have |d| <= 2 TPM_REACH_M per coordinate and
# T >= one control period, so none asks for rates beyond these peaks, and IK_RATES_SPARE
# leaves room above them. Rates beyond the bounds are refused (TPM_E_RANGE) before any product
# of them is formed; a planned stop whose quartic asks for more is refused like any other
# input, and the planner (the firmware's and its Python model, tpmgen.protocol) tries a longer
# stop.
IK_RATES_SPARE = 4.0
QUINTIC_PEAKS = (15.0 / 8.0, 10.0 / 3.0 ** 0.5, 60.0)
# The margin on r = sqrt(U^2 - V) below which a pose counts as the workspace's edge
# (TPM_E_UNREACHABLE): the rates divide by up to r^5; at r = 1 mm a joint rate is about 1000
# times the Cartesian rate times the lever, far beyond the supervisor's reference limits.
IK_RATES_ROOT_MIN_M = 1e-3


def ik_rates_bounds(rig) -> tuple[float, float, float]:
    """The largest |v|, |a|, |j| per coordinate (m/s, m/s^2, m/s^3) tpm_ik_rates accepts."""
    d = 2.0 * reach_bound_m(rig)
    T = rig.control_period_s
    return tuple(IK_RATES_SPARE * c * d / T**k for k, c in enumerate(QUINTIC_PEAKS, 1))


# A STOP's planned stop starts from the executing quintic's path fraction s, rate s' and
# acceleration s'' (the stop planner projects the segment's state on its displacement): s in
# [0, 1], |s'| <= 15/8 / T and |s''| <= 10/sqrt(3) / T^2 for a duration T of at least one
# period. tpm__ramp_state refuses a ramp whose sigma is beyond RAMP_SIGMA_SPARE times these (a
# corrupted struct: the rounding of the projection is below one in s, far below the spare),
# so that the quartic's arithmetic stays finite for every state it accepts.
RAMP_SIGMA_SPARE = 16.0


def stop_ramp_sigma_bounds(rig) -> tuple[float, float, float]:
    """The largest |sigma_0|, |sigma_1| (1/s), |sigma_2| (1/s^2) a planned stop may start from."""
    T = rig.control_period_s
    return (RAMP_SIGMA_SPARE, RAMP_SIGMA_SPARE * QUINTIC_PEAKS[0] / T, RAMP_SIGMA_SPARE * QUINTIC_PEAKS[1] / T**2)


def ik_rates_disc_min_m2() -> float:
    """The smallest U^2 - V tpm_ik_rates accepts: IK_RATES_ROOT_MIN_M squared."""
    return IK_RATES_ROOT_MIN_M ** 2


def consequent_bound() -> float:
    """The largest |consequent end point| of a rule: the controller projects every consequent
    onto [-alpha_max, alpha_max], and alpha_max is at most the upper end of its range in the
    gains table; tpm_it2_reduce and Reference.it2_reduce reject a consequent beyond it."""
    from tpmgen.symbolic.controller import GAIN_RANGES

    return float(GAIN_RANGES["alpha_max"][1])


# The Karnik-Mendel denominator below which its sums are not divided (templates/tpm_km.j2,
# tpmgen.reference.fuzzy): 2^-100, a normal number in float too. Every sum KM divides is at
# most n_rules * consequent_bound() in magnitude (a weight is a grade, <= 1) and every weight it
# divides is <= 1, so no quotient by a larger denominator exceeds n_rules * consequent_bound()
# * 2^100, which km_den_min checks is below FLT_MAX: Frama-C Eva then proves the divisions
# finite (docs/proof.md). A lower-membership sum this small stands for no weight at all.
KM_DEN_MIN = 2.0 ** -100


def km_den_min(n_rules: int) -> float:
    """KM_DEN_MIN, after the check that no quotient by a larger denominator overflows float."""
    import numpy as np

    if n_rules * consequent_bound() / KM_DEN_MIN >= float(np.finfo(np.float32).max) / 2:
        raise ValueError(f"{n_rules} rules with consequents up to {consequent_bound()}: the Karnik-Mendel "
                         f"quotients could overflow float above the denominator {KM_DEN_MIN!r}")
    return KM_DEN_MIN


def constants_for_header(rig, precision: str = "double") -> list[tuple[str, float, str, str]]:
    """Rig constants the templates need as numbers: (macro, value, unit, doc); a value that is a
    string is the macro it equals."""
    values = named_constant_values(rig)
    return [
        *((macro, values[macro], unit, doc) for macro, unit, doc, _, _ in NAMED_CONSTANTS),
        ("TPM_STROKE_M", rig.geometry.stroke_m, "m", "usable stroke of each actuator"),
        ("TPM_REACH_M", reach_bound_m(rig), "m", "no reachable pose has a coordinate beyond this "
         "(twice D + l + R1 + R2): tpm_ik rejects one before its arithmetic"),
        *((f"TPM_IK_RATES_{name}_MAX", value, unit, f"largest |{what}| per coordinate tpm_ik_rates accepts "
           "(tpmgen.model.formulas.ik_rates_bounds)")
          for name, what, unit, value in zip(("V", "A", "J"), ("velocity", "acceleration", "jerk"),
                                             ("m/s", "m/s^2", "m/s^3"), ik_rates_bounds(rig))),
        *((f"TPM_RAMP_SIGMA_{k}_MAX", value, unit, f"largest |sigma_{k}| a planned stop starts from "
           "(tpmgen.model.formulas.stop_ramp_sigma_bounds)")
          for k, unit, value in zip(range(3), ("1", "1/s", "1/s^2"), stop_ramp_sigma_bounds(rig))),
        ("TPM_IK_RATES_DISC_MIN", ik_rates_disc_min_m2(), "m^2", "smallest U^2 - V tpm_ik_rates accepts: "
         "nearer the workspace's edge its rates grow without bound"),
        ("TPM_CONSEQUENT_MAX", consequent_bound(), "1", "largest |consequent| tpm_it2_reduce accepts: the "
         "upper end of the gains table's range of alpha_max, the controller's projection bound"),
        ("TPM_KM_DEN_MIN", km_den_min(rig.controller.ait2fc.rules), "1", "Karnik-Mendel denominator "
         "below which the type reduction divides nothing (tpmgen.model.formulas.KM_DEN_MIN)"),
        ("TPM_CONTROL_RATE_HZ", rig.sampling.control_rate_hz, "Hz", "controller sample rate"),
        ("TPM_CONTROL_PERIOD_S", rig.control_period_s, "s", "controller sample period"),
        ("TPM_PLANT_STEP_S", rig.control_period_s / rig.sampling.plant_substeps, "s", "plant RK4 step"),
        ("TPM_ENCODER_RESOLUTION_M", rig.sensors.encoder_resolution_m, "m", "encoder quantum"),
        *plant_default_constants(rig, precision),
        ("TPM_VOLTAGE_MIN_V", rig.valve.voltage_min_v, "V", "lowest command voltage"),
        ("TPM_VOLTAGE_MAX_V", rig.valve.voltage_max_v, "V", "highest command voltage"),
        ("TPM_VOLTAGE_CENTRE_V", rig.valve.voltage_centre_v, "V", "valve closed"),
        ("TPM_SINGULAR_RELATIVE_TOLERANCE", SINGULAR_RELATIVE_TOLERANCE, "1", "|S| below this times sum Q^2 is singular"),
    ]


def plant_default_constants(rig, precision: str = "double") -> list[tuple[str, float, str, str]]:
    """TPM_PLANT_<FIELD>: the rig's tpm_plant_params (tpm_plant_params_default), and the
    event search's tolerance (tpmgen.model.plant.event_time_tolerance for the precision)."""

    units = {sym.name: (unit, doc) for sym, unit, doc in PLANT_PARAMETERS}
    units.update({name: (unit, doc) for name, unit, doc in PLANT_EXTRA_PARAMETERS})
    macros = constant_macros()
    out = [(f"TPM_PLANT_{name.upper()}", macros.get(name, value), *units[name])
           for name, value in plant_parameter_values(rig).items()]
    out.append(("TPM_PLANT_MAX_LATENCY_S", MAX_LATENCY_S, "s", "longest loop latency the command queue holds"))
    out.append(("TPM_PLANT_EVENT_TOLERANCE", event_time_tolerance(precision), "1",
                "event bracket width as a fraction of the step"))
    return out


def _plant_limits() -> tuple[int, int]:

    return MAX_EVENTS, EVENT_ITERATIONS


def integer_constants(rig) -> list[tuple[str, int, str]]:
    return [
        ("TPM_N_ACTUATORS", 3, "actuators"),
        ("TPM_N_PLANT_STATES", 6, "states per simulated actuator"),
        ("TPM_N_RULES", rig.controller.ait2fc.rules, "rules of the AIT2FC (eq 37)"),
        ("TPM_PLANT_SUBSTEPS", rig.sampling.plant_substeps, "plant steps per control period"),
        ("TPM_PLANT_MAX_EVENTS", _plant_limits()[0], "located plant events per actuator and step, at most"),
        ("TPM_PLANT_EVENT_ITERATIONS", _plant_limits()[1], "regula falsi steps per plant event, at most"),
        ("TPM_PLANT_COMMAND_QUEUE", command_queue_length(rig), "commands the plant's latency queue holds"),
        ("TPM_PLANT_COUPLED_WORK", rp.COUPLED_WORK_STATES, "three-actuator states of the coupled plant's scratch"),
    ]

