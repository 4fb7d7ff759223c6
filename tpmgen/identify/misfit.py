"""Does the fitted model class explain the logs? Each signal of the fit against the figure the
rig's own noise model gives for it when the model is right; a signal above LIMITS times its noise
floor says the model lacks an effect of the rig (docs/identify.md, "Does the model fit?").

- ``mechanics_residual``: the RMS of the mechanics fit's encoder residuals over their floor: the
  encoder's noise (quantisation q / sqrt(12) and the rig's `sensors.encoder_jitter_counts`) and
  the pressures' noise, which enters the model's force and is integrated twice along each run,
  less what the run's fitted start takes out (the continuity constraints leave the start free,
  nothing else).
- ``pressure_residual``: the RMS of the valve windows' pressure residuals over the pressure noise
  (`sensors.pressure_noise_std_pa`, at least the resolution's). Each window's chamber start is
  fitted to its own scored readings (one value per chamber of the window's SCORED), so a right
  model leaves sqrt(1 - 1 / SCORED) of the noise; a window started from its measured pressures
  (the windows' ``free_start`` off) puts their noise into every scored sample again: sqrt(2).
- ``validation_nrmse``: the held-back position NRMSE over its floor, the NRMSE that a right
  model's free run along the same runs gets from the noise (the start's position and velocity
  read from the encoder, the pressure noise in the force integrated twice) and from the fitted
  parameters' own uncertainty (their covariance propagated through the runs' sensitivities), in
  quadrature.
"""

from __future__ import annotations

import math

import numpy as np

# A signal above this many times its noise floor: the model does not explain the logs. The
# floors are what a right model gives (a ratio about 1); chance alone does not reach 2 on the
# fit's hundreds of residuals; the margin covers what the noise model simplifies (quantisation
# on slow motion is not white, the force's interpolation between samples). Measured ratios on
# rigs the model describes and on rigs with an effect it lacks: docs/identify.md.
LIMITS = {"mechanics_residual": 3.0, "pressure_residual": 2.5, "validation_nrmse": 3.0}

def encoder_noise_m(rig) -> float:
    q = float(rig.sensors.encoder_resolution_m)
    jitter = float(getattr(rig.sensors, "encoder_jitter_counts", 0.0) or 0.0)
    return math.sqrt(q * q / 12.0 + (jitter * q) ** 2)


def sample_jitter_variance_s2(rig) -> float:
    """E[delta^2] of the time by which a sample is read early (`sensors.sample_jitter_s`, as the
    twin's plant takes it: whole sub-steps h, min(floor(|n| sigma_t / h + 1/2), N_sub - 1) for a
    standard normal n; tpmgen.symbolic.sensor_dynamics.sample_lag). A reading of a position moving
    at v is off by v delta."""
    sigma_t = float(getattr(rig.sensors, "sample_jitter_s", 0.0) or 0.0)
    if sigma_t <= 0.0:
        return 0.0
    n_sub = int(rig.sampling.plant_substeps)
    h = rig.control_period_s / n_sub
    total = 0.0
    for m in range(1, n_sub):
        # lag >= m when |n| >= (m - 1/2) h / sigma_t (the last value takes the rest).
        p_ge = math.erfc((m - 0.5) * h / sigma_t / math.sqrt(2.0))
        p_next = math.erfc((m + 0.5) * h / sigma_t / math.sqrt(2.0)) if m < n_sub - 1 else 0.0
        total += (m * h) ** 2 * (p_ge - p_next)
    return total


def _reading_variance(rig, lg, a, nodes) -> np.ndarray:
    """Per node: the encoder's noise and the sample jitter's v^2 E[delta^2] (v from the encoder)."""
    s_x = encoder_noise_m(rig)
    jitter = sample_jitter_variance_s2(rig)
    if jitter <= 0.0:
        return np.full(nodes.size, s_x**2)
    v = np.gradient(lg.x[:, a], rig.control_period_s)[nodes]
    return s_x**2 + v**2 * jitter


def _force_noise_kernel(n: int, decay: float = 1.0) -> np.ndarray:
    """K with x_j = T^2 sum_k K[j, k] a_k: the position that white accelerations a_k (one a
    period) give at node j of a run started at rest, the velocity decaying by ``decay`` =
    exp(-T K_f / M) a period (the viscous friction): K[j, k] = sum_(m=k+1)^(j-1) decay^(m-1-k),
    j - 1 - k without damping."""
    j, k = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    steps = np.maximum(j - 1 - k, 0).astype(float)
    if decay >= 1.0:
        return np.where(k < j, steps, 0.0)
    return np.where(k < j, (1.0 - decay**steps) / (1.0 - decay), 0.0)


def _start_basis(n: int, decay: float = 1.0) -> np.ndarray:
    """The free response's two modes along a run (what a fitted start can take out): a constant
    and the position a start velocity gives, sum_(m<j) decay^m."""
    j = np.arange(n, dtype=float)
    ramp = j if decay >= 1.0 else (1.0 - decay**j) / (1.0 - decay)
    return np.vstack([np.ones(n), ramp]).T


def _force_accel_noise(rig, mass, sigma_p) -> float:
    """The acceleration noise (m/s^2 per sample) that the pressures' noise puts into the force
    A (P_a - P_b): A sqrt(2) sigma_p / M."""
    return float(rig.piston_area_m2) * math.sqrt(2.0) * sigma_p / mass


def _decay(rig, damping_of_axis, a) -> float:
    """exp(-T K_f / M) of axis a: ``damping_of_axis(a)`` = (M, K_f) (the fitted values)."""
    mass, viscous = damping_of_axis(a)
    return math.exp(-rig.control_period_s * max(viscous, 0.0) / mass)


def residual_floor(rig, runs, damping_of_axis, sigma_p) -> float:
    """The RMS encoder residual of a right model's multiple-shooting fit along ``runs``
    [(log, axis, nodes)]: the readings' noise (the encoder's, and the sample jitter's at the
    run's speed) and the pressures' noise in the force integrated twice (the viscous friction
    damping the velocity), less what each run's fitted start (position and velocity) takes out
    (the projection R off the free response's two modes): mean over the nodes of
    var_reading (n - 2) / n + T^4 s_a^2 diag(R K K^T R). ``damping_of_axis(a)``: (M, K_f)."""
    period = rig.control_period_s
    total, count = 0.0, 0
    cache: dict = {}
    for lg, a, nodes in runs:
        n = nodes.size
        decay = _decay(rig, damping_of_axis, a)
        key = (n, round(decay, 6))
        if key not in cache:
            B = _start_basis(n, decay)
            R = np.eye(n) - B @ np.linalg.pinv(B)
            RK = R @ _force_noise_kernel(n, decay)
            cache[key] = float(np.sum(RK * RK))       # trace(R K K^T R)
        s_a = _force_accel_noise(rig, damping_of_axis(a)[0], sigma_p)
        total += (n - 2) / n * float(np.sum(_reading_variance(rig, lg, a, nodes))) + period**4 * s_a**2 * cache[key]
        count += n
    return math.sqrt(total / count) if count else float("nan")


def validation_floor(rig, runs, damping_of_axis, sigma_p) -> float:
    """The position NRMSE of a right model's free run along ``runs`` [(log, axis, nodes)] from
    the noise alone: var(j) = var_0 + var_j (the start's and the sample's reading: the encoder's
    noise and the sample jitter's) + (s_x r_j / sqrt 2)^2 (the start's velocity, a central
    difference; r_j the free response to it) + T^4 s_a^2 sum_k K[j, k]^2 (the force's noise
    integrated twice), j periods into the run."""
    s_x = encoder_noise_m(rig)
    period = rig.control_period_s
    var, travel = [], []
    for lg, a, nodes in runs:
        decay = _decay(rig, damping_of_axis, a)
        ramp = _start_basis(nodes.size, decay)[:, 1]
        s_a = _force_accel_noise(rig, damping_of_axis(a)[0], sigma_p)
        kk = np.sum(_force_noise_kernel(nodes.size, decay) ** 2, axis=1)
        reading = _reading_variance(rig, lg, a, nodes)
        var.append(reading[0] + reading + (s_x * ramp / math.sqrt(2.0)) ** 2 + (s_a * period**2) ** 2 * kk)
        meas = lg.x[nodes, a]
        travel.append(meas - meas[0])
    if not var:
        return float("nan")
    v, d = np.concatenate(var), np.concatenate(travel)
    return float(math.sqrt(np.mean(v)) / max(math.sqrt(np.mean(d**2)), 1e-12))


def check(rig, detail, validation_nrmse, fit_runs, validation_runs, damping_of_axis, sigma_p, sigma_x_fit,
          parameter_nrmse=0.0) -> dict:
    """{"explained": bool, "signals": {name: {"value", "floor", "ratio", "limit", "unit",
    "exceeds"}}, "message"}: each available signal, its noise floor and the ratio.
    ``fit_runs`` [(log, axis, nodes)]: the mechanics fit's runs; ``validation_runs`` [(log, axis,
    nodes)]: the held-back free runs; ``damping_of_axis(a)``: the fitted (M, K_f) of axis a;
    ``parameter_nrmse``: the held-back NRMSE that the fitted parameters' own uncertainty gives
    (estimate._parameter_spread), added to the validation floor in quadrature."""
    signals = {}
    mech = detail.get("mechanics_residual")
    if mech and fit_runs:
        rms = mech["rms_over_sigma"] * sigma_x_fit
        signals["mechanics_residual"] = (rms, residual_floor(rig, fit_runs, damping_of_axis, sigma_p), "m")
    valve = detail.get("valve") or {}
    if valve.get("rms_residual_pa") is not None and math.isfinite(valve["rms_residual_pa"]):
        from tpmgen.identify.valve import SCORED

        floor = math.sqrt(1.0 - 1.0 / SCORED) if valve.get("free_start", False) else math.sqrt(2.0)
        signals["pressure_residual"] = (float(valve["rms_residual_pa"]), floor * sigma_p, "Pa")
    if math.isfinite(validation_nrmse) and validation_runs:
        floor = math.hypot(validation_floor(rig, validation_runs, damping_of_axis, sigma_p), parameter_nrmse)
        signals["validation_nrmse"] = (float(validation_nrmse), floor, "1")
    out, failing = {}, []
    for name, (value, floor, unit) in signals.items():
        ratio = value / floor if floor > 0 else float("inf")
        exceeds = bool(ratio > LIMITS[name])
        out[name] = {"value": value, "floor": floor, "unit": unit, "ratio": ratio, "limit": LIMITS[name],
                     "exceeds": exceeds}
        if exceeds:
            failing.append(f"{name} {value:.4g} {unit} is {ratio:.3g} times its noise floor {floor:.3g} {unit} "
                           f"(limit {LIMITS[name]:g})")
    message = ""
    if failing:
        message = ("the model does not explain these logs: " + "; ".join(failing)
                   + ": the rig has an effect that the fit's model lacks or the base rig file leaves out (e.g. "
                   "a platform carried by the links without platform.mass_kg, the supply's droop); the estimates "
                   "are those of the wrong model")
    return {"explained": not failing, "signals": out, "message": message}
