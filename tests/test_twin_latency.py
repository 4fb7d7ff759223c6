"""The loop latency (plant.latency_s), checked independently of how the plant splits it:
the delay recovered by cross-correlation, the plant against CVODES fed the delayed valve
voltages from the definition, the rig key's range and the shipped rigs."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tpmgen import config
from tpmgen.errors import ConfigError
from tpmgen.reference.plant import Plant
from tpmgen.sim import cvodes


def with_latency(rig, latency_s, **pneumatics):
    pn = dataclasses.replace(rig.pneumatics, **pneumatics)
    return dataclasses.replace(rig, pneumatics=pn, plant=dataclasses.replace(rig.plant, latency_s=latency_s))


def smooth_command(rig, seconds, seed=0):
    """Sums of sines below 25 Hz around the centre: band-limited, so it interpolates exactly."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(round(seconds / rig.control_period_s))) * rig.control_period_s
    v = np.full((t.size, 3), rig.valve.voltage_centre_v)
    for i in range(3):
        for f, a, ph in zip(rng.uniform(1.0, 25.0, 8), rng.uniform(0.1, 0.4, 8), rng.uniform(0, 2 * np.pi, 8)):
            v[:, i] += a * np.sin(2 * np.pi * f * t + ph)
    return v


def replay(rig, volts):
    plant = Plant(rig, noise=False)
    xs = [plant.state.copy()]
    for v in volts:
        plant.step(v)
        xs.append(plant.state.copy())
    return np.array(xs)


def delay_by_cross_correlation(a, b, sample_s, upsample=32):
    """The lag of b behind a: the peak of their cross-correlation, both band-limited signals
    interpolated by zero-padding their spectra."""
    n = a.size
    taper = np.hanning(n)          # no jump at the ends; zero padding: no circular wrap
    fa, fb = np.fft.rfft((a - a.mean()) * taper, 2 * n), np.fft.rfft((b - b.mean()) * taper, 2 * n)
    cross = np.fft.irfft(np.conj(fa) * fb, 2 * n * upsample)
    lag = int(np.argmax(cross))
    if lag > cross.size // 2:
        lag -= cross.size
    return lag * sample_s / upsample


@pytest.mark.parametrize("latency_s", [0.0025, 0.005, 0.0073])
@pytest.mark.oracle("b:plant_latency_split_expr", by="cross-correlation of the delayed response with the undelayed one")
def test_latency_is_recovered_by_cross_correlation(ideal_rig, latency_s):
    """The plant is time-invariant and at rest until the first command reaches the valve, so
    the twin's chamber pressures are the ideal plant's delayed by L: the cross-correlation of
    the two responses peaks at L within 0.2 ms (its resolution 0.16 ms). Pressures, not the
    spool: between samples the spool bends at every held command (its lag, 3 ms, is shorter
    than the period), so it is not band-limited and its interpolated correlation is biased."""
    volts = smooth_command(ideal_rig, 2.0)
    ideal = replay(ideal_rig, volts)[40:]                # after the first 0.2 s
    late = replay(with_latency(ideal_rig, latency_s), volts)[40:]
    for i in range(3):
        for j in (2, 3):
            got = delay_by_cross_correlation(ideal[:, i, j], late[:, i, j], ideal_rig.control_period_s)
            assert got == pytest.approx(latency_s, abs=2e-4)


@pytest.mark.parametrize("latency_s", [0.0, 0.0013, 0.005, 0.0127])
@pytest.mark.oracle("b:plant_latency_split_expr", by="casadi CVODES fed the voltages delayed by definition")
def test_delayed_plant_matches_cvodes_without_friction(ideal_rig, latency_s):
    """No stick-slip (no events): the fixed-step plant with the latency split inside its
    sub-steps is within 1e-6 m of CVODES on the voltages delayed from the definition."""
    rig = with_latency(ideal_rig, latency_s, coulomb_friction_n=0.0, static_friction_n=0.0)
    volts = smooth_command(rig, 0.4, seed=3)
    xs = replay(rig, volts)
    assert np.all((xs[:, :, 0] > 0.0) & (xs[:, :, 0] < rig.geometry.stroke_m))
    cv, _, _ = cvodes.integrate_profile(rig, volts, xs[0])
    assert np.abs(cv[:, :, 0] - xs[:, :, 0]).max() <= 1e-6
    assert np.abs(cv[:, :, 2:4] - xs[:, :, 2:4]).max() <= 1.0


def test_delayed_plant_with_friction_matches_cvodes():
    """The default rig's latency (5 ms) and a fractional 7.3 ms, with eq 24's stick-slip, on
    the paper's plant with the default's null and seal leakage and the spool's first-order lag
    (the latency's check; the second-order spool gives 5.6e-8 m at 10 sub-steps, 8e-7 at 5, not
    bounded here). cvodes.CvodesActuator integrates each actuator alone with eq 24's constant
    friction, so the rig has no coupling or supply droop (they tie the axes together) and no
    friction map (on the default's map the plants differ by 5.5 mm: the map is not in that
    model). The fixed-step plant converges to CVODES at RK4's order (the latency's split and
    the located events cost no order): <= 2e-8 m at 10 sub-steps, >= 8x less than at 5."""
    from rigtext import default_with_only

    rig = config.parse_rig(default_with_only("latency", "null_leakage", "cylinder_leakage"), "latency-stick-slip.toml")
    for twin in (rig, with_latency(rig, 0.0073)):
        volts = smooth_command(twin, 0.3, seed=5)
        cv, ev, _ = cvodes.integrate_profile(twin, volts, Plant(twin).state)
        assert len(ev) >= 3
        err = {}
        for n in (5, 10):
            coarse = dataclasses.replace(twin, sampling=dataclasses.replace(twin.sampling, plant_substeps=n))
            err[n] = np.abs(replay(coarse, volts)[:, :, 0] - cv[:, :, 0]).max()
        assert err[10] <= 2e-8 and err[10] <= err[5] / 8, err


def test_valve_segments_follow_the_definition(ideal_rig):
    rig = with_latency(ideal_rig, 0.0073)        # one period and 2.3 ms
    volts = np.arange(12.0).reshape(4, 3)
    seg = cvodes.valve_segments(rig, volts)
    assert [len(s) for s in seg] == [2, 2, 2, 2]
    assert seg[0][0][0] == pytest.approx(0.0023) and np.all(seg[0][0][1] == 5.0) and np.all(seg[0][1][1] == 5.0)
    assert np.all(seg[2][0][1] == volts[0]) and np.all(seg[2][1][1] == volts[1])


def test_zero_latency_is_the_paper_plant(ideal_rig):
    """latency_s = 0 gives the ideal plant's bits: the command acts from its own sample."""
    volts = smooth_command(ideal_rig, 0.2)
    a = replay(ideal_rig, volts)
    b = replay(with_latency(ideal_rig, 0.0), volts)
    np.testing.assert_array_equal(a, b)


def test_shipped_rigs():
    from rigtext import TWIN_EFFECTS, default_with_only

    twin, ideal = config.load_rig(), config.load_rig("ideal")
    assert twin.plant.latency_s == 0.005 and ideal.plant.latency_s == 0.0
    assert ideal.name == "ideal" and twin.name == "default"
    # the default is the twin with every effect on but the tubes (docs/twin.md); the ideal rig has none
    assert twin.valve.natural_frequency_hz == 100.0 and ideal.valve.natural_frequency_hz == 0.0
    assert twin.valve.null_leakage_kg_per_s_pa > 0.0 and ideal.valve.null_leakage_kg_per_s_pa == 0.0
    for effect, keys in TWIN_EFFECTS.items():
        changed = []
        for table, key in keys:
            section = getattr(twin, table)
            field = next(f for f in dataclasses.fields(section) if f.name == key)
            off = field.default if field.default is not dataclasses.MISSING else field.default_factory()
            changed.append(getattr(section, key) != off)        # a key absent takes its off value
        assert any(changed) == (effect != "tubes"), (effect, changed)
    # the same parts: with the twin's effects removed the default is the ideal rig's plant
    # (each actuator's fixed 3.0 kg then stands for the slider and the platform reflected at home)
    bare = config.parse_rig(default_with_only(), "bare.toml")
    skip = {"rig", "source", "hash", "controller"}
    assert {f.name: getattr(bare, f.name) for f in dataclasses.fields(bare) if f.name not in skip} == \
        {f.name: getattr(ideal, f.name) for f in dataclasses.fields(ideal) if f.name not in skip}
    # the controllers differ only in the gains `tpmgen tune` set on the twin (the lines of
    # the default rig that name their record); the ideal rig keeps its ideal-plant tuning
    from tpmgen.sim import tune
    from tpmgen.symbolic.controller import GAIN_KEYS

    tuned = {name for law in tune.SEARCH_SPACE.values() for name in law}
    twin_text = config.default_rig_text()
    assert {GAIN_KEYS[n].rpartition(".")[2] for n in tuned} == {
        line.split(" = ")[0] for line in twin_text.splitlines() if "# tuned: bench/results/tune/" in line}
    values = {n: tune._rig_value(twin, GAIN_KEYS[n]) for n in tuned}
    aligned = config.parse_rig(tune.with_gains(config.shipped_rig_text("ideal"), values, "twin's", values))
    assert aligned.controller == twin.controller
    assert ideal.controller != twin.controller


@pytest.mark.parametrize("value, expect", [("-0.001", "[0.0, 0.1]"), ("0.5", "[0.0, 0.1]"), ('"fast"', "a number")])
def test_latency_key_is_checked(tmp_path, value, expect):
    text = config.default_rig_text().replace("latency_s = 0.005", f"latency_s = {value}")
    with pytest.raises(ConfigError) as exc:
        config.parse_rig(text, "twin.toml")
    assert "twin.toml" in str(exc.value) and "plant.latency_s" in str(exc.value) and expect in str(exc.value)


def test_unknown_twin_key_is_refused():
    text = config.default_rig_text().replace("latency_s = 0.005", "latency_s = 0.005\nlatency_jitter_s = 1e-4")
    with pytest.raises(ConfigError, match="plant.latency_jitter_s"):
        config.parse_rig(text, "twin.toml")
