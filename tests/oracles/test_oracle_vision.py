"""eq 52 (normalised cross-correlation) against numpy's correlation coefficient and its
invariances: the score the matcher maximises."""

from __future__ import annotations

import numpy as np
import pytest

from tpmgen.vision.align import correlation


@pytest.mark.oracle("eq 52", by="numpy corrcoef and invariance under gain and offset")
def test_eq52_is_the_correlation_coefficient():
    rng = np.random.default_rng(52)
    for _ in range(50):
        w = rng.uniform(0, 255, 400)
        f = 0.6 * w + rng.normal(0, 30, 400)
        r = correlation(w, f)
        assert r == pytest.approx(np.corrcoef(w, f)[0, 1], rel=1e-12)
        # eq 52 subtracts the means and divides by the spreads: any gain > 0 and offset leave it
        assert correlation(w, 3.0 * f + 17.0) == pytest.approx(r, rel=1e-12)
        assert correlation(w, -f) == pytest.approx(-r, rel=1e-12)
    assert correlation(w, w) == pytest.approx(1.0, rel=1e-14)
    assert correlation(w, np.full(400, 9.0)) == 0.0          # a flat patch has no defined score: 0
