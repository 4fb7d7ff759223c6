"""Inverse and forward kinematics of the 3-DOF translational parallel manipulator (eq 1-19).

Frames (paper section 3): base frame O at the centre of the base; the platform centre P at
(x_p, y_p, z_p), z_p < 0 below the base. Actuator i moves joint A_i along the direction
beta_i in the base plane; D_i is its distance from O, with D_i = joint_offset + x1_i where
x1_i in [0, stroke] is the piston position. B_i = P + R2 (cos gamma_i, sin gamma_i, 0) with
gamma_i = beta_i, and |A_i B_i| = R1 (eq 4).

The forward kinematics of eq 17-19 assumes actuators 120 deg apart with actuator 1 on the
x axis; a rig whose actuators are rotated by theta0 is solved in the rotated frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

# Pose and parameters.
x_p, y_p, z_p = sp.symbols("x_p y_p z_p", real=True)
R1, R2 = sp.symbols("R1 R2", positive=True)
D_OFFSET = sp.Symbol("D_offset", positive=True)
Q1, Q2, Q3 = sp.symbols("Q1 Q2 Q3", real=True)
SQRT3 = sp.sqrt(3)

POSE = (x_p, y_p, z_p)


def direction(angle_deg: float) -> tuple[sp.Expr, sp.Expr]:
    """cos and sin of an actuator angle, exact for multiples of 30 deg."""
    a = sp.nsimplify(angle_deg)
    return sp.cos(sp.rad(a)), sp.sin(sp.rad(a))


STANDARD_ANGLES_DEG = (0.0, 120.0, 240.0)


@dataclass(frozen=True)
class InverseKinematics:
    U: tuple[sp.Expr, ...]       # eq 6
    V: tuple[sp.Expr, ...]       # eq 7
    discriminant: tuple[sp.Expr, ...]  # U^2 - V >= 0 means reachable
    D: tuple[sp.Expr, ...]       # eq 9 (+ root)
    x1: tuple[sp.Expr, ...]      # piston positions D_i - joint offset


def inverse(angles_deg=STANDARD_ANGLES_DEG) -> InverseKinematics:
    """eq 5-9 for each actuator."""
    U, V, disc, D, x1 = [], [], [], [], []
    for angle in angles_deg:
        cb, sb = direction(angle)
        cg, sg = cb, sb  # gamma_i = beta_i
        u_i = (x_p + R2 * cg) * cb + (y_p + R2 * sg) * sb          # eq 6
        v_i = (x_p + R2 * cg) ** 2 + (y_p + R2 * sg) ** 2 + z_p**2 - R1**2  # eq 7
        d_i = u_i + sp.sqrt(u_i**2 - v_i)                           # eq 9: links lean outward
        U.append(u_i)
        V.append(v_i)
        disc.append(u_i**2 - v_i)
        D.append(d_i)
        x1.append(d_i - D_OFFSET)
    return InverseKinematics(tuple(U), tuple(V), tuple(disc), tuple(D), tuple(x1))


def loop_closure(D: tuple[sp.Expr, ...], angles_deg=STANDARD_ANGLES_DEG) -> tuple[sp.Expr, ...]:
    """eq 4 / 12 as residuals: |A_i - B_i|^2 - R1^2 = 0 with A_i at D_i and B_i = P + R2 dir_i."""
    res = []
    for d_i, angle in zip(D, angles_deg):
        cb, sb = direction(angle)
        res.append((x_p - (d_i - R2) * cb) ** 2 + (y_p - (d_i - R2) * sb) ** 2 + z_p**2 - R1**2)
    return tuple(res)


@dataclass(frozen=True)
class ForwardKinematics:
    x: sp.Expr
    y: sp.Expr
    z: sp.Expr
    S: sp.Expr            # Q1 Q2 + Q2 Q3 + Q1 Q3; S = 0 is singular
    z_radicand: sp.Expr   # R1^2 - (x_p - Q1)^2 - y_p^2 >= 0 for a real pose


def forward_printed() -> ForwardKinematics:
    """eq 17-19 as printed (x_p depends on y_p), in terms of Q_i = D_i - R2 (eq 13/14 corrected)."""
    S = Q1 * Q2 + Q2 * Q3 + Q1 * Q3
    y = -((Q3**2 - Q1**2) * (2 * Q1 + Q2) + (Q1**2 - Q2**2) * (2 * Q1 + Q3)) / (2 * SQRT3 * S)  # eq 18
    x = (y * SQRT3 * Q2 + Q1**2 - Q2**2) / (2 * Q1 + Q2)                                    # eq 17
    radicand = R1**2 - (x - Q1) ** 2 - y**2
    z = -sp.sqrt(radicand)                                                                 # eq 19
    return ForwardKinematics(x, y, z, S, radicand)


def forward() -> ForwardKinematics:
    """Dependency-free forward kinematics (used for code): x_p and y_p each from Q alone.

    x_p = (Q1^2 - Q2 Q3)(Q2 + Q3) / (2S), y_p = sqrt(3)(Q2 - Q3)(Q1^2 + 2Q1Q2 + 2Q1Q3 + Q2Q3) / (6S).
    """
    S = Q1 * Q2 + Q2 * Q3 + Q1 * Q3
    x = (Q1**2 - Q2 * Q3) * (Q2 + Q3) / (2 * S)
    y = SQRT3 * (Q2 - Q3) * (Q1**2 + 2 * Q1 * Q2 + 2 * Q1 * Q3 + Q2 * Q3) / (6 * S)
    radicand = R1**2 - (x - Q1) ** 2 - y**2
    z = -sp.sqrt(radicand)
    return ForwardKinematics(x, y, z, S, radicand)


def forward_world(angles_deg=STANDARD_ANGLES_DEG) -> ForwardKinematics:
    """forward() expressed in the base frame of a rig whose actuators are rotated by theta0
    (eq 17-19 hold in the frame where actuator 1 lies on the x axis)."""
    fk = forward()
    theta0 = sp.rad(sp.nsimplify(rotation_offset_deg(angles_deg)))
    c, s = sp.cos(theta0), sp.sin(theta0)
    return ForwardKinematics(c * fk.x - s * fk.y, s * fk.x + c * fk.y, fk.z, fk.S, fk.z_radicand)


def singularity_scale() -> sp.Expr:
    """The size S is compared with: |S| <= tol * (Q1^2 + Q2^2 + Q3^2 + R1^2) counts as singular."""
    return Q1**2 + Q2**2 + Q3**2 + R1**2


def q_from_piston(x1: sp.Expr) -> sp.Expr:
    """Q_i = D_i - R2 = joint_offset + x1_i - R2 (eq 13/14 with the misprint R_i -> R2 corrected)."""
    return D_OFFSET + x1 - R2


def rotation_offset_deg(angles_deg) -> float:
    """theta0 such that angles = theta0 + (0, 120, 240) (mod 360)."""
    return float(angles_deg[0]) % 360.0


def constants(rig) -> dict[sp.Symbol, float]:
    """Parameter values of a rig for substitution."""
    g = rig.geometry
    return {R1: g.link_length_m, R2: g.platform_radius_m, D_OFFSET: g.joint_offset_m}


# Time derivatives of the inverse kinematics, for joint references from a Cartesian path.
pose_rates = tuple(sp.symbols(f"{s}_d1 {s}_d2 {s}_d3", real=True) for s in ("x_p", "y_p", "z_p"))


def _total_derivative(expr: sp.Expr) -> sp.Expr:
    """d/dt of an expression in the pose and its first two derivatives."""
    out = sp.Integer(0)
    for coord, (d1, d2, d3) in zip(POSE, pose_rates):
        out += sp.diff(expr, coord) * d1 + sp.diff(expr, d1) * d2 + sp.diff(expr, d2) * d3
    return out


def inverse_rates(angles_deg=STANDARD_ANGLES_DEG) -> list[tuple[sp.Expr, sp.Expr, sp.Expr, sp.Expr]]:
    """Per actuator: (x1, x1', x1'', x1''') as functions of the pose and its first three derivatives."""
    ik = inverse(angles_deg)
    out = []
    for x1 in ik.x1:
        v = _total_derivative(x1)
        a = _total_derivative(v)
        j = _total_derivative(a)
        out.append((x1, v, a, j))
    return out


# r_i = sqrt(U_i^2 - V_i) (eq 9's root) as a symbol of its own: tpm_ik_rates computes it once,
# after checking U_i^2 - V_i against a margin, and its rates take it as an input, so that every
# power of 1/r in them is bounded where it is evaluated (docs/proof.md).
ROOTS = sp.symbols("r_1 r_2 r_3", positive=True)


def inverse_rates_from_root(angles_deg=STANDARD_ANGLES_DEG) -> list[tuple[sp.Expr, sp.Expr, sp.Expr]]:
    """Per actuator: (x1', x1'', x1''') as functions of the pose, its first three derivatives and
    r_i = sqrt(U_i^2 - V_i) (ROOTS): eq 9, x1 = U + r - D_offset, differentiated with
    dr/dt = (U^2 - V)' / (2 r). The same functions as inverse_rates' wherever U^2 - V > 0."""
    ik = inverse(angles_deg)
    out = []
    for u_i, disc, r in zip(ik.U, ik.discriminant, ROOTS):
        disc_rate = _total_derivative(disc)

        def rate(expr, r=r, disc_rate=disc_rate):
            return _total_derivative(expr) + sp.diff(expr, r) * disc_rate / (2 * r)

        v = rate(u_i + r)
        a = rate(v)
        out.append((v, a, rate(a)))
    return out
