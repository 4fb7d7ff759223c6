"""The mechanism's coupling (docs/twin.md): the platform and its payload, carried by the three
links, reflected onto the sliders through the manipulator's Jacobian, with gravity.

Frames as tpmgen.symbolic.kinematics: slider i moves A_i = (D_offset + q_i) u_i along the unit
vector u_i = (cos beta_i, sin beta_i, 0); the platform centre is P = (x_p, y_p, z_p), z up
(z_p < 0 below the base), and joint B_i = P + R2 u_i. The links are massless rods of length R1:
w_i = B_i - A_i with |w_i|^2 = R1^2 (eq 4).

Velocity (the Jacobian): differentiating |w_i|^2 = R1^2 gives w_i . P' = (w_i . u_i) q_i', so
P' = J q' with J = W^-1 diag(w_i . u_i), W the matrix of rows w_i. Differentiating again,
w_i . P'' = (w_i . u_i) q_i'' - |w_i'|^2 with w_i' = P' - q_i' u_i, so P'' = J q'' + b with the
velocity-product term b = -W^-1 (|w_1'|^2, |w_2'|^2, |w_3'|^2).

Dynamics (d'Alembert in the sliders' coordinates; the platform translates only): with slider
masses m (pneumatics.moving_mass_kg each) and the platform plus payload m_P, the kinetic energy
is T = m |q'|^2 / 2 + m_P |P'|^2 / 2 and the potential m_P g z_p, so
  (m I + m_P J^T J) q'' = F - m_P J^T (b + g e_z),
F the sliders' net forces (each actuator's piston force minus its friction). The accelerations
come from this one 3x3 solve per evaluation. A stuck slider (eq 24) has q_i'' = 0: its row is
replaced by q_i'' = 0 and the force its friction holds is row i's residual, which must stay
within K_s.
"""

from __future__ import annotations

import sympy as sp

from tpmgen.symbolic import friction as fr
from tpmgen.symbolic import kinematics as sk
from tpmgen.symbolic import pneumatics as pn

STANDARD_GRAVITY_M_PER_S2 = 9.80665     # ISO 80000-3 standard gravity; the base plane is horizontal

pistons = sp.symbols("q1 q2 q3", real=True)
velocities = sp.symbols("v1 v2 v3", real=True)
forces = sp.symbols("F1 F2 F3", real=True)          # net force on each slider (pressure minus friction)
pressure_forces = sp.symbols("Fp1 Fp2 Fp3", real=True)  # A (P_a - P_b) of each slider
stuck = sp.symbols("stuck1 stuck2 stuck3", real=True)   # 1: the slider is stuck (q_i'' = 0), else 0
slider_mass = sp.Symbol("m_slider", positive=True)
carried_mass = sp.Symbol("m_carried", nonnegative=True)   # platform plus payload
gravity = sp.Symbol("g", nonnegative=True)
chamber_a = sp.symbols("Pa1 Pa2 Pa3", positive=True)    # each slider's chamber pressures (the plant's)
chamber_b = sp.symbols("Pb1 Pb2 Pb3", positive=True)
holding_force = sp.Symbol("F_hold", real=True)          # the force a stuck slider's friction holds


def link_vectors(angles_deg=sk.STANDARD_ANGLES_DEG, pose=sk.POSE, q=pistons) -> list[sp.Matrix]:
    """w_i = B_i - A_i (eq 4's link vectors)."""
    out = []
    for angle, qi in zip(angles_deg, q):
        cb, sb = sk.direction(angle)
        d = sk.D_OFFSET + qi
        out.append(sp.Matrix([pose[0] + sk.R2 * cb - d * cb, pose[1] + sk.R2 * sb - d * sb, pose[2]]))
    return out


class _Steps:
    """Named intermediate quantities, each a short expression of the earlier ones: the
    computation stays a sequence of small steps (an evaluator's or a printer's common
    subexpressions) instead of one expression of the inputs."""

    def __init__(self):
        self.assignments: list[tuple[sp.Symbol, sp.Expr]] = []

    def let(self, name: str, expr: sp.Expr) -> sp.Symbol:
        sym = sp.Symbol(f"cpl_{name}", real=True)
        self.assignments.append((sym, expr))
        return sym

    def matrix(self, name: str, M: sp.Matrix) -> sp.Matrix:
        return sp.Matrix(M.rows, M.cols, lambda i, j: self.let(f"{name}{i}{j}", M[i, j]))

    def vector(self, name: str, v) -> sp.Matrix:
        return sp.Matrix([self.let(f"{name}{i}", e) for i, e in enumerate(v)])


def _symmetric_solve(steps: _Steps, name: str, M: sp.Matrix, r: sp.Matrix) -> sp.Matrix:
    """M^-1 r for a symmetric M by its adjugate, symmetric too: the upper triangle's six
    entries and six cofactors named once, then the determinant and the three quotients."""
    m, adj = {}, {}
    for i in range(3):
        for j in range(i, 3):
            m[i, j] = m[j, i] = steps.let(f"{name}{i}{j}", M[i, j])
    S = sp.Matrix(3, 3, lambda i, j: m[i, j])
    cofactors = S.adjugate()
    for i in range(3):
        for j in range(i, 3):
            adj[i, j] = adj[j, i] = steps.let(f"{name}_adj{i}{j}", cofactors[i, j])
    det = steps.let(f"{name}_det", S[0, 0] * adj[0, 0] + S[0, 1] * adj[1, 0] + S[0, 2] * adj[2, 0])
    rhs = steps.vector(f"{name}_r", r)
    return steps.vector(f"{name}_sol", [sum(adj[i, j] * rhs[j] for j in range(3)) / det for i in range(3)])


def accelerations(angles_deg=sk.STANDARD_ANGLES_DEG):
    """(assignments, accelerations, holding forces) of the coupled mechanism.

    The accelerations q1'', q2'', q3'' and the force each stuck slider's friction holds
    (F_hold_i = Fp_i - row i of the unconstrained balance with the solved accelerations;
    meaningful where stuck_i = 1) are expressions of the assignments' symbols, which are
    evaluated in order from inputs(): the pose, the pistons, their velocities, the net forces
    F_i (moving sliders), the pressure forces Fp_i (stuck ones), the stuck flags and the masses."""
    steps = _Steps()
    units = [sp.Matrix([*sk.direction(a), 0]) for a in angles_deg]
    w = [steps.vector(f"w{i}_", wi) for i, wi in enumerate(link_vectors(angles_deg))]
    W = sp.Matrix.vstack(*[wi.T for wi in w])
    c = [steps.let(f"c{i}", (w[i].T * units[i])[0]) for i in range(3)]
    # J = W^-1 diag(c) through W's adjugate; P' = J q'.
    adjW = steps.matrix("Wadj", W.adjugate())
    detW = steps.let("Wdet", W[0, 0] * adjW[0, 0] + W[0, 1] * adjW[1, 0] + W[0, 2] * adjW[2, 0])
    J = steps.matrix("J", sp.Matrix(3, 3, lambda i, j: adjW[i, j] * c[j] / detW))
    pdot = steps.vector("Pd", J * sp.Matrix(velocities))
    rel = [pdot - velocities[i] * units[i] for i in range(3)]
    h = steps.vector("h", [(r.T * r)[0] for r in rel])
    b = steps.vector("b", -(adjW * h) / detW)              # P'' = J q'' + b
    JtJ = steps.matrix("JtJ", J.T * J)
    mass = steps.matrix("M", slider_mass * sp.eye(3) + carried_mass * JtJ)
    load = steps.vector("load", carried_mass * (J.T * (b + sp.Matrix([0, 0, gravity]))))
    # Stuck rows become q_i'' = 0, and so do their columns (they multiply a q_j'' that is 0): the
    # flags are exactly 0 or 1, so the other rows are kept as they are and the matrix stays
    # symmetric (positive definite: the moving sliders' block of the mass matrix, 1 elsewhere).
    M_mode = sp.Matrix(3, 3, lambda i, j: (1 - stuck[i]) * mass[i, i] + stuck[i] if i == j
                       else (1 - stuck[i]) * (1 - stuck[j]) * mass[i, j])
    r_mode = sp.Matrix([(1 - stuck[i]) * (forces[i] - load[i]) for i in range(3)])
    acc = _symmetric_solve(steps, "A", M_mode, r_mode)
    hold = tuple(pressure_forces[i] - load[i] - (mass[i, :] * acc)[0] for i in range(3))
    return steps.assignments, tuple(acc), hold


def lambdify_args(assignments, outputs, consts):
    """lambdify's ``cse`` callable that evaluates ``assignments`` (constants substituted) in
    order before ``outputs``."""
    subs = [(sym, expr.subs(consts)) for sym, expr in assignments]
    return lambda exprs: (subs, [e.subs(consts) for e in exprs])


def inputs() -> tuple[sp.Symbol, ...]:
    """The arguments of the coupled evaluation (gravity and the geometry are constants)."""
    return (*sk.POSE, *pistons, *velocities, *forces, *pressure_forces, *stuck, slider_mass, carried_mass)


def carried_mass_kg(rig) -> float:
    """platform.mass_kg + payload.mass_kg: 0 leaves the actuators decoupled."""
    return float(rig.platform.mass_kg) + float(rig.payload.mass_kg)


def coupled(rig) -> bool:
    return carried_mass_kg(rig) > 0.0


def plant_steps(rig):
    """(steps, outputs, inputs) of the coupled evaluation as the plant runs it: the pressure
    forces A (P_a - P_b) from each slider's chambers, then accelerations()'s steps with the
    rig's geometry and gravity substituted; inputs the pose, the sliders' positions, velocities,
    net forces, chamber pressures and stuck flags, the piston area and the two masses."""
    steps, acc, hold = accelerations(rig.geometry.actuator_angles_deg)
    consts = {**sk.constants(rig), gravity: STANDARD_GRAVITY_M_PER_S2}
    own = [(pressure_forces[i], pn.applied_force().xreplace({pn.x3: chamber_a[i], pn.x4: chamber_b[i]}))
           for i in range(3)]
    ins = (*sk.POSE, *pistons, *velocities, *forces, *chamber_a, *chamber_b, *stuck, pn.A, slider_mass,
           carried_mass)
    return (*own, *((sym, expr.subs(consts)) for sym, expr in steps)), (*acc, *hold), ins


def stick_margin() -> sp.Expr:
    """F_S - |F_hold|: a coupled slider at rest sticks while >= 0 (the friction map's breakaway
    force at its chamber pressures, tpmgen.symbolic.friction.static_force)."""
    return fr.static_force() - sp.Abs(holding_force)


def stop_margin() -> sp.Expr:
    """F_S - d F_hold (tpmgen.symbolic.friction.stop_margin): a coupled slider at rest against
    an end stop stays there while >= 0."""
    return fr.stop_margin(holding_force)


def breakaway_direction() -> sp.Expr:
    """sign(F_hold): the direction a coupled slider breaks away in."""
    return sp.sign(holding_force)
