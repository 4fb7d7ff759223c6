"""Outputs that are a scaled sum of other outputs of the same call, for the call-by-call
agreement of a cross target with the host build (pil.TargetFirmware).

Such an output cancels where its terms have opposite signs: u_fz = g_u (y_l + y_r) / 2 (eq 38)
is the midpoint of the type-reduced interval, near zero while the interval straddles zero
(a consequent set symmetric about zero, as at the start). A last-bit difference of y_l or
y_r between two libms (the Gaussian memberships' expf, newlib's and glibc's each within 1 ulp)
is then large against u_fz itself though not against its terms, so its agreement is judged
against |scale| (|y_l| + |y_r|) (verify.TERM_BOUNDS derives the bound).
"""

from __future__ import annotations

import numpy as np

# function -> struct argument -> output field -> (term fields, scale field). The fields are
# those of pil.struct_arrays (nested fields as a.b).
SCALED_SUMS: dict[str, dict[str, dict[str, tuple[tuple[str, ...], str]]]] = {
    "tpm_controller_step": {"ctrl": {"last.u_fz": (("last.y_l", "last.y_r"), "derived.u_fz_scale")}},
}


def term_scale(host: dict[str, np.ndarray], target: dict[str, np.ndarray], terms: tuple[str, ...],
               scale: str) -> float:
    """|scale| times the sum over the terms of each term's largest magnitude in this call, on
    either build: the bound on the terms' own disagreement (each within its bound of its
    largest value in the call) is relative to the same figure."""
    s = max(float(np.max(np.abs(host[scale].astype(float)))), float(np.max(np.abs(target[scale].astype(float)))))
    total = 0.0
    for name in terms:
        total += max(float(np.max(np.abs(host[name].astype(float)))), float(np.max(np.abs(target[name].astype(float)))))
    return s * total
