"""Closed loop on the reference plant (the ideal rig): AIT2FC-STFSMC follows a quintic move on one actuator."""

from __future__ import annotations

import numpy as np
import pytest

from tpmgen.config import load_rig
from tpmgen.reference.controller import Controller
from tpmgen.reference.plant import Plant
from tpmgen.trajectory import quintic

MOVE_M = 0.03
MOVE_S = 1.5
HOLD_S = 0.5


def run(law: str):
    rig = load_rig("ideal")   # the paper's plant: this test holds it to its accuracy
    plant = Plant(rig, seed=3)
    ctrl = Controller(rig, law, record=True)
    x0 = plant.state[:, 0].copy()
    T = rig.control_period_s
    n = int(round((MOVE_S + HOLD_S) / T))
    errors = []
    for i in range(n):
        tau = min(i * T / MOVE_S, 1.0)
        s, ds, dds, ddds = (np.asarray(v, dtype=float).reshape(()) for v in quintic(np.array([tau])))
        moving = tau < 1.0
        ref = np.zeros((3, 4))
        ref[:, 0] = x0
        ref[0] = [x0[0] + MOVE_M * s, MOVE_M * ds / MOVE_S * moving, MOVE_M * dds / MOVE_S**2 * moving,
                  MOVE_M * ddds / MOVE_S**3 * moving]
        plant.step(ctrl.step(ref, plant.measure()))
        errors.append(ref[:, 0] - plant.state[:, 0])
    return np.array(errors), ctrl.signals


@pytest.fixture(scope="module")
def ait2fc_run():
    return run("ait2fc-stfsmc")


def test_follows_a_quintic_move(ait2fc_run):
    err, sig = ait2fc_run
    rmse = np.sqrt(np.mean(err[:, 0] ** 2))
    # Measured on the default rig: rmse 0.111 mm, final error 0.039 mm, peak 0.247 mm. A
    # controller that did not follow (piston left at rest) gives rmse ~ 13 mm and a final
    # error of 30 mm; the PID baseline 1.6 mm and 3.7 mm. The bounds sit near 3x the
    # measured values, so a broken law (or one degraded to the PID's accuracy) fails.
    assert rmse < 0.3e-3
    assert abs(err[-1, 0]) < 0.15e-3
    assert np.max(np.abs(err[:, 0])) < 0.6e-3
    assert np.max(np.abs(err[:, 1:])) < 0.001          # the held actuators stay put
    assert np.all((sig["V"] >= 0) & (sig["V"] <= 10))
