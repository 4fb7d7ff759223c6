"""The rig's physics behind two supervisor bounds (docs/safety.md, "Why these bounds"):
the breakaway force a still slider may hold, and what the sampling adds to the one-sample
force balance.

Breakaway. A slider at rest stays at rest while the force on it is within the friction map's
breakaway force F_S = K_s f_axis + K_seal (P_a + P_b - 2 P_e) (tpmgen.symbolic.friction), and
the force on it is the chambers' A (P_a - P_b) less the share of the carried mass's weight its
link takes (tpmgen.symbolic.coupling: m_P g (J^T e_z)_i at rest). So a still encoder under a
measured force |A (P_a - P_b)| up to c_f F_S + F_g + the reading's error is a healthy slider in
stiction; only a force beyond it must move an unjammed slider. F_g is the largest static share
over the stroke (a grid of the sliders' positions, the forward kinematics of eq 17-19), and the
reading's error is the two chambers' noise at N_SIGMA standard deviations plus the lag of the
sensors and of the sample instant times the force's rate.

Sampling. The second difference of positions read early by tau_k (tpmgen.symbolic.
sensor_dynamics: |n| sigma_t, to the nearest plant sub-step) errs by v (tau_k - 2 tau_(k-1)
+ tau_(k-2)) / T^2, at most 2 tau_max |v| / T^2, and the raw speed it is judged with by
tau_max / T of itself; a pressure read tau earlier (plus the sensor's own lag
1 / (2 pi f_p)) errs by the force's rate times that time.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import sympy as sp

from tpmgen.symbolic import coupling as scp
from tpmgen.symbolic import kinematics as sk

N_SIGMA = 4.5            # standard deviations of a Gaussian error taken as its bound
NOISE_FLOOR_FACTOR = 3.0  # the pressure noise may be three times the rig's (the envelope's 1500 Pa at 500 Pa)
GRID_POINTS = 11          # per slider, over the stroke, for the largest static gravity share


def _per_axis(values) -> tuple[float, ...]:
    values = tuple(float(v) for v in values)
    return values if len(values) == 3 else values * 3


def breakaway_constants(rig) -> dict[str, float]:
    """The largest static friction of any axis (K_s times the largest axis factor, N) and the
    largest seal load (N/Pa) of the rig's friction map."""
    fr = rig.friction
    return {"K_s_max": rig.pneumatics.static_friction_n * max(_per_axis(fr.axis_factor)),
            "K_seal_max": max(_per_axis(fr.seal_load_n_per_pa))}


def workspace_key(rig) -> tuple:
    """The geometry the workspace sweep depends on, hashable (the sweep's cache key)."""
    g = rig.geometry
    return (tuple(float(a) for a in g.actuator_angles_deg), float(g.link_length_m), float(g.platform_radius_m),
            float(g.joint_offset_m), float(g.stroke_m))


@functools.lru_cache(maxsize=16)
def workspace_links(angles, link, radius, offset, stroke) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
    """The sliders' unit vectors u_i (rows) and, at every pose of a GRID_POINTS^3 grid of the
    sliders' positions over the stroke that the forward kinematics of eq 17-19 reaches and that
    is not singular, the link matrix W (row i: slider i's joint to the platform's)."""
    x1 = sp.symbols("x1:4", real=True)
    fk = sk.forward_world(angles)
    consts = {sk.R1: link, sk.R2: radius, sk.D_OFFSET: offset}
    sub = {q: sk.q_from_piston(x) for q, x in zip((sk.Q1, sk.Q2, sk.Q3), x1)}
    f = sp.lambdify(x1, [e.xreplace(sub).subs(consts) for e in (fk.x, fk.y, fk.z_radicand)], "numpy")
    grid = np.linspace(0.0, stroke, GRID_POINTS)
    q = np.array(np.meshgrid(grid, grid, grid, indexing="ij")).reshape(3, -1)
    with np.errstate(all="ignore"):
        px, py, rad = (np.broadcast_to(np.asarray(v, dtype=float), q.shape[1:]) for v in f(*q))
    units = [np.array([math.cos(math.radians(a)), math.sin(math.radians(a)), 0.0]) for a in angles]
    links = []
    for k in np.flatnonzero(np.isfinite(px) & np.isfinite(py) & (rad > 0.0)):
        pose = np.array([px[k], py[k], -math.sqrt(rad[k])])
        W = np.array([pose + radius * u - (offset + q[i, k]) * u for i, u in enumerate(units)])
        if abs(np.linalg.det(W)) < 1e-9 * link**3:
            continue                      # a singular pose: the rig's workspace excludes it
        links.append(W)
    return np.array(units), tuple(links)


@functools.lru_cache(maxsize=16)
def _gravity_share_per_kg(angles, link, radius, offset, stroke) -> float:
    units, links = workspace_links(angles, link, radius, offset, stroke)
    best = 0.0
    for W in links:
        share = np.linalg.solve(W.T, np.array([0.0, 0.0, 1.0])) * np.array([w @ u for w, u in zip(W, units)])
        best = max(best, float(np.max(np.abs(share))))
    return best * scp.STANDARD_GRAVITY_M_PER_S2


def gravity_share_n(rig) -> float:
    """The largest force a slider at rest holds of the carried mass's weight (platform and
    payload, N): m_P g max_i |(J^T e_z)_i| over the stroke; 0 for a decoupled rig."""
    m = scp.carried_mass_kg(rig)
    if m <= 0.0:
        return 0.0
    return m * _gravity_share_per_kg(*workspace_key(rig))


def sample_lead_max_s(rig) -> float:
    """The most a sample is read early (s): the plant's rule (nearest sub-step, within the
    period) at |n| = N_SIGMA; 0 without jitter."""
    sigma = float(rig.sensors.sample_jitter_s)
    if sigma <= 0.0:
        return 0.0
    n_sub = int(rig.sampling.plant_substeps)
    h = rig.control_period_s / n_sub
    return h * min(math.floor(N_SIGMA * sigma / h + 0.5), n_sub - 1)


def pressure_lag_s(rig) -> float:
    """The pressure reading's lag behind the chamber (s): the sensor's first-order time
    constant 1 / (2 pi f_p) (0 when off) plus the sample's lead."""
    f_p = float(rig.sensors.pressure_bandwidth_hz)
    return (1.0 / (2.0 * math.pi * f_p) if f_p > 0.0 else 0.0) + sample_lead_max_s(rig)


def pressure_force_noise_n(rig) -> float:
    """N_SIGMA standard deviations of A (P_a - P_b)'s noise, the pressure noise at three times
    the rig's (N)."""
    return N_SIGMA * math.sqrt(2.0) * NOISE_FLOOR_FACTOR * rig.sensors.pressure_noise_std_pa * rig.piston_area_m2
