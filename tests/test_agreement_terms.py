"""The call-by-call agreement of a cross target with the host for an output that is a scaled
sum of others (agreement_terms): u_fz = s (y_l + y_r), judged against its terms."""

from __future__ import annotations

import numpy as np

from tpmgen.targets.agreement_terms import SCALED_SUMS, term_scale
from tpmgen.targets.pil import Agreement
from tpmgen.targets.verify import judge_agreement

EPS = 2.0**-23
U_FZ = "tpm_controller_step.ctrl.last.u_fz"


def _fields(y_l, y_r, s):
    return {"last.y_l": np.array(y_l, dtype=np.float32), "last.y_r": np.array(y_r, dtype=np.float32),
            "derived.u_fz_scale": np.array(s, dtype=np.float32)}


def _u_fz(f):
    return (f["derived.u_fz_scale"] * (f["last.y_l"] + f["last.y_r"])).astype(np.float32)


def test_a_cancelling_midpoint_is_judged_against_its_terms():
    # Measured on the M4F (5 Gaussian rules): y_l one ulp apart, u_fz 256 ulp of itself apart.
    host = _fields([-0.055449676, -0.05578013, -0.05550667], [0.055774674, 0.05550609, 0.05572850], 0.27444)
    target = dict(host, **{"last.y_l": np.nextafter(host["last.y_l"], np.float32(-1))})
    terms, scale_field = SCALED_SUMS["tpm_controller_step"]["ctrl"]["last.u_fz"]
    scale = term_scale(host, target, terms, scale_field)
    # |s| times each term's largest magnitude on either build (the target's y_l is the larger).
    assert scale == float(np.float32(0.27444)) * (float(np.max(np.abs(target["last.y_l"]))) + float(np.float32(0.055774674)))
    agg = Agreement(U_FZ)
    agg.add(_u_fz(host), _u_fz(target), scale)
    assert agg.max_ulp > 8 and agg.max_rel_to_output > 8 * EPS       # the target's own bound fails
    assert 0 < agg.max_rel_to_terms <= 10 * EPS
    judged = judge_agreement("cortex-m4f", "float", [agg.as_dict()])
    assert judged[0]["passed"]
    # The same figures on an output that is not a scaled sum: not admitted.
    other = dict(agg.as_dict(), name="tpm_controller_step.ctrl.last.u_comp")
    assert not judge_agreement("cortex-m4f", "float", [other])[0]["passed"]
    # Beyond 10 eps of the terms: not admitted.
    far = dict(agg.as_dict(), max_rel_to_terms=11 * EPS)
    assert not judge_agreement("cortex-m4f", "float", [far])[0]["passed"]


def test_outputs_without_terms_report_none():
    agg = Agreement("tpm_controller_step.ctrl.last.u")
    agg.add(np.array([1.0], dtype=np.float32), np.array([np.nextafter(np.float32(1.0), np.float32(2))]))
    assert agg.max_rel_to_terms is None and agg.max_ulp == 1
