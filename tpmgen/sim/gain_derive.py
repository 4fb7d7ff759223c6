"""Default gains of the smooth AIT2FC-STFSMC derived from a rig (docs/controller.md, "Gains
derived from the rig"): the loop delay its latency, control period and spool lag give, the
crossover that delay allows, the plant's input gain G at mid-stroke and its bounds over the
envelope. `tpmgen gains derive RIG` prints them or writes the rig with them; `tpmgen tune`
refines them from there."""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path

# Design margins (docs/controller.md): the latency and the spool lag taken 1.5 times (the
# envelope's spread of both), 60 degrees of phase margin at the crossover, half the loop
# gain to the fuzzy part and a quarter each to the switching term and eq 48, the surface's
# triple pole an octave below the crossover, the integral term's clamp 5 % of full opening.
DELAY_MARGIN = 1.5
PHASE_MARGIN_RAD = math.pi / 3
FUZZY_SHARE, SWITCHING_SHARE, EQ48_SHARE = 0.5, 0.25, 0.25
SURFACE_POLE_RATIO = 0.5
INTEGRAL_OPENING = 0.05
DIGITS = 5


@dataclass(frozen=True)
class Derivation:
    """The design quantities and the derived gains (name -> value, the gains table's names)."""
    loop_delay_s: float
    crossover_rad_s: float
    g_mid_m_per_s3: float
    loop_gain_s2_per_m: float
    surface_pole_rad_s: float
    m0_m_per_s3: float
    gains: dict[str, float]


def _round(v: float) -> float:
    return float(f"{v:.{DIGITS}g}")


def g_mid(rig) -> float:
    """G (eq 30) at mid-stroke, at rest, both chambers at (P_s + P_e) / 2."""
    import numpy as np      # here, so that registering the sub-command does not load it

    from tpmgen.reference.pneumatics import pneumatics

    pm = 0.5 * (rig.pneumatics.supply_pressure_pa + rig.pneumatics.exhaust_pressure_pa)
    x = np.array([[0.5 * rig.geometry.stroke_m, 0.0, pm, pm]])
    _, g = pneumatics(rig).rpa_FG(x, np.array([1.0]))
    return float(np.asarray(g).ravel()[0])


def derive(rig) -> Derivation:
    """The smooth law's gains (and M0, shared) for a rig, by the formulas of docs/controller.md."""
    from tpmgen.symbolic import linearization as sl

    st = rig.controller.stfsmc
    envelope = {}
    if hasattr(st, "envelope_speed_max_m_per_s"):
        envelope = dict(speed_max_m_per_s=st.envelope_speed_max_m_per_s, pressure_margin=st.envelope_pressure_margin)
    m0 = sl.gain_bounds(rig, **envelope).M0
    T = rig.control_period_s
    delay = DELAY_MARGIN * (rig.plant.latency_s + rig.valve.time_constant_s) + T / 2
    w_c = (math.pi / 2 - PHASE_MARGIN_RAD) / delay       # the delay's phase lag w L leaves the margin
    g = g_mid(rig)
    K = w_c / g
    w_s = SURFACE_POLE_RATIO * w_c
    a = rig.controller.ait2fc
    from tpmgen.controller_config import dead_zone_fraction

    d = dead_zone_fraction(rig) if rig.controller.output.dead_zone_compensation else 0.0
    rho_max = rig.controller.smooth.rho_max
    gains = {
        "M0": m0,
        "c2_sm": 3 * w_s, "c1_sm": 3 * w_s**2, "c0_sm": w_s**3,
        "z_max_sm": INTEGRAL_OPENING / K,
        "g_u_sm": FUZZY_SHARE * K / (a.input_scale_s2_per_m * a.initial_slope),
        "phi_sw_sm": rho_max / (SWITCHING_SHARE * K),
        "M2_sm": EQ48_SHARE * K * 2 * m0**2,
        # The dead-zone inversion's small-signal slope (1 - d) + d / b is 2 - d <= 2 at b = d.
        "u_blend_sm": max(d, 0.01),
    }
    return Derivation(delay, w_c, g, K, w_s, m0, {n: _round(v) for n, v in gains.items()})


def summary(rig, der: Derivation) -> dict:
    return {"rig": rig.name, "source": rig.source, "law": "ait2fc-stfsmc-smooth",
            "loop_delay_s": der.loop_delay_s, "crossover_rad_s": der.crossover_rad_s,
            "g_mid_m_per_s3": der.g_mid_m_per_s3, "loop_gain_s2_per_m": der.loop_gain_s2_per_m,
            "surface_pole_rad_s": der.surface_pole_rad_s, "gains": der.gains}


def _cmd_derive(args: argparse.Namespace) -> int:
    from tpmgen import config
    from tpmgen.errors import InputError
    from tpmgen.output import emit_json
    from tpmgen.sim.tune import with_gains

    rig = config.load_rig(args.rig)
    der = derive(rig)
    if args.out:
        out = Path(args.out)
        if out.exists() and not args.force:
            raise InputError(f"--out: {out} exists; expected a new file (or --force)")
        text = Path(args.rig).read_text() if args.rig and Path(args.rig).is_file() else \
            config.shipped_rig_text(args.rig or "default")
        new = with_gains(text, der.gains, "derived: tpmgen gains derive (docs/controller.md)", {})
        config.parse_rig(new, str(out))          # refuses (exit 2) before anything is written
        tmp = out.with_name(out.name + ".tmp")
        tmp.write_text(new)
        tmp.replace(out)
    if args.json:
        emit_json(summary(rig, der))
    else:
        s = summary(rig, der)
        print(f"rig '{rig.name}': loop delay {s['loop_delay_s'] * 1e3:.2f} ms, crossover {s['crossover_rad_s']:.1f} "
              f"rad/s, G_mid {s['g_mid_m_per_s3']:.0f} m/s^3, loop gain {s['loop_gain_s2_per_m']:.4g} s^2/m")
        for name, value in der.gains.items():
            print(f"  {name} = {value!r}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("gains", help="gains derived from the rig")
    gsub = p.add_subparsers(dest="gains_command", required=True)
    d = gsub.add_parser("derive", help="the smooth law's gains from the rig's latency, valve and plant",
                        description="Derives the smooth AIT2FC-STFSMC's gains and M0 from the rig (docs/controller.md, "
                        "'Gains derived from the rig'); --out writes the rig with them, for `tpmgen tune` to refine.")
    d.add_argument("--rig", default=None, metavar="FILE", help="rig file (default: the shipped default rig)")
    d.add_argument("--out", default=None, metavar="FILE", help="write the rig with the derived gains here")
    d.add_argument("--force", action="store_true", help="overwrite --out")
    d.add_argument("--json", action="store_true", help="print the derivation as JSON")
    d.set_defaults(handler=_cmd_derive)
