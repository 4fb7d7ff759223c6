"""The formula blocks of the firmware for one rig, taken from the symbolic layer."""

from __future__ import annotations

import sympy as sp

from tpmgen.codegen.blocks import Block, StepBlock
from tpmgen.symbolic import kinematics as sk
from tpmgen.symbolic import linearization as sl
from tpmgen.symbolic import pneumatics as pn
from tpmgen.symbolic import sensors as ss


def kinematics_blocks(rig) -> list[Block]:
    g = rig.geometry
    consts = sk.constants(rig)
    ik = sk.inverse(g.actuator_angles_deg)
    out = [Block("ik_expr", "eq 6-9", "U_i^2 - V_i (reachable when >= 0) and piston positions x1_i = D_i - offset",
                 sk.POSE, tuple(e.subs(consts) for e in (*ik.discriminant, *ik.x1)))]
    rates = sk.inverse_rates(g.actuator_angles_deg)
    # Inputs ordered p, v, a, j (x, y, z each).
    ordered = (*sk.POSE, *(sk.pose_rates[c][0] for c in range(3)), *(sk.pose_rates[c][1] for c in range(3)),
               *(sk.pose_rates[c][2] for c in range(3)))
    # One block per actuator: the three share few subexpressions, and separate blocks keep
    # the temporaries (and the stack frame) of one actuator at a time.
    for i, per_actuator in enumerate(rates):
        exprs = (ik.discriminant[i].subs(consts), *(e.subs(consts) for e in per_actuator))
        out.append(Block(f"ik_rates_expr_{i + 1}", "eq 9 and its time derivatives",
                         f"actuator {i + 1}: U^2 - V, then x1 and its first three rates", ordered, exprs,
                         inline=False))
    pistons = sp.symbols("q1 q2 q3", real=True)
    fk = sk.forward()
    sub = {sk.Q1: sk.q_from_piston(pistons[0]), sk.Q2: sk.q_from_piston(pistons[1]),
           sk.Q3: sk.q_from_piston(pistons[2])}
    theta0 = sp.rad(sp.nsimplify(sk.rotation_offset_deg(g.actuator_angles_deg)))
    xw = sp.cos(theta0) * fk.x - sp.sin(theta0) * fk.y
    yw = sp.sin(theta0) * fk.x + sp.cos(theta0) * fk.y
    scale = sk.singularity_scale()
    exprs = [e.subs(sub).subs(consts) for e in (fk.S, scale, fk.z_radicand, xw, yw, fk.z)]
    out.append(Block("fk_expr", "eq 13-19 (dependency-free x_p, y_p)",
                     "S, the singularity scale, the eq 19 radicand, then x_p, y_p, z_p", pistons, tuple(exprs)))
    return out


def pneumatics_blocks(rig) -> list[Block]:
    consts = pn.constants(rig)
    F = sl.linearize(True).F.subs(consts)
    G = pn.branch_select(sl.linearize(True).G, sl.linearize(False).G).subs(consts)
    return [
        Block("flow_expr", "eq 21", "f~(pr) with guards", (pn.pr,), (pn.flow_function(pn.pr).subs(consts),)),
        Block("rpa_deriv_expr", "eq 20, 24", "x1', x2', P_a', P_b'", (*pn.STATE, pn.u),
              tuple(e.subs(consts) for e in pn.actuator_derivative())),
        Block("rpa_FG_expr", "eq 29-30 (derived by Lie derivatives)", "F, G", (*pn.STATE, pn.u), (F, G)),
        Block("plant_rates_expr", "eq 20, 24, spool lag and dead zone",
              "x1', x2', P_a', P_b', s_v' of the simulated actuator", (*pn.PLANT_STATE, pn.volts),
              tuple(e.subs(consts) for e in pn.plant_derivative())),
        Block("stick_margin_expr", "eq 24", "K_s - |A (P_a - P_b)|: the piston sticks when >= 0",
              (pn.x3, pn.x4), (pn.stick_margin().subs(consts),)),
    ]


def sensor_blocks(rig) -> list[Block]:
    consts = ss.constants(rig)
    return [
        Block("encoder_expr", "section 2 (1 um encoders)", "encoder reading: x rounded to the resolution",
              (ss.position,), (ss.encoder_reading().subs(consts),)),
        Block("normal_pair_expr", "", "Box-Muller: two standard normal samples from two uniforms",
              (ss.uniform_1, ss.uniform_2), ss.box_muller()),
    ]


def controller_step_blocks(rig) -> list[StepBlock]:
    """Every per-step formula of the controllers (tpmgen.symbolic.controller), by name."""
    from tpmgen.symbolic import controller as sc

    out = []
    for name, f in sorted(sc.controller_formulas(rig).items()):
        out.append(StepBlock(f.name, f.equation, f.doc, f.inputs, f.gains, f.steps, f.outputs, f.constants))
    return out


def controller_constants(rig) -> dict:
    """Numbers the controller templates need: rule count, centres, initial shape."""
    from tpmgen.symbolic import controller as sc
    from tpmgen.symbolic import fuzzy as sf

    a = rig.controller.ait2fc
    gains = sc.gain_values(rig)
    return {
        "n_rules": a.rules,
        "membership": a.membership,
        "centres": [float(c) for c in sf.rule_centres(a.rules)],
        "gains": [{"name": g.name, "value": float(v), "key": sc.GAIN_KEYS.get(g.name, "")}
                  for g, v in gains.items()],
    }


def trajectory_blocks(rig) -> list[Block]:
    """The on-target quintic segment (tpmgen.symbolic.trajectory); rig-independent."""
    from tpmgen.symbolic import trajectory as st

    del rig
    return [Block("quintic_segment_expr", "section 6 (quintic time scaling)",
                  "p, v, a, j (x, y, z each) at t on the segment p0 -> p0 + d of duration T",
                  st.SEGMENT_INPUTS, st.segment_state())]


def all_blocks(rig) -> list[Block]:
    return [*kinematics_blocks(rig), *pneumatics_blocks(rig), *sensor_blocks(rig), *trajectory_blocks(rig)]


def constants_for_header(rig) -> list[tuple[str, float, str, str]]:
    """Rig constants the templates need as numbers: (macro, value, unit, doc)."""
    from tpmgen.reference.kinematics import SINGULAR_RELATIVE_TOLERANCE
    from tpmgen.reference.plant import initial_state

    p0 = float(initial_state(rig, [0.0, 0.0, 0.0])[0, 2])
    return [
        ("TPM_STROKE_M", rig.geometry.stroke_m, "m", "usable stroke of each actuator"),
        ("TPM_CONTROL_RATE_HZ", rig.sampling.control_rate_hz, "Hz", "controller sample rate"),
        ("TPM_CONTROL_PERIOD_S", rig.control_period_s, "s", "controller sample period"),
        ("TPM_PLANT_STEP_S", rig.control_period_s / rig.sampling.plant_substeps, "s", "plant RK4 step"),
        ("TPM_ENCODER_RESOLUTION_M", rig.sensors.encoder_resolution_m, "m", "encoder quantum"),
        ("TPM_PRESSURE_NOISE_STD_PA", rig.sensors.pressure_noise_std_pa, "Pa", "pressure sensor noise"),
        ("TPM_END_STOP_RESTITUTION", rig.pneumatics.end_stop_restitution, "1", "speed kept at an end stop"),
        ("TPM_INITIAL_PRESSURE_PA", p0, "Pa", "chamber pressure of the plant at rest"),
        ("TPM_VOLTAGE_MIN_V", rig.valve.voltage_min_v, "V", "lowest command voltage"),
        ("TPM_VOLTAGE_MAX_V", rig.valve.voltage_max_v, "V", "highest command voltage"),
        ("TPM_VOLTAGE_CENTRE_V", rig.valve.voltage_centre_v, "V", "valve closed"),
        ("TPM_SINGULAR_RELATIVE_TOLERANCE", SINGULAR_RELATIVE_TOLERANCE, "1", "|S| below this times sum Q^2 is singular"),
    ]


def integer_constants(rig) -> list[tuple[str, int, str]]:
    return [
        ("TPM_N_ACTUATORS", 3, "actuators"),
        ("TPM_N_PLANT_STATES", 5, "states per simulated actuator"),
        ("TPM_N_RULES", rig.controller.ait2fc.rules, "rules of the AIT2FC (eq 37)"),
        ("TPM_PLANT_SUBSTEPS", rig.sampling.plant_substeps, "plant steps per control period"),
    ]

