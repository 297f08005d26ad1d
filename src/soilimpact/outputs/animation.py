"""An animation of one impact from the frames of its run.h5 (issue 27 item 4).

``write_animation(run_h5, gif_path)``: a side view of the column, the balls of a thin
slab through the axis (those within one radius of the plane y = 0 in the first frame,
followed as they move), coloured by their displacement since the start of the impact
stage, with the initial outline and the impactor; one GIF frame per stored frame, a few
seconds in all, written with matplotlib's animation writer for Pillow (matplotlib
depends on Pillow; no ffmpeg needed).

run.h5 /frames layout (written by soilimpact.stages.impact.files; SI units):

    /frames/time_s (F,), step (F,), impactor_bottom_z_m (F,), impactor_vz_m_s (F,)
    /frames/ball_id (n,), radius_m (n,), body (n,)    body < 0: column ball, >= 0: pebble
    /frames attrs n_column, floor_z_m, impactor_radius_m, impactor_thickness_m, length0_m
    /frames/<kkkk>/pos_m (n, 3), vel_m_s (n, 3), displacement_m (n, 3)  float32
        attrs time_s, step                       k = 0 .. F-1, four digits
    (n: the n_column column balls first, then the impactor's pebbles)
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

import h5py
import numpy as np
from matplotlib.animation import PillowWriter
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from soilimpact.outputs.figures.fig4_shapes import column_frame, draw_balls, draw_outline

#: the animation lasts about this long (s) at FPS_MIN .. FPS_MAX frames per second
TARGET_SECONDS = 5.0
FPS_MIN, FPS_MAX = 5, 25
#: the last frame is held this long (s) before the GIF loops
HOLD_SECONDS = 1.0


def read_frames(path) -> dict | None:
    """The column balls' frames of run.h5, or None without /frames.

    Returns dict time_s (F,), step (F,), impactor_bottom_z_m (F,), impactor_vz_m_s (F,),
    radius_m (n_column,), pos_m (F, n_column, 3), displacement_m (F, n_column, 3), and the
    attributes n_column, floor_z_m, impactor_radius_m, impactor_thickness_m, length0_m
    (where an attribute is missing: the impactor's extent from its pebbles in the first
    frame, L0 from the column's top there, the floor at z = 0).
    """
    with h5py.File(path, "r") as f:
        g = f.get("frames")
        if g is None:
            return None
        keys = sorted(k for k in g if k.isdigit())
        if not keys:
            return None
        body = np.asarray(g["body"])
        column = body < 0
        out = {k: np.asarray(g[k], float) for k in ("time_s", "impactor_bottom_z_m",
                                                    "impactor_vz_m_s")}
        out["step"] = np.asarray(g["step"], np.int64)
        out["radius_m"] = np.asarray(g["radius_m"], float)[column]
        out["pos_m"] = np.stack([np.asarray(g[k]["pos_m"], float)[column] for k in keys])
        out["displacement_m"] = np.stack([np.asarray(g[k]["displacement_m"], float)[column]
                                          for k in keys])
        attrs = {a: (v.item() if hasattr(v, "item") else v) for a, v in g.attrs.items()}
        out["n_column"] = int(attrs.get("n_column", column.sum()))
        out["floor_z_m"] = float(attrs.get("floor_z_m", 0.0))
        pos0 = out["pos_m"][0]
        out["length0_m"] = float(attrs.get("length0_m", np.max(pos0[:, 2] + out["radius_m"])
                                           - out["floor_z_m"]))
        # the impactor's size, else the extent of its pebbles in the first frame
        peb = ~column
        p = np.asarray(g[keys[0]]["pos_m"], float)[peb]
        rp = np.asarray(g["radius_m"], float)[peb]
        out["impactor_radius_m"] = float(attrs.get(
            "impactor_radius_m", np.max(np.hypot(p[:, 0], p[:, 1]) + rp) if peb.any() else 0.0))
        out["impactor_thickness_m"] = float(attrs.get(
            "impactor_thickness_m", np.ptp(p[:, 2]) + 2 * rp.max() if peb.any() else 0.0))
    return out


def _fps(n_frames: int) -> int:
    return int(np.clip(round(n_frames / TARGET_SECONDS), FPS_MIN, FPS_MAX))


def animation_figure(frames: dict, v0_m_s: float | None = None, t0_s: float | None = None):
    """The Figure of the animation and ``update(k)``, which draws frame k on it."""
    floor = float(frames["floor_z_m"])
    r = frames["radius_m"]
    pos0 = frames["pos_m"][0]
    slab = np.abs(pos0[:, 1]) < r                # the grains of the slab, followed
    L0 = float(frames["length0_m"]) * 1e3
    states = [{"pos_m": p - [0, 0, floor], "radius_m": r} for p in frames["pos_m"]]
    d0 = 2e3 * float(np.max(np.hypot(pos0[:, 0], pos0[:, 1]) + r))   # initial outline
    half, top = column_frame(states, d0, L0)
    disp = np.linalg.norm(frames["displacement_m"][:, slab], axis=2) * 1e3
    vmax = float(np.percentile(disp, 99)) if disp.size else 1.0
    norm = Normalize(0.0, vmax if vmax > 0 else 1.0)
    aspect = top / (2 * half)                  # the panel's height / width
    panel_h = min(5.5, 6.0 * aspect)
    fig = Figure(figsize=(max(panel_h / aspect + 1.9, 4.6), panel_h + 1.1), layout="constrained",
                 dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.set_xlim(-half, half)
    ax.set_ylim(0, top)
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("z above the floor (mm)")
    draw_outline(ax, d0, L0)
    x0, z0 = pos0[slab, 0] * 1e3, (pos0[slab, 2] - floor) * 1e3
    coll = draw_balls(ax, x0, z0, 2e3 * r[slab], disp[0], norm)
    coll.set_rasterized(False)
    R = float(frames["impactor_radius_m"]) * 1e3
    T = float(frames["impactor_thickness_m"]) * 1e3
    impactor = Rectangle((-R, 0), 2 * R, T, facecolor="0.72", edgecolor="0.25", lw=0.8, zorder=3)
    ax.add_patch(impactor)
    cbar = fig.colorbar(coll, ax=ax, extend="max", shrink=0.8)
    cbar.set_label("|displacement| since the start of the impact (mm)")
    t0 = frames["time_s"][0] if t0_s is None else t0_s
    head = f"v₀ = {v0_m_s:g} m/s: " if v0_m_s is not None else ""

    def update(k: int):
        p = frames["pos_m"][k][slab]
        coll.set_offsets(np.column_stack([p[:, 0] * 1e3, (p[:, 2] - floor) * 1e3]))
        coll.set_array(disp[k])
        impactor.set_y((frames["impactor_bottom_z_m"][k] - floor) * 1e3)
        ax.set_title(f"{head}t = {(frames['time_s'][k] - t0) * 1e3:.2f} ms, impactor "
                     f"v_z = {frames['impactor_vz_m_s'][k]:+.2f} m/s\nslab of grains "
                     "through the axis", fontsize=9)

    update(0)
    fig.canvas.draw()
    fig.set_layout_engine("none")    # the layout of the first frame for all: no jitter
    return fig, update


def write_animation(run_h5, gif_path, v0_m_s: float | None = None,
                    t0_s: float | None = None, dpi: int = 100) -> int:
    """The GIF of run.h5's frames (module doc), written atomically; returns the number of
    frames. ``t0_s``: the clock's zero (e.g. metrics time_first_contact_s; default the
    first frame). Raises ValueError when run.h5 has no frames."""
    frames = read_frames(run_h5)
    if frames is None:
        raise ValueError(f"{run_h5}: no /frames to animate (written by the impact stage)")
    fig, update = animation_figure(frames, v0_m_s, t0_s)
    n = frames["pos_m"].shape[0]
    fps = _fps(n)
    target = Path(gif_path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".gif")
    os.close(fd)
    try:
        writer = PillowWriter(fps=fps)
        with writer.saving(fig, tmp, dpi):
            for k in range(n):
                update(k)
                writer.grab_frame()
            for _ in range(int(round(HOLD_SECONDS * fps))):
                writer.grab_frame()
        os.chmod(tmp, 0o644)
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return n
