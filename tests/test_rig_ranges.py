"""Every number of the rig schema declares its physical range in the schema, and rig check
names the key and the range when a value is outside it."""

import dataclasses
import typing

import pytest

from rigtext import edit_rig
from tpmgen.config import Rig, load_rig, parse_rig, rig_problems
from tpmgen.errors import ConfigError
from tpmgen.schema import range_text


def _numeric_fields(cls, prefix=""):
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if f.metadata.get("internal"):
            continue
        tp = hints[f.name]
        if typing.get_origin(tp) in (typing.Union, getattr(__import__("types"), "UnionType")):
            tp = next(a for a in typing.get_args(tp) if a is not type(None))
        path = f"{prefix}.{f.name}" if prefix else f.name
        if dataclasses.is_dataclass(tp):
            yield from _numeric_fields(tp, path)
        elif tp in (int, float) or typing.get_origin(tp) is tuple:
            yield path, f


NUMERIC = list(_numeric_fields(Rig))


def test_every_number_declares_a_range():
    missing = [path for path, f in NUMERIC if f.metadata.get("range") is None]
    assert not missing, f"rig keys without a physical range in the schema: {missing}"
    assert len(NUMERIC) > 60


def test_the_default_rig_lies_inside_every_range():
    rig = load_rig()
    for path, f in NUMERIC:
        lo, hi, lo_open, hi_open = f.metadata["range"]
        value = rig
        for part in path.split("."):
            value = getattr(value, part)
        for v in (value if isinstance(value, tuple) else (value,)):
            assert (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi), (path, v)


@pytest.mark.parametrize("path, f", NUMERIC, ids=[p for p, _ in NUMERIC])
def test_above_the_range_is_rejected_naming_key_and_range(path, f, rig_text):
    lo, hi, lo_open, hi_open = f.metadata["range"]
    default = load_rig()
    for part in path.split("."):
        default = getattr(default, part)
    table, key = path.rsplit(".", 1)
    too_big = hi * 10 + 1 if hi > 0 else hi + 1
    literal = repr(float(too_big)) if not isinstance(default, int) else str(int(too_big))
    if isinstance(default, tuple):
        if default and isinstance(default[0], int):      # an array of integers (a rule map)
            literal = str(int(too_big))
        literal = "[" + ", ".join([literal] * (len(default) or 1)) + "]"   # an empty default: one entry
    with pytest.raises(ConfigError) as info:
        parse_rig(edit_rig(rig_text, table, key, literal), file="r.toml")
    assert info.value.key.startswith(path) and range_text(lo, hi, lo_open, hi_open) in str(info.value)


def test_every_problem_is_listed(rig_text):
    text = edit_rig(rig_text, "pneumatics", "bore_m", "1e308")
    text = edit_rig(text, "valve", "time_constant_s", "-1.0")
    text = edit_rig(text, "controller.pid", "kp_per_m", '"high"')
    text = edit_rig(text, "sampling", "extra_key", "1")
    problems = rig_problems(text, "r.toml")
    keys = [p.key for p in problems]
    assert keys == ["pneumatics.bore_m", "valve.time_constant_s", "sampling.extra_key", "controller.pid.kp_per_m"]
    with pytest.raises(ConfigError) as info:            # load raises the first of them
        parse_rig(text, "r.toml")
    assert info.value.key == "pneumatics.bore_m"


def test_cross_checks_are_all_listed(rig_text):
    text = edit_rig(rig_text, "pneumatics", "static_friction_n", "1.0")        # below Coulomb
    text = edit_rig(text, "geometry", "platform_radius_m", "0.9")             # above the link length
    keys = [p.key for p in rig_problems(text, "r.toml")]
    assert keys == ["pneumatics.static_friction_n", "geometry.platform_radius_m"]
    assert rig_problems(rig_text, "r.toml") == []
