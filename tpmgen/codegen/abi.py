"""The firmware's C ABI, declared once.

The header template (``tpm.h.j2``) and the ctypes binding (``tpmgen.firmware``) are both
generated from these tables, so the two cannot drift apart. Every public function returns
a ``tpm_status``; array arguments are C arrays of ``tpm_real`` with fixed sizes.
"""

from __future__ import annotations

from dataclasses import dataclass

from tpmgen.controller_config import LAWS

# tpmgen.symbolic.supervisor_flow.FLOW_WINDOW (this module stays free of sympy; the supervisor's
# tests hold the two equal).
_FLOW_WINDOW = 5

# Status codes of every public function.
STATUS_CODES = (
    ("TPM_OK", 0, "success"),
    ("TPM_E_NULL", 1, "a pointer argument is NULL"),
    ("TPM_E_NONFINITE", 2, "an input is NaN or infinite"),
    ("TPM_E_UNREACHABLE", 3, "the pose is outside the workspace or the stroke"),
    ("TPM_E_SINGULAR", 4, "forward kinematics is singular (S = 0)"),
    ("TPM_E_RANGE", 5, "an input is outside its valid range"),
    ("TPM_E_CAPACITY", 6, "a fixed-size buffer or queue is full"),
    ("TPM_E_MESSAGE", 7, "a command message is malformed"),
    ("TPM_E_SEQUENCE", 8, "a command message is out of order"),
    ("TPM_E_GAINS", 9, "a gain is outside its valid range (the gains table); nothing was changed"),
    ("TPM_E_FAULT", 10, "the supervisor holds a latched fault (tpm_controller.supervisor.fault): the outputs "
     "are the safe state until tpm_controller_init"),
    ("TPM_E_EPOCH", 11, "a command message belongs to another link epoch (a session before the latest reset)"),
    ("TPM_E_VERSION", 12, "a command message has a protocol version this firmware does not speak"),
    ("TPM_E_LIMIT", 13, "a commanded segment exceeds the supervisor's reference speed, acceleration or jerk limit"),
)


def _fault_codes():
    from tpmgen.symbolic.supervisor import FAULT_CODES

    return FAULT_CODES


@dataclass(frozen=True)
class Field:
    name: str
    ctype: str            # "real", "u64", "i32", "u32", or a struct name
    shape: tuple[int | str, ...] = ()
    unit: str = ""
    doc: str = ""


@dataclass(frozen=True)
class Struct:
    name: str
    doc: str
    fields: tuple[Field, ...]


@dataclass(frozen=True)
class Arg:
    name: str
    ctype: str                       # "real", "u64", "i32", "u32" or a struct name
    shape: tuple[int | str, ...] = ()   # () is a scalar; sizes may name TPM_ macros
    direction: str = "in"            # "in", "out" or "inout"
    unit: str = ""
    doc: str = ""

    @property
    def is_pointer(self) -> bool:
        return bool(self.shape) or self.direction != "in" or self.ctype.startswith("tpm_")


@dataclass(frozen=True)
class Function:
    name: str
    equation: str
    doc: str
    args: tuple[Arg, ...]
    module: str                      # which source file implements it


def _r(name, shape=(), direction="in", unit="", doc=""):
    return Arg(name, "real", tuple(shape), direction, unit, doc)


FUNCTIONS: tuple[Function, ...] = (
    Function("tpm_ik", "eq 6-9", "Inverse kinematics: platform centre -> piston positions.",
             (_r("p_m", (3,), unit="m", doc="platform centre (x, y, z)"),
              _r("q_m", (3,), "out", "m", "piston positions x1")), "kinematics"),
    Function("tpm_ik_rates", "eq 9, differentiated",
             "Piston positions and their first three time derivatives along a Cartesian motion.",
             (_r("p_m", (3,), unit="m"), _r("v_m_s", (3,), unit="m/s"), _r("a_m_s2", (3,), unit="m/s^2"),
              _r("j_m_s3", (3,), unit="m/s^3"),
              _r("ref", ("TPM_N_ACTUATORS", 4), "out", "m, m/s, m/s^2, m/s^3",
                 "per actuator: x1, x1', x1'', x1'''")), "kinematics"),
    Function("tpm_fk", "eq 17-19", "Forward kinematics: piston positions -> platform centre.",
             (_r("q_m", (3,), unit="m"), _r("p_m", (3,), "out", "m")), "kinematics"),
    Function("tpm_flow_function", "eq 21", "Normalised mass-flow function f~(pr), guarded for pr > 1.",
             (_r("pressure_ratio", unit="1", doc="downstream over upstream pressure"),
              _r("flow", (), "out", "1", "f~(pr)")), "pneumatics"),
    Function("tpm_rpa_deriv", "eq 20, 24", "One actuator's state derivative.",
             (_r("x", (4,), unit="m, m/s, Pa, Pa"), _r("u", unit="1", doc="valve opening in [-1, 1]"),
              _r("dx", (4,), "out", "m/s, m/s^2, Pa/s, Pa/s")), "pneumatics"),
    Function("tpm_rpa_FG", "eq 28-30", "F and G of the feedback-linearised actuator for the branch of sign(u).",
             (_r("x", (4,), unit="m, m/s, Pa, Pa"), _r("u", unit="1"),
              _r("F", (), "out", "m/s^3"), _r("G", (), "out", "m/s^3")), "pneumatics"),
    Function("tpm_stfsmc_ufs", "eq 44-46", "Closed-form self-tuning fuzzy sliding-mode output u_fs(k), k = S/Phi.",
             (_r("k", unit="1", doc="S / Phi"), _r("ufs", (), "out", "1", "u_fs(k)")), "fuzzy"),
    Function("tpm_it2_reduce", "eq 38-40", "Exact Karnik-Mendel type reduction of TPM_N_RULES rules.",
             (_r("lower", ("TPM_N_RULES",), unit="1", doc="lower membership grades per rule, in [0, upper]"),
              _r("upper", ("TPM_N_RULES",), unit="1", doc="upper membership grades per rule, at most 1"),
              _r("alpha", ("TPM_N_RULES", 2), doc="[left, right] consequent end points per rule, within +-TPM_CONSEQUENT_MAX"),
              _r("y_l", (), "out", "1", "left end point"), _r("y_r", (), "out", "1", "right end point")), "fuzzy"),
    Function("tpm_gains_default", "", "The rig's default gains.", (Arg("gains", "tpm_gains", (), "out"),),
             "controller"),
    Function("tpm_controller_init", "", "Resets a controller with the given gains and law (TPM_LAW_*).",
             (Arg("ctrl", "tpm_controller", (), "out"), Arg("gains", "tpm_gains", (), "in"),
              Arg("law", "i32", (), "in", "", "TPM_LAW_*")), "controller"),
    Function("tpm_controller_set_gains", "", "Changes a running controller's gains (checked as by "
             "tpm_controller_init) and the values derived from them; its state (filters, adaptive "
             "consequents, rho, integral) is kept.",
             (Arg("ctrl", "tpm_controller", (), "inout"), Arg("gains", "tpm_gains", (), "in")), "controller"),
    Function("tpm_controller_step", "eq 31-49, 53", "One control period for the three actuators.",
             (Arg("ctrl", "tpm_controller", (), "inout"),
              _r("ref", ("TPM_N_ACTUATORS", 4), unit="m, m/s, m/s^2, m/s^3", doc="x_d and its three rates"),
              _r("meas", ("TPM_N_ACTUATORS", 3), unit="m, Pa, Pa", doc="encoder position, P_a, P_b"),
              _r("volts", (3,), "out", "V", "valve command voltages")), "controller"),
    Function("tpm_controller_tick", "docs/safety.md",
             "The control timer's tick, once per period, before the step: arms the missed-tick watchdog. "
             "TICKS_MAX ticks without a step latch TPM_FAULT_WATCHDOG; then (or with any fault latched) the "
             "safe voltages are written and TPM_E_FAULT returned.",
             (Arg("ctrl", "tpm_controller", (), "inout"),
              _r("volts", (3,), "out", "V", "the safe voltages when a fault is latched, else untouched")), "supervisor"),
    Function("tpm_controller_link_alive", "docs/safety.md",
             "Command-link activity (an accepted message or a heartbeat): arms the link timeout and restarts it.",
             (Arg("ctrl", "tpm_controller", (), "inout"),), "supervisor"),
    Function("tpm_sim_run", "section 6", "The closed loop for n control periods in one call: at each step log the "
             "plant state, measure, run the controller, log the voltages, then advance the plant (not after the last).",
             (Arg("ctrl", "tpm_controller", (), "inout"), Arg("plant", "tpm_plant", (), "inout"),
              _r("refs", ("n", "TPM_N_ACTUATORS", 4), unit="m, m/s, m/s^2, m/s^3", doc="references per step"),
              Arg("n", "u32", (), "in", "", "number of control steps"),
              _r("state_log", ("n", "TPM_N_ACTUATORS", "TPM_N_PLANT_STATES"), "out", "m, m/s, Pa, Pa, 1, 1/s",
                 "plant state per step, before the plant advances"),
              _r("meas_log", ("n", "TPM_N_ACTUATORS", 3), "out", "m, Pa, Pa", "measurements per step"),
              _r("volts_log", ("n", 3), "out", "V")), "sim"),
    Function("tpm_plant_params_default", "", "The rig's plant parameters.",
             (Arg("params", "tpm_plant_params", (), "out"),), "plant"),
    Function("tpm_plant_init", "", "Initialises the simulated plant (the rig's parameters) at rest at the given pistons.",
             (Arg("plant", "tpm_plant", (), "out"), _r("pistons_m", (3,), unit="m"),
              Arg("seed", "u64", (), "in", "", "pressure-noise seed")), "plant"),
    Function("tpm_plant_init_params", "", "Initialises a simulated plant with the given parameters (copied; "
             "TPM_E_RANGE if one is out of its range) at rest at the given pistons.",
             (Arg("plant", "tpm_plant", (), "out"), Arg("params", "tpm_plant_params", (), "in"),
              _r("pistons_m", (3,), unit="m"), Arg("seed", "u64", (), "in", "", "pressure-noise seed")), "plant"),
    Function("tpm_plant_step", "eq 20, 24 + valve", "Advances the plant one control period at held voltages.",
             (Arg("plant", "tpm_plant", (), "inout"), _r("volts", (3,), unit="V")), "plant"),
    Function("tpm_plant_measure", "", "Encoder positions (rounded) and noisy chamber pressures.",
             (Arg("plant", "tpm_plant", (), "inout"),
              _r("meas", ("TPM_N_ACTUATORS", 3), "out", "m, Pa, Pa")), "plant"),
    # -- command link and on-target trajectory (pick-and-place): new functions below --
    Function("tpm_command_decode", "docs/protocol.md",
             "Parses one whole command message (header, payload, CRC-32) without touching any state.",
             (Arg("msg", "u8", ("n",), "in", "bytes", "the message as received"),
              Arg("n", "u32", (), "in", "", "its length in bytes"),
              Arg("cmd", "tpm_command", (), "out")), "command"),
    Function("tpm_motion_init", "", "Resets the command link and its segment queue; the platform rests at p_m; "
             "the link accepts messages of this epoch only.",
             (Arg("motion", "tpm_motion", (), "out"), _r("p_m", (3,), unit="m", doc="platform centre at rest"),
              Arg("epoch", "u32", (), "in", "", "link epoch of this reset (a fresh one after every reset)")),
             "command"),
    Function("tpm_motion_submit", "docs/protocol.md",
             "Checks one command message (format, version, epoch, sequence; for a move its ranges, reach and "
             "reference limits along the whole segment) and queues it, or stops or flushes the queue; a rejected "
             "message changes nothing but the reject counter and last status.",
             (Arg("motion", "tpm_motion", (), "inout"), Arg("msg", "u8", ("n",), "in", "bytes"),
              Arg("n", "u32", (), "in", "", "its length in bytes")), "command"),
    Function("tpm_segment_eval", "section 6 (quintic time scaling)",
             "Position, velocity, acceleration and jerk at t on the straight quintic segment p0 -> p0 + d of duration T.",
             (_r("p0_m", (3,), unit="m", doc="start, each coordinate within TPM_REACH_M"),
              _r("d_m", (3,), unit="m", doc="displacement, each coordinate within 2 TPM_REACH_M"),
              _r("duration_s", unit="s", doc="from TPM_CONTROL_PERIOD_S to 600 s (a queued segment's range)"),
              _r("t_s", unit="s", doc="clamped to [0, duration_s]"),
              _r("cart", (4, 3), "out", "m, m/s, m/s^2, m/s^3", "rows p, v, a, j")), "trajectory"),
    Function("tpm_motion_step", "section 6, eq 9 differentiated",
             "The references of this control period from the queue (quintic segment, then IK with rates), "
             "then advances the queue's clock by one period.",
             (Arg("motion", "tpm_motion", (), "inout"),
              _r("cart", (4, 3), "out", "m, m/s, m/s^2, m/s^3", "Cartesian reference: rows p, v, a, j"),
              _r("ref", ("TPM_N_ACTUATORS", 4), "out", "m, m/s, m/s^2, m/s^3", "per actuator x1 and rates"),
              Arg("gripper", "i32", (), "out", "", "1 closed, 0 open")), "trajectory"),
    Function("tpm_cell_run", "section 6.3",
             "n control periods of the cell in one call: queue -> references -> log -> measure -> controller -> "
             "plant, after every step, so that consecutive calls continue one timeline; commands may be "
             "submitted between calls.",
             (Arg("ctrl", "tpm_controller", (), "inout"), Arg("plant", "tpm_plant", (), "inout"),
              Arg("motion", "tpm_motion", (), "inout"), Arg("n", "u32", (), "in", "", "number of control steps"),
              _r("state_log", ("n", "TPM_N_ACTUATORS", "TPM_N_PLANT_STATES"), "out", "m, m/s, Pa, Pa, 1, 1/s",
                 "plant state per step, before the plant advances"),
              _r("meas_log", ("n", "TPM_N_ACTUATORS", 3), "out", "m, Pa, Pa", "measurements per step"),
              _r("volts_log", ("n", 3), "out", "V"),
              _r("pose_log", ("n", 3), "out", "m", "Cartesian reference of the platform centre"),
              Arg("gripper_log", "i32", ("n",), "out", "", "gripper command per step")), "trajectory"),
)

def _gain_fields() -> tuple[Field, ...]:
    """tpm_gains: one field per entry of the gains table, documented from it."""
    from tpmgen.controller_config import gains_table
    from tpmgen.schema import range_text

    return tuple(Field(name, "real", (), g.unit, f"{g.doc}; in {range_text(*g.range)} ({g.key})")
                 for name, g in gains_table().items())


def _derived_gain_fields() -> tuple[Field, ...]:
    from tpmgen.symbolic.controller import derived_gains

    window = "(M - 1)/2 w_u with the sign of the membership window's end"
    return tuple(Field(name, "real", (), "", window if name.startswith("win_") else f"{expr}")
                 for name, expr in derived_gains(3))


def _plant_param_fields() -> tuple[Field, ...]:
    from tpmgen.model.formulas import PLANT_EXTRA_PARAMETERS, PLANT_PARAMETERS

    return (tuple(Field(sym.name, "real", (), unit, doc) for sym, unit, doc in PLANT_PARAMETERS)
            + tuple(Field(name, "real", (), unit, doc) for name, unit, doc in PLANT_EXTRA_PARAMETERS))


# Per-actuator signals of the latest controller step (docs/controller.md, "Units and signals").
SIGNAL_NAMES = ("x", "v", "a", "a_model", "e", "e_dot", "e_ddot", "S", "S_delta", "u", "V",
                "x_fz", "y_l", "y_r", "u_fz", "u_fs", "k_c", "rho_hat", "u_comp", "u_ff", "I", "F", "G")
RULE_SIGNAL_NAMES = ("xi_l", "xi_r")
# Unit and meaning of each signal, for the header.
SIGNAL_DOCS = {
    "x": ("m", "encoder position"),
    "v": ("m/s", "filtered velocity (eq 53)"),
    "a": ("m/s^2", "acceleration used in e'' (eq 53, or blended with the pressure-based estimate)"),
    "a_model": ("m/s^2", "pressure-based acceleration estimate (0 when w_pa = 0)"),
    "e": ("m", "x_d - x (eq 31)"),
    "e_dot": ("m/s", "x_d' - v (eq 31)"),
    "e_ddot": ("m/s^2", "x_d'' - a (eq 31)"),
    "S": ("m/s^2", "sliding surface (eq 32)"),
    "S_delta": ("m/s^2", "distance of S outside the boundary layer (eq 33)"),
    "u": ("1", "valve opening after saturation and the breakaway preload"),
    "V": ("V", "valve command voltage"),
    "x_fz": ("1", "fuzzy input sat(g_s S)"),
    "y_l": ("1", "left end point of the type-reduced set (eq 40)"),
    "y_r": ("1", "right end point of the type-reduced set (eq 40)"),
    "u_fz": ("1", "fuzzy output (eq 38)"),
    "u_fs": ("1", "self-tuning fuzzy sliding-mode output (eq 44-46)"),
    "k_c": ("1", "compensation gain M2 |S_delta| / (2 M0^2) (eq 48)"),
    "rho_hat": ("1", "STFSMC bound used in this step (eq 49)"),
    "u_comp": ("1", "compensation -(k_c + rho) u_fs (eq 47)"),
    "u_ff": ("1", "reference feed-forward"),
    "I": ("1", "PID integral, its contribution to u, after this step"),
    "F": ("m/s^3", "model F of the SMC (eq 28-30)"),
    "G": ("m/s^3", "model G of the selected valve branch, per unit opening (eq 28-30)"),
    "xi_l": ("1", "Karnik-Mendel weights of the left end point, per rule (eq 39-40)"),
    "xi_r": ("1", "Karnik-Mendel weights of the right end point, per rule (eq 39-40)"),
}

LAW_CODES = tuple(("TPM_LAW_" + law.upper().replace("-", "_"), code, law) for code, law in enumerate(LAWS))

STRUCTS: tuple[Struct, ...] = (
    Struct("tpm_plant_params", "Physical parameters of the simulated plant; tpm_plant_params_default() fills the "
           "rig's values.", _plant_param_fields()),
    Struct("tpm_plant", "Simulated plant: three actuators, pressure-noise generator.", (
        Field("params", "tpm_plant_params", (), "", "physical parameters in use"),
        Field("state", "real", ("TPM_N_ACTUATORS", "TPM_N_PLANT_STATES"), "m, m/s, Pa, Pa, 1, 1/s",
              "x1, x2, P_a, P_b, spool position, spool rate"),
        Field("friction_events", "u32", (), "", "located stick, reversal, breakaway and end-stop events"),
        Field("valve_events", "u32", (), "", "located dead-zone edge crossings"),
        Field("edge_fallbacks", "u32", (), "", "edge crossings Newton's root left to regula falsi"),
        Field("time_s", "real", (), "s", "simulated time"),
        Field("rng_state", "u64", (), "", "state of the pressure-noise generator"),
        Field("spare_normal", "real", (), "1", "the second normal deviate of the last Box-Muller pair"),
        Field("has_spare", "i32", (), "", "1 while spare_normal is unused"),
        Field("commands", "real", ("TPM_PLANT_COMMAND_QUEUE", "TPM_N_ACTUATORS"), "V",
              "the latency queue: commands[0] the latest step's voltages, commands[j] those of j steps before"),
        Field("latency_steps", "i32", (), "", "whole plant steps of the latency (from params.latency_s)"),
        Field("latency_fraction", "real", (), "", "the latency's fraction of one more plant step"),
        Field("supply_pa", "real", (), "Pa", "supply pressure at the valves (params.P_s unless the supply droops)"),
        Field("sensed_pa", "real", ("TPM_N_ACTUATORS", 2), "Pa",
              "the pressure sensors' lagged P_a, P_b (read while params.f_p > 0)"),
        Field("snapshots", "real", ("TPM_PLANT_SUBSTEPS", "TPM_N_ACTUATORS", 3), "m, Pa, Pa",
              "x1 and the sensed P_a, P_b at the end of each sub-step of the last period (sample-timing jitter)"),
        Field("axis_params", "tpm_plant_params", (), "",
              "scratch of the plant step: params with the per-axis friction of the actuator being integrated and "
              "the supply at the valves, rebuilt every sub-step (here, not on the stack: the target's frame limit)"),
        Field("coupled_params", "tpm_plant_params", ("TPM_N_ACTUATORS",), "",
              "scratch of the coupled plant (params.m_carried > 0): each actuator's params as axis_params with a "
              "unit mass (its x2' the net force), rebuilt every sub-step"),
        Field("coupled_work", "real", ("TPM_PLANT_COUPLED_WORK", "TPM_N_ACTUATORS", "TPM_N_PLANT_STATES"), "",
              "scratch of the coupled plant: the three actuators' states and rates of one RK4 step, its stages and "
              "the located events' states (here, not on the stack: the target's frame limit)"),
        Field("coupled_hold", "real", ("TPM_N_ACTUATORS",), "N",
              "scratch of the coupled plant: the force each stuck slider's friction holds, of the last evaluation"),
    )),
    Struct("tpm_gains", "Runtime gains of the controllers; tpm_gains_default() fills the rig's values.",
           _gain_fields()),
    Struct("tpm_signals", "Every internal signal of the latest controller step, per actuator.",
           tuple(Field(n, "real", ("TPM_N_ACTUATORS",), *SIGNAL_DOCS[n]) for n in SIGNAL_NAMES)
           + tuple(Field(n, "real", ("TPM_N_ACTUATORS", "TPM_N_RULES"), *SIGNAL_DOCS[n])
                   for n in RULE_SIGNAL_NAMES)),
    Struct("tpm_gains_derived", "Values computed from the gains by tpm_controller_init, used by every step.",
           _derived_gain_fields()),
    Struct("tpm_supervisor", "The supervisor of one controller (docs/safety.md): the latched fault and the "
           "state of its checks.", (
        Field("fault", "i32", (), "", "TPM_FAULT_* latched (0: none); cleared only by tpm_controller_init"),
        Field("fault_actuator", "i32", (), "", "the actuator whose sample raised it (-1: not one actuator's)"),
        Field("fault_step", "u32", (), "", "the step that raised it"),
        Field("frozen_steps", "u32", ("TPM_N_ACTUATORS",), "", "samples without an encoder change under force"),
        Field("p_frozen_steps", "u32", ("TPM_N_ACTUATORS", 2), "", "samples of an identical pressure reading, "
              "valve open"),
        Field("p_stale_steps", "u32", ("TPM_N_ACTUATORS", 2), "", "successive identical pressure readings"),
        Field("sat_steps", "u32", ("TPM_N_ACTUATORS",), "", "length of the current saturation run"),
        Field("residual", "real", ("TPM_N_ACTUATORS",), "m/s^2", "low-passed force-balance residual"),
        Field("p_prev", "real", ("TPM_N_ACTUATORS", 2), "Pa", "previous pressure readings"),
        Field("ticks", "u32", (), "", "ticks since the last step"),
        Field("watchdog_armed", "i32", (), "", "1 once tpm_controller_tick was called"),
        Field("link_steps", "u32", (), "", "steps since the last command-link activity"),
        Field("link_armed", "i32", (), "", "1 once tpm_controller_link_alive was called"),
        Field("u_lo_hist", "real", ("TPM_N_ACTUATORS", _FLOW_WINDOW), "1", "lowest valve opening of each of the "
              "latest commands (newest first)"),
        Field("u_hi_hist", "real", ("TPM_N_ACTUATORS", _FLOW_WINDOW), "1", "highest valve opening of each of the "
              "latest commands (newest first)"),
        Field("flow_dev", "real", ("TPM_N_ACTUATORS",), "1", "low-passed deviation of the pressures' opening from "
              "the commands' range"),
        Field("flow_steps", "u32", ("TPM_N_ACTUATORS",), "", "samples in a row of that deviation beyond its bound"),
        Field("vol_dev", "real", ("TPM_N_ACTUATORS",), "1", "the volume check's low-passed signed deviation of "
              "the pressures' opening from the commands' range, while the encoder has not changed (0 when it "
              "changes)"),
        Field("brake_state", "i32", (), "", "the valve class's reaction (docs/safety.md): 0 not started, 1 holding, "
              "2 ended (the centre voltage)"),
        Field("brake_x_hold", "real", ("TPM_N_ACTUATORS",), "m", "the position the reaction holds"),
        Field("brake_x_prev", "real", ("TPM_N_ACTUATORS",), "m", "the reaction's previous encoder reading"),
        Field("stall_anchor", "real", ("TPM_N_ACTUATORS",), "m", "the stall check's encoder reading its band is "
              "centred on (moved to the reading when one leaves the band)"),
        Field("stall_steps", "u32", ("TPM_N_ACTUATORS",), "", "samples in a row of a stall excess beyond its bound, "
              "every encoder in its band"),
    )),
    Struct("tpm_controller", "State of one controller for the three actuators.", (
        Field("gains", "tpm_gains", (), "", "the gains in use: the caller's, with the SMC's own estimate gains in "
              "the shared slots while the SMC runs (pass the caller's struct, not this one, to another law)"),
        Field("derived", "tpm_gains_derived", (), "", "values derived from the gains by tpm_controller_init"),
        Field("law", "i32", (), "", "TPM_LAW_*"),
        Field("steps", "u32", (), "", "control steps since tpm_controller_init"),
        Field("x_prev", "real", ("TPM_N_ACTUATORS",), "m", "previous encoder reading"),
        Field("v_raw_prev", "real", ("TPM_N_ACTUATORS",), "m/s", "previous differenced velocity"),
        Field("v_prev", "real", ("TPM_N_ACTUATORS",), "m/s", "previous filtered velocity (eq 53)"),
        Field("a_raw_prev", "real", ("TPM_N_ACTUATORS",), "m/s^2", "previous differenced acceleration"),
        Field("a_prev", "real", ("TPM_N_ACTUATORS",), "m/s^2", "previous filtered acceleration (eq 53)"),
        Field("alpha_l", "real", ("TPM_N_ACTUATORS", "TPM_N_RULES"), "1",
              "left end points of the adaptive consequents (eq 41)"),
        Field("alpha_r", "real", ("TPM_N_ACTUATORS", "TPM_N_RULES"), "1",
              "right end points of the adaptive consequents (eq 41)"),
        Field("rho", "real", ("TPM_N_ACTUATORS",), "1", "adaptive STFSMC bound (eq 49)"),
        Field("integral", "real", ("TPM_N_ACTUATORS",), "1", "PID integral, its contribution to u"),
        Field("a_corr", "real", ("TPM_N_ACTUATORS",), "m/s^2", "correction of the pressure-based acceleration"),
        Field("s_int", "real", ("TPM_N_ACTUATORS",), "m/s^2", "the smooth law's integral term z of the surface"),
        Field("last", "tpm_signals", (), "", "every internal signal of the latest step"),
        Field("supervisor", "tpm_supervisor", (), "", "the supervisor's latched fault and its counters"),
    )),
    # -- command link and on-target trajectory (pick-and-place): new structs below --
    Struct("tpm_command", "One decoded command message (docs/protocol.md).", (
        Field("epoch", "u32", (), "", "link epoch the message belongs to"),
        Field("seq", "u32", (), "", "sequence number"),
        Field("kind", "u32", (), "", "message type (1: move, 2: stop, 3: flush)"),
        Field("target_m", "real", (3,), "m", "platform centre at the segment's end"),
        Field("duration_s", "real", (), "s", "duration of the segment"),
        Field("gripper", "i32", (), "", "1 closed, 0 open, during the segment"),
    )),
    Struct("tpm_motion", "Command link, segment queue (16 entries, a ring) and on-target trajectory clock.", (
        Field("seg_start_m", "real", (16, 3), "m", "platform centre at each queued segment's start"),
        Field("seg_delta_m", "real", (16, 3), "m", "each queued segment's displacement"),
        Field("seg_duration_s", "real", (16,), "s", "each queued segment's duration"),
        Field("seg_gripper", "i32", (16,), "", "each queued segment's gripper command"),
        Field("seg_seq", "u32", (16,), "", "each queued segment's sequence number"),
        Field("head", "u32", (), "", "index of the segment being executed"),
        Field("count", "u32", (), "", "queued segments, the executing one included"),
        Field("next_seq", "u32", (), "", "sequence number the link accepts next"),
        Field("epoch", "u32", (), "", "link epoch given at init: messages of another epoch are refused"),
        Field("tail_m", "real", (3,), "m", "end point of the last queued segment (where the next one starts)"),
        Field("hold_m", "real", (3,), "m", "where the platform rests while the queue is empty"),
        Field("ramp_active", "i32", (), "", "1 while a STOP's planned stop runs (before any queued segment)"),
        Field("ramp_start_m", "real", (3,), "m", "the stopped segment's start: the ramp is ramp_start_m + sigma(t) "
              "ramp_delta_m"),
        Field("ramp_delta_m", "real", (3,), "m", "the stopped segment's displacement"),
        Field("ramp_sigma", "real", (3,), "1, 1/s, 1/s^2", "the path fraction, its rate and acceleration at the STOP"),
        Field("ramp_duration_s", "real", (), "s", "the ramp's duration"),
        Field("ramp_ticks", "u32", (), "", "periods into the ramp"),
        Field("t_in_segment_s", "real", (), "s", "time into the executing segment: segment_offset_s plus "
              "segment_ticks periods"),
        Field("time_s", "real", (), "s", "periods stepped times the period (ticks times the period, not a sum)"),
        Field("ticks", "u32", (), "", "periods stepped: the clock, an integer so that it does not drift (wraps "
              "after 2^32 periods)"),
        Field("segment_ticks", "u32", (), "", "periods stepped in the executing segment"),
        Field("segment_offset_s", "real", (), "s", "time into the executing segment at its start: what the "
              "previous segment left of its last period"),
        Field("gripper", "i32", (), "", "current gripper command"),
        Field("accepted", "u32", (), "", "messages accepted"),
        Field("rejected", "u32", (), "", "messages rejected"),
        Field("completed", "u32", (), "", "segments finished"),
        Field("last_status", "i32", (), "", "tpm_status of the latest submit"),
    )),
)

# Struct fields that are scratch, not state: every call that uses one writes it before it reads
# it (their docs say "scratch of"), so what is left in them after a call is no output. Their
# leftovers are the last RK4 stage's rates, the event location's last trial and probe states and
# the last evaluation's holding forces, which follow the iterations a last-bit difference can
# change; the cross-target agreement (tpmgen.targets.pil) does not compare them, and
# firmware_tests/test_twin_coupled_plant.py checks that their contents never reach a step's
# outputs.
SCRATCH_FIELDS: dict[str, frozenset[str]] = {
    "tpm_plant": frozenset({"axis_params", "coupled_params", "coupled_work", "coupled_hold"}),
}


def function(name: str) -> Function:
    for f in FUNCTIONS:
        if f.name == name:
            return f
    raise KeyError(name)


C_SCALARS = {"real": "tpm_real", "u64": "uint64_t", "i32": "int32_t", "u32": "uint32_t", "u8": "uint8_t"}


def c_type(ctype: str) -> str:
    return C_SCALARS.get(ctype, ctype)


def c_param(arg: Arg) -> str:
    """The C declaration of one parameter; a leading dimension that names another argument
    (lower case) is a caller-sized array."""
    base = c_type(arg.ctype)
    const = "const " if arg.direction == "in" else ""
    if arg.shape:
        dims = "".join("[]" if isinstance(d, str) and d.islower() else f"[{d}]" for d in arg.shape)
        return f"{const}{base} {arg.name}{dims}"
    if arg.ctype.startswith("tpm_") or arg.direction != "in":
        return f"{const}{base} *{arg.name}"
    return f"{base} {arg.name}"


def c_field(f: Field) -> str:
    dims = "".join(f"[{d}]" for d in f.shape)
    return f"{c_type(f.ctype)} {f.name}{dims};"


def field_doc(f: Field) -> str:
    """The header's comment on a field: its unit, as the constants' ("1": dimensionless), and its doc."""
    return f"{f.unit}: {f.doc}" if f.unit and f.unit != "1" else f.doc


def prototype(fn: Function) -> str:
    params = ", ".join(c_param(a) for a in fn.args) or "void"
    return f"tpm_status {fn.name}({params})"


# -- the proof (docs/proof.md): which functions run on the target, and what each requires of its
# caller as ACSL. The simulated plant and the host-side closed loops stay on the host.
HOST_ONLY_MODULES = frozenset({"plant", "sim"})
HOST_ONLY_FUNCTIONS = frozenset({"tpm_cell_run"})


def runs_on_target(fn: Function) -> bool:
    return fn.module not in HOST_ONLY_MODULES and fn.name not in HOST_ONLY_FUNCTIONS


def struct(name: str) -> Struct:
    for st in STRUCTS:
        if st.name == name:
            return st
    raise KeyError(name)


def acsl_initialized_predicate(st: Struct) -> str:
    """ACSL: every field of a struct initialised (field by field, so padding does not count)."""
    parts = " &&\n      ".join(f"\\initialized(&p->{f.name})" for f in st.fields)
    return f"predicate {st.name}_initialized({st.name} *p) =\n      {parts};"


def _range(arg: Arg) -> str:
    """ACSL range of the elements behind an array argument: its first dimension."""
    first = arg.shape[0]
    return f"{arg.name} + (0 .. {first} - 1)"


def acsl_requires(fn: Function) -> tuple[str, ...]:
    """What a function requires of its caller: every pointer valid for what it reads or writes,
    every input it reads initialised (a struct that is the function's state: as its _init left it)."""
    out = []
    for a in fn.args:
        if not a.is_pointer:
            continue
        if a.shape:
            where = _range(a)
            out.append(f"\\valid_read({where})" if a.direction == "in" else f"\\valid({where})")
            if a.direction != "out":
                out.append(f"\\initialized({where})")
        elif a.ctype.startswith("tpm_"):
            out.append(f"\\valid_read({a.name})" if a.direction == "in" else f"\\valid({a.name})")
            if a.direction != "out":
                out.append(f"{a.ctype}_initialized({a.name})")
        else:
            out.append(f"\\valid({a.name})")
    return tuple(out)
