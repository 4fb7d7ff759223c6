"""Editing rig TOML text in tests (a module of its own: two conftest.py files would clash on import)."""


def edit_rig(text: str, table: str, key: str, value: str | None) -> str:
    """The rig text with ``key`` of ``[table]`` set to the TOML literal ``value`` (added if
    absent, with its table if that is absent too), or removed when ``value`` is None. Line-based: the default rig is one key a line."""
    out, current, done = [], None, False
    for line in text.splitlines():
        stripped = line.strip()
        if stripped.startswith("["):
            if current == table and not done and value is not None:
                out.append(f"{key} = {value}")
                done = True
            current = stripped.split("#")[0].strip().strip("[]")
        elif current == table and stripped.split("=")[0].strip() == key and "=" in stripped:
            done = True
            if value is not None:
                out.append(f"{key} = {value}")
            continue
        out.append(line)
    if current == table and not done and value is not None:
        out.append(f"{key} = {value}")
        done = True
    if not done and value is not None:       # a table the text does not have (an optional one)
        out += ["", f"[{table}]", f"{key} = {value}"]
    return "\n".join(out) + "\n"


def drop_table(text: str, table: str) -> str:
    """The rig text without ``[table]`` and its keys."""
    out, skipping = [], False
    for line in text.splitlines():
        stripped = line.strip()
        if stripped.startswith("["):
            skipping = stripped.split("#")[0].strip().strip("[]") == table
        if not skipping:
            out.append(line)
    return "\n".join(out) + "\n"


# The twin the identification's model describes: the default rig's latency, spool and null
# leakage with decoupled 3.0 kg actuators; the default rig's friction map, coupling, supply
# droop, seal leakage and sensor effects are outside that model (and its friction map lifts
# the breakaway past the drawn rig's bound in test_identify.py).
OUTSIDE_THE_IDENTIFIED_MODEL = (
    ("cylinder", "piston_leak_kg_per_s_pa"), ("cylinder", "atmosphere_leak_kg_per_s_pa"),
    ("platform", "mass_kg"), ("payload", "mass_kg"), ("friction", "stribeck_velocity_m_per_s"),
    ("friction", "seal_load_n_per_pa"), ("friction", "axis_factor"),
    ("supply", "regulator_conductance_kg_per_s_pa"), ("supply", "line_volume_m3"),
    ("sensors", "pressure_bandwidth_hz"), ("sensors", "pressure_offset_pa"),
    ("sensors", "encoder_jitter_counts"), ("sensors", "sample_jitter_s"))


def identified_model_twin_text() -> str:
    from tpmgen import config

    text = edit_rig(config.default_rig_text(), "pneumatics", "moving_mass_kg", "3.0")
    for table, key in OUTSIDE_THE_IDENTIFIED_MODEL:
        text = edit_rig(text, table, key, None)
    return text


# Every twin effect of the default rig, by name, with the rig keys that switch it on (a key
# absent turns its effect off; docs/twin.md). The valve's dead zone, stroke limits and eq 20-24
# are the paper's plant and stay.
TWIN_EFFECTS = {
    "latency": (("plant", "latency_s"),),
    "spool": (("valve", "natural_frequency_hz"), ("valve", "damping_ratio")),
    "null_leakage": (("valve", "null_leakage_kg_per_s_pa"),),
    "cylinder_leakage": (("cylinder", "piston_leak_kg_per_s_pa"), ("cylinder", "atmosphere_leak_kg_per_s_pa")),
    "coupling": (("platform", "mass_kg"), ("payload", "mass_kg")),
    "friction_map": (("friction", "stribeck_velocity_m_per_s"), ("friction", "seal_load_n_per_pa"),
                     ("friction", "axis_factor")),
    "supply": (("supply", "regulator_conductance_kg_per_s_pa"), ("supply", "line_volume_m3")),
    "tubes": (("tubes", "length_m"), ("tubes", "inner_diameter_m")),
    "sensors": (("sensors", "pressure_bandwidth_hz"), ("sensors", "pressure_offset_pa"),
                ("sensors", "encoder_jitter_counts"), ("sensors", "sample_jitter_s")),
}
# Tables that hold twin keys alone: dropped whole when none of their keys is kept.
_TWIN_TABLES = ("plant", "cylinder", "platform", "payload", "friction", "supply", "tubes")


def default_with_only(*effects: str) -> str:
    """The default rig's text with only the named twin effects on (TWIN_EFFECTS), the others'
    keys removed. Without the coupling each actuator carries a fixed 3.0 kg: the slider's 2.3 kg
    plus the platform reflected at home, the ideal rig's moving mass."""
    from tpmgen import config

    unknown = set(effects) - set(TWIN_EFFECTS)
    if unknown:
        raise ValueError(f"unknown twin effects {sorted(unknown)}; known: {sorted(TWIN_EFFECTS)}")
    text = config.default_rig_text()
    kept_tables = {t for e in effects for t, _ in TWIN_EFFECTS[e]}
    for effect, keys in TWIN_EFFECTS.items():
        if effect in effects:
            continue
        for table, key in keys:
            text = edit_rig(text, table, key, None)
    for table in _TWIN_TABLES:
        if table not in kept_tables:
            text = drop_table(text, table)
    if "coupling" not in effects:
        text = edit_rig(text, "pneumatics", "moving_mass_kg", "3.0")
    return text
