"""`identify fit --plot DIR`: the fit against the logs, one PNG per axis.

Per axis, the logs laid end to end in time (a dotted line between them):
(a) the encoder position, and the mechanics' free run from each one-way run's first sample
    (the fitted mass and friction, driven by the measured pressures; fit and held-back runs);
(b) the chamber pressures P_a, P_b, and the fitted valve model's prediction on each scored
    window (the spool simulated from the logged command, the latency applied);
(c) the position residual (simulated minus measured, in encoder counts);
(d) the pressure residuals (predicted minus measured, in kPa).
Every file is written to a temporary name in DIR and renamed into place.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from tpmgen.errors import InputError

AXIS_NAMES = ("A", "B", "C")


def check_dir(spec) -> Path:
    """DIR for --plot, created if absent; a clear error (exit 2) if it cannot be a writable
    folder. Called before the fit, so that a bad DIR costs nothing and writes nothing."""
    out = Path(spec)
    if out.exists() and not out.is_dir():
        raise InputError(f"--plot {out}: exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--plot {out}: cannot create the directory: {exc.strerror or exc}") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise InputError(f"--plot {out}: the directory is not writable")
    return out


def figure_names() -> list[str]:
    return [f"identify_axis_{n}.png" for n in AXIS_NAMES]


def _offsets(logs):
    """Start time of each log (by path) when the logs are laid end to end."""
    out, t = {}, 0.0
    for lg in logs:
        if lg.path in out:
            continue
        out[lg.path] = t - float(lg.t[0])
        t += float(lg.t[-1] - lg.t[0]) + 10 * float(np.median(np.diff(lg.t)))
    return out


def write(result, out_dir, resolution_m) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    data = result.plot_data
    logs = data.get("logs", [])
    off = _offsets(logs)
    out = Path(out_dir)
    paths = []
    for a, name in enumerate(figure_names()):
        fig, ax = plt.subplots(4, 1, figsize=(10.0, 11.0), sharex=True)
        for lg in logs:
            t = lg.t + off[lg.path]
            ax[0].plot(t, lg.x[:, a] * 1e3, color="0.6", lw=0.8)
            if lg.has_pressures:
                ax[1].plot(t, lg.pa[:, a] * 1e-3, color="tab:blue", lw=0.5, alpha=0.5)
                ax[1].plot(t, lg.pb[:, a] * 1e-3, color="tab:orange", lw=0.5, alpha=0.5)
            ax[0].axvline(t[0], color="k", ls=":", lw=0.6)
        for which, colour in (("position_fit", "tab:green"), ("position_validation", "tab:red")):
            for lg, ax_i, nodes, sim in data.get(which, []):
                if ax_i != a:
                    continue
                t = lg.t[nodes] + off.get(lg.path, 0.0)
                ax[0].plot(t, sim * 1e3, color=colour, lw=1.2)
                ax[2].plot(t, (sim - lg.x[nodes, a]) / resolution_m, ".", color=colour, ms=2)
        for lg, ax_i, idx, pa, pb in data.get("pressure", []):
            if ax_i != a:
                continue
            t = lg.t[idx] + off.get(lg.path, 0.0)
            ax[1].plot(t, pa * 1e-3, "-", color="navy", lw=1.2)
            ax[1].plot(t, pb * 1e-3, "-", color="darkred", lw=1.2)
            ax2 = ax[3]
            ax2.plot(t, (pa - lg.pa[idx, a]) * 1e-3, "x", color="navy", ms=3)
            ax2.plot(t, (pb - lg.pb[idx, a]) * 1e-3, "x", color="darkred", ms=3)
        ax[0].set_ylabel("position (mm)")
        ax[0].set_title(f"(a) axis {name[-5]}: encoder (grey); mechanics' free run: fit (green), held back (red)")
        ax[1].set_ylabel("pressure (kPa)")
        ax[1].set_title("(b) P_a, P_b logged (light); the valve model on its windows (dark)")
        ax[2].set_ylabel("counts")
        ax[2].set_title("(c) position residual of the free run (simulated minus encoder), in encoder counts")
        ax[3].set_ylabel("kPa")
        ax[3].set_title("(d) pressure residuals on the windows (predicted minus logged): P_a (blue), P_b (red)")
        ax[3].set_xlabel("time, logs end to end (s)")
        for x in ax:
            x.grid(alpha=0.3)
        fig.tight_layout()
        p = out / name
        fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".png", dir=out)
        os.close(fd)
        try:
            fig.savefig(tmp, dpi=100)
            os.replace(tmp, p)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        finally:
            plt.close(fig)
        paths.append(p)
    return paths
