"""Gains derived from the rig (docs/controller.md, "Gains derived from the rig"), the bandwidth
design (`--method bandwidth`): the formulas typed here from that page against
tpmgen.sim.gain_derive, the default rig giving the documented design values, another rig
giving other gains, and `tpmgen gains derive --out` writing a rig that rig check accepts.
The similarity derivation (the default method): tests/test_gain_similarity.py."""

from __future__ import annotations

import json
import math
import pytest

from rigtext import edit_rig
from tpmgen import config
from tpmgen.sim import gain_derive as gd
from tpmgen.symbolic.controller import gain_in_range


def _typed(rig, g_mid: float, m0: float) -> dict[str, float]:
    L = 1.5 * (rig.plant.latency_s + rig.valve.time_constant_s) + 0.5 / rig.sampling.control_rate_hz
    w_c = math.pi / (6 * L)
    K = w_c / g_mid
    w_s = w_c / 2
    a, sm = rig.controller.ait2fc, rig.controller.smooth
    return {"M0": m0, "c2_sm": 3 * w_s, "c1_sm": 3 * w_s * w_s, "c0_sm": w_s**3, "z_max_sm": 0.05 / K,
            "g_u_sm": K / 2 / (a.input_scale_s2_per_m * a.initial_slope), "phi_sw_sm": sm.rho_max / (K / 4),
            "M2_sm": K / 4 * 2 * m0 * m0}


@pytest.fixture(scope="module")
def rigs():
    base = config.load_rig()
    text = config.default_rig_text()
    for key, value in (("bore_m", "0.032"), ("stroke_m", "0.4"), ("moving_mass_kg", "3.5")):
        text = edit_rig(text, "pneumatics" if key != "stroke_m" else "geometry", key, value)
    text = edit_rig(text, "plant", "latency_s", "0.008")
    return base, config.parse_rig(text, "other.toml")


def test_the_formulas_of_the_docs(rigs):
    for rig in rigs:
        der = gd.derive(rig, "bandwidth")
        want = _typed(rig, der.g_mid_m_per_s3, der.m0_m_per_s3)
        for name, value in want.items():
            assert der.gains[name] == pytest.approx(value, rel=1e-4), name
        assert der.crossover_rad_s * der.loop_delay_s == pytest.approx(math.pi / 6, rel=1e-12)
        assert all(gain_in_range(n, v) for n, v in der.gains.items())


def test_default_rig_gives_the_documented_design(rigs):
    der = gd.derive(rigs[0], "bandwidth")
    assert der.loop_delay_s == pytest.approx(0.0145, abs=1e-12)
    # G follows the sliders' own 2.3 kg (the twin's platform is coupled, not lumped into them)
    assert round(der.crossover_rad_s, 1) == 36.1 and round(der.g_mid_m_per_s3) == 4737
    assert (der.gains["c1_sm"], der.gains["c2_sm"], der.gains["c0_sm"]) == (977.96, 54.165, 5885.8)
    assert (der.gains["g_u_sm"], der.gains["M2_sm"], der.gains["z_max_sm"]) == (0.10478, 20555.0, 6.5587)


def test_another_bore_stroke_and_latency_give_other_gains(rigs):
    a, b = (gd.derive(r, "bandwidth") for r in rigs)
    assert b.loop_delay_s > a.loop_delay_s and b.crossover_rad_s < a.crossover_rad_s
    assert b.g_mid_m_per_s3 != a.g_mid_m_per_s3 and b.gains["g_u_sm"] != a.gains["g_u_sm"]


def test_command_writes_a_rig_that_checks(tmp_path, capsys):
    """In process (tpmgen.cli.main), so the default rig's model is the session's."""
    from tpmgen.cli import main

    out = tmp_path / "derived.toml"
    assert main(["gains", "derive", "--method", "bandwidth", "--out", str(out), "--json"]) == 0
    gains = json.loads(capsys.readouterr().out)["gains"]
    rig = config.load_rig(out)
    assert rig.controller.smooth.c1_per_s2 == gains["c1_sm"] and rig.controller.stfsmc.m0_m_per_s3 == gains["M0"]
    assert rig.controller.smooth.output_scale == gains["g_u_sm"]
    assert main(["gains", "derive", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and "exists" in err[0]
