"""Figs. 5 and 6 of the paper from the DEM, set against the theory.

* Fig. 5 (``plot_fig5``): axial plastic strain eps1 against v0: Eq. 12 in the paper
  convention (left) and in consistent SI with the calibrated a, b (right), the DEM at the
  zero-velocity instant and in the residual state (mean and spread over the packings).
* Fig. 6 (``plot_fig6``): end diameter ratio d0/d against v0, Eq. 17 likewise.

A DEM value that is null in metrics.json is not drawn; the figure's caption file
(``write_caption``: figures/fig5_axial.md, fig6_lateral.md) gives the reason (its
``<key>_note``).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from matplotlib.figure import Figure

from soilimpact.analysis import theory
from soilimpact.analysis.results import by_velocity, ensemble, note, value
from soilimpact.outputs.figures.render import (
    _fmt,
    column_length_mm,
    markdown_rows,
    new_figure,
    save_figure,
)
from soilimpact.stages.atomic import atomic_write

#: Figs. 5-6: the SI panel goes logarithmic when its values span more than this factor
LOG_SPAN = 30.0
_DIMENSIONLESS = "(–)"
#: Figs. 5-6: the residual points are drawn this far right of their velocity (m/s)
DODGE_M_S = 0.08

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
                      "dashed: d0/d = 1, no bulge.", metrics_list, _FIG6_KEYS, calibrated,
                      calibrated_note, 17)
    return fig
