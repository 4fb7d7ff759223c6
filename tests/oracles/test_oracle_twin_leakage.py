"""The twin's leakage (tpmgen.symbolic.twin, docs/twin.md) against its definitions typed
here: laminar seal flows K (P - P') a -> b across the piston and from each chamber to the
exhaust, the valve's null leakage K_n (2 P - P_s - P_e) out of each chamber, and eq 20's
conversion of a chamber's net outflow m into a pressure rate -k R T m / (A V), with
V_a = x1 + Delta and V_b = l - x1 + Delta. Also the invariant that the piston's leak moves
mass from a to b and creates none. Random states and coefficients (Hypothesis), every
coefficient nonzero."""

from __future__ import annotations

import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from tpmgen.symbolic import pneumatics as pn
from tpmgen.symbolic import twin as tw

SETTINGS = settings(max_examples=60, deadline=None, derandomize=True)
RTOL = 1e-12

_RATES = tw.leakage_rates()
_SYMS = (pn.x1, pn.x3, pn.x4, pn.P_s, pn.P_e, pn.k, pn.R_gas, pn.T_a, pn.T_b, pn.A, pn.l, pn.Delta,
         tw.leak_piston, tw.leak_atmosphere, tw.leak_null)
_F = sp.lambdify(_SYMS, _RATES, "math")

stroke = 0.2
state = st.fixed_dictionaries({
    "x1": st.floats(0.0, stroke), "Pa": st.floats(1.1e5, 6e5), "Pb": st.floats(1.1e5, 6e5),
    "Ta": st.floats(250.0, 350.0), "Tb": st.floats(250.0, 350.0),
    "Kab": st.floats(1e-10, 1e-8), "Ke": st.floats(1e-10, 1e-8), "Kn": st.floats(1e-10, 1e-8),
})
P_S, P_E, K, R, AREA, DEAD = 6e5, 1.01325e5, 1.4, 287.0, 3.14e-4, 0.01


def rates(s, Kab=None, Ke=None, Kn=None):
    return _F(s["x1"], s["Pa"], s["Pb"], P_S, P_E, K, R, s["Ta"], s["Tb"], AREA, stroke, DEAD,
              s["Kab"] if Kab is None else Kab, s["Ke"] if Ke is None else Ke, s["Kn"] if Kn is None else Kn)


@pytest.mark.oracle("eq 20", by="numpy transcription (twin leakage, docs/twin.md)")
@SETTINGS
@given(s=state)
def test_leakage_pressure_rates_are_the_documented_flows(s):
    q_ab = s["Kab"] * (s["Pa"] - s["Pb"])
    q_ae = s["Ke"] * (s["Pa"] - P_E)
    q_be = s["Ke"] * (s["Pb"] - P_E)
    q_na = s["Kn"] * (2 * s["Pa"] - P_S - P_E)
    q_nb = s["Kn"] * (2 * s["Pb"] - P_S - P_E)
    va, vb = s["x1"] + DEAD, stroke - s["x1"] + DEAD
    want_a = -K * R * s["Ta"] * (q_ab + q_ae + q_na) / (AREA * va)
    want_b = -K * R * s["Tb"] * (-q_ab + q_be + q_nb) / (AREA * vb)
    got_a, got_b = rates(s)
    assert got_a == pytest.approx(want_a, rel=RTOL, abs=1e-9)
    assert got_b == pytest.approx(want_b, rel=RTOL, abs=1e-9)


@pytest.mark.oracle("eq 20", by="invariant (the piston's leak conserves mass)")
@SETTINGS
@given(s=state)
def test_the_piston_leak_moves_mass_from_a_to_b(s):
    """Only the piston's leak: chamber a loses what b gains, m' = P' A V / (k R T); the flow
    runs from the higher pressure to the lower."""
    pa_dot, pb_dot = rates(s, Ke=0.0, Kn=0.0)
    ma = pa_dot * AREA * (s["x1"] + DEAD) / (K * R * s["Ta"])
    mb = pb_dot * AREA * (stroke - s["x1"] + DEAD) / (K * R * s["Tb"])
    assert ma == pytest.approx(-mb, rel=1e-12, abs=1e-30)
    assert ma == pytest.approx(-s["Kab"] * (s["Pa"] - s["Pb"]), rel=1e-12, abs=1e-30)
    if s["Pa"] > s["Pb"]:
        assert pa_dot < 0 < pb_dot


def test_null_leakage_holds_a_closed_valve_at_the_mean_pressure():
    mid = (P_S + P_E) / 2
    s = {"x1": 0.05, "Pa": mid, "Pb": mid, "Ta": 293.0, "Tb": 293.0, "Kab": 1e-9, "Ke": 0.0, "Kn": 1e-9}
    assert max(map(abs, rates(s))) < 1e-6      # rounding of 2 P - P_s - P_e only
    above = dict(s, Pa=mid + 1e4, Pb=mid + 1e4)
    pa_dot, pb_dot = rates(above, Kab=0.0)
    assert pa_dot < 0 and pb_dot < 0       # above the mean both chambers bleed down
