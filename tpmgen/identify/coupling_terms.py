"""The mechanism's coupling as known terms of the mechanics fit (tpmgen.symbolic.coupling).

With the platform carried (platform.mass_kg + payload.mass_kg = m_P > 0) slider i obeys row i of
(m I + m_P J^T J) q'' = F - m_P J^T (b + g e_z), F the sliders' net forces (pressure force minus
friction). The geometry and m_P are the rig file's; the logs give the pose (the forward kinematics
of the three encoders), the velocities and the other sliders' accelerations. So per sample and
axis the row reads

    (m + m_r) q_i'' = F_i - f_e,   m_r = m_P (J^T J)_ii,
    f_e = m_P [J^T (b + g e_z)]_i + m_P sum_(j != i) (J^T J)_ij q_j'',

with m (the slider's own mass, `pneumatics.moving_mass_kg`) the only unknown of the coupling:
the fit takes m_r and f_e as inputs. J^T J and the load are the symbolic layer's own steps
(coupling.accelerations), evaluated numerically; nothing retyped.
"""

from __future__ import annotations

import functools

import numpy as np
import sympy as sp


@functools.lru_cache(maxsize=8)
def _evaluator(rig):
    from tpmgen.symbolic import coupling as cp
    from tpmgen.symbolic import kinematics as sk

    assignments, _, _ = cp.accelerations(rig.geometry.actuator_angles_deg)
    consts = {**sk.constants(rig), cp.gravity: cp.STANDARD_GRAVITY_M_PER_S2}
    names = {s.name: s for s, _ in assignments}
    jtj = [names[f"cpl_JtJ{i}{j}"] for i in range(3) for j in range(3)]
    load = [names[f"cpl_load{i}"] for i in range(3)]
    last = max(i for i, (s, _) in enumerate(assignments) if s in set(jtj) | set(load))
    # The steps in order up to the last one needed (the solve's steps are not).
    args = (*sk.POSE, *cp.pistons, *cp.velocities, cp.carried_mass, cp.slider_mass)   # m_slider: unused steps
    wanted = jtj + load
    return sp.lambdify(args, wanted, "numpy", cse=cp.lambdify_args(assignments[:last + 1], wanted, consts))


def terms(rig, lg) -> tuple[np.ndarray, np.ndarray]:
    """(m_r, f_e) per sample (N, 3) of the log ``lg`` (tpmgen.identify.logs.Log): the reflected
    mass (kg) and the other terms of the row (N) at the measured pose, velocities and the other
    sliders' accelerations (central differences of the encoders)."""
    from tpmgen.reference.kinematics import kinematics
    from tpmgen.symbolic import coupling as cp

    m_p = cp.carried_mass_kg(rig)
    n = lg.t.size
    if m_p <= 0.0:
        return np.zeros((n, 3)), np.zeros((n, 3))
    period = rig.control_period_s
    q = np.clip(lg.x, 0.0, rig.geometry.stroke_m)
    pose = kinematics(rig).fk(q)
    v = np.gradient(q, period, axis=0)
    acc = np.zeros_like(q)
    acc[1:-1] = (q[2:] - 2.0 * q[1:-1] + q[:-2]) / period**2
    out = _evaluator(rig)(pose[:, 0], pose[:, 1], pose[:, 2], q[:, 0], q[:, 1], q[:, 2], v[:, 0], v[:, 1], v[:, 2],
                          m_p, 1.0)
    out = [np.broadcast_to(np.asarray(o, dtype=float), (n,)) for o in out]
    jtj = np.stack(out[:9], axis=-1).reshape(n, 3, 3)
    load = np.stack(out[9:], axis=-1)
    m_r = m_p * np.einsum("nii->ni", jtj)
    off = m_p * (np.einsum("nij,nj->ni", jtj, acc) - np.einsum("nii,ni->ni", jtj, acc))
    return m_r, load + off
