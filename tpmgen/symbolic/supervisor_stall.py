"""The supervisor's stall check (docs/safety.md, "The stall check"): a mechanism held still
while the chambers push a slider with more than its static friction can hold.

While all three sliders are at rest the platform is at rest too (it translates only, P' = J q',
P'' = J q'' + b with b = 0 at rest: tpmgen.symbolic.coupling), and the coupled balance of each
slider is static: the force its friction holds is

    F_hold,i = A (P_a,i - P_b,i) - m_P g (J^T e_z)_i,

the chambers' force less the share of the carried mass's weight the Jacobian reflects onto it
at the measured pose (the forward kinematics of eq 17-19 from the three encoder readings). A
healthy slider stays at rest only while |F_hold,i| <= F_S,i = K_s f_axis + K_seal (P_a + P_b -
2 P_e) (tpmgen.symbolic.friction), with K_s at most STATIC_SPREAD times the rig's. So

    excess_i = |F_hold,i| - (STATIC_SPREAD K_s f_axis,max + K_seal (P_a + P_b - 2 P_e))

is at most the readings' error on a healthy held slider: the pressure noise (N_SIGMA standard
deviations at NOISE_FLOOR_FACTOR times the rig's) and the lag of the readings behind the chambers
(tau_lag times the force's rate). The bound adds F_move, the excess that moves a free slider out
of the encoder's band within STALL_STEPS samples:

    F_move = 2 d_exit M_eff / ((STALL_STEPS - 1) T)^2,

d_exit the travel that surely takes the reading out of the band (the band plus two readings'
largest jitter), M_eff = MASS_SPREAD M + m_P max (J^T J)_ii over the stroke (a stuck or moving
neighbour leaves slider i an acceleration of at least excess / M_ii: (M^-1)_ii >= 1 / M_ii for
the positive definite mass matrix). An excess beyond the bound for STALL_STEPS samples in a
row, with every encoder in its band, is a slider that cannot move: a jam, or an encoder that
does not follow a slider which does.

"Held" is the encoder's band: a still slider's reading is its count plus Gaussian jitter of
sigma_j counts, rounded, so two readings of it differ by at most 2 (N_SIGMA sigma_j + 1/2)
counts; the band is that, in whole counts (0 without jitter: the reading is then constant).
The check judges a slider only away from its end stops (an end stop takes any force into it).

The formulas are here once; tpmgen.reference.supervisor and templates/tpm_supervisor.c.j2
evaluate them (lambdified reference, printed C).
"""

from __future__ import annotations

import functools
import math

import numpy as np
import sympy as sp

from tpmgen.symbolic import controller as sc
from tpmgen.symbolic import coupling as scp
from tpmgen.symbolic import kinematics as sk
from tpmgen.symbolic import supervisor_bounds as sbounds

STALL_STEPS = 3        # samples in a row beyond the bound, the encoders in their bands
STATIC_SPREAD = 1.4    # the breakaway friction may reach 1.4 K_s (the robustness envelope's upper end)
MASS_SPREAD = 1.5      # the moving mass may reach 1.5 M (the envelope's upper end)


def _sym(name: str) -> sp.Symbol:
    return sp.Symbol(name, real=True)


# Inputs: the three sliders' encoder readings; one slider's chamber pressures, this sample's and
# the previous, and its weight share.
x_in = tuple(_sym(f"x{i}") for i in range(1, 4))
p_a, p_b = _sym("P_a"), _sym("P_b")
p_a_prev, p_b_prev = _sym("P_a_prev"), _sym("P_b_prev")
share_in = _sym("weight_share")
# Outputs.
share_out = tuple(_sym(f"weight_share{i}") for i in range(1, 4))
excess, bound = _sym("stall_excess"), _sym("stall_bound")

# Rig constants (named in the printed C, values attached per rig).
area = sp.Symbol("A_piston", positive=True)
k_static = sp.Symbol("K_s_stall", positive=True)      # STATIC_SPREAD K_s f_axis,max, N
k_seal = sp.Symbol("K_seal_rig", nonnegative=True)    # the friction map's largest seal load, N/Pa
p_exhaust = sp.Symbol("P_e_rig", positive=True)
weight = sp.Symbol("W_carried", nonnegative=True)     # m_P g, N
f_floor = sp.Symbol("F_stall_floor", positive=True)   # F_noise + F_move, N
tau_lag = sp.Symbol("tau_lag", nonnegative=True)      # the pressure readings' lag, s


def weight_share_steps(angles_deg=sk.STANDARD_ANGLES_DEG):
    """(steps, shares): m_P g (J^T e_z)_i at the pose the encoder readings give.

    Q_i = D + x_i - R2; the pose of eq 17-19 (tpmgen.symbolic.kinematics.forward_world); the
    link vectors w_i = P - Q_i u_i (coupling.link_vectors); J^T e_z = diag(w_i . u_i) W^-T e_z,
    and W^T y = e_z is solved by the third row of W's adjugate over det W = sum_j W_j2 adj_2j."""
    Q = tuple(_sym(f"stall_Q{i}") for i in range(1, 4))
    steps = [(Q[i], sk.D_OFFSET + x_in[i] - sk.R2) for i in range(3)]
    fk = sk.forward_world(angles_deg)
    qsub = {sk.Q1: Q[0], sk.Q2: Q[1], sk.Q3: Q[2]}
    S_expr = fk.S.xreplace(qsub)
    inv_s = _sym("stall_inv_S")
    steps.append((inv_s, 1 / S_expr))
    # x_p and y_p are polynomials over S: one division for both.
    px, py, pz = _sym("stall_px"), _sym("stall_py"), _sym("stall_pz")
    steps.append((px, sp.factor(sp.cancel(fk.x.xreplace(qsub) * S_expr)) * inv_s))
    steps.append((py, sp.factor(sp.cancel(fk.y.xreplace(qsub) * S_expr)) * inv_s))
    u = [sp.Matrix([*sk.direction(a), 0]) for a in angles_deg]
    # The link vectors' horizontal parts w_i = P - Q_i u_i (coupling.link_vectors); their z is z_p.
    wx, wy = [], []
    for i in range(3):
        for name, expr, out in ((f"stall_wx{i + 1}", px - Q[i] * u[i][0], wx), (f"stall_wy{i + 1}", py - Q[i] * u[i][1], wy)):
            if isinstance(expr, sp.Symbol):      # along an axis of the frame: the pose's own coordinate
                out.append(expr)
            else:
                out.append(_sym(name))
                steps.append((out[-1], expr))
    # eq 19 (|w_1| = R1); the rotation of forward_world keeps |P_xy - Q1 u1|.
    steps.append((pz, -sp.sqrt(sk.R1**2 - wx[0] ** 2 - wy[0] ** 2)))
    W = sp.Matrix([[wx[i], wy[i], pz] for i in range(3)])
    adj = W.adjugate()
    cof = tuple(_sym(f"stall_adj{j}") for j in range(3))
    steps += [(cof[j], sp.factor_terms(adj[2, j])) for j in range(3)]
    inv = _sym("stall_inv")
    steps.append((inv, weight / (pz * (cof[0] + cof[1] + cof[2]))))      # W_j2 = z_p for every link
    for i in range(3):
        steps.append((share_out[i], (wx[i] * u[i][0] + wy[i] * u[i][1]) * cof[i] * inv))
    return tuple(steps), share_out


def supervisor_weight_share(angles_deg=sk.STANDARD_ANGLES_DEG) -> sc.Formula:
    """m_P g (J^T e_z)_i of the three sliders at the pose their encoder readings give."""
    steps, shares = weight_share_steps(angles_deg)
    return sc.Formula("supervisor_weight_share", x_in, (), steps, shares, "eq 17-19 and docs/twin.md (coupling)",
                      "the carried mass's weight share each slider holds at rest at the measured pose: "
                      "m_P g (J^T e_z)_i")


def supervisor_stall() -> sc.Formula:
    """One slider's stall signal: the force beyond its static friction it would have to hold
    were the mechanism at rest (excess), and its bound (noise, lag, F_move)."""
    hold = _sym("stall_hold")
    dforce = area * ((p_a - p_b) - (p_a_prev - p_b_prev))
    steps = (
        (hold, area * (p_a - p_b) - share_in),
        (excess, sp.Abs(hold) - (k_static + k_seal * sp.Max(p_a + p_b - 2 * p_exhaust, 0))),
        (bound, f_floor + tau_lag * sp.Abs(dforce) / sc.T),
    )
    return sc.Formula("supervisor_stall", (p_a, p_b, p_a_prev, p_b_prev, share_in), (), steps, (excess, bound),
                      "docs/safety.md (the stall check)",
                      "one slider's force beyond its static friction were the mechanism at rest (the chambers' "
                      "force less the carried weight's share at the measured pose) and its bound (the readings' "
                      "noise and lag, and the excess that moves a free slider out of the encoder's band)")


# ---------------------------------------------------------------------------------- rig terms
def jitter_reach_counts(rig) -> float:
    """The most one reading of a still slider is off its position (counts): N_SIGMA sigma_j plus
    the rounding's half count; 0 without jitter (the reading is then constant)."""
    sigma = float(rig.sensors.encoder_jitter_counts)
    return sbounds.N_SIGMA * sigma + 0.5 if sigma > 0.0 else 0.0


def band_counts(rig) -> int:
    """Two readings of a still slider differ by at most this many counts."""
    return int(math.floor(2.0 * jitter_reach_counts(rig)))


def exit_travel_m(rig) -> float:
    """The travel that surely takes the reading out of the band (m): the band plus each of the
    anchor's and the reading's largest jitter (one count without jitter)."""
    res = float(rig.sensors.encoder_resolution_m)
    return (band_counts(rig) + 2.0 * jitter_reach_counts(rig) + (0.0 if rig.sensors.encoder_jitter_counts > 0 else 1.0)) * res


@functools.lru_cache(maxsize=16)
def _inertia_per_kg(angles, link, radius, offset, stroke) -> float:
    """max over the workspace sweep (supervisor_bounds.workspace_links) of max_i (J^T J)_ii (the
    carried mass's share of a slider's inertia, per kg)."""
    units, links = sbounds.workspace_links(angles, link, radius, offset, stroke)
    best = 0.0
    for W in links:
        J = np.linalg.solve(W, np.diag([w @ u for w, u in zip(W, units)]))
        best = max(best, float(np.max(np.diag(J.T @ J))))
    return best


def effective_mass_kg(rig) -> float:
    """MASS_SPREAD M + m_P max (J^T J)_ii: the largest inertia a slider's excess force moves."""
    m_p = scp.carried_mass_kg(rig)
    share = 0.0 if m_p <= 0.0 else m_p * _inertia_per_kg(*sbounds.workspace_key(rig))
    return MASS_SPREAD * float(rig.pneumatics.moving_mass_kg) + share


def move_force_n(rig) -> float:
    """F_move = 2 d_exit M_eff / ((STALL_STEPS - 1) T)^2 (N)."""
    t = (STALL_STEPS - 1) * rig.control_period_s
    return 2.0 * exit_travel_m(rig) * effective_mass_kg(rig) / (t * t)


def constants(rig) -> dict[sp.Symbol, float]:
    brk = sbounds.breakaway_constants(rig)
    g = rig.geometry
    return {area: rig.piston_area_m2, k_static: STATIC_SPREAD * brk["K_s_max"], k_seal: brk["K_seal_max"],
            p_exhaust: rig.pneumatics.exhaust_pressure_pa, sc.T: rig.control_period_s,
            weight: scp.carried_mass_kg(rig) * scp.STANDARD_GRAVITY_M_PER_S2,
            f_floor: sbounds.pressure_force_noise_n(rig) + move_force_n(rig), tau_lag: sbounds.pressure_lag_s(rig),
            sk.R1: g.link_length_m, sk.R2: g.platform_radius_m, sk.D_OFFSET: g.joint_offset_m}


def band_m(rig) -> float:
    """The band in metres, half a count wider than its whole counts (readings are whole counts)."""
    return (band_counts(rig) + 0.5) * float(rig.sensors.encoder_resolution_m)


def limits(rig) -> tuple[tuple, ...]:
    """The check's thresholds as (name, value, unit, doc, integer) rows of
    tpmgen.symbolic.supervisor.limits."""
    edge = exit_travel_m(rig)
    return (
        ("STALL_BAND", band_m(rig), "m", "the encoder band of a still slider (two readings of it differ by at most "
         "2 (4.5 sigma_j + 1/2) counts; half a count more)", False),
        ("STALL_MID", 0.5 * float(rig.geometry.stroke_m), "m", "the stroke's middle ...", False),
        ("STALL_REACH", 0.5 * float(rig.geometry.stroke_m) - edge, "m", "... and the stall check judges a slider "
         "closer to it than this (farther than the exit travel from an end stop, which takes any force into it)",
         False),
        ("STALL_STEPS", STALL_STEPS, "samples", "samples in a row of a stall excess beyond its bound, every encoder "
         "in its band", True),
    )


def formulas(rig) -> dict[str, sc.Formula]:
    """supervisor_stall, and supervisor_weight_share where the rig carries a mass (without one
    the share is 0 and the C passes 0)."""
    consts = constants(rig)
    makes = [supervisor_stall]
    if scp.coupled(rig):
        makes.append(lambda: supervisor_weight_share(tuple(float(a) for a in rig.geometry.actuator_angles_deg)))
    # A rig without seal load leaves its term out; the lag's term stays (0 times the force's
    # rate: the previous pressures stay inputs, and a step that is a bare constant would print as an int).
    absent = {k_seal: sp.Integer(0)} if float(consts[k_seal]) == 0.0 else {}
    out = {}
    for make in makes:
        f = make()
        f = sc.Formula(f.name, f.inputs, f.gains, tuple((sym, ex.subs(absent)) for sym, ex in f.steps), f.outputs,
                       f.equation, f.doc)
        used = set().union(*(ex.free_symbols for _, ex in f.steps))
        pairs = tuple((c, float(v)) for c, v in consts.items() if c in used)
        out[f.name] = sc.Formula(f.name, f.inputs, f.gains, f.steps, f.outputs, f.equation, f.doc, pairs)
    return out
