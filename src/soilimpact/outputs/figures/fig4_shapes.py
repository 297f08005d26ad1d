"""Fig. 4 of the paper from the DEM: the deformed column at each velocity.

``plot_fig4``: every grain projected on the x-z plane (a column swept flat leaves too few
grains in a slice through the axis to be seen), equal aspect and one scale in every
panel, at the impactor's zero-velocity instant (top row) and in the residual state
(bottom row), coloured by displacement, with the initial outline, the impactor and the
measured diameter profile d(z) where that measure is defined. The column-drawing helpers
(``column_frame``, ``draw_balls``, ``draw_outline``, ...) are the animation's too.
"""

from __future__ import annotations

from collections.abc import Sequence

import h5py
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import EllipseCollection
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle

from soilimpact.analysis.results import read_snapshot, value
from soilimpact.outputs.figures.render import column_length_mm, save_figure

_CMAP = "viridis"
#: Fig. 4 and the animation frame the region holding this fraction of the column's mass
#: (the widest over the panels); grains beyond it are counted in each panel's title
MASS_IN_FRAME = 0.9
#: ... and are never taller than this many times their width (a slender column would
#: otherwise give a strip); the frame is then widened
MAX_PANEL_ASPECT = 2.5
#: the frame's top above the initial column length L0
TOP_MARGIN = 1.1
#: grains are drawn at their true size, but no smaller than this fraction of the frame's
#: width (a 2 mm grain in a 440 mm frame would be a pixel)
MIN_DRAWN_FRACTION = 0.007
#: Fig. 4's common frame holds MASS_IN_FRAME of the mass in this share of its panels (the
#: others count what lies beyond it in their titles)
FIG4_PANELS_HELD = 0.5


def read_state(path, label: str) -> dict | None:
    """One snapshot of run.h5 for Fig. 4: results.read_snapshot's column balls (label,
    time_s, pos_m, radius_m, displacement_m, impactor_bottom_z_m) and ``impactor``
    {bottom_m, top_m, radius_m}, the extent of its pebbles (None without pebbles)."""
    snap = read_snapshot(path, labels=(label,))
    if snap is None:
        return None
    snap["impactor"] = None
    with h5py.File(path, "r") as f:
        g = f["snapshots"][label]
        if "body" in g:
            peb = np.asarray(g["body"]) >= 0
            if peb.any():
                pos = np.asarray(g["pos_m"], float)[peb]
                r = np.asarray(g["radius_m"], float)[peb]
                bottom = snap["impactor_bottom_z_m"]
                snap["impactor"] = {
                    "bottom_m": float(bottom if bottom is not None else (pos[:, 2] - r).min()),
                    "top_m": float((pos[:, 2] + r).max()),
                    "radius_m": float((np.hypot(pos[:, 0], pos[:, 1]) + r).max())}
    return snap


def _weighted_quantile(x, w, q):
    order = np.argsort(x)
    cum = np.cumsum(w[order])
    return float(x[order][np.searchsorted(cum, q * cum[-1])]) if x.size else 0.0


def column_frame(states, d0_mm, length0_mm, mass_fraction=MASS_IN_FRAME,
                 max_aspect=MAX_PANEL_ASPECT, states_held=1.0):
    """(half width, top) in mm of the side view common to ``states`` (dicts with pos_m,
    radius_m in m): wide enough for ``mass_fraction`` of the column's mass (radial reach of
    the balls, mass ~ r^3) in the share ``states_held`` of the states (1: every state, the
    frames of one animation; Fig. 4 holds it in the typical panel, FIG4_PANELS_HELD, so that
    one impact whose grains flew far does not shrink every column to a strip), for 1.3 d0,
    and for a panel no taller than ``max_aspect`` widths; from the floor to TOP_MARGIN L0."""
    top = TOP_MARGIN * length0_mm
    reaches = [_weighted_quantile((np.hypot(s["pos_m"][:, 0], s["pos_m"][:, 1])
                                   + s["radius_m"]) * 1e3, s["radius_m"] ** 3, mass_fraction)
               for s in states]
    half = 0.65 * (d0_mm or 0.0)
    if reaches:
        half = max(half, float(np.quantile(reaches, states_held, method="higher")))
    half = max(half, top / (2 * max_aspect))
    return float(half), float(top)


def outside_frame(state, half_mm, top_mm):
    """(number of column balls, fraction of their mass) whose centre is outside the
    frame (radially beyond half_mm, above top_mm or below the floor)."""
    pos = state["pos_m"] * 1e3
    w = state["radius_m"] ** 3
    out = (np.hypot(pos[:, 0], pos[:, 1]) > half_mm) | (pos[:, 2] > top_mm) | (pos[:, 2] < 0)
    return int(out.sum()), float(w[out].sum() / w.sum()) if w.sum() > 0 else 0.0


def side_projection(state):
    """Every column ball projected on the plane y = 0, the farthest (largest y) first so
    the nearer ones are drawn over them: (x_mm, z_mm, diameter mm, |displacement| mm)."""
    pos, r = state["pos_m"], state["radius_m"]
    order = np.argsort(-pos[:, 1], kind="stable")
    disp = np.linalg.norm(state["displacement_m"][order], axis=1) * 1e3
    return pos[order, 0] * 1e3, pos[order, 2] * 1e3, 2e3 * r[order], disp


def draw_balls(ax, x, z, diameter, colours, norm, cmap=_CMAP):
    """Balls as circles of their true size (data units) coloured by ``colours``."""
    coll = EllipseCollection(diameter, diameter, np.zeros_like(diameter), units="xy",
                             offsets=np.column_stack([x, z]), offset_transform=ax.transData,
                             cmap=cmap, norm=norm, linewidths=0.1, edgecolors="0.3")
    coll.set_array(colours)
    coll.set_rasterized(True)  # thousands of circles: keep the PDF small
    ax.add_collection(coll)
    return coll


def draw_impactor(ax, bottom_mm, top_mm, radius_mm):
    """The impactor in side view: a grey rectangle (clipped by the frame)."""
    ax.add_patch(Rectangle((-radius_mm, bottom_mm), 2 * radius_mm, top_mm - bottom_mm,
                           facecolor="0.72", edgecolor="0.25", lw=0.8, zorder=3))


def draw_outline(ax, d0_mm, length0_mm):
    ax.add_patch(Rectangle((-d0_mm / 2, 0), d0_mm, length0_mm, fill=False, ls="--", lw=0.8,
                           edgecolor="k", zorder=4))


def _profile_lines(ax, profile):
    prof = profile or {}
    pts = sorted((z, d) for z, d in zip(prof.get("z_mm", []), prof.get("d_mm", []))
                 if z is not None and d is not None and np.isfinite(z) and np.isfinite(d))
    if not pts:
        return False
    z, d = np.array(pts).T
    for sign in (-1, 1):
        ax.plot(sign * d / 2, z, color="C3", lw=1.3, zorder=5)
    return True


#: each row's profile is drawn only where the measure it belongs to is defined (a column
#: that broke up has no residual diameter: metrics.json says why)
_PROFILE_MEASURE = {"mushroom_profile": "d0_over_d",
                    "mushroom_profile_residual": "d0_over_d_residual"}
_FIG4_ROWS = (("zero_velocity", "mushroom_profile",
               "(a) at the impactor's zero-velocity instant (end of loading)"),
              ("final", "mushroom_profile_residual", "(b) residual state (end of the run)"))


def _time_ms(state, metrics):
    t0 = value(metrics, "time_first_contact_s")
    return (state["time_s"] - (t0 or 0.0)) * 1e3, t0 is not None


def plot_fig4(zero_velocity: Sequence[dict | None], residual: Sequence[dict | None],
              metrics_list: Sequence[dict], png_path, pdf_path) -> Figure:
    """Fig. 4: the deformed column at each velocity (one column of panels per velocity):
    top row at the impactor's zero-velocity instant, bottom row in the residual state.

    zero_velocity, residual: ``read_state`` of each run.h5 (None where absent), in the order
    of metrics_list. Each panel: every column ball projected on the plane y = 0 through
    the axis (``side_projection``; drawn no smaller than MIN_DRAWN_FRACTION of the
    frame), coloured by |displacement| since the start of the impact (one scale); dashed:
    the initial outline (d0 x L0); red: the measured profile ±d(z)/2 of that state where
    its measure (d0/d) is defined; grey: the impactor. Every panel has the frame of
    ``column_frame`` (equal aspect, one scale); grains outside it are counted in the
    panel's title.
    """
    n = len(metrics_list)
    if len(zero_velocity) != n or len(residual) != n:
        raise ValueError(f"{len(zero_velocity)} and {len(residual)} states for {n} metrics files")
    rows = (zero_velocity, residual)
    present = [s for states in rows for s in states if s is not None]
    d0 = next((d for d in (value(m, "d0_mm") for m in metrics_list) if d is not None), None)
    L0 = column_length_mm(metrics_list, 0.0)
    if not L0 and present:
        L0 = max(float(np.max(s["pos_m"][:, 2] + s["radius_m"])) * 1e3 for s in present)
    L0 = L0 or 1.0
    half, top = column_frame(present, d0, L0, states_held=FIG4_PANELS_HELD)
    in_frame = []
    for s in present:
        x, z, _, disp = side_projection(s)
        in_frame.append(disp[(np.abs(x) <= half) & (z <= top)])
    all_disp = np.concatenate(in_frame) if in_frame else np.zeros(1)
    all_disp = all_disp[np.isfinite(all_disp)]
    vmax = float(np.percentile(all_disp, 99)) if all_disp.size else 1.0
    norm = Normalize(0.0, vmax if vmax > 0 else 1.0)

    aspect = top / (2 * half)                            # a panel's height / width (in)
    pw = min(max(2.0, 6.0 / n), 10.0 / n, 6.0 / aspect)
    ph = pw * aspect
    fig = Figure(figsize=(max(n * pw + 2.0, 8.0), 2 * (ph + 0.85) + 1.05), layout="constrained")
    FigureCanvasAgg(fig)
    left, right = fig.subfigures(1, 2, width_ratios=[n * pw + 0.9, 1.1])
    # the legend has a row of its own, so that both rows of panels get the same height
    # (equal aspect: the same scale)
    *subs, legend_row = left.subfigures(3, 1, height_ratios=[ph + 0.85, ph + 0.85, 0.35])
    coll = None
    drew_profile = False
    for (label, profile_key, row_title), states, sub in zip(_FIG4_ROWS, rows, subs):
        axes = sub.subplots(1, n, sharex=True, sharey=True, squeeze=False)[0]
        for k, (ax, state, m) in enumerate(zip(axes, states, metrics_list)):
            v0 = float(m["v0_m_s"])
            ax.set_xlim(-half, half)
            ax.set_ylim(0, top)
            ax.set_aspect("equal")
            ax.tick_params(labelsize=7)
            ax.set_xlabel("x (mm)", fontsize=8)
            if k == 0:
                ax.set_ylabel("z above the floor (mm)", fontsize=8)
            if state is None:
                ax.set_title(f"v₀ = {v0:g} m/s\nno snapshot in run.h5\n", fontsize=8)
                continue
            x, z, diam, disp = side_projection(state)
            coll = draw_balls(ax, x, z, np.maximum(diam, MIN_DRAWN_FRACTION * 2 * half),
                              disp, norm)
            if d0 is not None:
                draw_outline(ax, d0, L0)
            imp = state.get("impactor")
            if imp is not None:
                draw_impactor(ax, imp["bottom_m"] * 1e3, imp["top_m"] * 1e3, imp["radius_m"] * 1e3)
            elif state.get("impactor_bottom_z_m") is not None:
                ax.axhline(state["impactor_bottom_z_m"] * 1e3, color="0.3", lw=2)
            if value(m, _PROFILE_MEASURE[profile_key]) is not None:
                drew_profile = _profile_lines(ax, m.get(profile_key)) or drew_profile
            t_ms, since_contact = _time_ms(state, m)
            n_out, f_out = outside_frame(state, half, top)
            when = f"t = {t_ms:.2f} ms" + (" after contact" if since_contact else "")
            if label == "final" and m.get("stop_reason") not in (None, "rest"):
                when += " (not at rest)"
            ax.set_title(f"v₀ = {v0:g} m/s\n{when}\noutside: {n_out} grains "
                         f"({100 * f_out:.1f} % of mass)", fontsize=7)
        sub.suptitle(row_title, fontsize=9, x=0.02, ha="left")
    if coll is not None:
        grid = right.add_gridspec(3, 1, height_ratios=[0.15, 1, 0.15])
        cax = right.add_subplot(grid[1])
        cbar = right.colorbar(coll, cax=cax, extend="max")
        cbar.set_label("|displacement| since the start of the impact (mm)", fontsize=8)
        cbar.ax.tick_params(labelsize=7)
        cax.set_box_aspect(25)
    entries = [(Line2D([], [], color="k", ls="--", lw=0.8), "initial outline d₀ × L₀"),
               (Line2D([], [], color="C3", lw=1.3), "measured diameter profile ±d(z)/2"),
               (Patch(facecolor="0.72", edgecolor="0.25"), "impactor")]
    if not drew_profile:                     # no panel has one: no legend entry for it
        del entries[1]
    legend_row.legend(*zip(*entries), loc="center", ncol=len(entries), fontsize=8,
                      frameon=False)
    fig.suptitle("Fig. 4 - the deformed soil column at each impact velocity (DEM): every "
                 "grain projected on a vertical plane through the axis", fontsize=10)
    save_figure(fig, png_path, pdf_path)
    return fig
