"""Excitation experiments that make a rig's parameters identifiable (``tpmgen identify plan``).

Each experiment is a trajectory file (contracts.md): ``tpmgen simulate FILE --log LOG.csv``
runs it on the twin, and the same file drives a real rig's closed loop. The controller turns
the motion into valve commands; the fit reads the commands and the measurements, so the
controller's gains do not enter the estimate.

- ``chirp.toml``: back-and-forth moves of falling duration (1 s down to 60 ms) around three
  operating points of the stroke, in pseudo-random directions per axis, so that each axis sees
  a broad-band command (the valve's area, natural frequency and damping, the mass, the
  viscous friction, the latency).
- ``ramps.toml``: slow moves (a few mm/s) with holds between them: the piston sticks and
  breaks away (static and Coulomb friction, apart from the viscous part).
- ``steps.toml``: short fast moves between holds: command steps (the latency and the valve's
  dynamics against its steady flow).

Every segment's peak piston speed stays below ``MAX_PISTON_SPEED_M_S`` and every point is
checked against the stroke and the workspace (tpmgen.trajectory) before a file is written.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tpmgen.errors import InputError

MAX_PISTON_SPEED_M_S = 0.5          # peak speed of a planned move (the MPYE's full-open speed is ~3.5 m/s)
STROKE_MARGIN_M = 0.04              # operating points keep this far from either stroke end
PLAN_SEED = 20261224                # the plan's pseudo-random directions (fixed: plans are reproducible)
QUINTIC_PEAK_RATE = 15.0 / 8.0      # peak ds/dtau of the trajectory's quintic time scaling
QUINTIC_PEAK_ACCELERATION = 5.7735  # peak d2s/dtau2 (10 / sqrt(3))
QUINTIC_PEAK_JERK = 60.0            # peak d3s/dtau3
# Half the supervisor's reference limits (docs/safety.md, REFERENCE_RANGE: 1 m/s, 20 m/s^2,
# 2000 m/s^3): a planned move never trips it, also along a curved joint path.
MAX_PISTON_ACCELERATION_M_S2 = 10.0
MAX_PISTON_JERK_M_S3 = 1000.0


def _max_move(T: float) -> float:
    """The longest piston move in T seconds within the speed, acceleration and jerk limits."""
    return min(MAX_PISTON_SPEED_M_S * T / QUINTIC_PEAK_RATE, MAX_PISTON_ACCELERATION_M_S2 * T**2 / QUINTIC_PEAK_ACCELERATION,
               MAX_PISTON_JERK_M_S3 * T**3 / QUINTIC_PEAK_JERK)


def _operating_points(rig, n: int = 3) -> list[np.ndarray]:
    """n piston positions spread over the stroke, all axes alike (a pure z move from home)."""
    stroke = rig.geometry.stroke_m
    lo, hi = 0.25 * stroke, 0.65 * stroke
    return [np.full(3, v) for v in np.linspace(lo, hi, n)]


def _segments_chirp(q_ops, rng, durations, amplitude_m):
    segs = []
    for q0 in q_ops:
        segs.append((q0, 1.5))
        for T in durations:
            a = min(amplitude_m, 0.8 * _max_move(T) / 2.0)
            d = rng.choice([-1.0, 1.0], size=3) * rng.uniform(0.4, 1.0, size=3)
            segs.append((q0 + a * d, T))
            segs.append((q0 - a * d, T))
        segs.append((q0, 0.5))
    return segs


def _segments_ramps(q_ops, rng, moves: int, span_m: float, speed_m_s: float, hold_s: float):
    segs = []
    for q0 in q_ops:
        segs.append((q0, 1.5))
        sign = 1.0
        for _ in range(moves):
            d = sign * rng.uniform(0.5, 1.0, size=3) * rng.choice([-1.0, 1.0], size=3)
            T = span_m / speed_m_s
            segs.append((q0 + 0.5 * span_m * d, T))
            segs.append((q0 + 0.5 * span_m * d, hold_s))       # hold: stuck, pressures settle
            sign = -sign
        segs.append((q0, 1.0))
    return segs


def _segments_steps(q_ops, rng, steps: int, size_m: float, move_s: float, hold_s: float):
    segs = []
    for q0 in q_ops:
        segs.append((q0, 1.0))
        for _ in range(steps):
            d = rng.choice([-1.0, 1.0], size=3) * rng.uniform(0.5, 1.0, size=3)
            target = q0 + min(size_m, 0.8 * _max_move(move_s)) * d
            segs.append((target, move_s))
            segs.append((target, hold_s))
            segs.append((q0, move_s))
            segs.append((q0, hold_s))
    return segs


def experiments(rig, scale: float = 1.0) -> dict[str, list[tuple[np.ndarray, float]]]:
    """The plan as piston-space segments: name -> [(pistons (3,) m, duration s)], the first
    entry the start. ``scale`` (0 < scale <= 1) shortens the plan (fewer moves), for tests."""
    rng = np.random.default_rng(PLAN_SEED)
    q_ops = _operating_points(rig)
    n = max(1, int(round(6 * scale)))
    durations = np.geomspace(1.0, 0.08, max(3, int(round(12 * scale))))
    amplitude = min(0.03, 0.5 * STROKE_MARGIN_M)
    return {
        "chirp": _segments_chirp(q_ops, rng, durations, amplitude),
        "ramps": _segments_ramps(q_ops, rng, moves=max(2, n // 2 + 1), span_m=0.008, speed_m_s=0.004,
                                 hold_s=0.5),
        "steps": _segments_steps(q_ops, rng, steps=n, size_m=0.012, move_s=0.1, hold_s=0.35),
    }


def _to_cartesian(rig, segments):
    from tpmgen.reference import Reference

    ref = Reference(rig)
    home = np.asarray(rig.geometry.home_m, dtype=float)
    q_home = ref.ik(home)
    points = [(ref.fk(q), T) for q, T in segments]
    # From home to the first operating point: a slow move, then the experiment.
    dist = float(np.max(np.abs(segments[0][0] - q_home)))
    lead = max(1.0, QUINTIC_PEAK_RATE * dist / (0.5 * MAX_PISTON_SPEED_M_S))
    return home, [(points[0][0], lead)] + points[1:]


def _limit_speed(rig, start, segs):
    """Stretches every segment whose peak piston speed, acceleration or jerk (along its straight
    Cartesian line, with the quintic's peaks) exceeds the plan's limits."""
    from tpmgen.reference import Reference

    ref = Reference(rig)
    lam = np.linspace(0.0, 1.0, 41)
    out, a = [], np.asarray(start, dtype=float)
    for b, T in segs:
        line = a[None, :] + lam[:, None] * (b - a)[None, :]
        dq_dlam = np.max(np.abs(np.diff(ref.ik(line), axis=0))) / (lam[1] - lam[0])
        while dq_dlam > 0.0 and _max_move(T) < dq_dlam:
            T *= 1.02
        out.append((b, T))
        a = b
    return out


def render(name: str, rig, segments) -> str:
    start, segs = _to_cartesian(rig, segments)
    segs = _limit_speed(rig, start, segs)
    lines = [f"# tpmgen identify plan: {name} (docs/identify.md). Piston speeds <= {MAX_PISTON_SPEED_M_S} m/s.",
             f"# Run: tpmgen simulate {name}.toml --log {name}.csv  (or drive a real rig with it and log the same columns)",
             "start = [" + ", ".join(f"{v:.9g}" for v in start) + "]"]
    for p, T in segs:
        lines += ["[[segment]]", "to = [" + ", ".join(f"{v:.9g}" for v in p) + "]", f"duration_s = {T:.6g}"]
    return "\n".join(lines) + "\n"


def write(rig, out_dir, scale: float = 1.0) -> list[Path]:
    """Writes the plan's trajectory files into ``out_dir`` (created if missing), each checked
    by tpmgen.trajectory for the rig's stroke and workspace first. Returns the paths."""
    from tpmgen import trajectory

    if not 0.0 < scale <= 1.0:
        raise InputError(f"scale: got {scale!r}; expected 0 < scale <= 1")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out: {out}: exists and is not a directory")
    texts = {}
    for name, segs in experiments(rig, scale).items():
        text = render(name, rig, segs)
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            p = Path(tmp) / f"{name}.toml"
            p.write_text(text, encoding="utf-8")
            path = trajectory.load(str(p))
            path.check(rig)
            _check_speed(path, rig, name)
        texts[name] = text
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, text in texts.items():
        p = out / f"{name}.toml"
        p.write_text(text, encoding="utf-8")
        written.append(p)
    return written


def _check_speed(path, rig, name: str) -> None:
    from tpmgen.reference import Reference

    dt = 1e-3
    t = np.arange(0.0, path.duration_s + dt, dt)
    q = Reference(rig).ik(path.cartesian(t)[0])
    v = np.diff(q, axis=0) / dt
    acc = np.diff(v, axis=0) / dt
    if float(np.max(np.abs(acc))) > 1.5 * MAX_PISTON_ACCELERATION_M_S2:
        raise InputError(f"identify plan: {name}: a planned piston acceleration of {np.max(np.abs(acc)):.3g} m/s^2 "
                         f"exceeds {MAX_PISTON_ACCELERATION_M_S2} m/s^2")
    peak = float(np.max(np.abs(v)))
    if peak > 1.05 * MAX_PISTON_SPEED_M_S:
        raise InputError(f"identify plan: {name}: a planned piston speed of {peak:.3f} m/s exceeds "
                         f"{MAX_PISTON_SPEED_M_S} m/s")
