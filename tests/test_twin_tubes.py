"""The twin's valve-to-cylinder lines (docs/twin.md, "Tubes"): the line volume joins the dead
volume and its sound travel time the loop latency; checked against the formulas typed from
the docs (the C plant with tubes against the reference: firmware_tests/test_twin_friction_plant.py)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from tpmgen import config
from tpmgen.errors import ConfigError
from tpmgen.model.formulas import plant_parameter_values


@pytest.fixture(scope="module")
def tubed(rig):
    return dataclasses.replace(rig, tubes=dataclasses.replace(rig.tubes, length_m=0.8, inner_diameter_m=0.004))


def test_tube_volume_and_delay_are_the_documented_formulas(rig, tubed):
    p = rig.pneumatics
    volume = math.pi * 0.004 ** 2 / 4 * 0.8
    c = math.sqrt(p.specific_heat_ratio * p.gas_constant_j_per_kg_k * p.supply_temperature_k)
    got, off = plant_parameter_values(tubed), plant_parameter_values(rig)
    assert got["Delta"] == pytest.approx(p.dead_length_m + volume / rig.piston_area_m2, rel=1e-14)
    assert got["latency_s"] == pytest.approx(rig.plant.latency_s + 0.8 / c, rel=1e-14)
    assert 0.8 / c == pytest.approx(2.33e-3, rel=1e-2)          # 343 m/s at 293 K
    assert off["Delta"] == p.dead_length_m and off["latency_s"] == rig.plant.latency_s   # absent: off
    assert {k: v for k, v in got.items() if k not in ("Delta", "latency_s")} == \
        {k: v for k, v in off.items() if k not in ("Delta", "latency_s")}


def test_tube_keys_are_checked():
    base = config.shipped_rig_text("default")
    for bad, words in (("length_m = -0.1", "tubes.length_m"), ("inner_diameter_m = 0.2", "tubes.inner_diameter_m"),
                       ("length_m = 9.0", "exceeds 0.1 s")):
        rig_text = base.replace("latency_s = 0.005", "latency_s = 0.08") + f"\n[tubes]\n{bad}\n"
        with pytest.raises(ConfigError) as exc:
            config.parse_rig(rig_text, "rig.toml")
        assert words in str(exc.value) and "rig.toml" in str(exc.value)
