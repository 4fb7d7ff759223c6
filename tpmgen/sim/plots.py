"""PNG figures of a run laid out like the paper's Figures 9-12 (square) and 14-17 (star).

Per actuator: (a) tracking response, (b) tracking error, (c) control voltage. End effector:
(a) front view (x-z), (b) top view (x-y), (c) error over time. Lengths are drawn in cm so
that they can be held against the paper's figures.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tpmgen.errors import TpmError
from tpmgen.sim.metrics import AXIS_NAMES, paper_values


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def figure_names(run) -> list[str]:
    paper = paper_values(run.trajectory)
    stem = Path(run.trajectory).stem if paper is None else run.trajectory
    tag = f"{stem}_{run.controller}"
    if paper:
        nums = [f"fig{n:02d}_" for n in paper["figures"]]
    else:
        nums = ["", "", "", ""]
    return [f"{tag}_{nums[i]}actuator_{AXIS_NAMES[i]}.png" for i in range(3)] + \
           [f"{tag}_{nums[3]}end_effector.png"]


def write_figures(run, metrics, out_dir) -> list[Path]:
    """Writes the four figures of a run and the command spectrum to out_dir; returns their paths."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise TpmError(f"--plot {out}: cannot create the directory: {exc.strerror}") from None
    plt = _pyplot()
    names = figure_names(run)
    paths = []
    t = run.t
    title = f"{run.trajectory}, {run.controller} ({run.backend})"
    for i in range(3):
        fig, ax = plt.subplots(3, 1, figsize=(7.0, 8.0), sharex=True)
        ax[0].plot(t, run.ref[:, i, 0] * 100, "r--", lw=1.2, label="desired")
        ax[0].plot(t, run.x_meas[:, i] * 100, "b-", lw=0.9, label="measured")
        ax[0].set_ylabel("position (cm)")
        ax[0].legend(loc="best", fontsize=8)
        ax[0].set_title(f"(a) tracking response, axis {AXIS_NAMES[i]}")
        ax[1].plot(t, (run.ref[:, i, 0] - run.x_meas[:, i]) * 100, "k-", lw=0.8)
        ax[1].set_ylabel("error (cm)")
        ax[1].set_title(f"(b) tracking error, RMSE {metrics.rmse_axis_m[i] * 100:.4f} cm")
        ax[2].plot(t, run.volts[:, i], "g-", lw=0.7)
        ax[2].set_ylabel("voltage (V)")
        ax[2].set_xlabel("time (s)")
        ax[2].set_title("(c) control voltage")
        for a in ax:
            a.grid(alpha=0.3)
        fig.suptitle(title)
        fig.tight_layout()
        p = out / names[i]
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)

    fig = plt.figure(figsize=(11.0, 8.0))
    pm, pr = metrics.p_meas * 100, run.p_ref * 100
    a1 = fig.add_subplot(2, 2, 1)
    a1.plot(pr[:, 0], pr[:, 2], "r--", lw=1.2, label="desired")
    a1.plot(pm[:, 0], pm[:, 2], "b-", lw=0.8, label="measured (FK)")
    a1.set_xlabel("x (cm)")
    a1.set_ylabel("z (cm)")
    a1.set_title("(a) end effector, front view")
    a1.legend(loc="best", fontsize=8)
    a2 = fig.add_subplot(2, 2, 2)
    a2.plot(pr[:, 0], pr[:, 1], "r--", lw=1.2, label="desired")
    a2.plot(pm[:, 0], pm[:, 1], "b-", lw=0.8, label="measured (FK)")
    a2.set_xlabel("x (cm)")
    a2.set_ylabel("y (cm)")
    a2.set_aspect("equal", adjustable="datalim")
    a2.set_title("(b) end effector, top view")
    a3 = fig.add_subplot(2, 1, 2)
    a3.plot(t, metrics.ee_error_m * 100, "k-", lw=0.8)
    a3.plot([metrics.t_max_ee_error_s], [metrics.max_ee_error_m * 100], "ro")
    a3.set_xlabel("time (s)")
    a3.set_ylabel("error (cm)")
    a3.set_title(f"(c) end-effector error, max {metrics.max_ee_error_m * 100:.4f} cm "
                 f"at {metrics.t_max_ee_error_s:.3f} s")
    for a in (a1, a2, a3):
        a.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    p = out / names[3]
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    paths.append(write_command_spectrum(run, metrics, out, Path(names[3]).name.replace("end_effector", "command_spectrum")
                                        .replace("_fig12_", "_").replace("_fig17_", "_")))
    return paths


def write_command_spectrum(run, metrics, out: Path, name: str) -> Path:
    """The valve command's amplitude spectrum per actuator (V, one-sided, of V minus its mean),
    the 20 Hz line of the chatter metrics marked."""
    from tpmgen.sim.chatter import HIGH_FREQUENCY_HZ

    plt = _pyplot()
    ts = float(run.t[1] - run.t[0]) if run.t.size > 1 else 1.0
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for i in range(3):
        v = run.volts[:, i] - np.mean(run.volts[:, i])
        amp = 2.0 * np.abs(np.fft.rfft(v)) / max(v.size, 1)
        f = np.fft.rfftfreq(v.size, ts)
        c = metrics.chatter
        ax.semilogy(f[1:], np.maximum(amp[1:], 1e-6), lw=0.8,
                    label=f"{AXIS_NAMES[i]}: RMS > 20 Hz {c['rms_above_20hz_v'][i]:.3f} V, "
                          f"limit cycle {'yes' if c['limit_cycle'][i] else 'no'}")
    ax.axvline(HIGH_FREQUENCY_HZ, color="k", ls="--", lw=0.8)
    ax.set_xlabel("frequency, Hz")
    ax.set_ylabel("command amplitude, V")
    ax.set_title(f"valve command spectrum: {run.trajectory}, {run.controller}")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    p = out / name
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p
