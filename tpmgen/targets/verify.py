"""Back-to-back verification: the built firmware against the numpy reference on the same vectors.

Each signal has a tolerance max(abs_tol, rel_tol * |reference|), stated per precision in
TOLERANCES; float bounds follow from single precision's 6e-8 relative rounding times the
conditioning of each function (docs/verification.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tpmgen.errors import TpmError


@dataclass(frozen=True)
class Tolerance:
    abs_tol: float | tuple[float, ...]   # a tuple: one per component (last axis)
    rel_tol: float


TOLERANCES = {
    # Absolute parts are per component where a signal mixes units (rpa_deriv: m/s, m/s^2,
    # Pa/s, Pa/s). Double: about 1e-12 of each signal's full-scale magnitude. Float: about
    # 1e-5 of full scale, except where eq 21's square root near pr = 1 turns an eps-sized
    # rounding into sqrt(eps) ~ 3.5e-4: the flow function, the pressure rates and G.
    "double": {
        "ik_m": Tolerance(1e-12, 1e-12), "fk_m": Tolerance(1e-12, 1e-12),
        "flow": Tolerance(1e-12, 1e-12),
        "rpa_deriv": Tolerance((1e-12, 1e-9, 2e-5, 2e-5), 1e-12),
        "rpa_F": Tolerance(1e-7, 1e-12), "rpa_G": Tolerance(1e-7, 1e-12),
        "plant_position_m": Tolerance(1e-9, 1e-12), "plant_velocity_m_s": Tolerance(1e-8, 1e-12),
        "plant_pressure_pa": Tolerance(1e-5, 1e-12), "plant_spool": Tolerance(1e-12, 1e-12),
        "plant_spool_rate_per_s": Tolerance(1e-9, 1e-12),
        "plant_perturbed_position_m": Tolerance(1e-9, 1e-12),
        "encoder_m": Tolerance(1e-9, 0.0),
    },
    "float": {
        "ik_m": Tolerance(1e-6, 1e-6), "fk_m": Tolerance(1e-6, 1e-6),
        "flow": Tolerance(2e-3, 1e-6),
        "rpa_deriv": Tolerance((1e-6, 1e-3, 2e3, 2e3), 1e-6),
        "rpa_F": Tolerance(1.0, 1e-5), "rpa_G": Tolerance(50.0, 1e-5),
        # Over 2 s (4000 RK4 steps) the float plant drifts from the double one by rounding
        # alone: position and velocity bounds of 1e-5 of their range (0.5 m, 3 m/s); the
        # pressures accumulate the float rounding of 5 kPa increments (ulp 0.03-0.06 Pa at
        # 3-6 bar) and are bounded at 1e-4 of the supply pressure, a tenth of the sensor noise.
        "plant_position_m": Tolerance(5e-6, 0.0), "plant_velocity_m_s": Tolerance(3e-5, 0.0),
        "plant_pressure_pa": Tolerance(60.0, 0.0), "plant_spool": Tolerance(1e-5, 0.0),
        # the second-order spool's rate: 1e-5 of its range (2 pi 100 Hz x the full stroke)
        "plant_spool_rate_per_s": Tolerance(6e-3, 0.0),
        "plant_perturbed_position_m": Tolerance(5e-6, 0.0),
        # Beyond the plant's own position difference (bounded above): one encoder count, plus
        # two float ulps of a reading near the 0.5 m stroke end (verify_host).
        "encoder_m": Tolerance(1.0e-6 + 6.0e-8, 0.0),
    },
}


# The ABI function each signal of verify_host verifies (tpmgen.targets.verify_functions
# verifies the others).
BASE_SIGNAL_FUNCTIONS = {
    "ik_m": "tpm_ik", "fk_m": "tpm_fk", "flow": "tpm_flow_function", "rpa_deriv": "tpm_rpa_deriv",
    "rpa_F": "tpm_rpa_FG", "rpa_G": "tpm_rpa_FG", "plant_position_m": "tpm_plant_step",
    "plant_velocity_m_s": "tpm_plant_step", "plant_pressure_pa": "tpm_plant_step", "plant_spool": "tpm_plant_step",
    "plant_spool_rate_per_s": "tpm_plant_step",
    "plant_perturbed_position_m": "tpm_plant_init_params", "encoder_m": "tpm_plant_measure",
    "measured_pressure_pa": "tpm_plant_measure",
}


@dataclass
class SignalResult:
    signal: str
    cases: int
    max_abs_err: float
    max_rel_err: float
    worst_ratio: float      # max error / tolerance; <= 1 passes
    passed: bool
    function: str = ""      # the ABI function (tpmgen.codegen.abi.FUNCTIONS) this signal verifies


def compare(signal: str, ref: np.ndarray, got: np.ndarray, tol: Tolerance) -> SignalResult:
    ref = np.asarray(ref, dtype=float)
    got = np.asarray(got, dtype=float)
    err = np.abs(got - ref)
    abs_tol = np.asarray(tol.abs_tol, dtype=float)
    bound = np.maximum(abs_tol, tol.rel_tol * np.abs(ref))
    finite = np.isfinite(got)
    rel = err / np.maximum(np.abs(ref), np.finfo(float).tiny)
    ratio = np.where(finite, err / bound, np.inf)
    cases = int(ref.shape[0]) if ref.ndim else 1
    return SignalResult(signal, cases, float(np.max(err)) if err.size else 0.0,
                        float(np.max(np.where(np.abs(ref) > abs_tol, rel, 0.0))) if rel.size else 0.0,
                        float(np.max(ratio)) if ratio.size else 0.0, bool(np.all(ratio <= 1.0)))


def random_poses(rig, n: int, rng: np.random.Generator) -> np.ndarray:
    """Reachable poses inside the stroke, drawn around home."""
    from tpmgen.reference.kinematics import kinematics

    kin = kinematics(rig)
    home = np.asarray(rig.geometry.home_m)
    out = []
    while sum(len(o) for o in out) < n:
        cand = home + rng.uniform([-0.25, -0.25, -0.12], [0.25, 0.25, 0.12], size=(4 * n, 3))
        out.append(cand[kin.reachable(cand)])
    return np.concatenate(out)[:n]


def random_actuator_states(rig, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    pn = rig.pneumatics
    x = np.column_stack([
        rng.uniform(0, rig.geometry.stroke_m, n), rng.uniform(-1.5, 1.5, n),
        rng.uniform(pn.exhaust_pressure_pa * 0.9, pn.supply_pressure_pa * 1.05, n),
        rng.uniform(pn.exhaust_pressure_pa * 0.9, pn.supply_pressure_pa * 1.05, n),
    ])
    x[rng.random(n) < 0.05, 1] = 0.0   # stuck pistons: eq 24's x2 = 0 branch
    u = rng.uniform(-1, 1, n)
    u[rng.random(n) < 0.05] = 0.0
    return x, u


def perturbed_plant_rig(rig):
    """The rig with the plant parameters of the robustness sweep moved by 10-30 %."""
    import dataclasses

    pn = dataclasses.replace(rig.pneumatics, moving_mass_kg=1.2 * rig.pneumatics.moving_mass_kg,
                             viscous_friction_n_s_per_m=0.8 * rig.pneumatics.viscous_friction_n_s_per_m,
                             coulomb_friction_n=1.3 * rig.pneumatics.coulomb_friction_n,
                             static_friction_n=1.3 * rig.pneumatics.static_friction_n,
                             dead_length_m=1.25 * rig.pneumatics.dead_length_m,
                             supply_pressure_pa=0.9 * rig.pneumatics.supply_pressure_pa)
    va = dataclasses.replace(rig.valve, time_constant_s=1.3 * rig.valve.time_constant_s)
    return dataclasses.replace(rig, pneumatics=pn, valve=va, hash=f"{rig.hash}-perturbed")


def _profile_volts(rig, k: int) -> np.ndarray:
    t = k * rig.control_period_s
    return rig.valve.voltage_centre_v + np.array([2.5 * np.sin(3 * t), 1.5 * np.sin(5 * t + 1), -2.0 * np.sin(2 * t)])


# The reference plant's runs by (rig, seed, steps): deterministic, and the same for every
# precision and target verified in one process.
_REFERENCE_RUNS: dict = {}
_REFERENCE_RUNS_KEPT = 8


def _reference_plant_run(rig, seed: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
    from tpmgen.reference.plant import Plant

    key = (rig, seed, steps)
    if key not in _REFERENCE_RUNS:
        plant = Plant(rig, seed=seed)
        states, meas = [], []
        for k in range(steps):
            plant.step(_profile_volts(rig, k))
            states.append(plant.state.copy())
            meas.append(plant.measure())
        if len(_REFERENCE_RUNS) >= _REFERENCE_RUNS_KEPT:
            _REFERENCE_RUNS.pop(next(iter(_REFERENCE_RUNS)))
        _REFERENCE_RUNS[key] = (np.array(states), np.array(meas))
    states, meas = _REFERENCE_RUNS[key]
    return states.copy(), meas.copy()


def _plant_runs(rig, seed: int, fw_plant, seconds: float):
    """States and measurements of the reference plant (seeded ``seed``) and of the firmware's,
    step by step, on the same voltage profile."""
    steps = int(round(seconds / rig.control_period_s))
    states_ref, meas_ref = _reference_plant_run(rig, seed, steps)
    states_fw, meas_fw = [], []
    for k in range(steps):
        fw_plant.step(_profile_volts(rig, k))
        states_fw.append(fw_plant.state)
        meas_fw.append(fw_plant.measure())
    return states_ref, np.array(states_fw), meas_ref, np.array(meas_fw)


def verify_host(rig, fw, cases: int = 10000, seed: int = 1, progress=None) -> list[SignalResult]:
    """Every public pure function on `cases` random vectors, and the plant over 2 s.

    ``progress(done, total, stage)``, if given, is called before each of the stages."""
    stage = (lambda i, name: progress(i, 6, name)) if progress else (lambda i, name: None)
    from tpmgen.reference.kinematics import kinematics
    from tpmgen.reference.pneumatics import pneumatics

    if fw.precision not in TOLERANCES:
        raise TpmError(f"no tolerances for precision {fw.precision!r}")
    tol = TOLERANCES[fw.precision]
    rng = np.random.default_rng(seed)
    kin, pnm = kinematics(rig), pneumatics(rig)
    results = []

    stage(0, "ik")
    poses = random_poses(rig, cases, rng)
    q_ref = kin.ik(poses)
    q_fw = np.array([fw.ik(p) for p in poses])
    results.append(compare("ik_m", q_ref, q_fw, tol["ik_m"]))
    stage(1, "fk")
    p_ref = kin.fk(q_ref)
    p_fw = np.array([fw.fk(q) for q in q_ref])
    results.append(compare("fk_m", p_ref, p_fw, tol["fk_m"]))

    stage(2, "flow")
    pr = np.concatenate([rng.uniform(0, 1.2, cases - 4), [0.0, 1.0, 0.5282817877171742, 2.0]])
    f_ref = pnm.flow_function(pr)
    f_fw = np.array([fw.flow_function(r) for r in pr])
    results.append(compare("flow", f_ref, f_fw, tol["flow"]))

    stage(3, "rpa_deriv")
    x, u = random_actuator_states(rig, cases, rng)
    d_ref = pnm.rpa_deriv(x, u)
    d_fw = np.array([fw.rpa_deriv(xi, ui) for xi, ui in zip(x, u)])
    results.append(compare("rpa_deriv", d_ref, d_fw, tol["rpa_deriv"]))
    stage(4, "rpa_FG")
    F_ref, G_ref = pnm.rpa_FG(x, u)
    FG_fw = np.array([fw.rpa_FG(xi, ui) for xi, ui in zip(x, u)])
    results.append(compare("rpa_F", F_ref, FG_fw[:, 0], tol["rpa_F"]))
    results.append(compare("rpa_G", G_ref, FG_fw[:, 1], tol["rpa_G"]))

    # The plant over 2 s of a varying voltage profile, noise on; then a perturbed plant
    # (tpm_plant_params) over 1 s against the reference plant built from the perturbed rig.
    stage(5, "plant")
    q0 = kin.ik(np.asarray(rig.geometry.home_m))
    sr, sf, mr, mf = _plant_runs(rig, seed, fw.plant(q0, seed=seed), 2.0)
    other = perturbed_plant_rig(rig)
    pr_, pf_, _, _ = _plant_runs(other, seed, fw.plant(q0, seed=seed, params=other), 1.0)
    results.append(compare("plant_position_m", sr[..., 0], sf[..., 0], tol["plant_position_m"]))
    results.append(compare("plant_velocity_m_s", sr[..., 1], sf[..., 1], tol["plant_velocity_m_s"]))
    results.append(compare("plant_pressure_pa", sr[..., 2:4], sf[..., 2:4], tol["plant_pressure_pa"]))
    results.append(compare("plant_spool", sr[..., 4], sf[..., 4], tol["plant_spool"]))
    results.append(compare("plant_spool_rate_per_s", sr[..., 5], sf[..., 5], tol["plant_spool_rate_per_s"]))
    results.append(compare("plant_perturbed_position_m", pr_[..., 0], pf_[..., 0], tol["plant_perturbed_position_m"]))
    # The encoder quantises the plant's position: two positions d apart may read up to d plus
    # one count apart. So the reading is bounded by the position difference of that sample or
    # the one before (the sample instant may fall early, sensors.sample_jitter_s) plus the
    # table's bound; the position difference has its own bound above.
    position_diff = np.abs(sr[..., 0] - sf[..., 0])
    position_diff = np.maximum(position_diff, np.concatenate([position_diff[:1], position_diff[:-1]]))
    encoder_tol = Tolerance(position_diff + np.asarray(tol["encoder_m"].abs_tol), tol["encoder_m"].rel_tol)
    results.append(compare("encoder_m", mr[..., 0], mf[..., 0], encoder_tol))
    results.append(compare("measured_pressure_pa", mr[..., 1:], mf[..., 1:], tol["plant_pressure_pa"]))
    for r in results:
        r.function = BASE_SIGNAL_FUNCTIONS.get(r.signal, r.function)
    if progress:
        progress(6, 6, "done")
    return results


# ================================================================ targets (crio, cortex-m4f)
# Owned by tpmgen/targets/build.py. On a cross target, verify_host above runs unchanged
# (the same vectors, the same TOLERANCES against the reference); in addition every call is
# made on the host build too, from the same inputs and struct states, and each output of
# each function is compared value by value (pil.Agreement). TARGET_TOLERANCES bounds that
# target-against-host difference. Status codes and integer outputs must always be equal.


@dataclass(frozen=True)
class AgreementBound:
    max_rel: float | None = None   # |target - host| <= max_rel * max(|target|, |host|)
    max_ulp: float | None = None   # or at most this many representable numbers apart
    why: str = ""
    # or within this many units of rounding (eps of the precision) of the largest value of the
    # same output in the same call (pil.Agreement.max_rel_to_output)
    max_eps_of_output: float | None = None
    eps: float = 0.0
    # or, for an output that is a scaled sum of others (agreement_terms.SCALED_SUMS), within
    # this many units of rounding of its terms (pil.Agreement.max_rel_to_terms)
    max_eps_of_terms: float | None = None

    def admits(self, agreement: dict) -> bool:
        if agreement["status_mismatches"]:
            return False
        if agreement["identical"] == agreement["values"]:
            return True
        rel_ok = self.max_rel is not None and agreement["max_rel"] <= self.max_rel
        ulp_ok = self.max_ulp is not None and agreement["max_ulp"] <= self.max_ulp
        out_ok = self.max_eps_of_output is not None and \
            agreement.get("max_rel_to_output", float("inf")) <= self.max_eps_of_output * self.eps
        terms = agreement.get("max_rel_to_terms")
        terms_ok = self.max_eps_of_terms is not None and terms is not None and terms <= self.max_eps_of_terms * self.eps
        return rel_ok or ulp_ok or out_ok or terms_ok


_SAME_LIBC = ("Same gcc 12 code generation and IEEE arithmetic with -ffp-contract=off; only libm "
              "results can differ (glibc's x86-64 pow/exp/log/sin/cos may take FMA paths that round "
              "differently from the ARM build's, well inside 1 ulp).")
_FLOAT_LIBM = ("Float arithmetic is identical (IEEE single, no contraction); powf/expf/logf/sinf/cosf "
               "of newlib and of glibc are each within 1 ulp of the exact value, so one libm result "
               "differs by at most 2 ulp between them, and an output formed from up to two such results "
               "with condition number up to 2 differs by at most 8 ulp. Measured: at most 3 ulp.")

TARGET_TOLERANCES: dict[str, dict[str, AgreementBound]] = {
    "crio": {
        # The target: bit-identical to the host build or within 1e-12 relative.
        "double": AgreementBound(max_rel=1e-12, why=_SAME_LIBC),
        "float": AgreementBound(max_ulp=8, why=_SAME_LIBC, max_eps_of_output=8, eps=2.0**-23),
    },
    "cortex-m4f": {
        "float": AgreementBound(max_ulp=8, why=_FLOAT_LIBM, max_eps_of_output=8, eps=2.0**-23),
        # Software double (libgcc's __aeabi_d*, correctly rounded) with newlib's fdlibm-derived
        # libm, within 1 ulp like glibc's: as on the cRIO.
        "double": AgreementBound(max_rel=1e-12, why=_SAME_LIBC, max_eps_of_output=8, eps=2.0**-52),
    },
}


_SCALED_SUM = ("u_fz = s (y_l + y_r), s = g_u / 2 the same on both builds. y_l and y_r each agree within "
               "8 ulp or 8 eps of their largest value in the call (their own bound), so within 8 eps of that "
               "largest value: |s| 8 eps (|y_l| + |y_r|). The sum and the product each round by half an eps, "
               "at most eps |s| (|y_l| + |y_r|) on each build: 10 eps of |s| (max |y_l| + max |y_r|) in all "
               "(to first order in eps), "
               "whatever the cancellation. Measured (5 Gaussian rules, M4F float): at most 1.8 eps, where "
               "u_fz was up to 422 ulp of itself apart.")

# Outputs bounded against their terms as well as by the target's bound, per precision.
TERM_BOUNDS: dict[str, dict[str, AgreementBound]] = {
    "float": {"tpm_controller_step.ctrl.last.u_fz": AgreementBound(max_eps_of_terms=10, eps=2.0**-23, why=_SCALED_SUM)},
}


def judge_agreement(target: str, precision: str, report: list[dict]) -> list[dict]:
    """Each output's agreement with the host build, with the bound applied and the verdict."""
    try:
        bound = TARGET_TOLERANCES[target][precision]
    except KeyError:
        raise TpmError(f"no target tolerances for {target} {precision}") from None
    terms = TERM_BOUNDS.get(precision, {})

    def admits(a):
        return bound.admits(a) or (a["name"] in terms and terms[a["name"]].admits(a))

    return [dict(a, bound_rel=bound.max_rel, bound_ulp=bound.max_ulp, passed=admits(a)) for a in report]
