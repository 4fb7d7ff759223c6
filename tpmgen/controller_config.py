"""The ``[controller]`` part of the rig schema: gains and layouts of every controller.

These values become the defaults of the firmware's runtime gain struct, so they can be
tuned on the target without regenerating. Units: S (eq 32) is in m/s^2; u is the
normalised spool command in [-1, 1]; voltages in V.
"""

from __future__ import annotations

from dataclasses import dataclass

from tpmgen.errors import ConfigError
from tpmgen.schema import in_range, nonnegative, one_of, positive, spec


@dataclass(frozen=True)
class SlidingSurface:
    c1_per_s2: float = spec("1/s^2", "c1 in S = c1 e + c2 e' + e'' (eq 32); s^2 + c2 s + c1 must be Hurwitz")
    c2_per_s: float = spec("1/s", "c2 in S = c1 e + c2 e' + e'' (eq 32)")
    boundary_layer_m_per_s2: float = spec("m/s^2", "Phi: boundary layer width of S (eq 33, 45-46)", positive)


@dataclass(frozen=True)
class DerivativeFilter:
    pole: float = spec("", "a in y(i) = a y(i-1) + b [x(i) + x(i-1)] (eq 53: 0.7)", in_range(0.0, 1.0, hi_open=True))
    gain: float = spec("", "b in eq 53 (0.15); unit DC gain needs 2b = 1 - a", positive)


@dataclass(frozen=True)
class AIT2FC:
    rules: int = spec("", "M: number of rules (eq 37)", in_range(2, 15))
    membership: str = spec("", "antecedent shape: 'triangular' or 'gaussian'", one_of("triangular", "gaussian"))
    input_scale_s2_per_m: float = spec("s^2/m", "g_s: scales S into the fuzzy input range [-1, 1]", positive)
    output_scale: float = spec("", "g_u: scales the type-reduced output to u", positive)
    upper_width: float = spec("", "upper membership half-width (triangular) or sigma (gaussian), input units", positive)
    lower_width: float = spec("", "lower membership half-width or sigma, <= upper_width", positive)
    lower_height: float = spec("", "height of the lower membership functions", in_range(0.0, 1.0, lo_open=True))
    consequent_spread: float = spec("", "initial half-width of each singleton consequent interval", nonnegative)
    learning_rate: float = spec("", "eta1 in the adaptive law (eq 41)", positive)
    weight_bound: float = spec("", "projection bound on |alpha| (keeps eq 41 bounded)", positive)


@dataclass(frozen=True)
class STFSMC:
    learning_rate: float = spec("", "eta2 in the adaptive law rho' = eta2 |S_Delta| (eq 49)", positive)
    rho_max: float = spec("", "projection bound on rho-hat", positive)
    gain_bounds: str = spec("", "M0, M2 of eq 48 from the 'envelope' or 'online' from measurements",
                            one_of("envelope", "online"))


@dataclass(frozen=True)
class OutputStage:
    dead_zone_compensation: bool = spec("", "add the valve dead zone to non-zero commands")


@dataclass(frozen=True)
class PID:
    kp_per_m: float = spec("1/m", "proportional gain, position error to u", nonnegative)
    ki_per_m_s: float = spec("1/(m s)", "integral gain", nonnegative)
    kd_s_per_m: float = spec("s/m", "derivative gain", nonnegative)
    derivative_filter_s: float = spec("s", "time constant of the derivative's first-order filter", positive)
    integrator_limit: float = spec("", "anti-windup clamp on the integral term's contribution to u", positive)


@dataclass(frozen=True)
class SMC:
    eta_per_s: float = spec("1/s", "eta in the ideal law (eq 33) with the nominal model's F and G", positive)
    switching_gain_m_per_s3: float = spec("m/s^3", "robust term K sat(S/Phi) against model error", nonnegative)


@dataclass(frozen=True)
class ControllerConfig:
    sliding: SlidingSurface
    filter: DerivativeFilter
    ait2fc: AIT2FC
    stfsmc: STFSMC
    output: OutputStage
    pid: PID
    smc: SMC


def validate_controller(ctrl: ControllerConfig, file: str) -> None:
    """Cross-field checks of the controller section."""
    s = ctrl.sliding
    if not (s.c1_per_s2 > 0 and s.c2_per_s > 0):
        raise ConfigError(
            f"got c1 = {s.c1_per_s2!r} 1/s^2, c2 = {s.c2_per_s!r} 1/s; expected both > 0 so that "
            "s^2 + c2 s + c1 is Hurwitz", file=file, key="controller.sliding")
    a = ctrl.ait2fc
    if a.lower_width > a.upper_width:
        raise ConfigError(
            f"got {a.lower_width!r}; expected <= controller.ait2fc.upper_width ({a.upper_width!r}): "
            "the lower membership lies inside the upper", file=file, key="controller.ait2fc.lower_width")
