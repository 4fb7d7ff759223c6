"""`tpmgen rig show`: a rig's values with units, and the quantities derived from them."""

from __future__ import annotations

import math

import numpy as np
import sympy as sp

from tpmgen.config import Rig, iter_fields
from tpmgen.output import table


def natural_frequency_hz(rig, position_m: float | None = None) -> float:
    """Pneumatic natural frequency: eigenvalues of the linearised model (eq 26, u = 0) at rest
    at ``position_m`` (default mid-stroke) with both chambers at the mean of P_s and P_e."""
    from tpmgen.symbolic import pneumatics as pn

    consts = pn.constants(rig)
    f = sp.Matrix(pn.actuator(True).f).subs(consts)
    J = f.jacobian(sp.Matrix(pn.STATE))
    x1 = rig.geometry.stroke_m / 2 if position_m is None else position_m
    p0 = 0.5 * (rig.pneumatics.supply_pressure_pa + rig.pneumatics.exhaust_pressure_pa)
    Jn = np.array(J.subs({pn.x1: x1, pn.x2: 0.0, pn.x3: p0, pn.x4: p0}).evalf(), dtype=float)
    eig = np.linalg.eigvals(Jn)
    return float(np.max(np.abs(eig))) / (2 * math.pi)


def full_open_speed_m_per_s(rig) -> float:
    """Steady no-load piston speed with the valve fully open (u = 1) at mid-stroke: the root
    of eq 20's x2', P_a', P_b' = 0, by Newton's method with a finite-difference Jacobian."""
    from tpmgen.reference.pneumatics import pneumatics

    model = pneumatics(rig)
    x1 = rig.geometry.stroke_m / 2
    ps, pe = rig.pneumatics.supply_pressure_pa, rig.pneumatics.exhaust_pressure_pa
    scale = np.array([1.0, ps, ps])

    def residual(z):
        v, pa, pb = z * scale
        d = model.rpa_deriv([x1, v, pa, pb], 1.0)
        return d[1:] / np.array([1.0, ps * 100, ps * 100])

    z = np.array([1.0, 0.8, 0.3])
    for _ in range(60):
        r = residual(z)
        J = np.empty((3, 3))
        for j in range(3):
            dz = np.zeros(3)
            dz[j] = 1e-7
            J[:, j] = (residual(z + dz) - r) / 1e-7
        step = np.linalg.solve(J, -r)
        z = z + step
        z[1:] = np.clip(z[1:], pe / ps, 1.0)
        if np.max(np.abs(step)) < 1e-12:
            break
    return float(z[0] * scale[0])


def derived(rig: Rig) -> dict:
    from tpmgen.reference.kinematics import kinematics
    from tpmgen.symbolic import linearization as sl
    from tpmgen.symbolic import pneumatics as pn

    k = rig.pneumatics.specific_heat_ratio
    C0, Cr, Ck = (float(v.subs({pn.k: k, pn.R_gas: rig.pneumatics.gas_constant_j_per_kg_k}))
                  for v in pn.flow_constants(sp.Float(k)))
    # The envelope the controller uses (its [controller.stfsmc] table), so that rig show
    # prints the M0, M2 the firmware gets.
    st = rig.controller.stfsmc
    envelope = {}
    if hasattr(st, "envelope_speed_max_m_per_s"):
        envelope = dict(speed_max_m_per_s=st.envelope_speed_max_m_per_s,
                        pressure_margin=st.envelope_pressure_margin)
    bounds = sl.gain_bounds(rig, **envelope)
    home = kinematics(rig).ik(np.asarray(rig.geometry.home_m))
    return {
        "piston_area_m2": rig.piston_area_m2,
        "flow_constant_C0_s_sqrtK_per_m": C0,
        "critical_pressure_ratio_Cr": Cr,
        "flow_constant_Ck": Ck,
        "effective_valve_area_m2": rig.pneumatics.discharge_coefficient * rig.valve.full_open_area_m2,
        "natural_frequency_mid_stroke_hz": natural_frequency_hz(rig),
        "full_open_no_load_speed_m_per_s": full_open_speed_m_per_s(rig),
        "home_pistons_m": home.tolist(),
        "control_period_s": rig.control_period_s,
        "plant_step_s": rig.control_period_s / rig.sampling.plant_substeps,
        "gain_bound_M0": bounds.M0,
        "gain_bound_M1": bounds.M1,
        "gain_bound_M2": bounds.M2,
        **_rule_base(rig),
    }


def _rule_base(rig: Rig) -> dict:
    """The AIT2FC's rule base as the firmware evaluates it at the rig's gains."""
    from tpmgen.controller_config import rule_base

    a = rig.controller.ait2fc
    rb = rule_base(a)
    return {
        "ait2fc_rule_centres": list(rb.centres),
        "ait2fc_upper_widths": [a.upper_width * f for f in rb.upper_factors],
        "ait2fc_lower_widths": [a.lower_width * f for f in rb.lower_factors],
        "ait2fc_lower_heights": [a.lower_height * f for f in rb.height_factors],
    }


DERIVED_UNITS = {
    "piston_area_m2": ("m^2", "A = pi bore^2 / 4"),
    "flow_constant_C0_s_sqrtK_per_m": ("s sqrt(K)/m", "C0 = sqrt(k/R (2/(k+1))^((k+1)/(k-1)))"),
    "critical_pressure_ratio_Cr": ("", "Cr = (2/(k+1))^(k/(k-1)), eq 21"),
    "flow_constant_Ck": ("", "Ck of eq 21"),
    "effective_valve_area_m2": ("m^2", "C_d w x_max"),
    "natural_frequency_mid_stroke_hz": ("Hz", "linearised eq 26 at mid-stroke, chambers at (P_s + P_e)/2"),
    "full_open_no_load_speed_m_per_s": ("m/s", "steady speed at u = 1, mid-stroke, eq 20 with friction"),
    "home_pistons_m": ("m", "IK of geometry.home_m (eq 9)"),
    "control_period_s": ("s", "1 / control_rate_hz"),
    "plant_step_s": ("s", "simulation RK4 step"),
    "gain_bound_M0": ("m/s^3", "Assumption 3: min G over the envelope (eq 48)"),
    "gain_bound_M1": ("m/s^3", "Assumption 3: max G over the envelope"),
    "gain_bound_M2": ("m/s^4", "Assumption 3: max |G'| over the envelope (eq 48)"),
    "ait2fc_rule_centres": ("", "controller.ait2fc.centres, or evenly spaced on [-1, 1]"),
    "ait2fc_upper_widths": ("", "upper half-width (sigma) of each rule: upper_width * its factor"),
    "ait2fc_lower_widths": ("", "lower half-width (sigma) of each rule: lower_width * its factor"),
    "ait2fc_lower_heights": ("", "lower height of each rule: lower_height * its factor"),
}


def rig_summary(rig: Rig) -> dict:
    return {"name": rig.name, "source": rig.source, "hash": rig.hash, "values": rig.to_dict(),
            "derived": derived(rig)}


def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    if value is None:                  # an optional table the rig file leaves out
        return "(absent)"
    return str(value)


def format_rig(rig: Rig) -> str:
    rows = [[path, _fmt(value), unit, doc] for path, value, unit, doc in iter_fields(rig)]
    out = [f"rig '{rig.name}' from {rig.source} (hash {rig.hash[:16]})", "",
           table(["key", "value", "unit", "meaning"], rows)]
    d = derived(rig)
    drows = [[name, _fmt(d[name]), *DERIVED_UNITS[name]] for name in d]
    out += ["", "derived quantities", "", table(["quantity", "value", "unit", "how"], drows)]
    return "\n".join(out)
