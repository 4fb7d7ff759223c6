"""Robustness over an envelope of real effects: draws of the simulated plant's parameters.

An envelope file (TOML) has one table, ``[ranges]``, mapping a rig key path to
- ``[low, high]``: the value drawn uniformly in [low, high] (rig units, SI), or
- ``{scale = [lo, hi], per_axis = false}``: the rig's value times a factor drawn uniformly in
  [lo, hi].
Only keys the simulated plant takes at run time can vary (ENVELOPE_KEYS: the controller is
always the nominal rig's, as on hardware whose parameters are not known exactly). Each
bound must lie in the key's physical range (the rig schema's checks). ``per_axis = true``
draws one factor per axis (A, B, C); only the per-axis keys (the friction map's,
``friction.*``) take it, the other parameters being shared by the three actuators. A
per-axis key drawn without it gets one factor (or value) for all three axes.

Draw i uses its own random stream, numpy.random.SeedSequence(seed).spawn(runs)[i]: the
values (keys in sorted order, then the pressure-noise seed) depend on (seed, i) alone, not
on --jobs or the order draws finish.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from tpmgen.errors import ConfigError

# Rig keys an envelope may draw: every runtime parameter of the simulated plant.
ENVELOPE_KEYS = (
    "plant.latency_s",
    "pneumatics.moving_mass_kg", "pneumatics.viscous_friction_n_s_per_m", "pneumatics.coulomb_friction_n",
    "pneumatics.static_friction_n", "pneumatics.dead_length_m", "pneumatics.supply_pressure_pa",
    "pneumatics.exhaust_pressure_pa", "pneumatics.supply_temperature_k", "pneumatics.chamber_temperature_k",
    "pneumatics.discharge_coefficient", "pneumatics.end_stop_restitution",
    "valve.full_open_area_m2", "valve.time_constant_s", "valve.dead_zone_v",
    "valve.natural_frequency_hz", "valve.damping_ratio", "valve.null_leakage_kg_per_s_pa",
    "sensors.pressure_noise_std_pa", "sensors.encoder_jitter_counts", "sensors.pressure_offset_pa",
    "cylinder.piston_leak_kg_per_s_pa", "cylinder.atmosphere_leak_kg_per_s_pa",
    "friction.stribeck_velocity_m_per_s", "friction.seal_load_n_per_pa", "friction.axis_factor",
    "tubes.length_m", "tubes.inner_diameter_m",
    "supply.regulator_conductance_kg_per_s_pa", "supply.line_volume_m3", "sensors.pressure_bandwidth_hz",
    "sensors.sample_jitter_s", "platform.mass_kg", "payload.mass_kg",
)
DEFAULT_ENVELOPE = "envelope.toml"     # tpmgen/rigs/envelope.toml


@dataclass(frozen=True)
class Range:
    key: str
    low: float
    high: float
    scale: bool          # True: factors of the rig's value; False: values
    per_axis: bool = False   # one factor per axis (a per-axis key)

    def describe(self) -> str:
        return f"{'scale ' if self.scale else ''}[{self.low!r}, {self.high!r}]"


@dataclass(frozen=True)
class Envelope:
    source: str
    ranges: tuple[Range, ...]

    def as_dict(self) -> dict:
        return {r.key: (({"scale": [r.low, r.high], "per_axis": True} if r.per_axis else {"scale": [r.low, r.high]})
                        if r.scale else [r.low, r.high]) for r in self.ranges}


def _field(key: str):
    from tpmgen import config

    section, name = key.split(".")
    cls = {f.name: f.type for f in dataclasses.fields(config.Rig)}[section]
    cls = getattr(config, cls) if isinstance(cls, str) else cls
    return {f.name: f for f in dataclasses.fields(cls)}[name]


def _number(value, file: str, key: str, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(float(value)):
        raise ConfigError(f"got {value!r}; expected {what}", file=file, key=key)
    return float(value)


def _pair(value, file: str, key: str, what: str) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2:
        raise ConfigError(f"got {value!r}; expected {what} as [low, high]", file=file, key=key)
    lo, hi = (_number(v, file, key, f"{what}: two finite numbers [low, high]") for v in value)
    if not lo <= hi:
        raise ConfigError(f"got [{lo!r}, {hi!r}]; expected low <= high", file=file, key=key)
    return lo, hi


def parse(text: str, file: str, rig) -> Envelope:
    """An envelope from TOML text, checked against the rig's schema; ConfigError names the
    file, the key and the range."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"not valid TOML: {exc}", file=file) from None
    except RecursionError:
        raise ConfigError("not valid TOML: nested too deeply", file=file) from None
    unknown = set(data) - {"ranges"}
    if unknown:
        raise ConfigError("unknown table; expected only [ranges]", file=file, key=sorted(unknown)[0])
    table = data.get("ranges")
    if not isinstance(table, dict) or not table:
        raise ConfigError("missing or empty; expected a table mapping rig keys to [low, high] or "
                          "{scale = [lo, hi]}", file=file, key="ranges")
    ranges = []
    for section, sub in table.items():
        # TOML reads the dotted key "plant.latency_s" as a nested table
        items = sub.items() if isinstance(sub, dict) and "scale" not in sub else [(None, sub)]
        for name, value in items:
            key = section if name is None else f"{section}.{name}"
            path = f"ranges.{key}"
            if key not in ENVELOPE_KEYS:
                raise ConfigError(f"unknown key; expected one of: {', '.join(ENVELOPE_KEYS)}", file=file, key=path)
            if isinstance(value, dict):
                extra = set(value) - {"scale", "per_axis"}
                if extra:
                    raise ConfigError(f"unknown field {sorted(extra)[0]!r}; expected scale and per_axis",
                                      file=file, key=path)
                if "scale" not in value:
                    raise ConfigError("missing scale; expected {scale = [lo, hi]}", file=file, key=path)
                per_axis = value.get("per_axis", False)
                if not isinstance(per_axis, bool):
                    raise ConfigError(f"per_axis: got {per_axis!r}; expected true or false", file=file, key=path)
                if per_axis and not _field(key).metadata.get("per_axis"):
                    per_axis_keys = ", ".join(k for k in ENVELOPE_KEYS if _field(k).metadata.get("per_axis"))
                    raise ConfigError(f"per_axis = true: {key} is shared by the three actuators; expected "
                                      f"per_axis = false, or a per-axis key ({per_axis_keys})", file=file, key=path)
                lo, hi = _pair(value["scale"], file, path, "the scale factors")
                if not lo > 0.0:
                    raise ConfigError(f"got scale [{lo!r}, {hi!r}]; expected factors > 0", file=file, key=path)
                r = Range(key, lo, hi, True, per_axis)
            else:
                r = Range(key, *_pair(value, file, path, "the range of values"), False)
            _check_bounds(r, rig, file, path)
            ranges.append(r)
    return Envelope(file, tuple(sorted(ranges, key=lambda r: r.key)))


def _check_bounds(r: Range, rig, file: str, path: str) -> None:
    f = _field(r.key)
    unit = f.metadata.get("unit", "")
    nominal = _get(rig, r.key)
    for bound in (r.low, r.high):
        value = _times(nominal, bound) if r.scale else (
            (bound,) * len(nominal) if isinstance(nominal, tuple) else bound)
        for check in f.metadata.get("checks", ()):
            problem = check(value)
            if problem:
                raise ConfigError(f"got {r.describe()} (a value of {value!r} {unit}); expected {problem} {unit} "
                                  f"for {r.key}", file=file, key=path)


def _get(rig, key: str):
    """The rig's value: a float, or a tuple of three for a per-axis key."""
    section, name = key.split(".")
    value = getattr(getattr(rig, section), name)
    return tuple(float(v) for v in value) if isinstance(value, tuple) else float(value)


def _times(nominal, factor):
    if isinstance(nominal, tuple):
        factors = factor if isinstance(factor, tuple) else (factor,) * len(nominal)
        return tuple(n * f for n, f in zip(nominal, factors))
    return nominal * factor


def load(path, rig) -> Envelope:
    """An envelope file, or the shipped default (tpmgen/rigs/envelope.toml) when None."""
    if path is None:
        text = resources.files("tpmgen").joinpath("rigs", DEFAULT_ENVELOPE).read_text(encoding="utf-8")
        return parse(text, "<default envelope>", rig)
    from tpmgen.inputs import read_text

    p = Path(path)
    text = read_text(p, "an envelope TOML file", error=ConfigError)   # size-capped; no FIFO or device
    return parse(text, str(p), rig)


def streams(seed: int, runs: int) -> list[np.random.SeedSequence]:
    return np.random.SeedSequence(int(seed)).spawn(int(runs))


def draw(envelope: Envelope, rig, stream: np.random.SeedSequence) -> tuple[dict[str, float], int]:
    """(values by rig key, pressure-noise seed) of one draw."""
    rng = np.random.default_rng(stream)
    values = {}
    for r in envelope.ranges:
        nominal = _get(rig, r.key)
        if r.per_axis:
            u = tuple(float(x) for x in rng.uniform(r.low, r.high, size=len(nominal)))
        else:
            u = float(rng.uniform(r.low, r.high))
        if r.scale:
            values[r.key] = _times(nominal, u)
        else:
            values[r.key] = (u,) * len(nominal) if isinstance(nominal, tuple) else u
    return values, int(rng.integers(0, 2**62))


def plant_rig(rig, values: dict[str, float], file: str):
    """The rig with the drawn plant values; the rig's cross-checks apply (ConfigError names
    the envelope file)."""
    from tpmgen import config

    by_section: dict[str, dict] = {}
    for key, value in values.items():
        section, name = key.split(".")
        by_section.setdefault(section, {})[name] = value
    out = dataclasses.replace(rig, **{s: dataclasses.replace(getattr(rig, s), **kv) for s, kv in by_section.items()},
                              source=f"{rig.source} (envelope draw)")
    try:
        config._cross_checks(out, file)
    except ConfigError as exc:
        raise ConfigError(f"a draw breaks the rig's rules ({exc}); narrow the ranges", file=file) from None
    digest = hashlib.sha256(json.dumps(out.to_dict(), sort_keys=True).encode()).hexdigest()
    return dataclasses.replace(out, hash=digest)
