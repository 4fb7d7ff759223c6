"""What a closed-loop run is judged by, and the paper's numbers beside ours.

Per actuator axis i, over every control sample t_k of the run (k = 0..N):
  e_i(t_k) = x_d,i(t_k) - x_meas,i(t_k)    reference minus encoder reading
  RMSE_i = sqrt(mean_k e_i^2),  max_i = max_k |e_i|.
End effector: E(t_k) = |FK(x_meas(t_k)) - p_ref(t_k)|, the Euclidean distance between the
pose the measured pistons imply and the Cartesian reference (the paper "calculates [it] from
the position error of the actuated joint", i.e. by forward kinematics). Its maximum and the
first time it occurs are reported.

Valve command activity, per actuator, from the voltages V_i(t_k) sent at the control rate:
  command_step_rms_v_i = sqrt(mean_k (V_i(t_k+1) - V_i(t_k))^2)   the step-to-step change
  command_reversals_per_s_i = (sign changes of that step) / run duration
(at most 1 / T = 200 per s at 200 Hz: a turn at every sample). A command that turns at about
every other sample with steps of a volt is an oscillation the valve spool has to follow:
accuracy bought with it wears the valve.

Chatter (tpmgen.sim.chatter, the ``"chatter"`` object of every closed-loop JSON): reversals
counting swings >= 50 mV, total variation, RMS and power share above 20 Hz, the longest
saturation and a limit-cycle flag, per axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tpmgen.errors import InputError

AXIS_NAMES = ("A", "B", "C")   # the paper's cylinders A, B, C = actuators 1, 2, 3

# Paper section 6 (hardware), converted to m.
PAPER = {
    "square": {"rmse_axis_m": (0.00214, 0.00203, 0.00173), "max_ee_error_m": 0.006097,
               "t_max_ee_error_s": 3.37, "figures": (9, 10, 11, 12)},
    "star": {"rmse_axis_m": (0.00176, 0.00189, 0.00142), "max_ee_error_m": 0.004833,
             "t_max_ee_error_s": 3.87, "figures": (14, 15, 16, 17)},
}


@dataclass(frozen=True)
class Metrics:
    rmse_axis_m: np.ndarray      # (3,)
    max_axis_m: np.ndarray       # (3,)
    ee_error_m: np.ndarray       # (N+1,)
    max_ee_error_m: float
    t_max_ee_error_s: float
    rmse_ee_m: float
    p_meas: np.ndarray           # (N+1, 3) FK of the measured pistons (NaN where FK fails)
    command_step_rms_v: np.ndarray       # (3,) RMS of the valve command's change per control step
    command_reversals_per_s: np.ndarray  # (3,) turns of the valve command per second
    chatter: dict = None                 # tpmgen.sim.chatter.chatter: per axis lists

    def as_dict(self) -> dict:
        return {"rmse_axis_m": self.rmse_axis_m.tolist(), "max_axis_m": self.max_axis_m.tolist(),
                "max_ee_error_m": self.max_ee_error_m, "t_max_ee_error_s": self.t_max_ee_error_s,
                "rmse_ee_m": self.rmse_ee_m, "command_step_rms_v": self.command_step_rms_v.tolist(),
                "command_reversals_per_s": self.command_reversals_per_s.tolist(), "chatter": self.chatter}


def command_activity(volts: np.ndarray, duration_s: float) -> tuple[np.ndarray, np.ndarray]:
    """RMS step-to-step change (V) and reversals per second of commands (N+1, 3)."""
    step = np.diff(np.asarray(volts, dtype=float), axis=0)
    if step.shape[0] == 0 or duration_s <= 0.0:
        return np.zeros(step.shape[1]), np.zeros(step.shape[1])
    rms = np.sqrt(np.mean(step**2, axis=0))
    # a reversal: two consecutive non-zero steps of opposite sign (zero steps are skipped)
    reversals = np.zeros(step.shape[1])
    for i in range(step.shape[1]):
        signs = np.sign(step[:, i])
        signs = signs[signs != 0.0]
        reversals[i] = np.count_nonzero(signs[1:] != signs[:-1])
    return rms, reversals / duration_s


def forward(rig, q: np.ndarray) -> np.ndarray:
    """FK of piston positions (N, 3); rows where FK is undefined give NaN instead of raising."""
    from tpmgen.reference.kinematics import kinematics

    kin = kinematics(rig)
    try:
        return kin.fk(q)
    except InputError:
        out = np.full(q.shape, np.nan)
        for i, row in enumerate(q):
            try:
                out[i] = kin.fk(row)
            except InputError:
                pass
        return out


def compute(run, rig) -> Metrics:
    e = run.ref[:, :, 0] - run.x_meas
    rmse = np.sqrt(np.mean(e**2, axis=0))
    mx = np.max(np.abs(e), axis=0)
    p_meas = forward(rig, run.x_meas)
    ee = np.linalg.norm(p_meas - run.p_ref, axis=1)
    # an undefined FK counts as an infinitely bad sample
    ee_for_max = np.where(np.isfinite(ee), ee, np.inf)
    k = int(np.argmax(ee_for_max))
    step_rms, reversals = command_activity(run.volts, run.duration_s)
    from tpmgen.sim.chatter import chatter

    return Metrics(rmse, mx, ee, float(ee_for_max[k]), float(run.t[k]),
                   float(np.sqrt(np.mean(np.where(np.isfinite(ee), ee, np.inf) ** 2))), p_meas,
                   step_rms, reversals, chatter(run.volts, rig.control_period_s, rig.valve.voltage_centre_v))


def paper_values(trajectory: str):
    return PAPER.get(trajectory)


def report_table(run, m: Metrics, rig_name: str = "") -> str:
    """Per actuator RMSE and max error in cm, the paper's RMSE beside ours."""
    from tpmgen.output import table

    paper = paper_values(run.trajectory)
    headers = (["axis", "RMSE cm", "max |e| cm"] + (["paper RMSE cm"] if paper else [])
               + ["reversals/s", "TV V/s", "RMS>20Hz V", "share>20Hz", "longest sat s", "limit cycle"])
    rows = []
    c = m.chatter
    for i, name in enumerate(AXIS_NAMES):
        row = [f"{name} (actuator {i + 1})", m.rmse_axis_m[i] * 100, m.max_axis_m[i] * 100]
        if paper:
            row.append(paper["rmse_axis_m"][i] * 100)
        row += [f"{c['reversals_per_s'][i]:.1f}", f"{c['total_variation_v_per_s'][i]:.1f}",
                f"{c['rms_above_20hz_v'][i]:.3f}", f"{c['power_share_above_20hz'][i]:.3f}",
                f"{c['longest_saturation_s'][i]:.3f}", "yes" if c["limit_cycle"][i] else "no"]
        rows.append(row)
    lines = [f"{run.trajectory}: controller {run.controller}, backend {run.backend}, "
             + (f"rig {rig_name}, " if rig_name else "")
             + f"{run.duration_s:.3f} s simulated in {run.wall_s:.2f} s "
             f"({run.duration_s / max(run.wall_s, 1e-12):.1f}x real time)",
             table(headers, rows, floatfmt="{:.4f}")]
    ee = f"max end-effector error {m.max_ee_error_m * 100:.4f} cm at {m.t_max_ee_error_s:.3f} s"
    if paper:
        ee += (f" (paper: {paper['max_ee_error_m'] * 100:.4f} cm at {paper['t_max_ee_error_s']:.2f} s)")
    lines.append(ee)
    lines.append("valve command: RMS change per step "
                 + " / ".join(f"{v:.3f}" for v in m.command_step_rms_v) + " V, reversals "
                 + " / ".join(f"{v:.0f}" for v in m.command_reversals_per_s) + " per s (A / B / C)")
    return "\n".join(lines)
