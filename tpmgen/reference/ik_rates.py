"""tpm_ik_rates in numpy: the joint references [x1, x1', x1'', x1'''] of a Cartesian pose and its
first three rates, with the firmware's checks in its order and its blocks
(tpmgen.model.formulas.kinematics_blocks: ik_expr, ik_root_expr, ik_rates_expr_1 to _3) evaluated
with the printed C's operations (tpmgen.model.numeric): the double firmware's values to the last
bit, and its status where it refuses."""

from __future__ import annotations

import numpy as np

from tpmgen.model import numeric

OK, NONFINITE, UNREACHABLE, RANGE = "TPM_OK", "TPM_E_NONFINITE", "TPM_E_UNREACHABLE", "TPM_E_RANGE"

_CACHE_SIZE = 8
_cache: dict[tuple, "IkRates"] = {}


class IkRates:
    """One rig's tpm_ik_rates, vectorised over poses (arrays of shape (..., 3))."""

    def __init__(self, rig):
        from tpmgen.model.formulas import (ik_rates_bounds, ik_rates_disc_min_m2, kinematics_blocks,
                                           reach_bound_m)

        blocks = {b.name: b for b in kinematics_blocks(rig)}
        self._ik = numeric.block_function(blocks["ik_expr"])          # U^2 - V (3), then x1 (3)
        self._root = numeric.block_function(blocks["ik_root_expr"])   # sqrt(U^2 - V) (3)
        rate_blocks = [blocks[f"ik_rates_expr_{i}"] for i in (1, 2, 3)]
        self._rates = tuple(numeric.block_function(b) for b in rate_blocks)
        self._rate_inputs = tuple(tuple(s.name for s in b.inputs) for b in rate_blocks)
        self.reach_m = reach_bound_m(rig)
        self.rate_bounds = ik_rates_bounds(rig)
        self.disc_min_m2 = ik_rates_disc_min_m2()
        self.stroke_m = rig.geometry.stroke_m

    def evaluate(self, p, v, a, j) -> tuple[np.ndarray, np.ndarray]:
        """(status per pose, a string array of shape p.shape[:-1]; the references, shape
        (..., 3, 4)): where the status is TPM_OK the firmware's references, elsewhere NaN, except
        x1 wherever U^2 - V >= its margin and the rates wherever they could be evaluated (a pose
        outside the stroke keeps its finite values, as the path checks expect)."""
        p, v, a, j = (np.asarray(x, dtype=float) for x in (p, v, a, j))
        shape = np.broadcast_shapes(p.shape[:-1], v.shape[:-1], a.shape[:-1], j.shape[:-1])
        p, v, a, j = (np.broadcast_to(x, shape + (3,)) for x in (p, v, a, j))
        finite = np.all(np.isfinite(p) & np.isfinite(v) & np.isfinite(a) & np.isfinite(j), axis=-1)
        within_reach = np.all((p >= -self.reach_m) & (p <= self.reach_m), axis=-1)
        within_rates = np.ones(shape, dtype=bool)
        for x, bound in zip((v, a, j), self.rate_bounds):
            within_rates &= np.all((x >= -bound) & (x <= bound), axis=-1)
        with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
            pos = [np.broadcast_to(np.asarray(o, dtype=float), shape) for o in self._ik(p[..., 0], p[..., 1], p[..., 2])]
            disc, x1 = np.stack(pos[:3], axis=-1), np.stack(pos[3:], axis=-1)
            past_margin = np.all(disc >= self.disc_min_m2, axis=-1)
            evaluated = finite & within_reach & within_rates & past_margin
            safe_disc = np.where(evaluated[..., None], disc, 1.0)
            root = self._root(safe_disc[..., 0], safe_disc[..., 1], safe_disc[..., 2])
            named = {f"r_{i + 1}": root[i] for i in range(3)}
            for c, axis in enumerate(("x_p", "y_p", "z_p")):
                named.update({axis: p[..., c], f"{axis}_d1": v[..., c], f"{axis}_d2": a[..., c],
                              f"{axis}_d3": j[..., c]})
            rates = np.stack([np.stack([np.broadcast_to(np.asarray(o, dtype=float), shape)
                                        for o in fn(*(named[n] for n in names))], axis=-1)
                              for fn, names in zip(self._rates, self._rate_inputs)], axis=-2)
        refs = np.concatenate([x1[..., None], rates], axis=-1)
        refs[~evaluated] = np.nan
        refs[..., 0] = np.where(np.all(disc >= self.disc_min_m2, axis=-1)[..., None] & finite[..., None], x1,
                                np.nan)
        reachable = np.all((disc >= 0.0) & (x1 >= 0.0) & (x1 <= self.stroke_m), axis=-1) & past_margin
        outputs_finite = np.all(np.isfinite(rates), axis=(-2, -1))
        status = np.full(shape, OK, dtype=object)
        status[~(reachable & outputs_finite)] = UNREACHABLE
        status[~within_rates] = RANGE
        status[~within_reach] = UNREACHABLE
        status[~finite] = NONFINITE
        return status, refs


def ik_rates(rig) -> IkRates:
    """The rig's IkRates, cached by what its blocks depend on (the tuning and the robustness
    sweeps evaluate many rigs that differ only in the plant)."""
    from tpmgen.symbolic import kinematics as sk

    consts = sk.constants(rig)
    key = (tuple(float(x) for x in rig.geometry.actuator_angles_deg),
           tuple(float(consts[s]) for s in sorted(consts, key=str)),
           float(rig.geometry.stroke_m), float(rig.control_period_s))
    out = _cache.get(key)
    if out is None:
        out = IkRates(rig)
        if len(_cache) >= _CACHE_SIZE:
            _cache.pop(next(iter(_cache)))
        _cache[key] = out
    return out
