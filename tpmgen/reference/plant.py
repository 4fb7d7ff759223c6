"""The simulated manipulator: three actuators integrated at a fixed step.

Per actuator the state is (x1, x2, P_a, P_b, s_v): eq 20 with stick-slip friction (eq 24),
the spool's first-order lag and its dead zone (tpmgen.symbolic.pneumatics.plant_derivative).
The command voltage is held over one control period, which is split into
``sampling.plant_substeps`` classical Runge-Kutta 4 steps. After each step:
1. stick: if x2 reached or crossed zero during the step (and was not already 0) and the
   applied force is within the breakaway force K_s, the piston sticks (x2 = 0);
2. end stops: a piston that left [0, stroke] is put back on the end and its speed into
   the end is reversed times ``end_stop_restitution``.
Measurements: the encoder rounds x1 to its resolution (halves up); pressures get seeded Gaussian noise
(tpmgen.reference.noise, reproduced bit for bit by the C plant).
"""

from __future__ import annotations

import numpy as np
import sympy as sp

from tpmgen.errors import InputError
from tpmgen.reference.kinematics import kinematics
from tpmgen.reference.noise import GaussianNoise
from tpmgen.reference.pneumatics import pneumatics
from tpmgen.symbolic import sensors

N_ACTUATORS = 3
N_PLANT_STATES = 5


def initial_state(rig, pistons_m=None) -> np.ndarray:
    """At rest, spool centred, both chambers at the mean of supply and exhaust pressure."""
    if pistons_m is None:
        pistons_m = kinematics(rig).ik(np.asarray(rig.geometry.home_m))
    pistons_m = np.asarray(pistons_m, dtype=float)
    p0 = 0.5 * (rig.pneumatics.supply_pressure_pa + rig.pneumatics.exhaust_pressure_pa)
    state = np.zeros((N_ACTUATORS, N_PLANT_STATES))
    state[:, 0] = pistons_m
    state[:, 2] = p0
    state[:, 3] = p0
    return state


class Plant:
    """Three simulated actuators; ``step(volts)`` advances one control period."""

    def __init__(self, rig, seed: int = 0, pistons_m=None, noise: bool = True):
        self.rig = rig
        self.model = pneumatics(rig)
        self.dt_s = rig.control_period_s / rig.sampling.plant_substeps
        self.substeps = rig.sampling.plant_substeps
        self.stroke_m = rig.geometry.stroke_m
        self.restitution = rig.pneumatics.end_stop_restitution
        self.encoder_m = rig.sensors.encoder_resolution_m
        self.pressure_noise_pa = rig.sensors.pressure_noise_std_pa if noise else 0.0
        self.state = initial_state(rig, pistons_m)
        self._encoder = sp.lambdify(sensors.position, sensors.encoder_reading().subs(sensors.constants(rig)), "numpy")
        self.noise = GaussianNoise(seed)
        self.time_s = 0.0

    def _rates(self, state, volts):
        with np.errstate(invalid="ignore", divide="ignore"):
            return self.model.plant_rates(state, volts)

    def substep(self, volts: np.ndarray) -> None:
        """One RK4 step of dt_s at held voltages, then stick and end-stop handling."""
        s, h = self.state, self.dt_s
        k1 = self._rates(s, volts)
        k2 = self._rates(s + (0.5 * h) * k1, volts)
        k3 = self._rates(s + (0.5 * h) * k2, volts)
        k4 = self._rates(s + h * k3, volts)
        new = s + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        v_old, v_new = s[:, 1], new[:, 1]
        reached_zero = (v_old != 0.0) & ((v_new == 0.0) | (np.sign(v_new) != np.sign(v_old)))
        stick = reached_zero & self.model.sticks(new)
        new[stick, 1] = 0.0
        low, high = new[:, 0] < 0.0, new[:, 0] > self.stroke_m
        new[low, 0] = 0.0
        new[high, 0] = self.stroke_m
        hit = (low & (new[:, 1] < 0.0)) | (high & (new[:, 1] > 0.0))
        new[hit, 1] = -self.restitution * new[hit, 1]
        self.state = new

    def step(self, volts) -> None:
        """Advances one control period with the command voltages (3,) held."""
        v = np.asarray(volts, dtype=float)
        if v.shape != (N_ACTUATORS,) or not np.all(np.isfinite(v)):
            raise InputError(f"volts: expected 3 finite voltages, got {volts!r}")
        for _ in range(self.substeps):
            self.substep(v)
        self.time_s += self.rig.control_period_s

    def measure(self) -> np.ndarray:
        """(3, 3): encoder position (m, rounded to the resolution), P_a and P_b (Pa, with noise)."""
        out = np.empty((N_ACTUATORS, 3))
        out[:, 0] = self._encoder(self.state[:, 0])
        for i in range(N_ACTUATORS):
            for j in (2, 3):
                out[i, j - 1] = self.state[i, j] + self.pressure_noise_pa * self.noise.normal()
        return out
