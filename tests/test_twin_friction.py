"""The twin's friction map (docs/twin.md, "Friction map"): Stribeck friction, dependent on the
velocity and the chamber pressures, per axis; its rig keys and its envelope draws. Checked
against the formula typed from the docs, a breakaway test and a steady-state force balance."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from tpmgen import config
from tpmgen.errors import ConfigError

CENTRE = 5.0
P_REST = 3.5e5
P_SUPPLY = 6.0e5      # the supply at the valves (the rates take it: supply droop)


def _with_friction(rig, **kw):
    return dataclasses.replace(rig, friction=dataclasses.replace(rig.friction, **kw))


@pytest.fixture(scope="module")
def ideal():
    return config.load_rig("ideal")


@pytest.fixture(scope="module")
def mapped(ideal):
    """Axis A: Stribeck and seal load; B: both, stronger, more friction; C: the map off, less friction."""
    return _with_friction(ideal, stribeck_velocity_m_per_s=(0.01, 0.02, 0.0),
                          seal_load_n_per_pa=(1e-5, 2e-5, 0.0), axis_factor=(1.0, 1.3, 0.8))


def friction_from_docs(rig, axis, v, pa, pb, sigma):
    """docs/twin.md: F_fr = sigma (F_C + (F_S - F_C) exp(-(v/v_s)^2)) + K_f v, both forces plus
    K_seal (P_a + P_b - 2 P_e), K_c, K_s, K_f times the axis factor."""
    p, f = rig.pneumatics, rig.friction
    load = f.seal_load_n_per_pa[axis] * (pa + pb - 2 * p.exhaust_pressure_pa)
    fc = f.axis_factor[axis] * p.coulomb_friction_n + load
    fs = f.axis_factor[axis] * p.static_friction_n + load
    vs = f.stribeck_velocity_m_per_s[axis]
    weight = math.exp(-(v / vs) ** 2) if vs > 0 else 0.0
    return sigma * (fc + (fs - fc) * weight) + f.axis_factor[axis] * p.viscous_friction_n_s_per_m * v


@pytest.mark.oracle("b:plant_mode_rates_expr", by="numpy transcription of the friction map")
def test_moving_acceleration_is_the_documented_map(mapped):
    from tpmgen.reference.plant import _functions

    rng = np.random.default_rng(4)
    area, mass = mapped.piston_area_m2, mapped.pneumatics.moving_mass_kg
    for axis in range(3):
        rates = _functions(mapped, axis)[0]
        for _ in range(50):
            v = rng.uniform(-0.05, 0.05)
            sigma = 1.0 if v >= 0 else -1.0
            pa, pb = rng.uniform(1.2e5, 5.9e5, 2)
            got = float(rates(0.2, v, pa, pb, 0.0, 0.0, CENTRE, sigma, P_SUPPLY)[1])
            want = (area * (pa - pb) - friction_from_docs(mapped, axis, v, pa, pb, sigma)) / mass
            assert got == pytest.approx(want, rel=1e-12, abs=1e-9)


def test_map_off_is_eq_24(mapped):
    """Both keys 0 (axis C): the moving acceleration is eq 24's (-K_f x2 - K_c sigma + A (P_a - P_b)) / M,
    with the axis factor on K_f and K_c."""
    from tpmgen.reference.plant import _functions

    p, factor = mapped.pneumatics, mapped.friction.axis_factor[2]
    rates = _functions(mapped, 2)[0]
    for v, pa, pb in ((0.03, 4e5, 2e5), (-0.2, 1.5e5, 5e5), (1e-6, 3.5e5, 3.5e5)):
        sigma = 1.0 if v > 0 else -1.0
        want = (-(p.viscous_friction_n_s_per_m * factor) * v - (p.coulomb_friction_n * factor) * sigma
                + mapped.piston_area_m2 * (pa - pb)) / p.moving_mass_kg
        assert float(rates(0.2, v, pa, pb, 0.0, 0.0, CENTRE, sigma, P_SUPPLY)[1]) == pytest.approx(want, rel=1e-14)


@pytest.mark.oracle("b:plant_stick_expr", by="breakaway test against the documented static force")
def test_breakaway_at_the_pressure_dependent_static_force_per_axis(mapped):
    """A stuck piston with the valve closed holds while |A (P_a - P_b)| is below its axis's
    F_S = factor K_s + K_seal (P_a + P_b - 2 P_e), and breaks away just above it."""
    from tpmgen.reference.plant import Plant

    area, pe = mapped.piston_area_m2, mapped.pneumatics.exhaust_pressure_pa
    pb = P_REST
    for ratio, moves in ((0.995, False), (1.005, True)):
        plant = Plant(mapped, pistons_m=[0.25] * 3, noise=False)
        for axis in range(3):
            f = mapped.friction
            # F_S at P_a = pb + dp: solve A dp = ratio (factor K_s + K_seal (2 pb + dp - 2 P_e))
            ks = f.axis_factor[axis] * mapped.pneumatics.static_friction_n
            k = f.seal_load_n_per_pa[axis]
            dp = ratio * (ks + k * (2 * pb - 2 * pe)) / (area - ratio * k)
            plant.state[axis, 2], plant.state[axis, 3] = pb + dp, pb
        plant.substep(np.full(3, CENTRE))
        assert np.all((plant.state[:, 1] != 0.0) == moves), (ratio, plant.state[:, 1])


def test_steady_velocity_balances_the_map(mapped):
    """A constant force F on the moving piston (its pressures frozen): x2 settles where F equals
    the documented friction at that velocity (brentq on the transcription)."""
    from scipy.integrate import solve_ivp
    from scipy.optimize import brentq

    from tpmgen.reference.plant import _functions

    area, mass = mapped.piston_area_m2, mapped.pneumatics.moving_mass_kg
    for axis in range(3):
        rates = _functions(mapped, axis)[0]
        pa, pb = 4.6e5, 3.0e5
        force = area * (pa - pb)
        v_star = brentq(lambda v: force - friction_from_docs(mapped, axis, v, pa, pb, 1.0), 1e-9, 10.0)
        sol = solve_ivp(lambda t, y: [float(rates(0.2, y[0], pa, pb, 0.0, 0.0, CENTRE, 1.0, P_SUPPLY)[1])],
                        (0.0, 40.0 * mass / (mapped.friction.axis_factor[axis] * 50.0)), [1e-4],
                        rtol=1e-10, atol=1e-12)
        assert sol.y[0, -1] == pytest.approx(v_star, rel=1e-6)


def test_friction_keys_take_a_number_or_three(ideal, tmp_path):
    base = config.shipped_rig_text("ideal")
    rig = config.parse_rig(base + "\n[friction]\nstribeck_velocity_m_per_s = 0.01\naxis_factor = [1.0, 1.2, 0.9]\n")
    assert rig.friction.stribeck_velocity_m_per_s == (0.01, 0.01, 0.01)
    assert rig.friction.axis_factor == (1.0, 1.2, 0.9)
    assert rig.friction.seal_load_n_per_pa == (0.0, 0.0, 0.0)
    for bad, words in (("axis_factor = [1.0, 1.2]", "exactly 3"), ("axis_factor = 0.0", "friction.axis_factor"),
                       ("stribeck_velocity_m_per_s = [0.01, -1.0, 0.0]", "[0.0, 1.0]"),
                       ("seal_load_n_per_pa = true", "friction.seal_load_n_per_pa"), ("stiction = 1.0", "unknown")):
        with pytest.raises(ConfigError) as exc:
            config.parse_rig(base + f"\n[friction]\n{bad}\n", "rig.toml")
        assert words in str(exc.value) and "rig.toml" in str(exc.value)


def test_envelope_draws_one_factor_per_axis(rig):
    from tpmgen.sim import envelope as ev

    env = ev.parse('[ranges]\n"friction.axis_factor" = { scale = [0.5, 1.5], per_axis = true }\n'
                   '"friction.stribeck_velocity_m_per_s" = [0.005, 0.02]\n', "env.toml", rig)
    values, _ = ev.draw(env, rig, ev.streams(0, 1)[0])
    factors = values["friction.axis_factor"]
    assert len(set(factors)) == 3 and all(0.5 <= f <= 1.5 for f in factors)
    vs = values["friction.stribeck_velocity_m_per_s"]
    assert len(vs) == 3 and vs[0] == vs[1] == vs[2]
    drawn = ev.plant_rig(rig, values, "env.toml")
    assert drawn.friction.axis_factor == factors
    with pytest.raises(ConfigError, match="shared by the three actuators"):
        ev.parse('[ranges]\n"pneumatics.coulomb_friction_n" = { scale = [0.5, 1.5], per_axis = true }\n',
                 "env.toml", rig)
    with pytest.raises(ConfigError, match=r"env.toml.*friction.axis_factor"):
        ev.parse('[ranges]\n"friction.axis_factor" = { scale = [0.5, 20.0], per_axis = true }\n', "env.toml", rig)
