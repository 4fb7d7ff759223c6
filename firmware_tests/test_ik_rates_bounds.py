"""tpm_ik_rates' refusals before its arithmetic (the reach, the rate bounds, the margin to the
workspace's edge: docs/proof.md) against the reference's (tpmgen.reference.ik_rates): the same
status on either side of every bound, and where both succeed the same bits (double)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tpmgen.model.formulas import ik_rates_bounds, ik_rates_disc_min_m2, reach_bound_m
from tpmgen.reference.ik_rates import IkRates, ik_rates


@pytest.fixture(scope="module")
def ref(rig) -> IkRates:
    return ik_rates(rig)


def _cases(rig):
    """(p, v, a, j) rows: each rate coordinate at its bound and one ulp beyond, either sign; the
    reach at its bound and beyond, with rates within and beyond theirs (reach checked first);
    poses along rays from home across the workspace's edge; non-finite inputs."""
    home = np.array(rig.geometry.home_m, dtype=float)
    zero = np.zeros(3)
    small = (np.array([0.05, -0.03, 0.02]), np.array([0.4, 0.2, -0.3]), np.array([3.0, -2.0, 1.0]))
    rows = []
    for k, bound in enumerate(ik_rates_bounds(rig)):
        for c in range(3):
            for sign in (1.0, -1.0):
                for value in (sign * bound, sign * math.nextafter(bound, math.inf)):
                    rates = [r.copy() for r in small]
                    rates[k][c] = value
                    rows.append((home, *rates))
    reach = reach_bound_m(rig)
    beyond_rate = np.array([2.0 * ik_rates_bounds(rig)[0], 0.0, 0.0])
    for c in range(3):
        for value in (reach, -reach, math.nextafter(reach, math.inf), -math.nextafter(reach, math.inf)):
            p = home.copy()
            p[c] = value
            rows += [(p, zero, zero, zero), (p, beyond_rate, zero, zero)]
    rng = np.random.default_rng(5)
    for d in rng.normal(size=(12, 3)):
        d /= np.linalg.norm(d)
        for t in np.linspace(0.0, 0.8, 41):
            rows.append((home + t * d, *small))
    rows.append((np.array([0.0, 0.0, -0.75 + 1e-7]), zero, zero, zero))   # all three U^2 - V below the margin
    rows.append((home, np.array([np.nan, 0.0, 0.0]), zero, zero))
    rows.append((np.array([np.inf, 0.0, 0.0]), beyond_rate, zero, zero))
    return rows


def test_ik_rates_refuses_where_the_reference_refuses(fw_double, rig, ref):
    rows = _cases(rig)
    p, v, a, j = (np.array([r[i] for r in rows]) for i in range(4))
    want_status, want = ref.evaluate(p, v, a, j)
    got_status = []
    got = np.empty_like(want)
    for k in range(len(rows)):
        status, (out,) = fw_double.call("tpm_ik_rates", p[k], v[k], a[k], j[k])
        got_status.append(fw_double.status_names[status])
        got[k] = out
    got_status = np.array(got_status, dtype=object)
    assert list(got_status) == list(want_status)
    ok = want_status == "TPM_OK"
    # Every kind of outcome is exercised: at a rate's bound the call succeeds, one ulp beyond it
    # is refused, and the rays cross the workspace's edge.
    assert {"TPM_OK", "TPM_E_RANGE", "TPM_E_UNREACHABLE", "TPM_E_NONFINITE"} <= set(want_status)
    assert ok.sum() > 60
    np.testing.assert_array_equal(got[ok], want[ok])
    assert np.all(got[~ok] == 0.0)      # a refusal zeroes the output


def test_the_margin_lies_outside_the_default_rigs_stroke(rig, ref):
    """Within the stroke U^2 - V stays far above the margin on the default rig: the margin
    refuses no pose that tpm_ik accepts (the poses of piston positions sampled over the stroke's
    cube, by the forward kinematics' block, where it closes and is not singular)."""
    from tpmgen.config import SINGULAR_RELATIVE_TOLERANCE
    from tpmgen.reference.kinematics import kinematics

    kin = kinematics(rig)
    q = np.random.default_rng(2).uniform(0.0, rig.geometry.stroke_m, (20000, 3))
    with np.errstate(invalid="ignore", divide="ignore"):
        S, scale, rad, x, y, z = (np.broadcast_to(np.asarray(o, dtype=float), q.shape[:1])
                                  for o in kin._fk(q[:, 0], q[:, 1], q[:, 2]))
    closes = (rad >= 0) & (np.abs(S) > SINGULAR_RELATIVE_TOLERANCE * scale)
    assert closes.sum() > 1000
    disc = np.stack(ref._ik(x[closes], y[closes], z[closes])[:3], axis=-1)
    assert np.min(disc) > 1e3 * ik_rates_disc_min_m2(), np.min(disc)
