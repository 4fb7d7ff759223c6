"""The simulated actuators: sticking, breakaway, end stops, encoder, seeded noise."""

import numpy as np
import pytest

from tpmgen.errors import InputError
from tpmgen.reference.plant import Plant, initial_state

CENTRE = 5.0


def _plant(rig, pa, pb, x1=0.25, **kw):
    plant = Plant(rig, pistons_m=[x1, x1, x1], **kw)
    plant.state[:, 2] = pa
    plant.state[:, 3] = pb
    return plant


def test_initial_state_at_home(rig):
    s = initial_state(rig)
    assert s.shape == (3, 5)
    assert np.allclose(s[:, 0], 0.144883, atol=1e-6) and np.all(s[:, 1] == 0) and np.all(s[:, 4] == 0)


def test_stick_holds_the_piston_under_a_small_force(rig):
    A, Ks = rig.piston_area_m2, rig.pneumatics.static_friction_n
    dp = np.array([0.5, 0.9, -0.99]) * Ks / A
    plant = _plant(rig, 3.5e5 + dp, 3.5e5)
    for _ in range(40):  # 0.2 s, valve closed
        plant.step(np.full(3, CENTRE))
    assert np.all(plant.state[:, 0] == 0.25) and np.all(plant.state[:, 1] == 0.0)


def test_breakaway_above_static_friction(rig):
    A, p = rig.piston_area_m2, rig.pneumatics
    force = 1.3 * p.static_friction_n
    plant = _plant(rig, 3.5e5 + np.array([force, 0.5 * force, -0.5 * force]) / A, 3.5e5)
    plant.substep(np.full(3, CENTRE))
    expected = (force - p.coulomb_friction_n) / p.moving_mass_kg * plant.dt_s
    assert plant.state[0, 1] == pytest.approx(expected, rel=2e-2)
    for _ in range(20):
        plant.step(np.full(3, CENTRE))
    assert plant.state[0, 0] > 0.25 + 1e-4  # it moved ...
    assert np.all(plant.state[1:, 0] == 0.25)  # ... the two held below K_s did not


def test_end_stops(rig):
    stroke = rig.geometry.stroke_m
    plant = Plant(rig, pistons_m=[stroke - 0.05, 0.05, 0.25])
    seen_max, seen_min = 0.0, 1.0
    for _ in range(60):
        plant.step(np.array([10.0, 0.0, CENTRE]))
        seen_max, seen_min = max(seen_max, plant.state[0, 0]), min(seen_min, plant.state[1, 0])
    assert seen_max == stroke and plant.state[0, 0] == stroke
    assert seen_min == 0.0 and plant.state[1, 0] == 0.0
    assert plant.state[0, 1] == 0.0 and plant.state[1, 1] == 0.0  # restitution 0: stops dead
    assert plant.state[0, 2] > 5e5 and plant.state[1, 3] > 5e5       # pushing against the ends


def test_encoder_rounds_to_its_resolution(rig):
    res = rig.sensors.encoder_resolution_m
    plant = Plant(rig, pistons_m=[0.1234564, 0.1234566, 0.2000004])
    m = plant.measure()
    steps = m[:, 0] / res
    assert np.allclose(steps, np.round(steps), atol=1e-6)
    assert np.all(np.abs(m[:, 0] - plant.state[:, 0]) <= res / 2 + 1e-15)
    assert m[0, 0] == pytest.approx(0.123456, abs=1e-12) and m[1, 0] == pytest.approx(0.123457, abs=1e-12)


def test_seeded_noise_is_reproducible(rig):
    def run(seed, noise=True):
        plant = Plant(rig, seed=seed, noise=noise)
        out = []
        for _ in range(30):
            plant.step(np.array([5.5, 4.6, 5.0]))
            out.append(plant.measure())
        return np.array(out), plant

    a, pa = run(7)
    b, _ = run(7)
    c, _ = run(8)
    clean, pc = run(7, noise=False)
    assert np.array_equal(a, b)
    assert not np.array_equal(a[:, :, 1:], c[:, :, 1:])
    assert np.array_equal(a[:, :, 0], clean[:, :, 0])  # noise never touches the encoder
    assert np.array_equal(pa.state, pc.state)  # measuring does not disturb the plant
    std = rig.sensors.pressure_noise_std_pa
    assert 0.5 * std < np.std(a[:, :, 1:] - clean[:, :, 1:]) < 1.5 * std


def test_noise_generator_statistics():
    from tpmgen.reference.noise import GaussianNoise

    gen = GaussianNoise(123)
    x = np.array([gen.normal() for _ in range(200000)])
    assert abs(x.mean()) < 5 / np.sqrt(x.size)
    assert x.std() == pytest.approx(1.0, rel=0.01)           # std error ~0.16 %
    assert np.mean(np.abs(x) > 3) == pytest.approx(0.0027, rel=0.15)
    again = GaussianNoise(123)
    assert [again.normal() for _ in range(10)] == x[:10].tolist()


def test_step_rejects_bad_voltages(rig):
    plant = Plant(rig)
    for bad in ([5.0, 5.0], [5.0, np.nan, 5.0]):
        with pytest.raises(InputError):
            plant.step(bad)
