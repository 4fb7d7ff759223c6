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
from tpmgen.schema import in_range, nonnegative_upto, spec, text_length

# Forward kinematics is singular when |S| = |Q1Q2 + Q2Q3 + Q1Q3| <= this times (Q1^2 + Q2^2 +
# Q3^2 + R1^2). R1^2 keeps the scale finite where every Q_i -> 0 (links hanging straight
# down), a singular point that a scale of sum Q_i^2 alone would never flag.
SINGULAR_RELATIVE_TOLERANCE = 1e-9


# --------------------------------------------------------------------------- sections


@dataclass(frozen=True)
class RigInfo:
    name: str = spec("", "short name of the rig", text_length(1, 200))
    description: str = spec("", "what this rig describes", text_length(0, 2000))


@dataclass(frozen=True)
class Geometry:
    link_length_m: float = spec("m", "R1: length of each parallel link A_i B_i (eq 1)", in_range(1e-3, 10.0))
    platform_radius_m: float = spec("m", "R2: distance from platform centre P to each joint B_i (eq 1)", in_range(1e-3, 5.0))
    actuator_angles_deg: tuple[float, ...] = spec(
        "deg", "beta_i = gamma_i: direction of each actuator in the base plane (eq 2-3)", in_range(-360.0, 360.0), length=3
    )
    joint_offset_m: float = spec(
        "m", "D_i = joint_offset_m + x1_i: joint A_i's distance from the base centre at piston position 0",
        in_range(1e-3, 10.0),
    )
    stroke_m: float = spec("m", "l: usable stroke of each rodless actuator (DGC-25-500: 0.5 m)", in_range(1e-3, 10.0))
    home_m: tuple[float, ...] = spec("m", "home pose of the platform centre (x, y, z); z < 0 below the base", in_range(-10.0, 10.0), length=3)


@dataclass(frozen=True)
class Pneumatics:
    bore_m: float = spec("m", "piston diameter (DGC-25: 25 mm); area A = pi bore^2 / 4", in_range(1e-3, 0.5))
    moving_mass_kg: float = spec("kg", "M: carriage, link share and payload moved by one actuator", in_range(1e-3, 1000.0))
    viscous_friction_n_s_per_m: float = spec("N s/m", "K_f: viscous friction coefficient (eq 20)", nonnegative_upto(1e5))
    coulomb_friction_n: float = spec("N", "K_c: Coulomb (sliding) friction force (eq 24)", nonnegative_upto(1e5))
    static_friction_n: float = spec("N", "K_s: static (breakaway) friction force (eq 24), >= Coulomb", nonnegative_upto(1e5))
    dead_length_m: float = spec("m", "Delta: residual chamber volume expressed as a length of bore (eq 20)", in_range(1e-5, 1.0))
    supply_pressure_pa: float = spec("Pa", "P_s: absolute supply pressure (paper: 6e5)", in_range(1e4, 1e7))
    exhaust_pressure_pa: float = spec("Pa", "P_e: absolute exhaust (atmospheric) pressure (paper: 1e5)", in_range(1e3, 1e7))
    supply_temperature_k: float = spec("K", "T_s: supply air temperature (paper: 293 K)", in_range(150.0, 500.0))
    chamber_temperature_k: float = spec("K", "T_a = T_b: chamber air temperature (eq 22-23)", in_range(150.0, 500.0))
    specific_heat_ratio: float = spec("", "k: ratio of specific heats of air (paper: 1.4)", in_range(1.0, 2.0, lo_open=True))
    gas_constant_j_per_kg_k: float = spec("J/(kg K)", "R: specific gas constant of air", in_range(100.0, 5000.0))
    discharge_coefficient: float = spec("", "C_d: valve discharge coefficient (paper: 0.8)", in_range(0.0, 1.0, lo_open=True))
    end_stop_restitution: float = spec("", "fraction of speed kept (reversed) when the piston hits a stroke end", in_range(0.0, 1.0))


@dataclass(frozen=True)
class Valve:
    full_open_area_m2: float = spec(
        "m^2", "w x_max: geometric orifice area at full spool travel (C_d times it is the effective area)", in_range(1e-9, 1e-2)
    )
    time_constant_s: float = spec("s", "first-order lag of the spool (MPYE: a few ms)", in_range(1e-6, 1.0))
    dead_zone_v: float = spec("V", "half-width of the dead zone around the centre voltage", nonnegative_upto(100.0))
    voltage_min_v: float = spec("V", "lowest command voltage", in_range(-100.0, 100.0), )
    voltage_max_v: float = spec("V", "highest command voltage", in_range(-100.0, 100.0))
    voltage_centre_v: float = spec("V", "voltage at which the spool is centred (closed)", in_range(-100.0, 100.0))
    natural_frequency_hz: float = spec("Hz", "second-order spool dynamics: natural frequency; replaces the first-order "
                                       "lag (absent or 0: the lag)", in_range(0.0, 1000.0), default=0.0)
    damping_ratio: float = spec("", "second-order spool dynamics: damping ratio (with valve.natural_frequency_hz)",
                                in_range(0.0, 5.0), default=0.0)
    null_leakage_kg_per_s_pa: float = spec("kg/(s Pa)", "laminar leakage of each spool land at any spool position, "
                                           "supply to chamber and chamber to exhaust, per Pa across the land "
                                           "(absent or 0: off)", in_range(0.0, 1e-8), default=0.0)


@dataclass(frozen=True)
class Sensors:
    encoder_resolution_m: float = spec("m", "linear encoder quantum (paper: 1 um)", in_range(1e-10, 1e-2))
    pressure_noise_std_pa: float = spec("Pa", "standard deviation of the chamber pressure sensor noise", nonnegative_upto(1e6))
    pressure_resolution_pa: float = spec("Pa", "step of the converted pressure reading (span / 2^bits)", in_range(1e-6, 1e6))
    encoder_jitter_counts: float = spec("counts", "standard deviation of Gaussian jitter added to the position "
                                        "before the encoder rounds it, in encoder counts (0: off)",
                                        nonnegative_upto(100.0), default=0.0)
    pressure_offset_pa: float = spec("Pa", "zero-point offset added to every chamber pressure reading (0: off)",
                                     in_range(-1e5, 1e5), default=0.0)
    pressure_bandwidth_hz: float = spec("Hz", "cut-off frequency of the pressure sensors' first-order lag (0: off, "
                                        "no lag)", nonnegative_upto(1e5), default=0.0)
    sample_jitter_s: float = spec("s", "standard deviation of the sampling instant's jitter: the sensors are read "
                                  "|n| times it early, to the plant sub-step, within the control period (0: off)",
                                  nonnegative_upto(0.01), default=0.0)


@dataclass(frozen=True)
class Sampling:
    control_rate_hz: float = spec("Hz", "controller sample rate (paper: 200 Hz)", in_range(1.0, 1e5))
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


@dataclass(frozen=True)
class Friction:
    """The twin's friction map, per axis (docs/twin.md, "Friction map"): each key is a number
    (all three axes) or an array of three (axes A, B, C); absent: eq 24's constant friction."""
    stribeck_velocity_m_per_s: tuple[float, ...] = spec(
        "m/s", "Stribeck velocity: the sliding friction falls from the static to the Coulomb force over it "
        "(0: off)", in_range(0.0, 1.0), length=3, default=(0.0, 0.0, 0.0), per_axis=True)
    seal_load_n_per_pa: tuple[float, ...] = spec(
        "N/Pa", "static and Coulomb friction added per Pa of the chambers' summed gauge pressure, "
        "P_a + P_b - 2 P_e (the seals' load; 0: off)", in_range(0.0, 1e-3), length=3, default=(0.0, 0.0, 0.0),
        per_axis=True)
    axis_factor: tuple[float, ...] = spec(
        "", "factor on the pneumatics' Coulomb, static and viscous friction for the axis (1: as given)",
        in_range(0.0, 10.0, lo_open=True), length=3, default=(1.0, 1.0, 1.0), per_axis=True)


@dataclass(frozen=True)
class Tubes:
    """The valve-to-cylinder lines (docs/twin.md, "Tubes"); absent: the valve on the cylinder."""
    length_m: float = spec("m", "length of each valve-to-chamber line: its volume adds to the chamber's dead volume, "
                           "its sound travel time to the loop latency (0: off)", nonnegative_upto(10.0), default=0.0)
    inner_diameter_m: float = spec("m", "inner diameter of the lines", nonnegative_upto(0.05), default=0.004)


@dataclass(frozen=True)
class Supply:
    """The regulator and the supply line of the three valves (docs/twin.md, "Supply droop");
    absent: an ideal supply at pneumatics.supply_pressure_pa."""
    regulator_conductance_kg_per_s_pa: float = spec(
        "kg/(s Pa)", "mass flow the regulator and its line deliver per Pa of droop below the set pressure "
        "(pneumatics.supply_pressure_pa; 0: an ideal supply)", nonnegative_upto(1e-3), default=0.0)
    line_volume_m3: float = spec("m^3", "volume of the supply line and manifold between the regulator and the valves",
                                 in_range(1e-6, 0.1), default=5e-4)


@dataclass(frozen=True)
class Platform:
    """The moving platform's mass, carried by the three links (docs/twin.md); absent: the
    actuators are decoupled, each carrying pneumatics.moving_mass_kg alone."""
    mass_kg: float = spec("kg", "mass of the moving platform, reflected onto the sliders through the "
                          "manipulator's Jacobian, with gravity (0: off)", nonnegative_upto(100.0), default=0.0)


@dataclass(frozen=True)
class Payload:
    """A payload rigidly held at the platform centre (docs/twin.md); absent: none."""
    mass_kg: float = spec("kg", "mass of the payload at the platform centre, added to the platform's (0: none)",
                          nonnegative_upto(100.0), default=0.0)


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
    platform: Platform = field(default_factory=Platform,
                               metadata={"unit": "", "doc": "the moving platform (mechanism coupling)", "checks": ()})
    payload: Payload = field(default_factory=Payload,
                             metadata={"unit": "", "doc": "the payload at the platform centre", "checks": ()})
    friction: Friction = field(default_factory=Friction,
                               metadata={"unit": "", "doc": "the friction map, per axis", "checks": ()})
    tubes: Tubes = field(default_factory=Tubes,
                         metadata={"unit": "", "doc": "the valve-to-cylinder lines", "checks": ()})
    supply: Supply = field(default_factory=Supply,
                           metadata={"unit": "", "doc": "the regulator and the supply line", "checks": ()})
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


def _coerce(value: Any, tp: Any, length: int | None, file: str, key: str, problems: list | None = None) -> Any:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):     # an optional table: X | None
        if value is None:
            return None
        (inner,) = [a for a in typing.get_args(tp) if a is not type(None)]
        return _coerce(value, inner, length, file, key, problems)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"got {_short(value)}; expected a table", file=file, key=key)
        return _build(tp, value, file, key, problems)
    if origin is tuple:
        (elem_tp, _ellipsis) = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):      # a tuple: the field's default
            count = f"{length} " if length is not None else ""
            raise ConfigError(f"got {_short(value)}; expected an array of {count}numbers", file=file, key=key)
        if length is not None and len(value) != length:
            raise ConfigError(
                f"got {len(value)} elements; expected exactly {length}", file=file, key=key
            )
        return tuple(_coerce(v, elem_tp, None, file, f"{key}[{i}]") for i, v in enumerate(value))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"got {_short(value)}; expected a number", file=file, key=key)
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"got {_short(value)}; expected a finite number", file=file, key=key)
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"got {_short(value)}; expected an integer", file=file, key=key)
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"got {_short(value)}; expected true or false", file=file, key=key)
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"got {_short(value)}; expected a string", file=file, key=key)
        return value
    raise TypeError(f"unsupported field type {tp!r}")  # a schema bug, not a user error


def _build(cls: type, table: dict[str, Any], file: str, prefix: str, problems: list | None = None) -> Any:
    """The dataclass ``cls`` from a TOML table. With a ``problems`` list, every problem found
    is appended to it (and None returned if there was one); without, the first is raised."""
    own: list[ConfigError] = []
    hints = typing.get_type_hints(cls)
    fields = [f for f in dataclasses.fields(cls) if not f.metadata.get("internal")]
    known = {f.name for f in fields}
    for key in table:
        if key not in known:
            path = f"{prefix}.{key}" if prefix else key
            own.append(ConfigError(
                f"unknown key; expected one of: {', '.join(sorted(known))}", file=file, key=path))
            if problems is None:
                raise own[0]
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
            own.append(ConfigError(f"missing key; expected {what}{unit_txt}{doc_txt}", file=file, key=path))
            if problems is None:
                raise own[-1]
            continue
        if not defaulted:
            given = table[f.name]
        elif dataclasses.is_dataclass(tp):
            given = {}    # an optional table: built from its own fields' defaults
        else:
            given = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        shown = given
        if f.metadata.get("per_axis") and isinstance(given, (int, float)) and not isinstance(given, bool):
            given = [given] * int(f.metadata["length"])     # a number: the same for every axis
        try:
            value = _coerce(given, tp, f.metadata.get("length"), file, path, problems)
        except ConfigError as exc:
            if problems is None:
                raise
            own.append(exc)
            continue
        if value is _INVALID:
            own.append(None)          # a nested table's problems are already in ``problems``
            continue
        failed = False
        for check in (f.metadata.get("checks", ()) if value is not None else ()):   # a default passes them too
            problem = check(value)
            if problem:
                unit = f.metadata.get("unit")
                unit_txt = f" {unit}" if unit else ""
                exc = ConfigError(f"got {_short(shown)}{unit_txt}; expected {problem}", file=file, key=path)
                if problems is None:
                    raise exc
                own.append(exc)
                failed = True
                break
        if not failed:
            values[f.name] = value
    if problems is not None:
        problems.extend(p for p in own if p is not None)
        if own:
            return _INVALID
    return cls(**values)


_INVALID = object()     # a table that had problems (collected, not raised)


def _short(value: Any, limit: int = 80) -> str:
    """repr of a value, cut to ``limit`` characters: an error stays one readable line."""
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _hash_values(data: dict[str, Any]) -> str:
    canonical = json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(canonical.encode()).hexdigest()


def _raise(exc: ConfigError) -> None:
    raise exc


def _cross_checks(rig: Rig, file: str, report=_raise) -> None:
    """Checks that involve several fields; each problem goes to ``report`` (default: raised)."""
    reported = []

    def report(exc: ConfigError, _outer=report) -> None:
        reported.append(exc)
        _outer(exc)

    pn, va, geo = rig.pneumatics, rig.valve, rig.geometry
    if rig.tubes.length_m > 0.0:
        # the lines' sound travel time joins the latency (tpmgen.symbolic.tubes); the queue holds 0.1 s
        delay = rig.tubes.length_m / math.sqrt(pn.specific_heat_ratio * pn.gas_constant_j_per_kg_k
                                                * pn.supply_temperature_k)
        if rig.plant.latency_s + delay > 0.1:
            report(ConfigError(
                f"got {rig.tubes.length_m!r} m: its transport delay {delay:.4g} s plus plant.latency_s "
                f"({rig.plant.latency_s!r} s) exceeds 0.1 s; expected a total in [0, 0.1] s",
                file=file, key="tubes.length_m"))
    if pn.static_friction_n < pn.coulomb_friction_n:
        report(ConfigError(
            f"got {pn.static_friction_n!r} N; expected >= pneumatics.coulomb_friction_n "
            f"({pn.coulomb_friction_n!r} N): breakaway friction is at least the sliding friction",
            file=file, key="pneumatics.static_friction_n"))
    if pn.exhaust_pressure_pa >= pn.supply_pressure_pa:
        report(ConfigError(
            f"got {pn.supply_pressure_pa!r} Pa; expected > pneumatics.exhaust_pressure_pa "
            f"({pn.exhaust_pressure_pa!r} Pa)", file=file, key="pneumatics.supply_pressure_pa"))
    if not (va.voltage_min_v < va.voltage_centre_v < va.voltage_max_v):
        report(ConfigError(
            f"got min {va.voltage_min_v!r} V, centre {va.voltage_centre_v!r} V, max {va.voltage_max_v!r} V; "
            "expected min < centre < max", file=file, key="valve.voltage_centre_v"))
    half_span = min(va.voltage_max_v - va.voltage_centre_v, va.voltage_centre_v - va.voltage_min_v)
    if va.dead_zone_v >= half_span:
        report(ConfigError(
            f"got {va.dead_zone_v!r} V; expected less than the half voltage span ({half_span!r} V)",
            file=file, key="valve.dead_zone_v"))
    if geo.platform_radius_m >= geo.link_length_m:
        report(ConfigError(
            f"got {geo.platform_radius_m!r} m; expected < geometry.link_length_m ({geo.link_length_m!r} m)",
            file=file, key="geometry.platform_radius_m"))
    if geo.home_m[2] >= 0:
        report(ConfigError(f"got z = {geo.home_m[2]!r} m; expected z < 0 (the platform hangs below the base)",
                          file=file, key="geometry.home_m"))
    offset = geo.actuator_angles_deg[0]
    spacing_ok = all(
        abs(((a - offset - 120.0 * i) + 180.0) % 360.0 - 180.0) < 1e-9
        for i, a in enumerate(geo.actuator_angles_deg))
    if not spacing_ok:
        report(ConfigError(
            f"got {list(geo.actuator_angles_deg)!r} deg; expected three directions 120 deg apart "
            "in counter-clockwise order (theta0, theta0 + 120, theta0 + 240)",
            file=file, key="geometry.actuator_angles_deg"))
    plant_step = 1.0 / (rig.sampling.control_rate_hz * rig.sampling.plant_substeps)
    if va.time_constant_s < plant_step:
        # RK4 on the spool lag is unstable for steps above ~2.8 time constants; keep one.
        report(ConfigError(
            f"got {va.time_constant_s!r} s; expected >= the plant step {plant_step!r} s "
            "(1 / (sampling.control_rate_hz * sampling.plant_substeps)) so that the simulated spool "
            "lag stays stable", file=file, key="valve.time_constant_s"))
    if (va.natural_frequency_hz > 0.0) != (va.damping_ratio > 0.0):
        given, missing = (("valve.natural_frequency_hz", "valve.damping_ratio") if va.natural_frequency_hz > 0.0
                          else ("valve.damping_ratio", "valve.natural_frequency_hz"))
        report(ConfigError(f"{missing} is absent; expected it with {given} (the second-order spool needs both)",
                          file=file, key=missing))
    elif 2.0 * math.pi * va.natural_frequency_hz * plant_step > 1.0:
        # RK4 on the second-order spool: keep omega h <= 1 (stable and accurate).
        report(ConfigError(
            f"got {va.natural_frequency_hz!r} Hz; expected <= {1.0 / (2.0 * math.pi * plant_step)!r} Hz "
            "(2 pi f times the plant step <= 1, so that the simulated spool stays accurate)",
            file=file, key="valve.natural_frequency_hz"))
    validate_controller(rig.controller, file, report)
    if reported:
        return        # home_check needs a consistent geometry and pneumatics
    # Home must be reachable and inside the stroke.
    problem = home_problem(geo)
    if problem:
        report(ConfigError(f"got {list(geo.home_m)!r} m; expected a pose that every link reaches with "
                          f"each piston inside its stroke, but the {problem}", file=file, key="geometry.home_m"))


def _toml(text: str, file: str) -> dict:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML: {exc}", file=file) from None
    except RecursionError:
        raise ConfigError("not valid TOML: nested too deeply", file=file) from None


def parse_rig(text: str, file: str = "<string>") -> Rig:
    """Parses and validates rig TOML text; raises ConfigError naming file and key."""
    data = _toml(text, file)
    rig = _build(Rig, data, file, "")
    rig = dataclasses.replace(rig, source=file, hash=_hash_values(rig.to_dict()))
    _cross_checks(rig, file)
    return rig


def rig_problems(text: str, file: str = "<string>") -> list[ConfigError]:
    """Every problem of rig TOML text (empty: valid). Field problems come first; the checks
    between fields run when every field is valid."""
    try:
        data = _toml(text, file)
    except ConfigError as exc:
        return [exc]
    problems: list[ConfigError] = []
    rig = _build(Rig, data, file, "", problems)
    if problems:
        return problems
    _cross_checks(dataclasses.replace(rig, source=file), file, problems.append)
    return problems


def rig_file_problems(path: str | Path) -> list[ConfigError]:
    """Every problem of a rig file, reading it as load_rig does."""
    from tpmgen.inputs import read_text

    try:
        text = read_text(Path(path), "a rig TOML file", error=ConfigError)
    except ConfigError as exc:
        return [exc]
    return rig_problems(text, str(path))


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
    from tpmgen.inputs import read_text

    p = Path(path)
    text = read_text(p, "a rig TOML file", error=ConfigError)   # size-capped; no FIFO or device
    return parse_rig(text, file=str(p))


def as_rig(rig: "Rig | str | Path | None" = None) -> Rig:
    """A rig given as a loaded Rig, the path of a rig file, or None for the embedded default
    rig: the one spelling every public API accepts (``rig=PATH_OR_RIG``)."""
    if rig is None:
        return load_rig()
    if isinstance(rig, Rig):
        return rig
    if isinstance(rig, (str, Path)):
        return load_rig(rig)
    raise ConfigError(f"rig: got a {type(rig).__name__}; expected a Rig, the path of a rig TOML file, or None "
                      "for the default rig")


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


def home_problem(geometry: "Geometry") -> str | None:
    """None when the home pose is reachable (eq 9), inside every stroke and not singular for
    forward kinematics (S = Q1Q2 + Q2Q3 + Q1Q3 != 0), else what is wrong.

    Written here in plain floating point from eq 6-9 and 13, so that checking a rig needs
    neither sympy nor the formula blocks; tests/test_config.py compares it with the
    reference kinematics (tpmgen.reference.kinematics.home_check) over random geometries."""
    x, y, z = (float(v) for v in geometry.home_m)
    r1, r2 = geometry.link_length_m, geometry.platform_radius_m
    q = []
    for i, angle in enumerate(geometry.actuator_angles_deg):
        c, s = math.cos(math.radians(angle)), math.sin(math.radians(angle))
        bx, by = x + r2 * c, y + r2 * s
        u = bx * c + by * s                                  # eq 6
        # U^2 - V of eq 6-7 without its cancellation (c^2 + s^2 = 1): exact where the links
        # hang straight, the edge case of a reachable pose.
        lateral = bx * s - by * c
        disc = r1 * r1 - z * z - lateral * lateral
        if disc < 0:
            return (f"pose {[x, y, z]} m is outside the workspace: actuator {i + 1}'s link cannot reach "
                    f"(U^2 - V = {disc:.3g} m^2 < 0, eq 9)")
        d = u + math.sqrt(disc)                              # eq 9, + root
        piston = d - geometry.joint_offset_m
        if not 0.0 <= piston <= geometry.stroke_m:
            return (f"pose {[x, y, z]} m needs actuator {i + 1} at {piston * 1e3:.1f} mm, outside its "
                    f"stroke [0, {geometry.stroke_m * 1e3:.0f}] mm")
        q.append(d - r2)                                     # eq 13/14: Q_i = D_i - R2
    S = q[0] * q[1] + q[1] * q[2] + q[0] * q[2]
    if abs(S) <= SINGULAR_RELATIVE_TOLERANCE * (q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + r1 * r1):
        return f"pose {[x, y, z]} m is a singular configuration (S = Q1Q2 + Q2Q3 + Q1Q3 = 0)"
    return None
