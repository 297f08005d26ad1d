"""Figures 4-6 of the paper from the DEM results, set against the theory, and the figures
of the impactor's speed and of the calibration.

* Fig. 4 (``plot_fig4``): the deformed column at each velocity, a thin slice through the
  axis (the cut of every ball by the plane y = 0), equal aspect and one scale in every
  panel, at the impactor's zero-velocity instant (top row) and in the residual state
  (bottom row), coloured by displacement, with the initial outline, the impactor and the
  measured diameter profile d(z).
* Fig. 5 (``plot_fig5``): axial plastic strain eps1 against v0: Eq. 12 in the paper
  convention (left) and in consistent SI with the calibrated a, b (right), the DEM at the
  zero-velocity instant and in the residual state (mean and spread over the packings).
* Fig. 6 (``plot_fig6``): end diameter ratio d0/d against v0, Eq. 17 likewise.
* ``plot_speed_penetration``: the impactor's speed against its penetration, v/v0 against
  x/L0 for every velocity, with the closed forms of a column without strength
  (theory.speed_thrown_aside, theory.speed_snowplow) and the decay lengths fitted to each
  run, and the table of fitted against predicted decay lengths.
* ``plot_calibration``: the virtual compression tests and their Duncan-Chang fits.

A DEM value that is null in metrics.json is not drawn; the figure's caption file
(``write_caption``: figures/fig5_axial.md, fig6_lateral.md) gives the reason (its
``<key>_note``). Every figure function returns its Figure after writing it, so that the
tests can check its layout (soilimpact.layout). Same rendering rules as plots.py (no
pyplot, atomic files).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import EllipseCollection
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle

from soilimpact import theory
from soilimpact.atomic import atomic_write
from soilimpact.plots import save_figure
from soilimpact.results import by_velocity, ensemble, note, read_snapshot, value

_CMAP = "viridis"
#: Fig. 4 and the animation frame the region holding this fraction of the column's mass
#: (the widest over the panels); grains beyond it are counted in each panel's title
MASS_IN_FRAME = 0.9
#: ... and are never taller than this many times their width (a slender column would
#: otherwise give a strip); the frame is then widened
MAX_PANEL_ASPECT = 2.5
#: the frame's top above the initial column length L0
TOP_MARGIN = 1.1
#: Figs. 5-6: the SI panel goes logarithmic when its values span more than this factor
LOG_SPAN = 30.0
_DIMENSIONLESS = "(–)"
#: Figs. 5-6: the residual points are drawn this far right of their velocity (m/s)
DODGE_M_S = 0.08


def new_figure(figsize) -> Figure:
    """A constrained-layout Figure on the Agg canvas (no pyplot)."""
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def column_length_mm(metrics_list: Sequence[dict], default_mm: float) -> float:
    """L0 for eps1 -> mm: the median DEM ``column_length_mm`` if given, else ``default_mm``."""
    lengths = [value(m, "column_length_mm") for m in metrics_list]
    lengths = [x for x in lengths if x is not None]
    return float(np.median(lengths)) if lengths else float(default_mm)


def _fmt(x, spec="{:.4g}") -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else spec.format(x)


def _md_cell(text) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def markdown_rows(header: Sequence[str], rows: Sequence[Sequence]) -> str:
    """A GitHub markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------- Figs. 5-6
_CONVENTIONS = (("paper", "(a) paper convention"), ("si", "(b) consistent SI"))


def _parameter_text(convention: str, p: Mapping[str, float]) -> str:
    if convention == "paper":
        return f"a = {p['a']:g}, b = {p['b']:g}, ρ = {p['rho']:g} as bare numbers"
    return f"a = {p['a']:.3g} 1/Pa, b = {p['b']:.3g} 1/Pa, ρ = {p['rho']:g} kg/m³"


def _calibrated_label(eq, calibrated) -> str:
    where = (f"σ₃ = {calibrated['sigma3_Pa'] / 1e3:g} kPa" if calibrated.get("sigma3_Pa")
             else "unconfined")
    return (f"Eq. {eq}, a = {calibrated['a']:.3g} 1/Pa, b = {calibrated['b']:.3g} 1/Pa "
            f"measured on the DEM material ({where})")


def _dem_points(groups, key):
    """[(v0, mean, sd or None, n, [values])] of the velocities where ``key`` is defined."""
    out = []
    for v0, ms in groups:
        mean, sd, n = ensemble(ms, key)
        if mean is not None:
            out.append((v0, mean, sd, n, [x for x in (value(m, key) for m in ms) if x is not None]))
    return out


def _dem_label(label, n_rep):
    return label + (f", mean ± 1 s.d. of {n_rep} packings" if n_rep > 1 else ", one packing")


def _theory_vs_dem(metrics_list, paper, si, v_max_m_s, *, column, eq, dem_keys, ylabel, title,
                   reference=None, secondary=None, calibrated=None, log_si=False):
    """Two panels (paper convention; SI with the calibrated a, b) with the Eq. curves and
    the DEM points of ``dem_keys`` [(metrics key, label, marker, filled)]: the mean over the
    packings with an error bar of one standard deviation (two packings or more). One
    legend for both, below the panels. Returns the figure."""
    fig = new_figure((11, 5.8))
    axes = fig.subplots(1, 2)
    groups = by_velocity(metrics_list)
    v_dem = [v for v, _ in groups]
    v_max = max([v_max_m_s] + v_dem)
    n_rep = max((len(ms) for _, ms in groups), default=0)
    handles: dict[str, object] = {}          # the theory's, then the DEM's
    dem_handles: dict[str, object] = {}
    for ax, (convention, panel) in zip(axes, _CONVENTIONS):
        p = paper if convention == "paper" else si
        curves = theory.theory_curves(p["a"], p["b"], p["rho"], v_max, convention)
        colour = "C0" if convention == "paper" else "C1"
        (h,) = ax.plot(curves["v0_m_s"], curves[column], color=colour, lw=1.6)
        handles[f"Eq. {eq}, {panel[4:]} ({_parameter_text(convention, p)})"] = h
        values = list(curves[column][curves["v0_m_s"] >= 0.5])
        if convention == "si" and calibrated is not None:
            cal = theory.theory_curves(calibrated["a"], calibrated["b"], calibrated["rho"],
                                       v_max, "si")
            (h,) = ax.plot(cal["v0_m_s"], cal[column], color="C2", ls="-.", lw=1.4)
            handles[_calibrated_label(eq, calibrated)] = h
            values += list(cal[column][cal["v0_m_s"] >= 0.5])
        for k, (key, label, marker, filled) in enumerate(dem_keys):
            pts = _dem_points(groups, key)
            if not pts:
                continue
            # the second measure a little to the right, so that it never hides the first
            v = np.array([t[0] for t in pts]) + k * DODGE_M_S
            y = np.array([t[1] for t in pts])
            err = np.array([t[2] if t[2] is not None else 0.0 for t in pts])
            c = "k" if filled else "C3"
            h = ax.errorbar(v, y, yerr=err if n_rep > 1 else None, fmt=marker, color=c,
                            mfc=c if filled else "white", ms=7, capsize=3, lw=1.0, zorder=4)
            dem_handles[_dem_label(label, n_rep)] = h
            values += list(y)
        if reference is not None:
            (h,) = ax.plot([0, v_max], [reference[0]] * 2, color="0.5", ls="--", lw=0.8)
            handles[reference[1]] = h
        positive = [x for x in values if x is not None and np.isfinite(x)]
        if (convention == "si" and log_si and positive and min(positive) > 0
                and max(positive) / min(positive) > LOG_SPAN):
            ax.set_yscale("log")
            ax.set_ylim(min(positive) / 2, max(positive) * 2)
            panel += ", logarithmic scale"
        ax.set_xlim(0, v_max)
        ax.set_xlabel("impact velocity v₀ (m/s)")
        ax.set_ylabel(ylabel)
        ax.set_title(panel, fontsize=10, loc="left")
        ax.grid(alpha=0.3)
        if secondary is not None:
            functions, sec_label = secondary
            ax.secondary_yaxis("right", functions=functions).set_ylabel(sec_label)
    handles.update(dem_handles)
    fig.legend(list(handles.values()), list(handles.keys()), loc="outside lower center",
               ncol=2, fontsize=8, frameon=False)
    fig.suptitle(title, fontsize=11)
    return fig


def _caption_rows(metrics_list, dem_keys):
    rows = []
    for v0, ms in by_velocity(metrics_list):
        for key, label, _, _ in dem_keys:
            mean, sd, n = ensemble(ms, key)
            missing = [m for m in ms if value(m, key) is None]
            why = "; ".join(dict.fromkeys(note(m, key) for m in missing))
            rows.append([f"{v0:g}", label, f"{n} of {len(ms)}", _fmt(mean), _fmt(sd),
                         "yes" if n else "no", why or ""])
    return rows


def write_caption(md_path, title: str, what: str, metrics_list, dem_keys, calibrated,
                  calibrated_note, eq: int) -> None:
    """figures/fig5_axial.md, fig6_lateral.md: what the figure shows, every DEM value it
    draws and why each undefined one is not drawn (the metrics' ``<key>_note``)."""
    rows = _caption_rows(metrics_list, dem_keys)
    cal = (f"drawn: {_calibrated_label(eq, calibrated)}" if calibrated is not None
           else f"not drawn: {calibrated_note or 'no calibration given'}")
    text = [f"# {title}\n", what + "\n",
            f"**Eq. {eq} with a, b measured on the DEM material:** {cal}.\n",
            "## DEM values and why some are not shown\n",
            "One row per impact velocity and DEM measure: over how many packings it is "
            "defined, their mean and sample standard deviation (the error bar), whether the "
            "figure shows it, and why it is undefined where it is (the impact stage's note "
            "in metrics.json).\n",
            markdown_rows(["v0 (m/s)", "DEM measure", "defined", "mean", "s.d.", "shown",
                           "why not defined"], rows)]
    with atomic_write(md_path) as fh:
        fh.write("\n".join(text))


_FIG5_KEYS = [("eps1", "DEM at the impactor's zero-velocity instant", "o", True),
              ("eps1_residual", "DEM in the residual state", "s", False)]
_FIG6_KEYS = [("d0_over_d", "DEM at the impactor's zero-velocity instant", "o", True),
              ("d0_over_d_residual", "DEM in the residual state", "s", False)]


def plot_fig5(metrics_list, paper, si, v_max_m_s, length_mm, png_path, pdf_path,
              calibrated=None, calibrated_note=None, md_path=None) -> Figure:
    """Fig. 5: |eps1| against v0, Eq. 12 (both conventions, and with the calibrated a, b)
    and the DEM (see module doc); ``md_path``: its caption file (``write_caption``).

    metrics_list: the metrics dicts (results.load_metrics) of every replicate; paper, si:
    {"a", "b", "rho"}; length_mm: L0 for the mm axis when the metrics carry no
    ``column_length_mm``; calibrated: {"a", "b", "rho"} (SI) or None with calibrated_note.
    """
    L0 = column_length_mm(metrics_list, length_mm)
    fig = _theory_vs_dem(
        metrics_list, paper, si, v_max_m_s, column="eps1", eq=12, dem_keys=_FIG5_KEYS,
        ylabel=f"axial plastic strain |ε₁| {_DIMENSIONLESS}",
        title="Fig. 5 - axial plastic strain of the soil column against impact velocity: "
              "Duncan-Chang theory (Eq. 12) and DEM",
        secondary=((lambda e: e * L0, lambda mm: mm / L0), "axial shortening |ε₁|·L₀ (mm)"),
        calibrated=calibrated, log_si=True)
    save_figure(fig, png_path, pdf_path)
    if md_path is not None:
        write_caption(md_path, "Fig. 5 - axial plastic strain against impact velocity",
                      "Left: Eq. 12 in the paper convention (a, b, rho as printed, bare "
                      "numbers: the paper's Table 1). Right: Eq. 12 in consistent SI and with "
                      "a, b measured on the DEM material; logarithmic when its values span "
                      f"more than a factor {LOG_SPAN:g}. Both panels: the same DEM points, "
                      "|eps1| = (L0 - L)/L0 at the impactor's zero-velocity instant (filled "
                      f"circles) and in the residual state (open squares, drawn {DODGE_M_S:g} m/s "
                      "to the right of their velocity so as not to hide the circles). "
                      "Right-hand axes: "
                      f"the same strain as a shortening |eps1| L0, L0 = {L0:.1f} mm (the "
                      "median DEM column length).", metrics_list, _FIG5_KEYS, calibrated,
                      calibrated_note, 12)
    return fig


def plot_fig6(metrics_list, paper, si, v_max_m_s, png_path, pdf_path, calibrated=None,
              calibrated_note=None, md_path=None) -> Figure:
    """Fig. 6: d0/d against v0, Eq. 17 (both conventions, and with the calibrated a, b)
    and the DEM (see module doc)."""
    fig = _theory_vs_dem(
        metrics_list, paper, si, v_max_m_s, column="d0_over_d", eq=17, dem_keys=_FIG6_KEYS,
        ylabel=f"end diameter ratio d₀/d {_DIMENSIONLESS}",
        title="Fig. 6 - lateral deformation of the impacted end against impact velocity: "
              "Duncan-Chang theory (Eq. 17) and DEM",
        reference=(1.0, "d₀/d = 1: no bulge"), calibrated=calibrated)
    save_figure(fig, png_path, pdf_path)
    if md_path is not None:
        write_caption(md_path, "Fig. 6 - end diameter ratio against impact velocity",
                      "Left: Eq. 17 in the paper convention (Table 1). Right: Eq. 17 in "
                      "consistent SI and with a, b measured on the DEM material. Both panels: "
                      "the same DEM points, d0/d with d the outer diameter of the top slab "
                      "of the main cluster, at the impactor's zero-velocity instant (filled "
                      f"circles) and in the residual state (open squares, drawn {DODGE_M_S:g} "
                      "m/s to the right of their velocity so as not to hide the circles); "
                      "dashed: d0/d = 1, no bulge.", metrics_list, _FIG6_KEYS, calibrated, calibrated_note, 17)
    return fig


# ------------------------------------------------------------------------------ Fig. 4
def read_state(path, label: str) -> dict | None:
    """One snapshot of run.h5 for Fig. 4: results.read_snapshot's column balls (label,
    time_s, pos_m, radius_m, displacement_m, impactor_bottom_z_m) and ``impactor``
    {bottom_m, top_m, radius_m}, the extent of its pebbles (None without pebbles)."""
    import h5py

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
                 max_aspect=MAX_PANEL_ASPECT):
    """(half width, top) in mm of the side view common to ``states`` (dicts with pos_m,
    radius_m in m): wide enough for ``mass_fraction`` of the column's mass in every state
    (radial reach of the balls, mass ~ r^3), for 1.3 d0, and for a panel no taller than
    ``max_aspect`` widths; from the floor to TOP_MARGIN L0."""
    top = TOP_MARGIN * length0_mm
    half = 0.65 * (d0_mm or 0.0)
    for s in states:
        reach = (np.hypot(s["pos_m"][:, 0], s["pos_m"][:, 1]) + s["radius_m"]) * 1e3
        half = max(half, _weighted_quantile(reach, s["radius_m"] ** 3, mass_fraction))
    half = max(half, top / (2 * max_aspect))
    return float(half), float(top)


def outside_frame(state, half_mm, top_mm):
    """(number of column balls, fraction of their mass) whose centre is outside the
    frame (radially beyond half_mm, above top_mm or below the floor)."""
    pos = state["pos_m"] * 1e3
    w = state["radius_m"] ** 3
    out = (np.hypot(pos[:, 0], pos[:, 1]) > half_mm) | (pos[:, 2] > top_mm) | (pos[:, 2] < 0)
    return int(out.sum()), float(w[out].sum() / w.sum()) if w.sum() > 0 else 0.0


def axial_slice(state, y_m=0.0):
    """The cut of the column balls by the plane y = y_m: (x_mm, z_mm, cut diameter mm,
    |displacement| mm) of every ball it crosses."""
    pos, r = state["pos_m"], state["radius_m"]
    dy = pos[:, 1] - y_m
    hit = np.abs(dy) < r
    cut = 2e3 * np.sqrt(r[hit] ** 2 - dy[hit] ** 2)
    disp = np.linalg.norm(state["displacement_m"][hit], axis=1) * 1e3
    return pos[hit, 0] * 1e3, pos[hit, 2] * 1e3, cut, disp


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
    of metrics_list. Each panel: the cut of the column balls by the plane y = 0 through
    the axis, balls coloured by |displacement| since the start of the impact (one scale);
    dashed: the initial outline (d0 x L0); red: the measured profile ±d(z)/2 of that
    state; grey: the impactor. Every panel has the frame of ``column_frame`` (equal
    aspect, one scale); grains outside it are counted in the panel's title.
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
    half, top = column_frame(present, d0, L0)
    in_frame = []
    for s in present:
        x, z, _, disp = axial_slice(s)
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
            x, z, cut, disp = axial_slice(state)
            coll = draw_balls(ax, x, z, cut, disp, norm)
            if d0 is not None:
                draw_outline(ax, d0, L0)
            imp = state.get("impactor")
            if imp is not None:
                draw_impactor(ax, imp["bottom_m"] * 1e3, imp["top_m"] * 1e3, imp["radius_m"] * 1e3)
            elif state.get("impactor_bottom_z_m") is not None:
                ax.axhline(state["impactor_bottom_z_m"] * 1e3, color="0.3", lw=2)
            _profile_lines(ax, m.get(profile_key))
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
    handles = [Line2D([], [], color="k", ls="--", lw=0.8), Line2D([], [], color="C3", lw=1.3),
               Patch(facecolor="0.72", edgecolor="0.25")]
    legend_row.legend(handles, ["initial outline d₀ × L₀", "measured diameter profile ±d(z)/2",
                                "impactor"], loc="center", ncol=3, fontsize=8, frameon=False)
    fig.suptitle("Fig. 4 - the deformed soil column at each impact velocity (DEM): slice "
                 "through the axis", fontsize=10)
    save_figure(fig, png_path, pdf_path)
    return fig


# ------------------------------------------------- impactor speed against penetration
_MODELS = (("thrown_aside", "thrown aside, v = v₀ exp(−x/λ)", "-"),
           ("snowplow", "snowplow, v = v₀ / (1 + x/λ)", "--"))


def _speed_series(m):
    """(x, v): the impactor's travel since first contact (m; the metrics' penetration less
    its first value, the contact gap) and its downward speed (m/s)."""
    sp = m.get("speed_vs_penetration") or {}
    pts = [(x, v) for x, v in zip(sp.get("penetration_mm") or [], sp.get("speed_m_s") or [])
           if x is not None and v is not None and np.isfinite(x) and np.isfinite(v)]
    x = np.array([p[0] for p in pts]) * 1e-3
    return (x - x[0] if x.size else x), np.array([p[1] for p in pts])


def strengthless_fit_frame(metrics_list, impactor_mass_kg, bulk_density_kg_m3,
                           column_radius_m) -> pd.DataFrame:
    """One row per run: the decay length lambda = M/(rho A) of a column without strength
    (A = pi R^2, theory.strengthless_decay_length_m) and lambda fitted to the impactor's
    speed against penetration for each closed form (theory.fit_decay_length)."""
    area = math.pi * column_radius_m ** 2
    lam = theory.strengthless_decay_length_m(impactor_mass_kg, bulk_density_kg_m3, area)
    rows = []
    for m in metrics_list:
        v0 = float(m["v0_m_s"])
        x, v = _speed_series(m)
        row = {"v0_m_s": v0, "n_points": int(x.size),
               "L0_mm": value(m, "column_length_mm"),
               "max_penetration_mm": float(x.max() * 1e3) if x.size else float("nan"),
               "lambda_predicted_mm": lam * 1e3}
        why = "" if x.size >= 3 else (m.get("speed_vs_penetration_note")
                                      or "fewer than 3 points of speed against penetration")
        for model, _, _ in _MODELS:
            lam_fit, rms = None, None
            if not why:
                try:
                    fit = theory.fit_decay_length(x, v, v0, model=model)
                    lam_fit, rms = fit["decay_length_m"], fit["rms_residual"]
                except ValueError as err:          # nothing to fit on (no travel, v <= 0)
                    why = str(err)
            if lam_fit is not None and not math.isfinite(lam_fit):
                why = why or "the impactor did not slow down: no finite decay length"
                lam_fit = None
            row[f"lambda_{model}_mm"] = float("nan") if lam_fit is None else lam_fit * 1e3
            row[f"rms_{model}_m_s"] = float("nan") if rms is None else float(rms)
            row[f"ratio_{model}"] = float("nan") if lam_fit is None else lam_fit / lam
        row["note"] = why
        rows.append(row)
    return pd.DataFrame(rows)


def write_strengthless_fit(csv_path, md_path, frame: pd.DataFrame, impactor_mass_kg,
                           bulk_density_kg_m3, column_radius_m, code_version: str) -> None:
    with atomic_write(csv_path) as fh:
        frame.to_csv(fh, index=False, float_format="%.6g", lineterminator="\n")
    header = ["v0 (m/s)", "points", "max x (mm)", "λ predicted (mm)",
              "λ thrown aside (mm)", "fit / predicted", "RMS (m/s)",
              "λ snowplow (mm)", "fit / predicted", "RMS (m/s)", "why no fit"]
    rows = [[f"{r.v0_m_s:g}", r.n_points, _fmt(r.max_penetration_mm, "{:.2f}"),
             _fmt(r.lambda_predicted_mm, "{:.1f}"), _fmt(r.lambda_thrown_aside_mm, "{:.1f}"),
             _fmt(r.ratio_thrown_aside, "{:.3f}"), _fmt(r.rms_thrown_aside_m_s, "{:.3g}"),
             _fmt(r.lambda_snowplow_mm, "{:.1f}"), _fmt(r.ratio_snowplow, "{:.3f}"),
             _fmt(r.rms_snowplow_m_s, "{:.3g}"), r.note] for r in frame.itertuples()]
    area = math.pi * column_radius_m ** 2
    text = ["# Impactor speed against penetration: a column without strength?\n",
            "A column without strength decelerates the impactor only by the mass it sets in "
            "motion. If each grain hit is thrown aside, M dv/dt = -rho A v^2 and "
            "v = v0 exp(-x/lambda); if the grains hit are carried along (a snowplow), "
            "(M + rho A x) v = M v0 and v = v0 / (1 + x/lambda); both with the decay length "
            f"lambda = M/(rho A) = {impactor_mass_kg:g} kg / ({bulk_density_kg_m3:g} kg/m^3 x "
            f"{area * 1e6:.4g} mm^2) = {frame['lambda_predicted_mm'].iloc[0]:.1f} mm "
            "(A = pi R^2, the column's cross-section). Fitted: lambda of each closed form by "
            "least squares on the impactor's speed against its travel x since first contact "
            "over the loading (metrics speed_vs_penetration; theory.fit_decay_length), with "
            "the RMS speed residual. A column "
            "with strength stops the impactor within a finite penetration, where both "
            "forms only slow it down: fitted lambda well below the prediction.\n",
            markdown_rows(header, rows),
            f"\nWritten by soilimpact {code_version}.\n"]
    with atomic_write(md_path) as fh:
        fh.write("\n".join(text))


def plot_speed_penetration(metrics_list, impactor_mass_kg, bulk_density_kg_m3,
                           column_radius_m, png_path, pdf_path, csv_path, md_path,
                           code_version: str) -> Figure:
    """The impactor's speed against its penetration for every velocity, as v/v0 against
    x/L0 (a column without strength collapses them on one curve), with the two closed
    forms for the predicted decay length (left) and the decay lengths fitted to each
    run against the prediction (right); the table of ``strengthless_fit_frame`` (csv, md)."""
    frame = strengthless_fit_frame(metrics_list, impactor_mass_kg, bulk_density_kg_m3,
                                   column_radius_m)
    write_strengthless_fit(csv_path, md_path, frame, impactor_mass_kg, bulk_density_kg_m3,
                           column_radius_m, code_version)
    lam_mm = float(frame["lambda_predicted_mm"].iloc[0]) if len(frame) else float("nan")
    L0 = column_length_mm(metrics_list, lam_mm)
    fig = new_figure((11, 5.4))
    ax_v, ax_l = fig.subplots(1, 2, width_ratios=[1.35, 1])
    handles: dict[str, object] = {}
    colours = colormaps["plasma"](np.linspace(0.05, 0.8, max(len(metrics_list), 1)))
    x_max = 0.0
    for m, c in zip(metrics_list, colours):
        x, v = _speed_series(m)
        if x.size == 0:
            continue
        L0_m = (value(m, "column_length_mm") or L0) * 1e-3
        (h,) = ax_v.plot(x / L0_m, v / float(m["v0_m_s"]), color=c, lw=1.4)
        handles[f"DEM, v₀ = {float(m['v0_m_s']):g} m/s"] = h
        x_max = max(x_max, float((x / L0_m).max()))
    x_max = 1.05 * x_max if x_max > 0 else 1.0
    xi = np.linspace(0, x_max, 200)
    lam_over_L0 = lam_mm / L0
    for model, label, ls in _MODELS:
        fn = theory.speed_thrown_aside if model == "thrown_aside" else theory.speed_snowplow
        (h,) = ax_v.plot(xi, fn(xi, 1.0, lam_over_L0), color="k", ls=ls, lw=1.0)
        handles[f"no strength, {label}, λ = M/(ρA) = {lam_mm:.0f} mm"] = h
    ax_v.set_xlim(0, x_max)
    ax_v.set_ylim(0, 1.05)
    ax_v.set_xlabel("penetration of the impactor x/L₀ (–)")
    ax_v.set_ylabel("impactor speed v/v₀ (–)")
    ax_v.set_title("(a) speed against penetration, all velocities", fontsize=10, loc="left")
    ax_v.grid(alpha=0.3)
    v0s = frame["v0_m_s"].to_numpy(float) if len(frame) else np.zeros(0)
    for (model, label, _), marker in zip(_MODELS, ("o", "s")):
        y = frame[f"lambda_{model}_mm"].to_numpy(float) if len(frame) else np.zeros(0)
        ok = np.isfinite(y)
        (h,) = ax_l.plot(v0s[ok], y[ok], marker, color="k", mfc="k" if marker == "o" else "white",
                         ms=7, ls=":", lw=0.8)
        handles[f"λ fitted, {label.split(',')[0]}"] = h
    if np.isfinite(lam_mm):
        (h,) = ax_l.plot([0, max(list(v0s) + [1.0]) * 1.1], [lam_mm] * 2, color="0.4", lw=1.0)
        handles[f"λ = M/(ρA) = {lam_mm:.0f} mm, no strength"] = h
    ax_l.set_xlim(0, max(list(v0s) + [1.0]) * 1.1)
    fitted = [y for model, _, _ in _MODELS for y in frame.get(f"lambda_{model}_mm", [])]
    top = max([y for y in fitted + [lam_mm] if np.isfinite(y)] + [1.0])
    ax_l.set_ylim(0, 1.12 * top)
    ax_l.set_xlabel("impact velocity v₀ (m/s)")
    ax_l.set_ylabel("decay length λ (mm)")
    ax_l.set_title("(b) decay length fitted to each run", fontsize=10, loc="left")
    ax_l.grid(alpha=0.3)
    fig.legend(list(handles.values()), list(handles.keys()), loc="outside lower center",
               ncol=3, fontsize=8, frameon=False)
    fig.suptitle("Impactor speed against penetration: DEM and the closed forms of a column "
                 "without strength", fontsize=11)
    save_figure(fig, png_path, pdf_path)
    return fig


# ------------------------------------------------------------------ calibration (issue 8)
def plot_calibration(tests: Sequence[dict], result: Mapping, png_path, pdf_path,
                     rate_tests: Sequence[dict] = ()) -> Figure:
    """The virtual compression tests and their Duncan-Chang fits (calibration.py).

    Left: deviator stress q = sigma1 - sigma3 against axial strain, each test with its
    fitted hyperbola q = eps/(a + b eps). Right: the transformed form eps/q against eps with
    the fitted line a + b eps and R^2. A test without a fit says so in the legend; the
    reasons are in duncan_chang.json (each test's ``note``, ``theory.note``).
    """
    from soilimpact.calibration import hyperbola

    fig = new_figure((11, 5.4))
    ax_q, ax_t = fig.subplots(1, 2)
    fits = {r["sigma3_target_Pa"]: r for r in result["tests"]}
    handles: dict[str, object] = {}
    for k, t in enumerate(sorted(tests, key=lambda t: t["sigma3_target_Pa"])):
        s3 = t["sigma3_target_Pa"]
        c = t["curve"]
        eps = np.asarray(c["axial_strain"], float)
        q = np.asarray(c["deviator_Pa"], float)
        colour = f"C{k}"
        label = "unconfined" if s3 == 0 else f"σ₃ = {s3 / 1e3:g} kPa"
        fit = fits.get(s3, {})
        has_fit = fit.get("a_per_Pa") is not None
        (h,) = ax_q.plot(eps, q / 1e3, color=colour, lw=0.8)
        handles[f"DEM, {label}" + ("" if has_fit else " (no Duncan-Chang fit)")] = h
        if has_fit:
            lo, hi = fit["fit_strain_range"]
            e = np.linspace(max(lo, 1e-6), hi, 200)
            (h,) = ax_q.plot(e, hyperbola(e, fit["a_per_Pa"], fit["b_per_Pa"]) / 1e3, "--",
                             color=colour, lw=1.2)
            handles[f"fit, {label}: a = {fit['a_per_MPa']:.3g} 1/MPa, "
                    f"b = {fit['b_per_MPa']:.3g} 1/MPa, R² = {fit['r2']:.3f}"] = h
            sel = (eps > lo) & (eps <= hi) & (q > 0)
            ax_t.plot(eps[sel], eps[sel] / q[sel] * 1e6, ".", ms=2, color=colour)
            ax_t.plot(e, (fit["a_per_Pa"] + fit["b_per_Pa"] * e) * 1e6, "-", color=colour, lw=1.0)
    checks = {chk["sigma3_target_Pa"]: chk for chk in result.get("rate_checks", [])}
    for t in rate_tests:
        c = t["curve"]
        s3 = t["sigma3_target_Pa"]
        chk = checks.get(s3, {})
        (h,) = ax_q.plot(c["axial_strain"], np.asarray(c["deviator_Pa"], float) / 1e3,
                         color="0.4", lw=0.6, ls=":")
        status = {True: "quasi-static", False: "NOT quasi-static"}.get(chk.get("quasi_static"),
                                                                       "undecided")
        handles[f"rate check, σ₃ = {s3 / 1e3:g} kPa, platen {t['platen_speed_m_s']:g} m/s "
                f"({status})"] = h
    ax_q.axhline(0.0, color="0.5", lw=0.6)
    ax_q.set_xlabel("axial strain ε = (H₀ − H)/H₀ (–)")
    ax_q.set_ylabel("deviator stress σ₁ − σ₃ (kPa)")
    ax_q.set_title("(a) virtual compression tests of the settled column", fontsize=10, loc="left")
    ax_t.set_xlabel("axial strain ε (–)")
    ax_t.set_ylabel("ε / (σ₁ − σ₃) (1/MPa)")
    ax_t.set_title("(b) transformed form ε/(σ₁ − σ₃) = a + b ε", fontsize=10, loc="left")
    for ax in (ax_q, ax_t):
        ax.grid(alpha=0.3)
    if not ax_t.lines:
        ax_t.text(0.5, 0.5, "no test has a fit", transform=ax_t.transAxes, ha="center",
                  va="center", color="C3")
    th = result["theory"]
    chosen = (f"theory curves use the σ₃ = {th['sigma3_Pa'] / 1e3:g} kPa fit"
              if th.get("a_per_Pa") is not None else "no calibrated theory curve")
    fig.legend(list(handles.values()), list(handles.keys()), loc="outside lower center",
               ncol=2, fontsize=8, frameon=False)
    fig.suptitle(f"Duncan-Chang a, b measured on the study's DEM material ({chosen})",
                 fontsize=11)
    save_figure(fig, png_path, pdf_path)
    return fig
