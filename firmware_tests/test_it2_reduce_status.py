"""tpm_it2_reduce names what is wrong: a non-finite grade or consequent at any position is
TPM_E_NONFINITE, checked before the ranges, so that it is never reported as a value out of
range (TPM_E_RANGE, which a NaN or an infinity would also fail)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tpmgen.errors import InputError


def test_a_non_finite_input_is_nonfinite_not_out_of_range(fw, rig):
    m = rig.controller.ait2fc.rules
    lower, upper = np.full(m, 0.25), np.ones(m)
    alpha = np.column_stack([np.linspace(-1.0, 1.0, m), np.full(m, 1.0)])
    assert fw.it2_reduce(lower, upper, alpha) is not None
    for bad in (math.nan, math.inf, -math.inf):
        for rule in range(m):
            for side in (0, 1):
                far = alpha.copy()
                far[rule, side] = bad
                with pytest.raises(InputError, match="TPM_E_NONFINITE"):
                    fw.it2_reduce(lower, upper, far)
            for grades in ("lower", "upper"):
                lo, up = lower.copy(), upper.copy()
                (lo if grades == "lower" else up)[rule] = bad
                with pytest.raises(InputError, match="TPM_E_NONFINITE"):
                    fw.it2_reduce(lo, up, alpha)
    # a finite consequent beyond the bound is the range error
    far = alpha.copy()
    far[0, 0] = 1e30
    with pytest.raises(InputError, match="TPM_E_RANGE"):
        fw.it2_reduce(lower, upper, far)
