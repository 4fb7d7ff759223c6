"""Figures of pick-and-place runs: a top view of one run with the grip errors of all runs, and
an animated GIF of one run."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from tpmgen.pickplace.cell import CellConfig

GIF_FRAMES = 60


def _hexagon(x, y, radius, angle_deg):
    a = np.radians(angle_deg) + np.arange(7) * np.pi / 3
    return x + radius * np.cos(a), y + radius * np.sin(a)


def _belt(ax, cfg: CellConfig, y_range):
    bx = -cfg.base_on_belt_m[0]
    half = 0.5 * cfg.belt_width_m
    ax.fill_between([bx - half, bx + half], y_range[0], y_range[1], color="0.88", zorder=0, label="belt")
    ax.annotate("", xy=(bx + half + 0.02, y_range[1] - 0.02), xytext=(bx + half + 0.02, y_range[1] - 0.09),
                arrowprops={"arrowstyle": "->"})


def write_figures(results, cfg: CellConfig, out_dir, gif_frames: int = GIF_FRAMES) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    traced = [r for r in results if r.trace]
    written = []
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(12, 6))
    y_range = (-0.25, 0.2)
    _belt(ax, cfg, y_range)
    if traced:
        r = traced[0]
        tr = r.trace
        k = tr["k_grip"]
        ax.plot(tr["object"][:, 0], tr["object"][:, 1], color="tab:orange", label="object centre (true)")
        ax.plot(tr["tcp"][:, 0], tr["tcp"][:, 1], color="tab:blue", label="grip point (true, FK)")
        ax.plot(tr["tcp_ref"][:, 0], tr["tcp_ref"][:, 1], "--", color="tab:blue", lw=0.8, label="grip point reference")
        ax.plot(*_hexagon(tr["object"][k, 0], tr["object"][k, 1], r.radius_m, tr["angle_deg"]), color="tab:orange", lw=1)
        ax.plot(*tr["object"][0, :2], "o", color="tab:orange", ms=4)
        ax.plot(*tr["tcp"][k, :2], "+", color="k", ms=10, label=f"grip at t = {tr['t'][k]:.2f} s")
    ax.plot(*cfg.ready_tcp[:2], "s", color="tab:green", label="ready")
    ax.plot(*cfg.place_tcp[:2], "^", color="tab:red", label="place")
    ax.set_aspect("equal")
    ax.set_xlabel("robot x (m)")
    ax.set_ylabel("robot y (m), belt travels +y")
    ax.set_title("top view of run 0")
    ax.legend(fontsize=7, loc="lower right")
    offs = np.array([r.grip_offset_m for r in results if r.grip_offset_m]) * 1e3
    if offs.size:
        ok = np.array([r.success for r in results if r.grip_offset_m])
        ax2.plot(offs[ok, 0], offs[ok, 1], ".", color="tab:blue", label="gripped")
        if (~ok).any():
            ax2.plot(offs[~ok, 0], offs[~ok, 1], "x", color="tab:red", label="missed")
        p95 = np.percentile(np.hypot(offs[:, 0], offs[:, 1]), 95)
        th = np.linspace(0, 2 * math.pi, 200)
        ax2.plot(p95 * np.cos(th), p95 * np.sin(th), color="tab:blue", lw=0.8, label=f"p95 {p95:.2f} mm")
        ax2.plot(3 * np.cos(th), 3 * np.sin(th), "--", color="0.4", lw=0.8, label="target p95 3 mm")
        lim = max(3.5, 1.2 * np.abs(offs).max())
        ax2.set_xlim(-lim, lim)
        ax2.set_ylim(-lim, lim)
    ax2.set_aspect("equal")
    ax2.set_xlabel("grip point - object, x (mm)")
    ax2.set_ylabel("y (mm)")
    ax2.set_title(f"grip errors of {len(results)} runs (capture tolerance "
                  f"{cfg.gripper.capture_tolerance_m * 1e3:.0f} mm)")
    ax2.legend(fontsize=7)
    fig.tight_layout()
    path = out / "pick_place_top_view.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    written.append(path)
    if traced:
        written.append(_gif(traced[0], cfg, out / "pick_place_run0.gif", plt, FuncAnimation, PillowWriter, gif_frames))
    return written


def _gif(r, cfg, path, plt, FuncAnimation, PillowWriter, frames: int) -> Path:
    tr = r.trace
    idx = np.linspace(0, tr["t"].size - 1, max(2, frames)).astype(int)
    fig, ax = plt.subplots(figsize=(5, 5))
    _belt(ax, cfg, (-0.25, 0.2))
    ax.plot(*cfg.place_tcp[:2], "^", color="tab:red")
    ax.set_xlim(-0.3, 0.2)
    ax.set_ylim(-0.25, 0.2)
    ax.set_aspect("equal")
    obj_line, = ax.plot([], [], color="tab:orange")
    trail, = ax.plot([], [], color="tab:blue", lw=0.8)
    grip, = ax.plot([], [], "o", mfc="none", ms=14, color="tab:blue")
    label = ax.set_title("")

    def draw(i):
        k = idx[i]
        o = tr["object"][k]
        obj_line.set_data(*_hexagon(o[0], o[1], r.radius_m, tr["angle_deg"]))
        trail.set_data(tr["tcp"][:k + 1, 0], tr["tcp"][:k + 1, 1])
        grip.set_data([tr["tcp"][k, 0]], [tr["tcp"][k, 1]])
        grip.set_color("tab:red" if tr["gripper"][k] else "tab:blue")
        label.set_text(f"t = {tr['t'][k]:.2f} s, z = {tr['tcp'][k, 2] * 100:.1f} cm, "
                       f"gripper {'closed' if tr['gripper'][k] else 'open'}")
        return obj_line, trail, grip, label

    anim = FuncAnimation(fig, draw, frames=len(idx), blit=False)
    anim.save(path, writer=PillowWriter(fps=10))
    plt.close(fig)
    return path
