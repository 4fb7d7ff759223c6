"""Kinematics (eq 1-19): IK/FK round trips, casadi's rootfinder, the printed forms, the
paper's corrections, reachability and singularity, and the paper's paths inside the stroke."""

import math

import casadi as ca
import numpy as np
import pytest
import sympy as sp

from tpmgen.errors import InputError, SingularError, UnreachableError
from tpmgen.reference.kinematics import kinematics
from tpmgen.symbolic import kinematics as sk

HOME = (0.0, 0.0, -0.666)
SQUARE = [HOME, (-0.15, 0.15, -0.60), (0.15, 0.15, -0.60), (0.15, -0.15, -0.60), (-0.15, -0.15, -0.60),
          (-0.15, 0.15, -0.60)]
STAR = [HOME, (0.10, 0.0, -0.60), (-0.081, 0.059, -0.60), (0.031, -0.095, -0.60), (0.031, 0.095, -0.60),
        (-0.081, -0.059, -0.60), (0.10, 0.0, -0.60)]


@pytest.fixture(scope="module")
def kin(rig):
    return kinematics(rig)


def _geometry(rig):
    g = rig.geometry
    ang = np.radians(np.asarray(g.actuator_angles_deg))
    return g.link_length_m, g.platform_radius_m, g.joint_offset_m, g.stroke_m, np.cos(ang), np.sin(ang)


def _paper_ik(rig, P):
    """eq 6, 7, 9 typed from the paper, in numpy: (D - offset, U^2 - V) per actuator."""
    R1, R2, off, _, c, s = _geometry(rig)
    x, y, z = P[:, :1], P[:, 1:2], P[:, 2:3]
    U = (x + R2 * c) * c + (y + R2 * s) * s
    V = (x + R2 * c) ** 2 + (y + R2 * s) ** 2 + z**2 - R1**2
    disc = U**2 - V
    with np.errstate(invalid="ignore"):
        D = U + np.sqrt(disc)
    return D - off, disc


def _reachable_poses(rig, n, seed):
    rng = np.random.default_rng(seed)
    P = np.column_stack([rng.uniform(-0.35, 0.35, 8 * n), rng.uniform(-0.35, 0.35, 8 * n),
                         rng.uniform(-0.75, -0.40, 8 * n)])
    q, disc = _paper_ik(rig, P)
    stroke = rig.geometry.stroke_m
    ok = np.all(disc >= 0, axis=1) & np.all((q >= 0) & (q <= stroke), axis=1)
    assert ok.sum() >= n
    return P[ok][:n], P[~np.all(disc >= 0, axis=1)]


@pytest.mark.oracle("eq 6", "eq 7", "eq 8", "eq 9", "eq 13-19", "b:ik_expr", "b:fk_expr", by="numpy transcription of eq 6-9 and the IK-FK round trip")
def test_ik_then_fk_round_trip(rig, kin):
    P, _ = _reachable_poses(rig, 20000, seed=1)
    q = kin.ik(P)
    q_paper, _ = _paper_ik(rig, P)
    assert np.max(np.abs(q - q_paper)) < 1e-13
    back = kin.fk(q)
    err = np.max(np.linalg.norm(back - P, axis=1))
    assert err < 1e-12, err


def test_fk_then_ik_round_trip(rig, kin):
    rng = np.random.default_rng(2)
    q = rng.uniform(0.0, rig.geometry.stroke_m, (20000, 3))
    P = kin.fk(q)
    assert np.all(np.isfinite(P)) and np.all(P[:, 2] < 0)
    assert np.max(np.abs(kin.ik(P) - q)) < 1e-12


@pytest.mark.oracle("eq 1", "eq 2", "eq 3", "eq 4", "eq 13-19", "b:fk_expr", by="casadi rootfinder on the loop closure")
def test_fk_agrees_with_casadi_rootfinder(rig, kin):
    """Loop closure |A_i B_i|^2 = R1^2 (eq 4) built in casadi SX and solved by Newton."""
    R1, R2, off, stroke, c, s = _geometry(rig)
    p, q = ca.SX.sym("p", 3), ca.SX.sym("q", 3)
    res = []
    for i in range(3):
        D = off + q[i]
        A = ca.vertcat(D * c[i], D * s[i], 0.0)
        B = ca.vertcat(p[0] + R2 * c[i], p[1] + R2 * s[i], p[2])
        res.append(ca.sumsqr(A - B) - R1**2)
    closure = ca.Function("closure", [p, q], [ca.vertcat(*res)])
    solve = ca.rootfinder("solve", "newton", closure, {"abstol": 1e-15, "abstolStep": 1e-16, "max_iter": 100})
    rng = np.random.default_rng(3)
    Q = rng.uniform(0.0, stroke, (400, 3))
    guess = np.tile([[0.0], [0.0], [-0.6]], (1, len(Q)))
    numeric = np.array(solve.map(len(Q))(guess, Q.T)).T
    residual = np.array(closure.map(len(Q))(numeric.T, Q.T))
    assert np.max(np.abs(residual)) < 1e-14
    err = np.max(np.linalg.norm(kin.fk(Q) - numeric, axis=1))
    assert err < 1e-13, err


@pytest.mark.oracle("eq 1-5", "b:ik_expr", by="invariant (loop closure)")
def test_ik_closes_the_loop_with_links_leaning_outward(rig, kin):
    R1, R2, off, _, c, s = _geometry(rig)
    P, _ = _reachable_poses(rig, 5000, seed=4)
    D = kin.ik(P) + off
    A = np.stack([D * c, D * s, np.zeros_like(D)], axis=-1)
    B = P[:, None, :] + R2 * np.stack([c, s, np.zeros(3)], axis=-1)[None]
    length = np.linalg.norm(A - B, axis=-1)
    assert np.max(np.abs(length - R1)) < 1e-13
    U = np.einsum("nij,ij->ni", B[..., :2], np.stack([c, s], axis=-1))
    assert np.all(D >= U)  # eq 9's + root: A_i beyond B_i along the actuator direction


@pytest.mark.oracle("eq 17", "eq 18", by="sympy identity with the printed form")
def test_printed_and_dependency_free_fk_agree():
    printed, free = sk.forward_printed(), sk.forward()
    assert sp.simplify(printed.x - free.x) == 0
    assert sp.simplify(printed.y - free.y) == 0
    assert sp.simplify(printed.z_radicand - free.z_radicand) == 0
    f_printed = sp.lambdify((sk.Q1, sk.Q2, sk.Q3), [printed.x, printed.y], "numpy")
    f_free = sp.lambdify((sk.Q1, sk.Q2, sk.Q3), [free.x, free.y], "numpy")
    Q = np.random.default_rng(5).uniform(0.2, 0.7, (10000, 3)).T
    assert np.max(np.abs(np.array(f_printed(*Q)) - np.array(f_free(*Q)))) < 1e-13


@pytest.mark.oracle("eq 14-18", by="sympy identity")
def test_dependency_free_fk_solves_eq_14_to_16():
    """x_p, y_p from Q alone satisfy eq 14-15 and 14-16 (differences: linear in x_p, y_p)."""
    x, y, z, R1 = sk.x_p, sk.y_p, sk.z_p, sk.R1
    Q1, Q2, Q3, r3 = sk.Q1, sk.Q2, sk.Q3, sp.sqrt(3)
    eq14 = x**2 + Q1**2 - 2 * x * Q1 + y**2 + z**2 - R1**2
    eq15 = x**2 + Q2**2 / 4 + x * Q2 + y**2 + 3 * Q2**2 / 4 - r3 * y * Q2 + z**2 - R1**2
    eq16 = x**2 + Q3**2 / 4 + x * Q3 + y**2 + 3 * Q3**2 / 4 + r3 * y * Q3 + z**2 - R1**2
    fk = sk.forward()
    at = {x: fk.x, y: fk.y}
    assert sp.simplify((eq14 - eq15).subs(at)) == 0
    assert sp.simplify((eq14 - eq16).subs(at)) == 0
    assert sp.simplify(eq14.subs(at).subs(z, fk.z)) == 0  # eq 19 closes eq 14


@pytest.mark.oracle("eq 10-16", by="sympy derivation")
def test_q_is_d_minus_r2_not_r_i():
    """eq 13 -> 14-16 holds with Q_i = D_i - R2 (the paper writes D_i - R_i)."""
    x, y, z, R1, R2 = sk.x_p, sk.y_p, sk.z_p, sk.R1, sk.R2
    D = sp.symbols("D1:4", real=True)
    closure = sk.loop_closure(D)  # eq 12
    Q = [d - R2 for d in D]
    r3 = sp.sqrt(3)
    eq14 = x**2 + Q[0] ** 2 - 2 * x * Q[0] + y**2 + z**2 - R1**2
    eq15 = x**2 + Q[1] ** 2 / 4 + x * Q[1] + y**2 + 3 * Q[1] ** 2 / 4 - r3 * y * Q[1] + z**2 - R1**2
    eq16 = x**2 + Q[2] ** 2 / 4 + x * Q[2] + y**2 + 3 * Q[2] ** 2 / 4 + r3 * y * Q[2] + z**2 - R1**2
    for lhs, rhs in zip(closure, (eq14, eq15, eq16)):
        assert sp.expand(lhs - rhs) == 0
    # Read as R1 the substitution breaks the loop closure.
    wrong = eq14.subs(R2, R1)
    assert sp.expand(closure[0] - wrong) != 0


def test_singularity_is_s_zero():
    """The linear system for (x_p, y_p) from eq 14-15 and 14-16 has determinant 2 sqrt(3) S."""
    x, y = sk.x_p, sk.y_p
    Q1, Q2, Q3, r3 = sk.Q1, sk.Q2, sk.Q3, sp.sqrt(3)
    rows = [(-2 * Q1 - Q2, r3 * Q2), (-2 * Q1 - Q3, -r3 * Q3)]  # coefficients of x_p, y_p in eq14 - eq15/16
    det = sp.Matrix(rows).det()
    assert sp.expand(det - 2 * r3 * sk.forward().S) == 0


@pytest.mark.oracle("eq 5", "eq 8", "eq 9", by="sympy identity")
def test_reachability_is_the_discriminant_of_eq_5():
    D = sp.Symbol("D", real=True)
    ik = sk.inverse()
    for U, V, disc, d in zip(ik.U, ik.V, ik.discriminant, ik.D):
        quad = D**2 - 2 * U * D + V  # eq 5 with eq 6-7
        roots = sp.solve(quad, D)
        assert sp.expand(disc - (U**2 - V)) == 0
        assert any(sp.simplify(r - d) == 0 for r in roots)


def test_unreachable_and_singular_raise_never_nan(rig, kin):
    rng = np.random.default_rng(6)
    wide = np.column_stack([rng.uniform(-0.8, 0.8, 400), rng.uniform(-0.8, 0.8, 400), rng.uniform(-0.9, -0.3, 400)])
    _, disc = _paper_ik(rig, wide)
    unreachable = wide[np.any(disc < 0, axis=1)]
    assert len(unreachable) >= 50
    for p in unreachable[:20]:
        with pytest.raises(UnreachableError, match="outside the workspace"):
            kin.ik(p)
    with pytest.raises(UnreachableError, match="outside the workspace"):
        kin.ik(unreachable[:50])  # vectorised: one bad pose fails the batch
    with pytest.raises(UnreachableError, match="stroke"):
        kin.ik([0.0, 0.0, -0.74])  # reachable by the links but needs x1 < 0
    with pytest.raises(UnreachableError, match="stroke"):
        kin.fk([0.1, 0.2, 0.6])
    with pytest.raises(UnreachableError, match="stroke"):
        kin.fk([-0.01, 0.2, 0.3])
    for bad in ([np.nan, 0.0, -0.6], [0.0, 0.0], "x"):
        with pytest.raises(InputError):
            kin.ik(bad)
    assert issubclass(UnreachableError, InputError)


def test_singular_fk_raises(rig_text):
    """With joint_offset < R2, Q_i = x1_i - 0.05 can make S = 0 inside the stroke."""
    from rigtext import edit_rig
    from tpmgen.config import parse_rig

    r = parse_rig(edit_rig(rig_text, "geometry", "joint_offset_m", "0.05"))
    k = kinematics(r)
    for q in ([0.05, 0.05, 0.05], [0.15, 0.15, 0.0], [0.0, 0.15, 0.15]):  # Q = (a, a, -a/2) and all 0
        with pytest.raises(SingularError, match="S = "):
            k.fk(q)
    with pytest.raises(SingularError):
        k.fk(np.array([[0.3, 0.3, 0.3], [0.15, 0.15, 0.0]]))
    assert np.all(np.isfinite(k.fk([0.3, 0.3, 0.3])))


def _path_pistons(kin, corners, per_segment=4001):
    pts = [np.linspace(a, b, per_segment) for a, b in zip(corners[:-1], corners[1:])]
    return kin.ik(np.concatenate(pts))


@pytest.mark.parametrize("name,corners", [("square", SQUARE), ("star", STAR)])
def test_paper_paths_keep_30_mm_margin(rig, kin, name, corners):
    q = _path_pistons(kin, np.asarray(corners))
    stroke = rig.geometry.stroke_m
    margin = np.minimum(q.min(axis=0), stroke - q.max(axis=0))
    print(f"{name}: margin per actuator {np.round(margin * 1e3, 2)} mm, "
          f"range {np.round(q.min(axis=0) * 1e3, 1)}..{np.round(q.max(axis=0) * 1e3, 1)} mm")
    assert np.all(margin >= 0.030), margin


def test_home_pistons(rig, kin):
    q = kin.ik(np.asarray(HOME))
    assert np.allclose(q, q[0], atol=1e-15)
    # On the axis U_i = R2 and U_i^2 - V_i = R1^2 - z^2: D_i = R2 + sqrt(R1^2 - z^2) (paper-notes: 144.9 mm).
    g = rig.geometry
    expected = g.platform_radius_m + math.sqrt(g.link_length_m**2 - HOME[2] ** 2) - g.joint_offset_m
    assert q[0] == pytest.approx(expected, abs=1e-15)
    assert round(q[0] * 1e3, 1) == 144.9
    assert 0.0 < q[0] < rig.geometry.stroke_m


@pytest.mark.oracle("eq 9", "b:ik_root_expr", "b:ik_rates_expr_1", "b:ik_rates_expr_2", "b:ik_rates_expr_3",
                    by="finite differences")
def test_inverse_rates_match_finite_differences(rig):
    """x1', x1'', x1''' from sk.inverse_rates along a smooth path, vs central differences."""
    values = {k: sp.Float(v) for k, v in sk.constants(rig).items()}
    rates = sk.inverse_rates()
    (xd, yd, zd) = sk.pose_rates
    args = (*sk.POSE, *xd, *yd, *zd)
    fns = {i: sp.lambdify(args, [e.xreplace(values) for e in rates[i]], "numpy") for i in (1,)}  # 120 deg
    # The firmware's form (tpm_ik_rates passes r = sqrt(U^2 - V) in): the same rates, with r
    # from the pose, for every actuator.
    ik = sk.inverse()
    from_root = sk.inverse_rates_from_root()
    root_fns = {i: sp.lambdify(args, [ik.x1[i].xreplace(values)] + [
        e.xreplace({sk.ROOTS[i]: sp.sqrt(ik.discriminant[i])}).xreplace(values) for e in from_root[i]], "numpy")
        for i in range(3)}

    def path(t, k=0):
        w = np.array([1.3, 0.9, 2.1])
        amp = np.array([0.1, 0.08, 0.04])
        base = np.array([0.0, 0.0, -0.62])
        return (base if k == 0 else 0) + amp * w**k * np.sin(w * t + k * np.pi / 2)

    t, h = 0.7, 1e-4
    vals = np.concatenate([path(t, 0), *[[path(t, k)[i] for k in (1, 2, 3)] for i in range(3)]])
    kin = kinematics(rig)
    for i, f in [*fns.items(), *root_fns.items()]:
        x1, v, a, j = f(*vals)
        q = [kin.ik(path(t + m * h))[i] for m in (-2, -1, 0, 1, 2)]
        assert x1 == pytest.approx(q[2], abs=1e-14)
        assert v == pytest.approx((q[3] - q[1]) / (2 * h), rel=1e-6)
        assert a == pytest.approx((q[3] - 2 * q[2] + q[1]) / h**2, rel=1e-4)
        assert j == pytest.approx((q[4] - 2 * q[3] + 2 * q[1] - q[0]) / (2 * h**3), rel=2e-2)


def test_rotated_rig_round_trips(rig_text):
    """Actuators at 30/150/270 deg: FK (solved in the rotated frame, then rotated back) inverts IK."""
    from rigtext import edit_rig
    from tpmgen.config import parse_rig
    from tpmgen.reference.kinematics import Kinematics

    rotated = parse_rig(edit_rig(rig_text, "geometry", "actuator_angles_deg", "[30.0, 150.0, 270.0]"))
    kin = Kinematics(rotated)
    rng = np.random.default_rng(11)
    poses = np.asarray(rotated.geometry.home_m) + rng.uniform([-0.1, -0.1, -0.05], [0.1, 0.1, 0.05], (500, 3))
    poses = poses[kin.reachable(poses)]
    assert len(poses) > 400
    assert np.max(np.abs(kin.fk(kin.ik(poses)) - poses)) < 1e-12
