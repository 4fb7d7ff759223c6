"""The closed loop: path -> joint references -> controller -> plant -> measurements.

Timing (one control period Ts = 1 / sampling.control_rate_hz): at t_k = k Ts, k = 0..N with
N = ceil(duration / Ts), the plant is measured (encoder, noisy pressures), the controller
computes the voltages from the references at t_k and that measurement, and the voltages are
held over [t_k, t_k+1) while the plant integrates ``sampling.plant_substeps`` fixed steps.
The controller's computation takes no time (no one-period delay). The run ends with the
measurement at t_N; the voltage computed there is logged but not applied.

The plant starts at rest at the inverse kinematics of the path's start (both chambers at
the mean of supply and exhaust pressure); the controller starts from its reset state.

Backends: ``reference`` runs this loop in Python (tpmgen.reference.plant and .controller);
``firmware`` runs the whole loop inside the generated C in one call.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from tpmgen.controller_config import LAWS
from tpmgen.errors import TpmError
from tpmgen.sim import BACKENDS

CONTROLLERS = LAWS


@dataclass
class Run:
    """Logs of one closed-loop run, one row per control sample t_k (SI units)."""
    trajectory: str
    controller: str
    backend: str
    seed: int
    t: np.ndarray            # (N+1,) s
    ref: np.ndarray          # (N+1, 3, 4) joint references [x_d, x_d', x_d'', x_d''']
    p_ref: np.ndarray        # (N+1, 3) Cartesian reference of the platform centre, m
    meas: np.ndarray         # (N+1, 3, 3) measurements [encoder x1 m, P_a Pa, P_b Pa]
    state: np.ndarray        # (N+1, 3, 6) true plant state [x1, x2, P_a, P_b, s_v, ds_v]
    volts: np.ndarray        # (N+1, 3) command voltages computed at t_k
    wall_s: float
    signals: dict = field(default_factory=dict)   # controller internals (record=True)
    fault: int = 0           # the supervisor's latched fault at the end (TPM_FAULT_*, 0 = none)
    fault_step: int = -1     # the control step that latched it (-1: none)

    @property
    def duration_s(self) -> float:
        return float(self.t[-1])

    @property
    def x_meas(self) -> np.ndarray:
        return self.meas[:, :, 0]


def sample_times(path, rig) -> np.ndarray:
    """Control sample times covering the path: 0, Ts, ..., N Ts >= duration."""
    ts = rig.control_period_s
    n = int(math.ceil(path.duration_s / ts - 1e-9))
    return np.arange(n + 1) * ts


def run(path, rig, controller: str = "ait2fc-stfsmc", backend: str = "reference", seed: int = 0,
        plant_rig=None, record: bool = False, progress=None, precision: str = "double",
        check: bool = True) -> Run:
    """One closed-loop run of ``path`` on ``rig``.

    ``plant_rig`` (default: ``rig``) is the simulated hardware; the controller is always
    built from ``rig`` (the robustness sweep perturbs only the plant). ``progress`` is
    called with the simulated time from time to time. The path is checked for reachability
    and stroke (TrajectoryError) before anything runs."""
    if controller not in CONTROLLERS:
        raise TpmError(f"controller: got {controller!r}; expected one of {', '.join(CONTROLLERS)}")
    if backend not in BACKENDS:
        raise TpmError(f"backend: got {backend!r}; expected one of {', '.join(BACKENDS)}")
    if check:
        path.check(rig)
    plant_rig = rig if plant_rig is None else plant_rig
    t = sample_times(path, rig)
    ref = path.joint_references(rig, t)
    p_ref = path.cartesian(t)[0]
    if backend == "reference":
        logs = _run_reference(rig, plant_rig, controller, ref, seed, record, progress)
    else:
        logs = _run_firmware(rig, plant_rig, controller, ref, seed, record, progress, precision)
    meas, state, volts, wall, signals, (fault, fault_step) = logs
    return Run(path.name, controller, backend, int(seed), t, ref, p_ref, meas, state, volts, wall, signals,
               fault, fault_step)


def _run_reference(rig, plant_rig, law, ref, seed, record, progress):
    from tpmgen.reference.controller import Controller
    from tpmgen.reference.plant import Plant

    n = ref.shape[0]
    ctrl = Controller(rig, law=law, record=record)
    plant = Plant(plant_rig, seed=seed, pistons_m=ref[0, :, 0])
    meas = np.empty((n, 3, 3))
    state = np.empty((n, 3, 6))
    volts = np.empty((n, 3))
    ts = rig.control_period_s
    every = max(1, n // 100)
    start = time.perf_counter()
    for k in range(n):
        state[k] = plant.state
        meas[k] = plant.measure()
        volts[k] = ctrl.step(ref[k], meas[k])
        if k + 1 < n:
            plant.step(volts[k])
        if progress is not None and (k % every == 0 or k + 1 == n):
            progress(k * ts)
    wall = time.perf_counter() - start
    signals = ctrl.signals if record else {}
    return meas, state, volts, wall, signals, (ctrl.fault, ctrl.fault_step if ctrl.fault else -1)


class FirmwareLoopMissing(TpmError):
    """The generated firmware has no closed-loop runner (yet)."""


def _run_firmware(rig, plant_rig, law, ref, seed, record, progress, precision):
    """The whole loop inside the generated C (tpm_sim_run), in one call for the run.

    The controller is the generated rig's; a different ``plant_rig`` reaches the C plant as
    runtime parameters (tpm_plant_params). What is compiled into the plant (the gas k and R,
    the plant step, the encoder and pressure-reading steps) must agree with the rig, or this raises FirmwareLoopMissing."""
    try:
        from tpmgen.firmware import Firmware, generated_dir_for
    except ImportError:
        raise FirmwareLoopMissing(
            "backend firmware: the firmware closed loop is not built yet (tpmgen.firmware is missing); "
            "use --backend reference") from None
    # The firmware rendered from this rig: its gains and model are compiled in.
    fw = Firmware.load(precision=precision, source_dir=generated_dir_for(rig) / precision)
    plant_params = None
    if plant_rig is not rig and plant_rig != rig:
        compiled = {
            "pneumatics.specific_heat_ratio": lambda r: r.pneumatics.specific_heat_ratio,
            "pneumatics.gas_constant_j_per_kg_k": lambda r: r.pneumatics.gas_constant_j_per_kg_k,
            "sampling.control_rate_hz": lambda r: r.sampling.control_rate_hz,
            "sampling.plant_substeps": lambda r: r.sampling.plant_substeps,
            "sensors.encoder_resolution_m": lambda r: r.sensors.encoder_resolution_m,
            "sensors.pressure_resolution_pa": lambda r: r.sensors.pressure_resolution_pa,
        }
        if plant_rig.platform.mass_kg + plant_rig.payload.mass_kg > 0.0:
            # The mechanism coupling's kinematics are compiled into the C plant.
            compiled.update({f"geometry.{name}": (lambda r, n=name: getattr(r.geometry, n)) for name in
                             ("link_length_m", "platform_radius_m", "joint_offset_m", "actuator_angles_deg")})
        differ = [key for key, get in compiled.items() if get(plant_rig) != get(rig)]
        if differ:
            raise FirmwareLoopMissing(f"backend firmware: the plant differs from the rig in {', '.join(differ)}, "
                                      "which the firmware has compiled in (not runtime plant parameters); "
                                      "use --backend reference")
        plant_params = fw.plant_params(plant_rig)
    start = time.perf_counter()
    logs = fw.simulate(np.ascontiguousarray(ref, dtype=float), seed=seed, pistons_m=ref[0, :, 0], law=law,
                       plant_params=plant_params)
    wall = time.perf_counter() - start
    if progress is not None:
        progress((ref.shape[0] - 1) * rig.control_period_s)
    ctrl = logs["controller"]
    return (np.asarray(logs["meas"]), np.asarray(logs["state"]), np.asarray(logs["volts"]), wall,
            dict(logs.get("signals", {})) if record else {}, (ctrl.fault, ctrl.fault_step if ctrl.fault else -1))
