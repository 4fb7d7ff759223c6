"""The reference supervisor (docs/safety.md): the checks of every sample, the latched fault
and the safe state, in the order templates/tpm_supervisor.c.j2 runs them.

Its quantities come from tpmgen.symbolic.supervisor's formulas (lambdified, not retyped),
its thresholds from that module's one limits table; only the comparisons and the counters
are written here. The three actuators are judged together as arrays; the first fault (the
watchdog's and the link's first, then by actuator, then by check) is the one latched.
"""

from __future__ import annotations

import functools

import numpy as np

from tpmgen.model.numeric import formula_function
from tpmgen.symbolic import supervisor as ss
from tpmgen.symbolic.supervisor import FAULT_VALUES as F
from tpmgen.symbolic.supervisor_reaction import BRAKE_FAULTS

N_ACTUATORS = 3


def flow_check_functions(rig, formulas=None):
    """The flow check's formulas (tpmgen.symbolic.supervisor_flow) as numpy functions:
    (supervisor_flow, supervisor_opening), the subsonic flow as the plant's own block."""
    from tpmgen.model.formulas import flow_subsonic_block
    from tpmgen.model.numeric import block_function
    from tpmgen.symbolic import pneumatics as sp_pn

    formulas = formulas or ss.supervisor_formulas(rig)
    subsonic = block_function(flow_subsonic_block(rig))
    flow = formula_function(formulas["supervisor_flow"],
                            functions={sp_pn.flow_subsonic_fn.__name__: lambda p: subsonic(p)[0]})
    return flow, formula_function(formulas["supervisor_opening"])


@functools.lru_cache(maxsize=16)
def _supervisor_functions(rig):
    """(limits, motion, flow, opening, brake) of a rig: a second of sympy and lambdify, built
    once per rig in a process (every reference controller has a supervisor)."""
    formulas = ss.supervisor_formulas(rig)
    flow, opening = flow_check_functions(rig, formulas)
    return (ss.limit_values(rig), formula_function(formulas["supervisor_motion"]), flow, opening,
            formula_function(formulas["supervisor_brake"]), formula_function(formulas["supervisor_stall"]),
            formula_function(formulas["supervisor_weight_share"]) if "supervisor_weight_share" in formulas else None)


@functools.lru_cache(maxsize=16)
def _state_bounds(rig):
    from tpmgen.symbolic.state_bounds import state_bounds

    return state_bounds(rig)


class Supervisor:
    """The supervisor of one reference controller; ``reset()`` clears the fault."""

    def __init__(self, rig):
        self.rig = rig
        (lim, self._motion, self._flow, self._opening, self._brake, self._stall,
         self._weight_share) = _supervisor_functions(rig)
        self.lim = dict(lim)
        self._state_bounds = _state_bounds(rig)
        self._brake_codes = frozenset(F[name] for name in BRAKE_FAULTS)
        va = rig.valve
        self.v_centre, self.v_min, self.v_max = va.voltage_centre_v, va.voltage_min_v, va.voltage_max_v
        self.stroke = rig.geometry.stroke_m
        self.reset()

    def reset(self) -> None:
        n = N_ACTUATORS
        self.fault = 0
        self.fault_actuator = -1
        self.fault_step = 0
        self.frozen_steps = np.zeros(n, dtype=np.int64)
        self.p_frozen_steps = np.zeros((n, 2), dtype=np.int64)
        self.p_stale_steps = np.zeros((n, 2), dtype=np.int64)
        self.sat_steps = np.zeros(n, dtype=np.int64)
        self.residual = np.zeros(n)
        self.p_prev = np.zeros((n, 2))
        self.ticks = 0
        self.watchdog_armed = False
        self.link_steps = 0
        self.link_armed = False
        self.last_volts = np.zeros(n)      # the C's last.V, zero after a reset
        w = int(self.lim["FLOW_WINDOW"])
        self.u_lo_hist = np.zeros((n, w))
        self.u_hi_hist = np.zeros((n, w))
        self.flow_dev = np.zeros(n)
        self.flow_steps = np.zeros(n, dtype=np.int64)
        self.vol_dev = np.zeros(n)
        self.brake_state = 0
        self.brake_x_hold = np.zeros(n)
        self.brake_x_prev = np.zeros(n)
        self.stall_anchor = np.zeros(n)
        self.stall_steps = np.zeros(n, dtype=np.int64)
        self.stall_signal = None

    def reaction(self, meas: np.ndarray) -> np.ndarray:
        """The latched fault's reaction (tpm__safe_reaction): the centre voltage, or for the
        valve class (BRAKE_FAULTS) the brake of tpmgen.symbolic.supervisor_reaction within
        [BRAKE_V_LO, BRAKE_V_HI], until a sample the range checks would refuse."""
        L = self.lim
        volts = self.safe_volts
        if self.fault not in self._brake_codes or self.brake_state == 2:
            return volts
        x = np.asarray(meas, dtype=float)[:, 0]
        out_of_range = (x < L["X_MIN"]) | (x > L["X_MAX"])
        refused = bool(np.any(out_of_range))
        if self.brake_state == 0:
            self.brake_x_hold = np.where(out_of_range, self.brake_x_hold, x)
            self.brake_x_prev = np.where(out_of_range, self.brake_x_prev, x)
        if not refused:
            self.brake_state = 1
            with np.errstate(over="ignore", invalid="ignore"):
                v_brake, v = (np.asarray(o, dtype=float) for o in self._brake(x, self.brake_x_prev, self.brake_x_hold))
            refused = bool(np.any(np.abs(v) > L["V_MAX"]))
            volts = v_brake.copy()
            self.brake_x_prev = x.copy()
        if refused:
            self.brake_state = 2
            volts = self.safe_volts
        lo, hi = L["BRAKE_V_LO"], L["BRAKE_V_HI"]
        volts = np.where(~(volts >= lo), lo, volts)
        return np.where(~(volts <= hi), hi, volts)

    @property
    def safe_volts(self) -> np.ndarray:
        return np.full(N_ACTUATORS, float(self.v_centre))

    def latch(self, fault: int, actuator: int, step: int) -> None:
        if self.fault == 0:
            self.fault, self.fault_actuator, self.fault_step = int(fault), int(actuator), int(step)

    # ------------------------------------------------------------------ host calls
    def tick(self, step: int) -> bool:
        """tpm_controller_tick; True when a fault is latched (the safe volts go out)."""
        self.watchdog_armed = True
        if self.ticks < self.lim["TICKS_MAX"]:
            self.ticks += 1
        if self.ticks >= self.lim["TICKS_MAX"]:
            self.latch(F["TPM_FAULT_WATCHDOG"], -1, step)
        return self.fault != 0

    def link_alive(self) -> None:
        self.link_armed = True
        self.link_steps = 0

    # ------------------------------------------------------------------ checks
    @staticmethod
    def _run_length(count: np.ndarray, cond: np.ndarray, limit: float) -> tuple[np.ndarray, np.ndarray]:
        """Counts while cond holds (up to limit), restarts at 0 when not: (the new counts, True
        at the limit)."""
        counted = np.where(cond, np.minimum(count + 1, int(limit)), 0)
        return counted, counted >= limit

    def _check_flow(self, meas: np.ndarray, ctrl) -> tuple[np.ndarray, np.ndarray, dict]:
        """The flow check and the volume check (tpmgen.symbolic.supervisor_flow), per actuator:
        (True where the flow deviation stayed beyond its bound for FLOW_STEPS samples, True where
        the volume check's low-passed deviation is beyond its bound, the encoder unchanged, and
        the check's state after this sample: committed by check_inputs for the actuators the C
        reaches)."""
        L = self.lim
        lo_o, hi_o = (np.asarray(o, dtype=float) for o in self._opening(self.last_volts))
        u_lo, u_hi = self.u_lo_hist.copy(), self.u_hi_hist.copy()
        u_lo[:, 1:] = self.u_lo_hist[:, :-1]
        u_hi[:, 1:] = self.u_hi_hist[:, :-1]
        u_lo[:, 0] = lo_o
        u_hi[:, 0] = hi_o
        state = {"u_lo_hist": u_lo, "u_hi_hist": u_hi}
        bad = np.zeros(N_ACTUATORS, dtype=bool)
        if ctrl.steps <= L["FLOW_WINDOW"]:
            return bad, bad.copy(), state
        # The C's scan: the newest first, then each older one that is lower (higher).
        lo, hi = u_lo[:, 0].copy(), u_hi[:, 0].copy()
        for w in range(1, int(L["FLOW_WINDOW"])):
            lo = np.where(u_lo[:, w] < lo, u_lo[:, w], lo)
            hi = np.where(u_hi[:, w] > hi, u_hi[:, w], hi)
        with np.errstate(all="ignore"):   # the actuators the C does not reach are not committed
            _, dev_next, bound, vol_next, vol_bound = (np.asarray(o, dtype=float) for o in self._flow(
                meas[:, 0], ctrl.x_prev, meas[:, 1], meas[:, 2], self.p_prev[:, 0], self.p_prev[:, 1], lo, hi,
                self.flow_dev, self.vol_dev))
        limit = int(L["FLOW_STEPS"])
        state["flow_steps"] = np.where(dev_next > bound, np.minimum(self.flow_steps + 1, limit), 0)
        state["flow_dev"] = dev_next
        # The volume check: its low-pass is 0 (below the bound) where the encoder changed.
        state["vol_dev"] = vol_next
        flow_bad = state["flow_steps"] >= limit
        return flow_bad, (vol_next > vol_bound) & ~flow_bad, state

    def _check_stall(self, meas: np.ndarray) -> int:
        """The stall check (tpmgen.symbolic.supervisor_stall): the first actuator whose excess
        stayed beyond its bound for STALL_STEPS samples in a row with every encoder in its band
        (-1: none)."""
        L = self.lim
        x = meas[:, 0]
        moved = np.abs(x - self.stall_anchor) > L["STALL_BAND"]
        self.stall_anchor = np.where(moved, x, self.stall_anchor)
        judged = (~np.any(moved)) & (np.abs(x - L["STALL_MID"]) < L["STALL_REACH"])
        share = np.zeros(N_ACTUATORS)
        excess, bound = np.zeros(N_ACTUATORS), np.zeros(N_ACTUATORS)
        if np.any(judged):
            with np.errstate(all="ignore"):
                if self._weight_share is not None:
                    share = np.asarray(self._weight_share(*x), dtype=float)
                ex, bo = (np.asarray(o, dtype=float) for o in self._stall(meas[:, 1], meas[:, 2], self.p_prev[:, 0],
                                                                          self.p_prev[:, 1], share))
            excess, bound = np.where(judged, ex, 0.0), np.where(judged, bo, 0.0)
        self.stall_signal = (judged, excess, bound)      # for the margin bench
        self.stall_steps = np.where(excess > bound, np.minimum(self.stall_steps + 1, int(L["STALL_STEPS"])), 0)
        stalled = np.flatnonzero(self.stall_steps >= L["STALL_STEPS"])
        return int(stalled[0]) if stalled.size else -1

    def check_inputs(self, ref: np.ndarray, meas: np.ndarray, ctrl) -> int:
        """The checks before the law; latches and returns the first fault (0: none). As the C,
        the step stops at the first fault: the watchdog's and the link's before any sample,
        then actuator by actuator its range checks (a failure ends the step before that
        actuator's plausibility checks) and its plausibility checks, then the stall check and
        the previous pressures; what the C does not reach keeps its state."""
        L = self.lim
        fault = 0
        if self.watchdog_armed and self.ticks != 1:
            fault = F["TPM_FAULT_WATCHDOG"]
        self.ticks = 0
        if self.link_armed:
            if self.link_steps < L["LINK_TIMEOUT_STEPS"] + 1:
                self.link_steps += 1
            if fault == 0 and self.link_steps > L["LINK_TIMEOUT_STEPS"]:
                fault = F["TPM_FAULT_LINK_TIMEOUT"]
        if fault != 0:
            self.latch(fault, -1, ctrl.steps)
            return fault
        x, pa, pb = meas[:, 0], meas[:, 1], meas[:, 2]
        ref_bad = ((ref[:, 0] < 0.0) | (ref[:, 0] > self.stroke)
                   | (ref[:, 1] < -L["REF_V_MAX"]) | (ref[:, 1] > L["REF_V_MAX"])
                   | (ref[:, 2] < -L["REF_A_MAX"]) | (ref[:, 2] > L["REF_A_MAX"])
                   | (ref[:, 3] < -L["REF_J_MAX"]) | (ref[:, 3] > L["REF_J_MAX"]))
        pos_bad = (x < L["X_MIN"]) | (x > L["X_MAX"])
        p_bad = (pa < L["P_MIN"]) | (pa > L["P_MAX"]) | (pb < L["P_MIN"]) | (pb > L["P_MAX"])
        codes = np.where(ref_bad, F["TPM_FAULT_REFERENCE_RANGE"],
                         np.where(pos_bad, F["TPM_FAULT_POSITION_RANGE"],
                                  np.where(p_bad, F["TPM_FAULT_PRESSURE_RANGE"], 0)))
        index = np.arange(N_ACTUATORS)
        range_failed = np.flatnonzero(codes != 0)
        # The actuators the C's plausibility checks reach: those before the first range fault.
        judged = index < (int(range_failed[0]) if range_failed.size else N_ACTUATORS)
        state = {}
        if ctrl.steps > 0:
            flow_bad, volume_bad, state = self._check_flow(meas, ctrl)
            with np.errstate(all="ignore"):   # the actuators not judged are not committed
                v, a, margin, force, r_next, r_inst, r_bound, f_break = (
                    np.asarray(o, dtype=float) for o in self._motion(
                        x, ctrl.x_prev, ctrl.v_raw_prev, pa, pb, self.residual, self.p_prev[:, 0], self.p_prev[:, 1]))
                open_v = np.abs(self.last_volts - self.v_centre)
                still = x == ctrl.x_prev
                # Samples under a force a still slider cannot hold, counted while the encoder has not changed.
                state["frozen_steps"] = np.where(still, np.minimum(self.frozen_steps + (np.abs(force) > f_break),
                                                                   int(L["FROZEN_STEPS"])), 0)
                frozen = state["frozen_steps"] >= L["FROZEN_STEPS"]
                acting = ~still | (open_v > L["VALVE_ACT_V"])
                p_frozen_steps, p_stale_steps = self.p_frozen_steps.copy(), self.p_stale_steps.copy()
                for j in range(2):
                    p = meas[:, 1 + j]
                    away = (p > L["P_FROZEN_LO"]) & (p < L["P_FROZEN_HI"])
                    p_frozen_steps[:, j], at_limit = self._run_length(
                        self.p_frozen_steps[:, j], (p == self.p_prev[:, j]) & (open_v > L["VALVE_OPEN_V"]) & away,
                        L["P_FROZEN_STEPS"])
                    frozen = frozen | at_limit
                    # A repeat the sensor's noise makes improbable, while the slide moves or the valve acts.
                    p_stale_steps[:, j], stale = self._run_length(self.p_stale_steps[:, j], p == self.p_prev[:, j],
                                                                  L["P_STALE_STEPS"])
                    frozen = frozen | (stale & acting)
                state["p_frozen_steps"], state["p_stale_steps"] = p_frozen_steps, p_stale_steps
                inconsistent = np.abs(r_next) > L["RESIDUAL_MAX"]
                if ctrl.steps > 1:
                    inconsistent = inconsistent | (np.abs(r_inst) > r_bound)
                state["sat_steps"], saturated = self._run_length(self.sat_steps, open_v >= L["SAT_V"], L["SAT_STEPS"])
            plaus = np.where((np.abs(v) > L["V_MAX"]) | (np.abs(a) > L["A_MAX"]), F["TPM_FAULT_MOTION_RANGE"],
                             np.where(margin < 0.0, F["TPM_FAULT_END_STOP_APPROACH"],
                                      np.where(inconsistent, F["TPM_FAULT_PRESSURE_INCONSISTENT"],
                                               np.where(frozen, F["TPM_FAULT_SENSOR_FROZEN"],
                                                        np.where(saturated, F["TPM_FAULT_SATURATION"],
                                                                 np.where(flow_bad, F["TPM_FAULT_FLOW_INCONSISTENT"],
                                                                          np.where(volume_bad,
                                                                                   F["TPM_FAULT_VOLUME_INCONSISTENT"],
                                                                                   0)))))))
            codes = np.where(codes == 0, plaus, codes)
            state["residual"] = r_next
        with np.errstate(all="ignore"):
            late = np.where((pa < L["SUPPLY_LOW"]) & (pb < L["SUPPLY_LOW"]), F["TPM_FAULT_SUPPLY_LOW"],
                            np.where(np.abs(ref[:, 0] - x) > L["E_MAX"], F["TPM_FAULT_TRACKING"], 0))
        codes = np.where(codes == 0, late, codes)
        failed = np.flatnonzero(codes != 0)
        last = int(failed[0]) if failed.size else N_ACTUATORS - 1
        # The C's counters of each actuator it judged, up to and with the one that failed.
        commit = judged & (index <= last)
        for name, value in state.items():
            old = getattr(self, name)
            mask = commit.reshape((-1,) + (1,) * (old.ndim - 1))
            setattr(self, name, np.where(mask, value, old).astype(old.dtype))
        if failed.size:
            fault = int(codes[last])
            self.latch(fault, last, ctrl.steps)
            return fault
        stalled = self._check_stall(meas) if ctrl.steps > 0 else -1
        self.p_prev = meas[:, 1:].copy()
        if stalled >= 0:
            fault = F["TPM_FAULT_SENSOR_FROZEN"]
            self.latch(fault, stalled, ctrl.steps)
        return fault

    def check_entry(self, ctrl) -> int:
        """The state check at the start of a step (tpm__supervise_entry): every real field of
        the state within its bound (tpmgen.symbolic.state_bounds); latches TPM_FAULT_STATE."""
        owners = {"last": self, "supervisor": self}
        for b in self._state_bounds:
            owner, _, name = b.field.rpartition(".")
            value = getattr(owners[owner] if owner else ctrl, "last_volts" if b.field == "last.V" else name, None)
            if value is None:      # a state this law does not keep (the C's stays at its init value)
                continue
            value = np.asarray(value, dtype=float)
            if not np.all((value >= -b.bound) & (value <= b.bound)):
                self.latch(F["TPM_FAULT_STATE"], -1, ctrl.steps)
                return F["TPM_FAULT_STATE"]
        return 0

    def check_state(self, ctrl, volts: np.ndarray) -> int:
        """The checks after the law: finite filters and estimates, the output inside the
        valve's range, each adaptive state inside its projection."""
        from tpmgen.symbolic import controller as sc

        g = ctrl._bound_gains
        finite = (np.isfinite(ctrl.v_prev) & np.isfinite(ctrl.a_prev) & np.isfinite(ctrl.a_corr)
                  & np.isfinite(ctrl.v_raw_prev) & np.isfinite(ctrl.a_raw_prev))
        ok = finite & (volts >= self.v_min) & (volts <= self.v_max)
        if ctrl.law in ("ait2fc-stfsmc", "ait2fc-stfsmc-smooth"):
            ok &= (ctrl.rho >= 0.0) & (ctrl.rho <= g[sc.rho_max])
            ok &= np.all(np.abs(ctrl.alpha_l) <= g[sc.alpha_max], axis=1)
            ok &= np.all(np.abs(ctrl.alpha_r) <= g[sc.alpha_max], axis=1)
        elif ctrl.law == "pid":
            ok &= np.abs(ctrl.integral) <= g[sc.i_max]
        if ctrl.law == "ait2fc-stfsmc-smooth":
            ok &= np.isfinite(ctrl.s_int) & (np.abs(ctrl.s_int) <= g[sc.z_max_sm])
        if not np.all(ok):
            self.latch(F["TPM_FAULT_STATE"], -1, ctrl.steps)
            return F["TPM_FAULT_STATE"]
        return 0
