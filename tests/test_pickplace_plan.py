"""Pick-and-place planning without vision: quintic formulas, intercept, plan, cell settings."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from tpmgen import config, protocol
from tpmgen.pickplace.cell import CellConfig, Gripper, PickPlaceError
from tpmgen.pickplace.plan import PlanError, intercept, plan_pick_place, transfer_time_s
from tpmgen.symbolic import trajectory as st
from tpmgen.trajectory import quintic


@pytest.fixture(scope="module")
def rig():
    return config.load_rig()


def test_symbolic_quintic_is_the_one_numpy_evaluates():
    assert all(v == 0 for v in st.boundary_conditions().values())
    fns = [sp.lambdify(st.tau, e) for e in st.scaling_derivatives()]
    tau = np.linspace(0.0, 1.0, 101)
    for f, got in zip(fns, quintic(tau)):
        assert np.allclose(np.broadcast_to(f(tau), tau.shape), got, atol=1e-12)
    # The segment state is p0 + s(t/T) d and its time derivatives.
    exprs = st.segment_state()
    subs = {st.t: sp.Rational(3, 10), st.T: 2, **dict(zip(st.P0, (1, 2, 3))), **dict(zip(st.DELTA, (4, 5, 6)))}
    s, ds, dds, ddds = quintic(0.15)
    want = [1 + 4 * s, 2 + 5 * s, 3 + 6 * s] + [c * ds / 2 for c in (4, 5, 6)] + \
        [c * dds / 4 for c in (4, 5, 6)] + [c * ddds / 8 for c in (4, 5, 6)]
    assert np.allclose([float(e.subs(subs)) for e in exprs], want, atol=1e-12)


def moving(cfg, x0=0.02, y0=-0.12):
    return lambda t: np.array([x0, y0 + cfg.belt_speed_m_s * t])


def test_intercept_is_the_fixed_point_of_the_motion_time():
    cfg = CellConfig()
    obj = moving(cfg, x0=0.12, y0=-0.14)   # far enough that the speed limit sets the approach time
    t, grip, iterations = intercept(obj, 1.2, cfg)
    assert iterations > 2
    d = np.linalg.norm(np.array([*obj(t), cfg.approach_z_m]) - cfg.ready_tcp)
    assert transfer_time_s(d, cfg) > cfg.min_move_s
    assert t == pytest.approx(1.2 + transfer_time_s(d, cfg) + cfg.descend_s + cfg.settle_s, abs=1e-8)
    assert np.allclose(grip[:2], obj(t)) and grip[2] == cfg.grip_z_m


def test_plan_grips_where_the_object_will_be(rig):
    cfg = CellConfig()
    ts = rig.control_period_s
    plan = plan_pick_place(moving(cfg), 1.2, cfg, rig)
    names = [m.name for m in plan.moves]
    assert names == ["approach", "descend", "settle", "grip", "lift", "transfer", "lower", "release", "rise",
                     "return"]
    for m in plan.moves:
        assert abs(m.duration_s / ts - round(m.duration_s / ts)) < 1e-9, m
    assert plan.move_start_s("grip") == pytest.approx(plan.t_grip_s)
    assert np.allclose(plan.intercept_tcp_m[:2], moving(cfg)(plan.t_grip_s), atol=1e-12)
    grips = [m.gripper for m in plan.moves]
    assert grips == [False, False, False, True, True, True, True, False, False, False]
    assert np.allclose(plan.moves[-1].target_tcp_m, cfg.ready_tcp)
    assert np.allclose(plan.moves[6].target_tcp_m, cfg.place_tcp)
    msgs = plan.messages(cfg)
    decoded = [protocol.decode(m) for m in msgs]
    assert [c.seq for c in decoded] == list(range(len(msgs)))
    assert np.allclose(decoded[1].target_m, cfg.platform(plan.intercept_tcp_m), atol=1e-6)


def test_unreachable_intercept_is_refused(rig):
    cfg = CellConfig()
    with pytest.raises(PlanError, match="infeasible"):
        plan_pick_place(moving(cfg, x0=0.30), 1.2, cfg, rig)
    far = CellConfig(place_tcp_m=(-0.40, 0.0))
    with pytest.raises(PlanError, match="infeasible"):
        plan_pick_place(moving(far), 1.2, far, rig)


def test_capture_tolerance_comes_from_the_radius_range():
    g = Gripper()
    assert g.capture_tolerance_m == pytest.approx(0.015)
    assert g.strict_tolerance_m(0.050) == pytest.approx(0.015)
    assert g.strict_tolerance_m(0.060) == pytest.approx(0.005)
    assert g.vertical_tolerance_m(0.008) == pytest.approx(0.004)


@pytest.mark.parametrize("kwargs, word", [({"belt_speed_m_s": 0.0}, "belt_speed"),
                                          ({"belt_speed_m_s": float("nan")}, "belt_speed"),
                                          ({"radius_range_m": (0.03, 0.05)}, "radius_range"),
                                          ({"track_frames": 2}, "track_frames"),
                                          ({"descend_s": 0.0}, "descend_s"),
                                          ({"precision": "half"}, "precision")])
def test_bad_settings_are_named(kwargs, word):
    with pytest.raises(PickPlaceError, match=word):
        CellConfig(**kwargs)
