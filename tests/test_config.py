"""The rig schema and loader: the default rig, units and sources, values and hashing."""

import dataclasses
import math
import re
import tomllib

import pytest

from rigtext import edit_rig
from tpmgen.config import Rig, iter_fields, load_rig, parse_rig, shipped_rig_text
from tpmgen.errors import ConfigError

# Name suffix -> the unit the schema must declare for it.
SUFFIX_UNITS = {"_m": "m", "_kg": "kg", "_pa": "Pa", "_s": "s", "_hz": "Hz", "_v": "V", "_k": "K",
                "_n": "N", "_deg": "deg", "_m2": "m^2", "_n_s_per_m": "N s/m", "_j_per_kg_k": "J/(kg K)"}
PHYSICAL_TABLES = ("geometry", "pneumatics", "valve", "sensors", "sampling")


def test_default_rig_values(rig):
    assert rig.name == "default" and rig.source == "<default rig>"
    assert rig.geometry.stroke_m == 0.5 and rig.sampling.control_rate_hz == 200.0
    assert rig.piston_area_m2 == pytest.approx(math.pi * 0.025**2 / 4, rel=1e-15)
    assert rig.control_period_s == 0.005
    assert len(rig.hash) == 64


def test_every_field_has_unit_and_doc(rig):
    leaves = list(iter_fields(rig))
    assert len(leaves) > 40
    for path, _value, unit, doc in leaves:
        assert doc.strip(), path
        name = path.rsplit(".", 1)[1]
        for suffix in sorted(SUFFIX_UNITS, key=len, reverse=True):
            if ("_per_" in name) != ("_per_" in suffix):
                continue  # c2_per_s is 1/s, not s: only compound suffixes judge compound names
            if name.endswith(suffix):
                assert unit == SUFFIX_UNITS[suffix], (path, unit)
                break


def test_every_physical_value_has_a_source_comment(rig_text):
    """Each key line of the physical tables carries a trailing '# source or rationale'."""
    table, checked = None, 0
    for line in rig_text.splitlines():
        s = line.strip()
        if s.startswith("["):
            table = s.strip("[]")
        elif "=" in s and not s.startswith("#") and table in PHYSICAL_TABLES:
            checked += 1
            assert re.search(r"#\s*\S.{8,}", s), f"[{table}] {s}"
    assert checked >= 30


def test_parse_matches_load_and_hash_tracks_values(rig, rig_text):
    again = parse_rig(rig_text, file="copy.toml")
    assert again == rig and again.hash == rig.hash and again.source == "copy.toml"
    changed = parse_rig(edit_rig(rig_text, "pneumatics", "moving_mass_kg", "3.5"))
    assert changed.pneumatics.moving_mass_kg == 3.5
    assert changed != rig and changed.hash != rig.hash
    # Comments and layout do not change the hash: it is of the values.
    assert parse_rig("# a comment\n" + rig_text).hash == rig.hash


def test_integer_accepted_for_number(rig_text):
    r = parse_rig(edit_rig(rig_text, "geometry", "stroke_m", "1"))
    assert r.geometry.stroke_m == 1.0 and isinstance(r.geometry.stroke_m, float)


def test_to_dict_round_trips_through_the_schema(rig):
    data = rig.to_dict()
    assert set(data) == {f.name for f in dataclasses.fields(Rig) if not f.metadata.get("internal")}
    assert data["geometry"]["home_m"] == [0.0, 0.0, -0.666]
    leaves = {path for path, *_ in iter_fields(rig)}
    flat = set()

    def walk(d, prefix):
        for k, v in d.items():
            walk(v, f"{prefix}{k}.") if isinstance(v, dict) else flat.add(prefix + k)

    walk(data, "")
    assert flat == leaves


def test_config_error_carries_file_and_key(rig_text):
    with pytest.raises(ConfigError) as info:
        parse_rig(edit_rig(rig_text, "geometry", "stroke_m", "-0.5"), file="rig.toml")
    err = info.value
    assert err.file == "rig.toml" and err.key == "geometry.stroke_m"
    assert str(err) == "rig.toml: geometry.stroke_m: got -0.5 m; expected a value in [0.001, 10.0]"


def test_load_rig_from_path(tmp_path, rig_text):
    path = tmp_path / "r.toml"
    path.write_text(rig_text, encoding="utf-8")
    assert load_rig(path).source == str(path)
    assert load_rig(str(path)) == load_rig()


def test_singular_home_is_rejected(rig_text):
    """With joint_offset = 0.05 m and R2 = 0.10 m, Q_i = x1_i - 0.05 can be 0 (S = 0)."""
    text = edit_rig(rig_text, "geometry", "joint_offset_m", "0.05")
    assert parse_rig(text).geometry.joint_offset_m == 0.05  # the usual home is fine there
    # At (0, 0, -R1) the links hang vertically: D_i = R2, so Q_i = 0 on all three and S = 0.
    bad = edit_rig(text, "geometry", "home_m", "[0.0, 0.0, -0.75]")
    with pytest.raises(ConfigError, match=r"geometry\.home_m: .*singular"):
        parse_rig(bad)


def test_default_toml_is_plain_toml(rig_text):
    data = tomllib.loads(rig_text)
    twin = {"plant", "cylinder", "platform", "payload", "friction", "supply"}     # the twin's effect tables
    assert set(data) == {"rig", "geometry", "pneumatics", "valve", "sensors", "sampling", "controller"} | twin
    assert set(tomllib.loads(shipped_rig_text("ideal"))) == set(data) - twin   # the paper's plant: no effects


def test_keys_added_later_default_to_the_value_they_replaced(rig_text):
    """A rig file written before the PID and SMC had their own dead-zone blend loads, with
    the blend every law ran with then (0.02); a given value is read and checked like any other."""
    old = edit_rig(edit_rig(rig_text, "controller.pid", "dead_zone_blend", None),
                   "controller.smc", "dead_zone_blend", None)
    assert "[controller.smc]" in old and "[controller.pid]" in old
    r = parse_rig(old)
    assert r.controller.pid.dead_zone_blend == 0.02 and r.controller.smc.dead_zone_blend == 0.02
    assert r.controller.output.dead_zone_blend == parse_rig(rig_text).controller.output.dead_zone_blend
    given = parse_rig(edit_rig(old, "controller.smc", "dead_zone_blend", "0.05"))
    assert given.controller.smc.dead_zone_blend == 0.05 and given.hash != r.hash
    with pytest.raises(ConfigError) as info:
        parse_rig(edit_rig(old, "controller.smc", "dead_zone_blend", "0.0"), file="rig.toml")
    assert info.value.key == "controller.smc.dead_zone_blend"
    # the other keys stay required
    with pytest.raises(ConfigError, match="missing key") as info:
        parse_rig(edit_rig(old, "controller.smc", "eta_per_s", None))
    assert info.value.key == "controller.smc.eta_per_s"


def test_defaults_pass_the_fields_checks(monkeypatch, rig_text):
    """A defaulted key is coerced and checked like a given one: a schema default outside
    its own range is a ConfigError naming the key, not a silently bad rig."""
    import tpmgen.controller_config as cc

    old = edit_rig(rig_text, "controller.smc", "dead_zone_blend", None)
    fields = {f.name: f for f in dataclasses.fields(cc.SMC)}
    monkeypatch.setattr(fields["dead_zone_blend"], "default", 0.0)
    with pytest.raises(ConfigError) as info:
        parse_rig(old)
    assert info.value.key == "controller.smc.dead_zone_blend"


def test_a_rig_without_the_stiction_preload_loads_with_it_off(rig_text):
    """The breakaway preload's keys came later: a rig file without [controller.stiction] or
    the PID's and SMC's own gains loads with every gain 0 (off, as it ran before); a given
    value is read and checked like any other, naming its key."""
    from rigtext import drop_table

    old = drop_table(rig_text, "controller.stiction")
    for law in ("controller.pid", "controller.smc"):
        old = edit_rig(old, law, "stiction_gain_per_n", None)
    assert "[controller.stiction]" not in old and "stiction_gain_per_n" not in old
    r = parse_rig(old)
    st = r.controller.stiction
    assert st.gain_per_n == 0.0 and r.controller.pid.stiction_gain_per_n == 0.0
    assert r.controller.smc.stiction_gain_per_n == 0.0
    assert st.reference_speed_m_per_s > 0.0 and st.velocity_window_m_per_s > 0.0
    given = parse_rig(old + "\n[controller.stiction]\ngain_per_n = 0.002\n")
    assert given.controller.stiction.gain_per_n == 0.002 and given.hash != r.hash
    assert given.controller.stiction.velocity_window_m_per_s == st.velocity_window_m_per_s
    for key, bad in (("gain_per_n", "-0.001"), ("reference_speed_m_per_s", "0.0"),
                     ("velocity_window_m_per_s", "-1e-4")):
        with pytest.raises(ConfigError) as info:
            parse_rig(old + f"\n[controller.stiction]\n{key} = {bad}\n", file="rig.toml")
        assert info.value.key == f"controller.stiction.{key}"
    with pytest.raises(ConfigError, match="unknown key") as info:
        parse_rig(old + "\n[controller.stiction]\ngain = 0.002\n")
    assert info.value.key == "controller.stiction.gain"
    with pytest.raises(ConfigError) as info:
        parse_rig(edit_rig(old, "controller.smc", "stiction_gain_per_n", "-1.0"))
    assert info.value.key == "controller.smc.stiction_gain_per_n"
