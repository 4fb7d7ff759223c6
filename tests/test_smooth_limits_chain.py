"""The noise-to-surface chain of bench/bench_smooth_limits.py, typed from the equations of
docs/controller.md (steps 1-3), against the generated controller: the response of S to a
small encoder or chamber-pressure impulse along a run, replayed through the C controller,
equals the chain computed from the gains alone. The chain is what docs/controller.md ("The
limits") builds the sensors' floor on."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from tpmgen import config, trajectory
from tpmgen.sim import loop

REPO = Path(__file__).resolve().parents[1]
HORIZON = 24


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_smooth_limits", REPO / "bench" / "bench_smooth_limits.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def setup():
    from tpmgen.firmware import Firmware

    rig = config.load_rig()
    fw = Firmware.load("double")
    path = trajectory.builtin("square")
    refs = path.joint_references(rig, loop.sample_times(path, rig))[:900]
    return rig, fw, refs


def _replay_response(fw, law, refs, meas, k0, channel, delta):
    """dS/d(input) of actuator A over HORIZON samples from k0, by two replays of the C
    controller on the run's measurements."""
    out = []
    for d in (0.0, delta):
        ctrl = fw.controller(law)
        s = []
        for k in range(k0 + HORIZON):
            m = meas[k].copy()
            if k == k0:
                m[0, channel] += d
            ctrl.step(refs[k], m)
            if k >= k0:
                s.append(ctrl.last["S"][0])
        out.append(np.array(s))
    return (out[1] - out[0]) / delta


# (The SMC's law builds its own surface from e, e' and e'' with c1_smc, c2_smc; the signal S
# it records is the shared surface's, so it is not compared here.)
@pytest.mark.parametrize("law", ["ait2fc-stfsmc", "ait2fc-stfsmc-smooth"])
def test_surface_response_from_gains_matches_the_controller(bench, setup, law):
    rig, fw, refs = setup
    logs = fw.simulate(refs, seed=0, law=law)
    meas = np.asarray(logs["meas"])
    assert logs["controller"].fault == 0
    v = np.diff(meas[:, 0, 0]) / rig.control_period_s
    g = fw.default_gains()
    # an instant where the piston moves well above the stick velocity over the whole horizon
    # (the pressure acceleration's moving branch, the one the chain transcribes)
    moving = [k for k in range(200, len(v) - HORIZON) if np.all(np.abs(v[k - 2:k + HORIZON]) > 20 * g.v_stick)]
    assert moving, "no moving stretch on the square"
    k0 = moving[len(moving) // 2]
    chain = bench.chain_from_gains(g, law, rig.control_period_s, HORIZON)
    enc = _replay_response(fw, law, refs, meas, k0, 0, 1e-9)
    pa = _replay_response(fw, law, refs, meas, k0, 1, 1e-2)
    pb = _replay_response(fw, law, refs, meas, k0, 2, 1e-2)
    scale_x = np.max(np.abs(chain["S_per_encoder"]))
    scale_p = np.max(np.abs(chain["S_per_pa"]))
    np.testing.assert_allclose(enc, chain["S_per_encoder"], rtol=0, atol=1e-5 * scale_x)
    np.testing.assert_allclose(pa, chain["S_per_pa"], rtol=0, atol=1e-5 * scale_p)
    np.testing.assert_allclose(pb, -chain["S_per_pa"], rtol=0, atol=1e-5 * scale_p)
    # the chain is not trivially small: c1 alone gives -c1 per m at the impulse
    assert abs(chain["S_per_encoder"][0]) > chain["gains"]["c1"]
