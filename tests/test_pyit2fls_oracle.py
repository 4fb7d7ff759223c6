"""pyit2fls (an interval type-2 fuzzy logic library written elsewhere) as an independent
oracle of the AIT2FC on rule bases of their own (uneven centres, per-rule widths and
heights): the reference's memberships against pyit2fls's triangular and Gaussian membership
functions (docs/controller.md, "The AIT2FC rule base": h max(0, 1 - |x - c| / w), h exp(-(x -
c)^2 / (2 w^2))), and the rule base's type-reduced output at the initial consequents against
pyit2fls's grades reduced by its own KM algorithm. (Type reduction alone against pyit2fls:
tests/test_fuzzy_type_reduction.py.)"""

from __future__ import annotations

import numpy as np
import pytest

from rigtext import edit_rig
from tpmgen import config

pyit2fls = pytest.importorskip("pyit2fls")

LAYOUT = (("centres", "[-1.0, -0.45, 0.1, 0.5, 1.0]"), ("upper_width_factors", "[1.2, 0.9, 1.0, 0.85, 1.3]"),
          ("lower_width_factors", "[1.1, 0.6, 0.9, 0.85, 1.0]"), ("lower_height_factors", "[1.0, 0.9, 0.8, 1.0, 0.95]"),
          ("rules", "5"), ("upper_width", "0.45"), ("lower_width", "0.3"))


def _rig(shape: str):
    text = config.default_rig_text()
    for key, value in LAYOUT + (("membership", f'"{shape}"'),):
        text = edit_rig(text, "controller.ait2fc", key, value)
    return config.parse_rig(text, f"{shape}.toml")


def _theirs(a, shape: str, i: int, c: float, xs):
    wu, wl = a.upper_width * a.upper_width_factors[i], a.lower_width * a.lower_width_factors[i]
    hl = a.lower_height * a.lower_height_factors[i]
    if shape == "gaussian":
        return pyit2fls.gaussian_mf(xs, [c, wu, 1.0]), pyit2fls.gaussian_mf(xs, [c, wl, hl])
    return pyit2fls.tri_mf(xs, [c - wu, c, c + wu, 1.0]), pyit2fls.tri_mf(xs, [c - wl, c, c + wl, hl])


@pytest.mark.oracle("eq 37", by="pyit2fls tri_mf and gaussian_mf (rule bases of their own)")
@pytest.mark.parametrize("shape", ["triangular", "gaussian"])
def test_rule_base_against_pyit2fls(shape):
    from tpmgen.reference import fuzzy as rf
    from tpmgen.reference.controller import Controller

    rig = _rig(shape)
    ctrl = Controller(rig, law="ait2fc-stfsmc", supervised=False)
    a = rig.controller.ait2fc
    xs = np.linspace(-1.0, 1.0, 401)
    ours = np.array([np.broadcast_to(np.asarray(g, dtype=float), (2, a.rules))
                     for g in (ctrl._memberships(float(x), ctrl.centres) for x in xs)])    # (x, upper/lower, rule)
    assert np.max(ours[:, 0]) > 0.99 and np.min(ours[:, 0].max(axis=1)) > 0.0      # every x fires a rule
    theirs = np.array([_theirs(a, shape, i, c, xs) for i, c in enumerate(a.centres)])   # (rule, upper/lower, x)
    for i in range(a.rules):
        np.testing.assert_allclose(ours[:, 0, i], theirs[i, 0], rtol=1e-12, atol=1e-15, err_msg=f"upper, rule {i}")
        np.testing.assert_allclose(ours[:, 1, i], theirs[i, 1], rtol=1e-12, atol=1e-15, err_msg=f"lower, rule {i}")
    # The type-reduced output over x: ours from our grades, pyit2fls's from its grades and KM.
    left, right = ctrl.alpha_l[0], ctrl.alpha_r[0]
    for k in range(0, xs.size, 8):
        km = rf.karnik_mendel(ours[k, 1], ours[k, 0], left, right)
        y_l, y_r = pyit2fls.KM_algorithm(np.column_stack([left, right, theirs[:, 1, k], theirs[:, 0, k]]))
        assert km.y_l == pytest.approx(y_l, rel=1e-9, abs=1e-12) and km.y_r == pytest.approx(y_r, rel=1e-9, abs=1e-12)
