"""The model feed-forward's friction term at the kink of sat (docs/controller.md, step 5a.8):
d/dt sat(v_l/v_fric) is v_l'/v_fric strictly inside |v_l| < v_fric and 0 from |v_l| = v_fric
on (the firmware's convention: the saturated side includes its bound). The running
controller's u_ff at v_l exactly +-v_fric, and one ulp inside, against that transcription;
random references never land on the bound, so this is the only check of it."""

from __future__ import annotations

import numpy as np
import pytest

from tpmgen.config import load_rig
from tpmgen.reference.controller import Controller
from tpmgen.reference.pneumatics import pneumatics
from tpmgen.symbolic import controller as sc

RIG = load_rig()
V_FRIC = 0.02
GAINS = {sc.w_ff: 0.0, sc.w_fric: 0.6, sc.v_fric: V_FRIC, sc.tau_ff: 0.0, sc.k_ffv: 0.0, sc.k_ffa: 0.0}


@pytest.mark.oracle("eq 33", "f:feedforward", by="numpy transcription at the kink of sat")
def test_friction_feedforward_at_the_kink_of_sat():
    ctrl = Controller(RIG, "ait2fc-stfsmc", record=True, supervised=False)
    ctrl.set_gains(GAINS)
    model = pneumatics(RIG)
    a_fric = RIG.pneumatics.coulomb_friction_n / RIG.pneumatics.moving_mass_kg
    inside = np.nextafter(V_FRIC, 0.0)
    meas = np.column_stack([np.full(3, 0.2), np.full(3, 4.0e5), np.full(3, 3.0e5)])
    for v in ((V_FRIC, -V_FRIC, inside), (-inside, V_FRIC, -V_FRIC)):
        ref = np.zeros((3, 4))
        ref[:, 0] = 0.2
        ref[:, 1] = v
        ref[:, 2] = (1.5, -2.0, 0.7)
        ctrl.step(ref, meas)
        X = np.column_stack([ref[:, 0], ref[:, 1], meas[:, 1], meas[:, 2]])
        _, Gp = model.rpa_FG(X, np.ones(3))
        _, Gn = model.rpa_FG(X, -np.ones(3))
        for i in range(3):
            dsat = ref[i, 2] / V_FRIC if abs(ref[i, 1]) < V_FRIC else 0.0
            num = 0.6 * a_fric * dsat
            G = max(ctrl.gains[sc.M0], Gp[i] if num >= 0 else Gn[i])
            assert ctrl.last["u_ff"][i] == pytest.approx(num / G, rel=1e-12, abs=1e-300), (v, i)
            assert (ctrl.last["u_ff"][i] == 0.0) == (abs(ref[i, 1]) >= V_FRIC), (v, i)
