"""The reference controllers, per actuator at the control rate: AIT2FC-STFSMC (eq 31-49,
53) and the PID and SMC baselines, sharing one measurement path and one voltage mapping.

This is the oracle the firmware is checked against, so it is written plainly: every
formula comes from tpmgen.symbolic.controller (lambdified, not retyped); the order of a
step is the table tpmgen.model.step_order.STEP_ORDER, which the C template follows too; only
each stage's evaluation and state updates are written here (``_stage_<name>``). All three
actuators are evaluated together as arrays of shape (3,), except the rule loop and type
reduction.
"""

from __future__ import annotations

import numpy as np

from tpmgen.controller_config import LAWS, rule_base
from tpmgen.errors import InputError
from tpmgen.reference import fuzzy as rf
from tpmgen.symbolic import controller as sc
from tpmgen.model.numeric import formula_function
from tpmgen.model.step_order import (FEEDFORWARD_KINEMATIC_GAINS, FEEDFORWARD_MODEL_GAINS, FUZZY_LAWS,
                                     LAW_OUTPUT_GAINS, STEP_ORDER, ZERO_STATE, stages_for)
from tpmgen.symbolic import fuzzy as sf
from tpmgen.symbolic.supervisor import FAULT_VALUES

N_ACTUATORS = 3

# Signals every law records, and those of each law (docs/controller.md, "Observability").
COMMON_SIGNALS = ("x", "v", "a", "e", "e_dot", "e_ddot", "S", "S_delta", "u", "V")
LAW_SIGNALS = {
    "ait2fc-stfsmc": ("x_fz", "y_l", "y_r", "u_fz", "u_fs", "k_c", "rho_hat", "u_comp", "u_ff"),
    "ait2fc-stfsmc-smooth": ("x_fz", "y_l", "y_r", "u_fz", "u_fs", "k_c", "rho_hat", "u_comp", "u_ff"),
    "pid": ("I",),
    "smc": ("F", "G"),
}
RULE_SIGNALS = ("xi_l", "xi_r", "alpha_l", "alpha_r")   # (steps, 3, M), AIT2FC only
SMOOTH = "ait2fc-stfsmc-smooth"


# Each law's dead-zone blend (docs/controller.md, "Valve voltage") and breakaway-preload gain
# (step 5d), as symbols: the model's LAW_OUTPUT_GAINS.
BLEND_GAIN = {law: sc.gain_symbols()[name] for law, name in LAW_OUTPUT_GAINS["blend"].items()}
STICTION_GAIN = {law: sc.gain_symbols()[name] for law, name in LAW_OUTPUT_GAINS["st_gain"].items()}


class _Bound:
    """A formula's numpy function with its gains bound: call with the inputs only."""

    def __init__(self, formula: sc.Formula, gains: dict):
        self.fn = formula_function(formula)
        self.gains = tuple(gains[g] for g in formula.gains)
        self.n_out = len(formula.outputs)

    def __call__(self, *inputs):
        out = self.fn(*inputs, *self.gains)
        return out[0] if self.n_out == 1 else out


class Controller:
    """One controller for the three actuators.

    ``Controller(rig, law="ait2fc-stfsmc" | "pid" | "smc", record=False, supervised=True)``.
    ``step(ref, meas) -> volts (3,)`` with ref (3, 4) = per actuator [x_d m, x_d' m/s,
    x_d'' m/s^2, x_d''' m/s^3] and meas (3, 3) = [x1 m (the encoder reading), P_a Pa, P_b Pa].
    ``reset()`` returns to the initial state and clears the supervisor's fault (docs/safety.md:
    ``fault``, ``tick()``, ``link_alive()``; ``supervised=False`` runs the law alone). ``last`` holds every signal of the latest step;
    with ``record=True`` ``signals`` gives each signal over all steps since the last reset
    (arrays (steps, 3), or (steps, 3, M) for the rule signals).
    """

    def __init__(self, rig, law: str = "ait2fc-stfsmc", record: bool = False, supervised: bool = True):
        if law not in LAWS:
            raise InputError(f"law: expected one of {', '.join(LAWS)}, got {law!r}")
        self.rig = rig
        self.law = law
        self.record = bool(record)
        # False: the law alone, for studying it under inputs the supervisor refuses (the
        # firmware always supervises; the input checks for NaN and pressure stay).
        self.supervised = bool(supervised)
        self.gains = sc.gain_values(rig)
        bad = sc.gains_problems(self.gains)
        if bad:
            raise InputError(f"gains of rig {rig.name!r}: {'; '.join(bad)}")
        from tpmgen.reference.supervisor import Supervisor

        self.supervisor = Supervisor(rig)
        self._bind()
        if law != "pid":
            from tpmgen.reference.pneumatics import pneumatics

            self._model = pneumatics(rig)
        self.reset()

    def set_gains(self, gains: dict) -> None:
        """New values for some or all gains (sympy symbol -> value) of the running controller,
        its state kept (as tpm_controller_set_gains)."""
        unknown = [str(k) for k in gains if k not in self.gains]
        if unknown:
            raise InputError(f"gains: unknown {', '.join(unknown)}")
        new = {**self.gains, **{k: float(v) for k, v in gains.items()}}
        bad = sc.gains_problems(new)
        if bad:      # as TPM_E_GAINS: nothing changes
            raise InputError(f"gains: {'; '.join(bad)}")
        self.gains = new
        self._bind()

    def _law_gains(self) -> dict:
        """The gains the running law's formulas read: the SMC's own acceleration estimate in
        place of the shared one, and the smooth law's own surface, layer, scale, eq 48-49 bounds and
        blend in place of the shared ones (as tpm_controller applies them)."""
        if self.law == "smc":
            return {**self.gains, **{shared: self.gains[own] for shared, own in sc.SMC_ESTIMATE.items()}}
        if self.law == SMOOTH:
            return {**self.gains, **{shared: self.gains[own] for shared, own in sc.SMOOTH_OWN.items()}}
        return self.gains

    def _bind(self) -> None:
        """The step formulas with the current gains."""
        cfg = self.rig.controller
        law = self.law
        f = sc.controller_formulas(self.rig)
        g = self._bound_gains = self._law_gains()
        symbols = sc.gain_symbols()
        # The rows of the step table this law runs, each with its method (a row without one
        # fails here) and its gate resolved to a gain symbol.
        self._stages = [(s, getattr(self, f"_stage_{s.name}")) for s in stages_for(law, STEP_ORDER)]
        self._gate_gains = {s.gate[1]: symbols[s.gate[1]] for s, _ in self._stages
                            if s.gate is not None and s.gate[0] == "gain"}
        self._output_gains = {role: self.gains[symbols[per_law[law]]] for role, per_law in LAW_OUTPUT_GAINS.items()}
        # The feed-forward's parts that the gains switch on (as the C's ff_mode).
        self._ff_model = any(g[symbols[n]] != 0.0 for n in FEEDFORWARD_MODEL_GAINS)
        self._ff_any = self._ff_model or any(g[symbols[n]] != 0.0 for n in FEEDFORWARD_KINEMATIC_GAINS)
        self._difference = _Bound(f["difference"], g)
        self._filter = _Bound(f["filter53"], g)
        self._pressure_acc = _Bound(f["pressure_acceleration"], g)
        self._acc_blend = _Bound(f["acceleration_blend"], g)
        self._errors = _Bound(f["tracking_errors"], g)
        self._surface = _Bound(f["sliding_surface"], g)
        self._layer = _Bound(f["boundary_layer"], g)
        self._preload = _Bound(f["stiction_preload"], g)
        self._voltage = _Bound(f["valve_voltage"], g)
        if law == SMOOTH:
            self._integral_surface = _Bound(f["integral_surface"], g)
            self._switching_ratio = _Bound(f["switching_ratio"], g)
        if law in FUZZY_LAWS:
            a = cfg.ait2fc
            self.n_rules = a.rules
            rb = rule_base(a)
            self._fuzzy_input = _Bound(f["fuzzy_input"], g)
            if rb.own:
                # A rule base of its own: each rule's centre and width and height factors.
                self.centres = np.array(rb.centres)
                factors = (np.array(rb.upper_factors), np.array(rb.lower_factors), np.array(rb.height_factors))
                bound = _Bound(f["memberships_layout"], g)
                self._memberships = lambda x, c, _b=bound, _f=factors: _b(x, c, *_f)
            else:
                self.centres = np.array([float(c) for c in sf.rule_centres(a.rules)])
                self._memberships = _Bound(f[f"memberships_{a.membership}"], g)
            self._fuzzy_output = _Bound(f["fuzzy_output"], g)
            self._initial = _Bound(f["initial_consequents"], g)
            self._alpha_update = _Bound(f["alpha_update"], g)
            self._ratio = _Bound(f["stfsmc_ratio"], g)
            self._ufs = _Bound(f["stfsmc_ufs"], g)
            self._kc = _Bound(f["compensation_gain"], g)
            self._rho_update = _Bound(f["rho_update"], g)
            self._comp = _Bound(f["stfsmc_output"], g)
            self._lead = _Bound(f["feedforward_lead"], g)
            self._feedforward = _Bound(f["feedforward"], g)
            self._feedforward_kinematic = _Bound(f["feedforward_kinematic"], g)
            self._sum = _Bound(f["control_sum"], g)
        elif law == "pid":
            self._pid = _Bound(f["pid_law"], g)
        else:
            self._smc = _Bound(f["smc_law"], g)

    # ------------------------------------------------------------------ state

    def reset(self) -> None:
        """Initial state (docs/controller.md, "State and initial values")."""
        n = N_ACTUATORS
        self.steps = 0
        # x_prev is primed with the first measurement (stage prime), a_corr is the pressure
        # estimate's correction, s_int the smooth law's integral term of the surface.
        for name in ZERO_STATE:
            setattr(self, name, np.zeros(n))
        if self.law in FUZZY_LAWS:
            a_l, a_r = self._initial(self.centres)
            self.alpha_l = np.tile(np.asarray(a_l, dtype=float), (n, 1))
            self.alpha_r = np.tile(np.asarray(a_r, dtype=float), (n, 1))
        self.last: dict[str, np.ndarray] = {}
        self._log: dict[str, list] = {}
        self.stages_run: list[str] = []
        self.supervisor.reset()

    # ------------------------------------------------------------------ supervisor
    @property
    def fault(self) -> int:
        """The supervisor's latched fault (tpmgen.symbolic.supervisor.FAULT_CODES, 0 = none)."""
        return self.supervisor.fault

    @property
    def fault_name(self) -> str:
        from tpmgen.symbolic.supervisor import FAULT_NAMES

        return FAULT_NAMES[self.supervisor.fault]

    @property
    def fault_actuator(self) -> int:
        return self.supervisor.fault_actuator

    @property
    def fault_step(self) -> int:
        return self.supervisor.fault_step

    def tick(self):
        """The control timer's tick (as tpm_controller_tick): None, or the safe volts when a
        fault is latched (the watchdog's included)."""
        return self.supervisor.safe_volts if self.supervisor.tick(self.steps) else None

    def link_alive(self) -> None:
        """Command-link activity (as tpm_controller_link_alive)."""
        self.supervisor.link_alive()

    @property
    def signals(self) -> dict[str, np.ndarray]:
        """Every recorded signal over the steps since the last reset (needs record=True)."""
        if not self.record:
            raise InputError("signals: construct the controller with record=True to record signals")
        return {k: np.array(v) for k, v in self._log.items()}

    # ------------------------------------------------------------------ one step

    def step(self, ref, meas) -> np.ndarray:
        """One control period: measurement path, law, voltage; returns volts (3,).

        Runs the rows of tpmgen.model.step_order.STEP_ORDER that the law runs, in order (the
        firmware's tpm_controller_step follows the same table); ``stages_run`` lists the rows
        this step ran."""
        w = _Work(ref=ref, meas=meas, sig={})
        run = self.stages_run = []
        for stage, method in self._stages:
            if stage.gate is not None and self._gate_value(stage.gate, w) == 0.0:
                for name in stage.off:
                    setattr(w, name, np.zeros(N_ACTUATORS))
                continue
            run.append(stage.name)
            done = method(w)
            if done is not None:        # the step ends here with these volts
                return done
        return w.volts.copy()

    def _gate_value(self, gate, w) -> float:
        kind, name = gate
        if kind == "gain":
            return self._bound_gains[self._gate_gains[name]]
        return getattr(w, name)

    def _stage_check_inputs(self, w):
        sup = self.supervisor
        try:
            w.ref = _checked(w.ref, (N_ACTUATORS, 4), "ref")
            w.meas = _checked(w.meas, (N_ACTUATORS, 3), "meas")
        except _NonFinite:
            sup.latch(FAULT_VALUES["TPM_FAULT_NONFINITE"], -1, self.steps)
            raise
        meas = w.meas
        if np.any(meas[:, 1:] <= 0.0):
            sup.latch(FAULT_VALUES["TPM_FAULT_PRESSURE_RANGE"], -1, self.steps)
            raise InputError(f"meas: chamber pressures must be > 0 Pa (absolute), got {meas[:, 1:].tolist()}")
        # The supervisor (docs/safety.md): a latched fault holds the safe state; a sample that
        # fails a check latches one before anything reaches the state.
        if self.supervised and (sup.fault != 0 or sup.check_entry(self) != 0
                                or sup.check_inputs(w.ref, meas, self) != 0):
            return sup.reaction(meas)
        return None

    def _stage_prime(self, w):
        if self.steps == 0:
            self.x_prev = w.meas[:, 0].copy()          # no motion before the first sample

    def _stage_measurement(self, w):
        w.x = x = w.meas[:, 0].copy()
        v_raw = self._difference(x, self.x_prev)
        w.v = v = self._filter(v_raw, self.v_raw_prev, self.v_prev)
        a_raw = self._difference(v, self.v_prev)
        w.acc = acc = self._filter(a_raw, self.a_raw_prev, self.a_prev)
        self.x_prev, self.v_raw_prev, self.v_prev = x, v_raw, v
        self.a_raw_prev, self.a_prev = a_raw, acc

    def _stage_pressure_acceleration(self, w):
        meas = w.meas
        w.a_model = np.asarray(self._pressure_acc(meas[:, 1], meas[:, 2], w.v), dtype=float)
        c_next, acc = self._acc_blend(w.acc, w.a_model, self.a_corr)
        self.a_corr = np.asarray(c_next, dtype=float)
        w.acc = np.asarray(acc, dtype=float)

    def _stage_tracking_errors(self, w):
        ref = w.ref
        w.e, w.e_dot, w.e_ddot = self._errors(ref[:, 0], ref[:, 1], ref[:, 2], w.x, w.v, w.acc)

    def _stage_sliding_surface(self, w):
        w.S = self._surface(w.e, w.e_dot, w.e_ddot)

    def _stage_integral_surface(self, w):
        z_next, S = self._integral_surface(w.S, w.e, self.s_int)
        self.s_int = np.asarray(z_next, dtype=float)
        w.S = np.asarray(S, dtype=float)

    def _stage_boundary_layer(self, w):
        w.S_delta = self._layer(w.S)

    def _stage_shared_signals(self, w):
        w.sig.update(x=w.x, v=w.v, a=w.acc, a_model=w.a_model, e=w.e, e_dot=w.e_dot, e_ddot=w.e_ddot, S=w.S,
                     S_delta=w.S_delta)

    def _stage_ait2fc_stfsmc(self, w):
        w.u = self._ait2fc_stfsmc(w.S, w.S_delta, w.ref, w.meas, w.sig)

    def _stage_pid(self, w):
        w.u, self.integral = self._pid(w.e, w.e_dot, w.ref[:, 1], self.integral)
        w.sig["I"] = self.integral

    def _stage_smc(self, w):
        w.u = self._smc_step(w.meas, w.v, w.e, w.e_dot, w.e_ddot, w.ref[:, 3], w.sig)

    def _stage_output_gains(self, w):
        for role, value in self._output_gains.items():
            setattr(w, role, value)

    def _stage_stiction_preload(self, w):
        meas = w.meas
        w.u = np.asarray(self._preload(w.u, w.ref[:, 1], w.v, meas[:, 1], meas[:, 2], w.st_gain), dtype=float)

    def _stage_valve_voltage(self, w):
        w.volts = np.asarray(self._voltage(w.u, w.blend), dtype=float)
        w.sig.update(u=np.asarray(w.u, dtype=float), V=w.volts)

    def _stage_check_state(self, w):
        sup = self.supervisor
        sup.last_volts = w.volts.copy()
        if self.supervised and sup.check_state(self, w.volts) != 0:
            return sup.safe_volts
        return None

    def _stage_advance(self, w):
        self.steps += 1
        self.last = {k: np.array(val, dtype=float) for k, val in w.sig.items()}
        if self.record:
            for k, val in self.last.items():
                self._log.setdefault(k, []).append(val)

    def _ait2fc_stfsmc(self, S, S_delta, ref, meas, sig) -> np.ndarray:
        n, m = N_ACTUATORS, self.n_rules
        x_fz = np.asarray(self._fuzzy_input(S), dtype=float)
        y_l, y_r = np.zeros(n), np.zeros(n)
        xi_l, xi_r = np.zeros((n, m)), np.zeros((n, m))
        for i in range(n):
            # AIT2FC (eq 37-40): grades of every rule, then exact KM type reduction.
            upper, lower = self._memberships(x_fz[i], self.centres)
            upper = np.broadcast_to(np.asarray(upper, dtype=float), (m,))
            lower = np.broadcast_to(np.asarray(lower, dtype=float), (m,))
            km = rf.karnik_mendel(lower, upper, self.alpha_l[i], self.alpha_r[i])
            y_l[i], y_r[i] = km.y_l, km.y_r
            xi_l[i], xi_r[i] = km.xi_l, km.xi_r
        u_fz = self._fuzzy_output(y_l, y_r)                       # eq 38
        # STFSMC (eq 45-49), with this step's rho-hat.
        u_fs = self._ufs(self._switching_ratio(S) if self.law == SMOOTH else self._ratio(S))
        k_c = self._kc(S_delta)
        u_comp = self._comp(k_c, self.rho, u_fs)
        # Reference feed-forward (docs/controller.md, 5a.8): model F, G at (x_d, x_d', P_a, P_b).
        # As the C: the model part only with a model weight nonzero (else u_model = 0 without
        # evaluating F and G), nothing with every weight 0 (u_ff = 0).
        if self._ff_any:
            x_l, v_l, a_l = self._lead(ref[:, 0], ref[:, 1], ref[:, 2], ref[:, 3])
            if self._ff_model:
                F, G_pos, G_neg = self._FG(x_l, v_l, meas)
                u_model = self._feedforward(v_l, a_l, ref[:, 3], F, G_pos, G_neg)
            else:
                u_model = np.zeros(n)
            u_ff = self._feedforward_kinematic(u_model, v_l, a_l)
        else:
            u_ff = np.zeros(n)
        u = self._sum(u_fz, u_comp, u_ff)                         # eq 36
        sig.update(x_fz=x_fz, y_l=y_l, y_r=y_r, u_fz=u_fz, u_fs=u_fs, k_c=k_c, rho_hat=self.rho.copy(),
                   u_comp=u_comp, u_ff=np.asarray(u_ff, dtype=float), xi_l=xi_l, xi_r=xi_r, alpha_l=self.alpha_l.copy(), alpha_r=self.alpha_r.copy())
        # Adaptation after the output (eq 41, 49): this step's S_delta and xi, then projection.
        Sd = S_delta[:, None]
        self.alpha_l = np.asarray(self._alpha_update(self.alpha_l, xi_l, Sd), dtype=float)
        self.alpha_r = np.asarray(self._alpha_update(self.alpha_r, xi_r, Sd), dtype=float)
        self.rho = np.asarray(self._rho_update(self.rho, S_delta), dtype=float)
        return u

    def _FG(self, x, v, meas):
        """Model F, G_pos, G_neg at position x (clipped to the stroke), velocity v and the
        measured pressures."""
        X = np.column_stack([np.clip(x, 0.0, self.rig.geometry.stroke_m), v, meas[:, 1], meas[:, 2]])
        F, G_pos = self._model.rpa_FG(X, np.ones(N_ACTUATORS))
        _, G_neg = self._model.rpa_FG(X, -np.ones(N_ACTUATORS))
        return F, G_pos, G_neg

    def _smc_step(self, meas, v, e, e1, e2, xd3, sig) -> np.ndarray:
        # The model is evaluated at the measured state, kept inside its domain (stroke, P > 0).
        F, G_pos, G_neg = self._FG(meas[:, 0], v, meas)
        u = self._smc(e, e1, e2, xd3, F, G_pos, G_neg)
        G = np.where(np.asarray(u) >= 0.0, G_pos, G_neg)
        sig.update(F=np.asarray(F, dtype=float), G=G)
        return u


class _Work:
    """The values of one step that its stages pass on (tpmgen.model.step_order: reads, writes)."""

    def __init__(self, **values):
        self.__dict__.update(values)


class _NonFinite(InputError):
    """A NaN or infinite input (the supervisor latches TPM_FAULT_NONFINITE)."""


def _checked(value, shape: tuple[int, ...], name: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected an array of numbers of shape {shape}, got {value!r}") from None
    if arr.shape != shape:
        raise InputError(f"{name}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise _NonFinite(f"{name}: contains NaN or Inf: {arr.tolist()!r}")
    return arr
