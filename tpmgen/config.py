"""Rig files: the TOML schema for one manipulator, validated, typed, SI units.

A rig file has the tables ``[rig]``, ``[geometry]``, ``[pneumatics]``, ``[valve]``,
``[sensors]``, ``[sampling]`` and ``[controller]`` (with sub-tables). Every key is
required, unknown keys are rejected, and every value is checked for type and physical
sense. Errors are :class:`~tpmgen.errors.ConfigError` naming the file, the key path, the
value and what was expected. The embedded default rig is ``tpmgen/rigs/default.toml``.

Field names carry their unit (``_m``, ``_kg``, ``_pa``, ``_s``, ``_hz``, ``_v``); the
``unit`` and ``doc`` in each field's metadata are what ``tpmgen rig show`` prints.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
import typing
import types
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from tpmgen.errors import ConfigError

from tpmgen.schema import in_range, nonempty, nonnegative, positive, spec


# --------------------------------------------------------------------------- sections


@dataclass(frozen=True)
class RigInfo:
    name: str = spec("", "short name of the rig", nonempty)
    description: str = spec("", "what this rig describes")


@dataclass(frozen=True)
class Geometry:
    link_length_m: float = spec("m", "R1: length of each parallel link A_i B_i (eq 1)", positive)
    platform_radius_m: float = spec("m", "R2: distance from platform centre P to each joint B_i (eq 1)", positive)
    actuator_angles_deg: tuple[float, ...] = spec(
        "deg", "beta_i = gamma_i: direction of each actuator in the base plane (eq 2-3)", length=3
    )
    joint_offset_m: float = spec(
        "m", "D_i = joint_offset_m + x1_i: joint A_i's distance from the base centre at piston position 0",
        positive,
    )
    stroke_m: float = spec("m", "l: usable stroke of each rodless actuator (DGC-25-500: 0.5 m)", positive)
    home_m: tuple[float, ...] = spec("m", "home pose of the platform centre (x, y, z); z < 0 below the base", length=3)


@dataclass(frozen=True)
class Pneumatics:
    bore_m: float = spec("m", "piston diameter (DGC-25: 25 mm); area A = pi bore^2 / 4", positive)
    moving_mass_kg: float = spec("kg", "M: carriage, link share and payload moved by one actuator", positive)
    viscous_friction_n_s_per_m: float = spec("N s/m", "K_f: viscous friction coefficient (eq 20)", nonnegative)
    coulomb_friction_n: float = spec("N", "K_c: Coulomb (sliding) friction force (eq 24)", nonnegative)
    static_friction_n: float = spec("N", "K_s: static (breakaway) friction force (eq 24), >= Coulomb", nonnegative)
    dead_length_m: float = spec("m", "Delta: residual chamber volume expressed as a length of bore (eq 20)", positive)
    supply_pressure_pa: float = spec("Pa", "P_s: absolute supply pressure (paper: 6e5)", positive)
    exhaust_pressure_pa: float = spec("Pa", "P_e: absolute exhaust (atmospheric) pressure (paper: 1e5)", positive)
    supply_temperature_k: float = spec("K", "T_s: supply air temperature (paper: 293 K)", positive)
    chamber_temperature_k: float = spec("K", "T_a = T_b: chamber air temperature (eq 22-23)", positive)
    specific_heat_ratio: float = spec("", "k: ratio of specific heats of air (paper: 1.4)", in_range(1.0, 2.0, lo_open=True))
    gas_constant_j_per_kg_k: float = spec("J/(kg K)", "R: specific gas constant of air", positive)
    discharge_coefficient: float = spec("", "C_d: valve discharge coefficient (paper: 0.8)", in_range(0.0, 1.0, lo_open=True))
    end_stop_restitution: float = spec("", "fraction of speed kept (reversed) when the piston hits a stroke end", in_range(0.0, 1.0))


@dataclass(frozen=True)
class Valve:
    full_open_area_m2: float = spec(
        "m^2", "w x_max: geometric orifice area at full spool travel (C_d times it is the effective area)", positive
    )
    time_constant_s: float = spec("s", "first-order lag of the spool (MPYE: a few ms)", positive)
    dead_zone_v: float = spec("V", "half-width of the dead zone around the centre voltage", nonnegative)
    voltage_min_v: float = spec("V", "lowest command voltage", )
    voltage_max_v: float = spec("V", "highest command voltage")
    voltage_centre_v: float = spec("V", "voltage at which the spool is centred (closed)")


@dataclass(frozen=True)
class Sensors:
    encoder_resolution_m: float = spec("m", "linear encoder quantum (paper: 1 um)", positive)
    pressure_noise_std_pa: float = spec("Pa", "standard deviation of the chamber pressure sensor noise", nonnegative)
    pressure_resolution_pa: float = spec("Pa", "step of the converted pressure reading (span / 2^bits)", positive)


@dataclass(frozen=True)
class Sampling:
    control_rate_hz: float = spec("Hz", "controller sample rate (paper: 200 Hz)", positive)
    plant_substeps: int = spec("", "plant integration steps per control period (>= 10)", in_range(10, 10000))


@dataclass(frozen=True)
class PlantEffects:
    """Effects of the real rig that the paper's plant leaves out (docs/twin.md); an absent
    key turns its effect off."""
    latency_s: float = spec("s", "loop latency from sensor sampling to valve actuation, fractions of a control "
                            "period included (0: off)", in_range(0.0, 0.1), default=0.0)


@dataclass(frozen=True)
class Cylinder:
    """Leakage of the cylinder's seals (docs/twin.md); absent: no leakage."""
    piston_leak_kg_per_s_pa: float = spec("kg/(s Pa)", "laminar leakage across the piston, chamber a to b, per Pa "
                                          "of pressure difference (0: off)", in_range(0.0, 1e-8), default=0.0)
    atmosphere_leak_kg_per_s_pa: float = spec("kg/(s Pa)", "laminar leakage from each chamber to the atmosphere, "
                                              "per Pa above the exhaust pressure (0: off)", in_range(0.0, 1e-8),
                                              default=0.0)


from tpmgen.controller_config import ControllerConfig, validate_controller  # noqa: E402


@dataclass(frozen=True)
class Rig:
    rig: RigInfo
    geometry: Geometry
    pneumatics: Pneumatics
    valve: Valve
    sensors: Sensors
    sampling: Sampling
    controller: ControllerConfig
    plant: PlantEffects = field(default_factory=PlantEffects,
                                metadata={"unit": "", "doc": "twin effects of the simulated plant", "checks": ()})
    cylinder: Cylinder = field(default_factory=Cylinder,
                               metadata={"unit": "", "doc": "the cylinders' seal leakage", "checks": ()})
    # Not part of the file: where it came from and the hash of its values.
    source: str = field(default="<default>", compare=False, metadata={"internal": True})
    hash: str = field(default="", compare=False, metadata={"internal": True})

    @property
    def name(self) -> str:
        return self.rig.name

    @property
    def piston_area_m2(self) -> float:
        return math.pi * self.pneumatics.bore_m**2 / 4.0

    @property
    def control_period_s(self) -> float:
        return 1.0 / self.sampling.control_rate_hz

    def to_dict(self) -> dict[str, Any]:
        """The rig's values as plain data (tables -> dicts), without source and hash."""
        out = {}
        for f in dataclasses.fields(self):
            if f.metadata.get("internal"):
                continue
            out[f.name] = _to_plain(getattr(self, f.name))
        return out


def _to_plain(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj):
        return {f.name: _to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple):
        return [_to_plain(v) for v in obj]
    return obj


# --------------------------------------------------------------------------- parsing


def _type_name(tp: Any) -> str:
    if tp is float:
        return "a number"
    if tp is int:
        return "an integer"
    if tp is str:
        return "a string"
    if tp is bool:
        return "true or false"
    return str(tp)


def _coerce(value: Any, tp: Any, length: int | None, file: str, key: str) -> Any:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):     # an optional table: X | None
        if value is None:
            return None
        (inner,) = [a for a in typing.get_args(tp) if a is not type(None)]
        return _coerce(value, inner, length, file, key)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"got {value!r}; expected a table", file=file, key=key)
        return _build(tp, value, file, key)
    if origin is tuple:
        (elem_tp, _ellipsis) = typing.get_args(tp)
        if not isinstance(value, list):
            raise ConfigError(f"got {value!r}; expected an array of {length} numbers", file=file, key=key)
        if length is not None and len(value) != length:
            raise ConfigError(
                f"got {len(value)} elements {value!r}; expected exactly {length}", file=file, key=key
            )
        return tuple(_coerce(v, elem_tp, None, file, f"{key}[{i}]") for i, v in enumerate(value))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"got {value!r}; expected a number", file=file, key=key)
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"got {value!r}; expected a finite number", file=file, key=key)
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"got {value!r}; expected an integer", file=file, key=key)
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"got {value!r}; expected true or false", file=file, key=key)
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"got {value!r}; expected a string", file=file, key=key)
        return value
    raise TypeError(f"unsupported field type {tp!r}")  # a schema bug, not a user error


def _build(cls: type, table: dict[str, Any], file: str, prefix: str) -> Any:
    hints = typing.get_type_hints(cls)
    fields = [f for f in dataclasses.fields(cls) if not f.metadata.get("internal")]
    known = {f.name for f in fields}
    for key in table:
        if key not in known:
            path = f"{prefix}.{key}" if prefix else key
            raise ConfigError(
                f"unknown key; expected one of: {', '.join(sorted(known))}", file=file, key=path
            )
    values = {}
    for f in fields:
        path = f"{prefix}.{f.name}" if prefix else f.name
        tp = hints[f.name]
        defaulted = f.name not in table and (f.default is not dataclasses.MISSING
                                             or f.default_factory is not dataclasses.MISSING)
        if f.name not in table and not defaulted:
            what = "a table" if dataclasses.is_dataclass(tp) else _type_name(tp)
            unit = f.metadata.get("unit")
            unit_txt = f" in {unit}" if unit else ""
            doc = f.metadata.get("doc")
            doc_txt = f" ({doc})" if doc else ""
            raise ConfigError(f"missing key; expected {what}{unit_txt}{doc_txt}", file=file, key=path)
        if not defaulted:
            given = table[f.name]
        elif dataclasses.is_dataclass(tp):
            given = {}    # an optional table: built from its own fields' defaults
        else:
            given = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        value = _coerce(given, tp, f.metadata.get("length"), file, path)
        for check in f.metadata.get("checks", ()):   # a default passes the same checks
            problem = check(value)
            if problem:
                unit = f.metadata.get("unit")
                unit_txt = f" {unit}" if unit else ""
                raise ConfigError(f"got {given!r}{unit_txt}; expected {problem}", file=file, key=path)
        values[f.name] = value
    return cls(**values)


def _hash_values(data: dict[str, Any]) -> str:
    canonical = json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(canonical.encode()).hexdigest()


def _cross_checks(rig: Rig, file: str) -> None:
    """Checks that involve several fields."""
    pn, va, geo = rig.pneumatics, rig.valve, rig.geometry
    if pn.static_friction_n < pn.coulomb_friction_n:
        raise ConfigError(
            f"got {pn.static_friction_n!r} N; expected >= pneumatics.coulomb_friction_n "
            f"({pn.coulomb_friction_n!r} N): breakaway friction is at least the sliding friction",
            file=file, key="pneumatics.static_friction_n")
    if pn.exhaust_pressure_pa >= pn.supply_pressure_pa:
        raise ConfigError(
            f"got {pn.supply_pressure_pa!r} Pa; expected > pneumatics.exhaust_pressure_pa "
            f"({pn.exhaust_pressure_pa!r} Pa)", file=file, key="pneumatics.supply_pressure_pa")
    if not (va.voltage_min_v < va.voltage_centre_v < va.voltage_max_v):
        raise ConfigError(
            f"got min {va.voltage_min_v!r} V, centre {va.voltage_centre_v!r} V, max {va.voltage_max_v!r} V; "
            "expected min < centre < max", file=file, key="valve.voltage_centre_v")
    half_span = min(va.voltage_max_v - va.voltage_centre_v, va.voltage_centre_v - va.voltage_min_v)
    if va.dead_zone_v >= half_span:
        raise ConfigError(
            f"got {va.dead_zone_v!r} V; expected less than the half voltage span ({half_span!r} V)",
            file=file, key="valve.dead_zone_v")
    if geo.platform_radius_m >= geo.link_length_m:
        raise ConfigError(
            f"got {geo.platform_radius_m!r} m; expected < geometry.link_length_m ({geo.link_length_m!r} m)",
            file=file, key="geometry.platform_radius_m")
    if geo.home_m[2] >= 0:
        raise ConfigError(f"got z = {geo.home_m[2]!r} m; expected z < 0 (the platform hangs below the base)",
                          file=file, key="geometry.home_m")
    offset = geo.actuator_angles_deg[0]
    spacing_ok = all(
        abs(((a - offset - 120.0 * i) + 180.0) % 360.0 - 180.0) < 1e-9
        for i, a in enumerate(geo.actuator_angles_deg))
    if not spacing_ok:
        raise ConfigError(
            f"got {list(geo.actuator_angles_deg)!r} deg; expected three directions 120 deg apart "
            "in counter-clockwise order (theta0, theta0 + 120, theta0 + 240)",
            file=file, key="geometry.actuator_angles_deg")
    plant_step = 1.0 / (rig.sampling.control_rate_hz * rig.sampling.plant_substeps)
    if va.time_constant_s < plant_step:
        # RK4 on the spool lag is unstable for steps above ~2.8 time constants; keep one.
        raise ConfigError(
            f"got {va.time_constant_s!r} s; expected >= the plant step {plant_step!r} s "
            "(1 / (sampling.control_rate_hz * sampling.plant_substeps)) so that the simulated spool "
            "lag stays stable", file=file, key="valve.time_constant_s")
    validate_controller(rig.controller, file)
    # Home must be reachable and inside the stroke; kinematics lives in the reference layer.
    from tpmgen.reference.kinematics import home_check

    problem = home_check(rig)
    if problem:
        raise ConfigError(f"got {list(geo.home_m)!r} m; expected a pose that every link reaches with "
                          f"each piston inside its stroke, but the {problem}", file=file, key="geometry.home_m")


def parse_rig(text: str, file: str = "<string>") -> Rig:
    """Parses and validates rig TOML text; raises ConfigError naming file and key."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML: {exc}", file=file) from None
    rig = _build(Rig, data, file, "")
    rig = dataclasses.replace(rig, source=file, hash=_hash_values(rig.to_dict()))
    _cross_checks(rig, file)
    return rig


DEFAULT_RIG_NAME = "default.toml"


def default_rig_text() -> str:
    return resources.files("tpmgen").joinpath("rigs", DEFAULT_RIG_NAME).read_text(encoding="utf-8")


SHIPPED_RIGS = ("default", "ideal")   # tpmgen/rigs/<name>.toml: the twin, and the paper's plant


def shipped_rig_text(name: str) -> str:
    return resources.files("tpmgen").joinpath("rigs", f"{name}.toml").read_text(encoding="utf-8")


def load_rig(path: str | Path | None = None) -> Rig:
    """Loads a rig file, or the embedded default rig when ``path`` is None; a shipped rig's
    name (``default``, ``ideal``) loads it unless a file of that name exists."""
    if path is None:
        return parse_rig(default_rig_text(), file="<default rig>")
    if isinstance(path, str) and path in SHIPPED_RIGS and not Path(path).exists():
        if path == "default":
            return parse_rig(default_rig_text(), file="<default rig>")
        return parse_rig(shipped_rig_text(path), file=f"<{path} rig>")
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError("no such file; expected the path of a rig TOML file", file=str(p)) from None
    except IsADirectoryError:
        raise ConfigError("is a directory; expected a rig TOML file", file=str(p)) from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"not UTF-8 text (byte {exc.start}); expected a UTF-8 rig TOML file",
                          file=str(p)) from None
    except OSError as exc:
        raise ConfigError(f"cannot read ({exc.strerror}); expected a readable rig TOML file",
                          file=str(p)) from None
    return parse_rig(text, file=str(p))


def iter_fields(obj: Any, prefix: str = ""):
    """Yields (key path, value, unit, doc) for every leaf of a rig section, in schema order."""
    for f in dataclasses.fields(obj):
        if f.metadata.get("internal"):
            continue
        value = getattr(obj, f.name)
        path = f"{prefix}.{f.name}" if prefix else f.name
        if dataclasses.is_dataclass(value):
            yield from iter_fields(value, path)
        else:
            yield path, value, f.metadata.get("unit", ""), f.metadata.get("doc", "")
