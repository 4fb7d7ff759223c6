"""Bounds of every real field of the controller's state, for the supervisor's state check at
the start of each step (docs/safety.md, docs/proof.md).

Each bound B says |field| <= B for every element of the field, in every state an unlatched
controller reaches from tpm_controller_init through any sequence of calls with any finite
inputs and any gains the gains table admits. Each follows from the supervisor's limits
(tpmgen.symbolic.supervisor.limits), the gains table (tpmgen.symbolic.controller.GAIN_RANGES)
and the formula that writes the field; a field written by a rounded formula gets a factor 2
to spare over its exact-arithmetic bound. A field beyond its bound is memory the code did not
write (corruption) or a defect: the check latches TPM_FAULT_STATE and the safe state before
any arithmetic of the step reads it.

The bounds are wide (they hold for every gain in the table, not only the rig's): they catch a
corrupted or runaway value, not a slow drift within the physics; the check after the law
(tpm__supervise_state) keeps the adaptive states inside their gains' projections.
"""

from __future__ import annotations

from dataclasses import dataclass

from tpmgen.symbolic import controller as sc
from tpmgen.symbolic import supervisor as ss
from tpmgen.symbolic import supervisor_flow as sflow


@dataclass(frozen=True)
class StateBound:
    field: str        # the C member path from the tpm_controller (e.g. "supervisor.p_prev")
    bound: float      # |each element| <= bound
    unit: str
    why: str          # the derivation (docs/safety.md)


def state_bounds(rig) -> tuple[StateBound, ...]:
    """The bound of each real field of tpm_controller the step reads, in the check's order."""
    lim = ss.limit_values(rig)
    gr = sc.GAIN_RANGES
    T = rig.control_period_s
    x_span = lim["X_MAX"] - lim["X_MIN"]
    x_b = max(-lim["X_MIN"], lim["X_MAX"])
    v_b = x_span / T                      # two plausible readings one period apart
    a_b = 2.0 * (2.0 * v_b) / T           # a difference of two filtered speeds, per period
    # The pressure-based acceleration over the gains table: the largest pressure force, the
    # largest friction and the viscous force at the filtered speed's bound, on the smallest mass.
    friction = gr["kappa_pa"][1] * max(gr["fs_est"][1], gr["fc_est"][1])
    a_model_b = (gr["area_est"][1] * (lim["P_MAX"] - lim["P_MIN"]) + friction
                 + gr["fv_est"][1] * 2.0 * v_b) / gr["m_est"][0]
    # The flow check's opening estimate u^ = (n_a - n_b) / (G phi_sum), phi_sum >= phi_floor.
    fc = sflow.constants(rig)
    dead, kap = fc[sflow.dead_length], fc[sflow.kappa]
    n_a = (lim["X_MAX"] + dead) / kap * (lim["P_MAX"] - lim["P_MIN"]) / T + v_b * lim["P_MAX"]
    n_b = (rig.geometry.stroke_m - lim["X_MIN"] + dead) / kap * (lim["P_MAX"] - lim["P_MIN"]) / T + v_b * lim["P_MAX"]
    u_hat_b = (n_a + n_b) / (fc[sflow.gain_full] * fc[sflow.phi_floor])
    dev_b = 2.0 * (u_hat_b + (1.0 + sflow.FLOW_GAIN_ERROR))
    va = rig.valve
    return (
        StateBound("x_prev", x_b, "m", "an encoder reading the position check passed (X_MIN..X_MAX), or 0"),
        StateBound("v_raw_prev", 2.0 * v_b, "m/s", "(x - x_prev) / T of two such readings: (X_MAX - X_MIN) / T, "
                   "twice"),
        StateBound("v_prev", 2.0 * v_b, "m/s", "eq 53's filter of those differences (pole in [0, 1): a convex "
                   "combination), twice (X_MAX - X_MIN) / T"),
        StateBound("a_raw_prev", a_b, "m/s^2", "the difference of two filtered speeds per period: 2 (X_MAX - X_MIN) "
                   "/ T^2, twice"),
        StateBound("a_prev", a_b, "m/s^2", "eq 53's filter of those differences, as a_raw_prev"),
        StateBound("a_corr", 2.0 * (a_b + a_model_b), "m/s^2", "a low-pass (pole lam_pa in [0, 1]) of a - a_model: "
                   "the filtered acceleration's bound plus the pressure acceleration's over the gains table "
                   "(area_est (P_MAX - P_MIN) + kappa_pa max(fs_est, fc_est) + fv_est |v|) / m_est, twice"),
        StateBound("alpha_l", float(gr["alpha_max"][1]), "", "eq 41's projection onto [-alpha_max, alpha_max] "
                   "(eq 37's initial values too): the upper end of alpha_max's range"),
        StateBound("alpha_r", float(gr["alpha_max"][1]), "", "as alpha_l"),
        StateBound("rho", float(max(gr["rho_max"][1], gr["rho_max_sm"][1])), "", "eq 49's projection onto "
                   "[0, rho_max]: the upper end of rho_max's (and rho_max_sm's) range"),
        StateBound("integral", float(gr["i_max"][1]), "", "the PID's clamp to [-i_max, i_max]: i_max's upper end"),
        StateBound("s_int", float(gr["z_max_sm"][1]), "m/s^2", "the smooth law's clamp to [-z_max_sm, z_max_sm]: "
                   "z_max_sm's upper end"),
        StateBound("last.V", float(max(abs(va.voltage_min_v), abs(va.voltage_max_v))), "V",
                   "the valve voltage's projection onto [V_min, V_max] (0 after init)"),
        StateBound("supervisor.residual", float(lim["RESIDUAL_MAX"]), "m/s^2", "a residual beyond RESIDUAL_MAX "
                   "latches PRESSURE_INCONSISTENT (so an unlatched one is within it)"),
        StateBound("supervisor.p_prev", float(lim["P_MAX"]), "Pa", "a reading the pressure check passed "
                   "(P_MIN..P_MAX), or 0"),
        StateBound("supervisor.u_lo_hist", 1.0, "", "an opening of the valve command: within [-1, 1]"),
        StateBound("supervisor.u_hi_hist", 1.0, "", "as u_lo_hist"),
        StateBound("supervisor.flow_dev", dev_b, "", "a low-pass of the positive part of u^'s distance from the "
                   "commands' widened range: |u^| <= (|n_a| + |n_b|) / (G phi_floor) at the plausible readings' "
                   "extremes, plus 1 + c_gain, twice"),
        StateBound("supervisor.vol_dev", dev_b, "", "as flow_dev, signed"),
        StateBound("supervisor.brake_x_hold", x_b, "m", "a reading the position check passed, or 0"),
        StateBound("supervisor.brake_x_prev", x_b, "m", "as brake_x_hold"),
    )
