"""Figures 4-6 of the paper from the DEM results, set against the theory in both conventions.

* Fig. 4 (``plot_fig4``): the deformed column at each velocity, side view, a close-up of
  the impacted end and a top view, balls coloured by their displacement since the start
  of the impact, with the initial outline and the measured mushroom profile d(z).
* Fig. 5 (``plot_fig5``): axial plastic strain eps1 against v0: Eq. 12 in the paper
  convention (left) and in consistent SI (right), each on its own scale (they differ by
  a factor ~20), with the DEM at the zero-velocity instant and in the residual state;
  a right-hand axis gives the same in mm of shortening (eps1 L0).
* Fig. 6 (``plot_fig6``): end diameter ratio d0/d against v0, Eq. 17 likewise.

A DEM value that is null in metrics.json is not plotted; the figure lists it with the
reason (its ``<key>_note``). Same rendering rules as plots.py (no pyplot, atomic files).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import EllipseCollection
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from soilimpact import theory
from soilimpact.plots import save_figure
from soilimpact.results import by_velocity, ensemble, note, value

_CMAP = "viridis"
#: Fig. 4 panels' height / width (side view, close-up), for the layout of plot_fig4.
_SIDE_PANEL_ASPECT = 2.6
_ZOOM_PANEL_ASPECT = 1.1
_CONVENTIONS = (
    ("paper", "paper convention (numbers as printed)"),
    ("si", "consistent SI"),
)


def _parameter_text(convention: str, p: Mapping[str, float]) -> str:
    if convention == "paper":
        return f"a = {p['a']:g}, b = {p['b']:g}, ρ = {p['rho']:g} (bare numbers)"
    return f"a = {p['a']:.3g} 1/Pa, b = {p['b']:.3g} 1/Pa, ρ = {p['rho']:g} kg/m³"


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


def _missing_lines(metrics_list, keys) -> list[str]:
    lines = []
    for v0, ms in by_velocity(metrics_list):
        for key, label in keys:
            if all(value(m, key) is None for m in ms):
                lines.append(f"v0 = {v0:g} m/s, {label}: not plotted ({note(ms[0], key)})")
    return lines


def _theory_vs_dem(metrics_list, paper, si, v_max_m_s, *, column, dem_keys, ylabel, eq,
                   title, reference=None, secondary=None, calibrated=None,
                   calibrated_note=None):
    """Two panels (paper convention, SI): the Eq. curve, its values at the DEM velocities,
    and the DEM points of ``dem_keys`` [(metrics key, label, marker, filled)], each the mean
    over the replicates with an error bar of one standard deviation (when there are two
    or more). The SI panel also has the curve with a, b measured on the DEM material
    (``calibrated``: {"a", "b", "rho"}), or says why there is none."""
    fig = new_figure((11, 5.2))
    axes = fig.subplots(1, 2)
    groups = by_velocity(metrics_list)
    v_dem = np.array([v for v, _ in groups])
    v_max = max(v_max_m_s, float(v_dem.max()) if v_dem.size else 0.0)
    n_rep = max((len(ms) for _, ms in groups), default=0)
    for ax, (convention, label) in zip(axes, _CONVENTIONS):
        p = paper if convention == "paper" else si
        curves = theory.theory_curves(p["a"], p["b"], p["rho"], v_max, convention)
        ax.plot(curves["v0_m_s"], curves[column], color="C0",
                label=f"theory, Eq. {eq}, {label}")
        if v_dem.size:
            points = theory.table1(p["a"], p["b"], p["rho"], v_dem, convention)
            ax.plot(points["v0_m_s"], points[column], "o", color="C0", mfc="white", ms=5,
                    label=f"Eq. {eq} at the DEM velocities")
        if convention == "si" and calibrated is not None:
            cal = theory.theory_curves(calibrated["a"], calibrated["b"], calibrated["rho"],
                                       v_max, "si")
            ax.plot(cal["v0_m_s"], cal[column], color="C5", ls="-.",
                    label=f"theory, Eq. {eq}, a = {calibrated['a']:.3g} 1/Pa, "
                          f"b = {calibrated['b']:.3g} 1/Pa\nmeasured on the DEM material"
                          + (f" at σ₃ = {calibrated['sigma3_Pa'] / 1e3:g} kPa"
                             if calibrated.get("sigma3_Pa") else " (unconfined)"))
        for k, (key, dem_label, marker, filled) in enumerate(dem_keys):
            pts = [(v, *ensemble(ms, key)) for v, ms in groups]
            pts = [(v, mu, sd) for v, mu, sd, n in pts if mu is not None]
            if pts:
                v = np.array([t[0] for t in pts])
                y = np.array([t[1] for t in pts])
                err = np.array([t[2] if t[2] is not None else np.nan for t in pts])
                colour = f"C{k + 1}"
                has_err = np.isfinite(err).any()
                ax.errorbar(v, y, yerr=np.nan_to_num(err) if has_err else None, fmt=marker,
                            color=colour, mfc=colour if filled else "white", ms=7,
                            ls="-" if filled else ":", lw=0.8, capsize=3,
                            label=dem_label + (f" (mean ± s.d., {n_rep} packings)"
                                               if has_err else ""))
        if reference is not None:
            ax.axhline(reference, color="0.5", ls="--", lw=0.8)
        ax.set_xlim(0, v_max)
        ax.set_xlabel("impact velocity v₀ (m/s)")
        ax.set_ylabel(ylabel)
        ax.set_title(f"Eq. {eq}, {label}\n{_parameter_text(convention, p)}", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
        if secondary is not None:
            functions, sec_label = secondary
            ax.secondary_yaxis("right", functions=functions).set_ylabel(sec_label)
    missing = _missing_lines(metrics_list, [(key, lab) for key, lab, _, _ in dem_keys])
    if calibrated is None:
        missing.append(f"no theory curve with a, b measured on the DEM material: "
                       f"{calibrated_note or 'no calibration given'}")
    if missing:
        fig.text(0.01, 0.0, "\n".join(missing), fontsize=7, va="bottom", color="C3")
        fig.get_layout_engine().set(rect=(0, 0.03 * len(missing), 1, 1 - 0.03 * len(missing)))
    fig.suptitle(title, fontsize=10)
    return fig


#: DEM values at the end of a run stopped at max_time_s while the impactor still moved
_AT_END = "DEM at the end of a run stopped at max_time_s, impactor still moving"


def plot_fig5(metrics_list, paper, si, v_max_m_s, length_mm, png_path, pdf_path,
              calibrated=None, calibrated_note=None) -> None:
    """Fig. 5: |eps1| against v0, Eq. 12 (both conventions, and with the calibrated a, b)
    and the DEM (see module doc).

    metrics_list: the metrics dicts (results.load_metrics) of every replicate; paper, si:
    {"a", "b", "rho"}; length_mm: L0 for the mm axis when the metrics carry no
    ``column_length_mm``; calibrated: {"a", "b", "rho"} (SI) or None with calibrated_note.
    """
    L0 = column_length_mm(metrics_list, length_mm)
    fig = _theory_vs_dem(
        metrics_list, paper, si, v_max_m_s, column="eps1", eq=12,
        dem_keys=[("eps1", "DEM, at the impactor's zero-velocity instant", "o", True),
                  ("eps1_residual", "DEM, residual (after separation)", "s", False),
                  ("eps1_at_end", _AT_END + " (eps1 at zero velocity is larger)", "^", False)],
        ylabel="axial plastic strain |ε₁| = (L₀ − L)/L₀",
        title="Fig. 5 - axial plastic strain of the soil column: Duncan-Chang theory (Eq. 12) "
              "against DEM,\nin the paper's convention (left) and in consistent SI (right); "
              "note the different strain scales",
        secondary=((lambda e: e * L0, lambda mm: mm / L0),
                   f"axial deformation ε₁·L₀ (mm), L₀ = {L0:.1f} mm"),
        calibrated=calibrated, calibrated_note=calibrated_note,
    )
    save_figure(fig, png_path, pdf_path)


def plot_fig6(metrics_list, paper, si, v_max_m_s, png_path, pdf_path, calibrated=None,
              calibrated_note=None) -> None:
    """Fig. 6: d0/d against v0, Eq. 17 (both conventions, and with the calibrated a, b)
    and the DEM (see module doc)."""
    fig = _theory_vs_dem(
        metrics_list, paper, si, v_max_m_s, column="d0_over_d", eq=17,
        dem_keys=[("d0_over_d", "DEM, at the impactor's zero-velocity instant", "o", True),
                  ("d0_over_d_residual", "DEM, residual (after separation)", "s", False),
                  ("d0_over_d_at_end", _AT_END + " (d0/d at zero velocity is smaller)", "v",
                   False)],
        ylabel="end diameter ratio d₀/d (1 = no bulge)",
        title="Fig. 6 - lateral deformation of the impacted end: Duncan-Chang theory (Eq. 17) "
              "against DEM,\nin the paper's convention (left) and in consistent SI (right); "
              "note the different scales",
        reference=1.0, calibrated=calibrated, calibrated_note=calibrated_note,
    )
    save_figure(fig, png_path, pdf_path)


# ------------------------------------------------------------------------------ Fig. 4
def _balls(ax, x, y, diameter, colours, norm):
    coll = EllipseCollection(diameter, diameter, np.zeros_like(diameter), units="xy",
                             offsets=np.column_stack([x, y]), offset_transform=ax.transData,
                             cmap=_CMAP, norm=norm, linewidths=0.15, edgecolors="0.25")
    coll.set_array(colours)
    coll.set_rasterized(True)  # tens of thousands of circles: keep the PDF small
    ax.add_collection(coll)
    return coll


def _profile_outline(ax, metrics, key, top_mm, lo_mm=-np.inf):
    prof = metrics.get(key) or {}
    pts = [(z, d) for z, d in zip(prof.get("z_mm", []), prof.get("d_mm", []))
           if z is not None and d is not None and lo_mm <= z <= top_mm]
    if not pts:
        return
    z, d = np.array(pts).T
    for sign in (-1, 1):
        ax.plot(sign * d / 2, z, color="C3", lw=1.0, marker=".", ms=3,
                label="measured d(z)/2" if sign > 0 else None)


def plot_fig4(snapshots: Sequence[dict | None], metrics_list: Sequence[dict], png_path,
              pdf_path, zoom_mm: float | None = None) -> None:
    """Fig. 4: the deformed column at each velocity (one column of panels per velocity).

    snapshots: results.read_snapshot of each run.h5 (None if absent), in the order of
    metrics_list. Rows: side view (x-z projection, all balls, far ones drawn first),
    close-up of the impacted end (``zoom_mm`` below the impactor face, default 1.5 d0),
    top view (x-y, top balls drawn last). Colour: |displacement| since the start of the
    impact stage, one scale for all panels. Dashed: the initial outline (d0); red: the
    measured profile d(z) of the snapshot's instant (side) and end diameter d (top); grey
    line: the impactor face.
    """
    from soilimpact.measure import MAIN_FRACTION_MIN  # "broke up" as measure.py defines it

    n = len(metrics_list)
    if len(snapshots) != n:
        raise ValueError(f"{len(snapshots)} snapshots for {n} metrics files")
    fig = new_figure((2.4 * n + 1.2, 12))
    grid = fig.add_gridspec(3, n + 1, height_ratios=[4.6, 2.2, 2.0], width_ratios=[1] * n + [0.08])
    present = [s for s in snapshots if s is not None]
    disp_mm = [np.linalg.norm(s["displacement_m"], axis=1) * 1e3 for s in present]
    all_disp = np.concatenate(disp_mm) if disp_mm else np.zeros(1)
    all_disp = all_disp[np.isfinite(all_disp)]
    vmax = float(np.percentile(all_disp, 99.5)) if all_disp.size else 1.0
    norm = Normalize(0.0, vmax if vmax > 0 else 1.0)
    d0s = [value(m, "d0_mm") for m in metrics_list]
    d0_ref = next((d for d in d0s if d is not None), None)
    # common limits: the widest main reach (99.5 % of balls) and the highest top
    half_w, top = 0.0, 0.0
    for s in present:
        reach = (np.hypot(s["pos_m"][:, 0], s["pos_m"][:, 1]) + s["radius_m"]) * 1e3
        half_w = max(half_w, float(np.percentile(reach, 99.5)))
        top = max(top, float(np.percentile(s["pos_m"][:, 2] + s["radius_m"], 99.9)) * 1e3)
    for m in metrics_list:       # the measured diameters must fit too
        prof = (m.get("mushroom_profile") or {}).get("d_mm") or []
        ds = [d for d in prof + [value(m, "d_mm"), value(m, "d0_mm")] if d is not None]
        half_w = max([half_w] + [d / 2 for d in ds])
    half_w = 1.15 * max(half_w, 1.0)
    if zoom_mm is None:
        zoom_mm = 1.5 * (d0_ref if d0_ref else 2 * half_w)
    # a column wider than its panel (one that broke up and spread) would leave the panels
    # nearly empty at an equal aspect: show more height instead (panel height/width ratios)
    top = max(top * 1.08, 2 * half_w * _SIDE_PANEL_ASPECT)
    zoom_mm = max(zoom_mm, 2 * half_w * _ZOOM_PANEL_ASPECT / 1.1)
    coll = None
    for k, (snap, m) in enumerate(zip(snapshots, metrics_list)):
        ax_side, ax_zoom, ax_top = (fig.add_subplot(grid[row, k]) for row in range(3))
        v0 = float(m["v0_m_s"])
        if snap is None:
            for ax in (ax_side, ax_zoom, ax_top):
                ax.text(0.5, 0.5, "no snapshot\nin run.h5", ha="center", va="center",
                        transform=ax.transAxes, color="C3")
                ax.set_xticks([])
                ax.set_yticks([])
            ax_side.set_title(f"v₀ = {v0:g} m/s", fontsize=9)
            continue
        pos = snap["pos_m"] * 1e3
        dia = 2e3 * snap["radius_m"]
        disp = np.linalg.norm(snap["displacement_m"], axis=1) * 1e3
        face = snap["impactor_bottom_z_m"]
        face = None if face is None else face * 1e3
        d0 = value(m, "d0_mm")
        d = value(m, "d_mm") if snap["label"] == "zero_velocity" else value(m, "d_residual_mm")
        back_to_front = np.argsort(-pos[:, 1])      # viewer on the -y side
        for ax in (ax_side, ax_zoom):
            coll = _balls(ax, pos[back_to_front, 0], pos[back_to_front, 2], dia[back_to_front],
                          disp[back_to_front], norm)
            if d0 is not None:
                for sign in (-1, 1):
                    ax.axvline(sign * d0 / 2, color="k", ls="--", lw=0.7,
                               label="initial d₀/2" if sign > 0 else None)
            if face is not None:
                ax.axhline(face, color="0.4", lw=1.5, label="impactor face")
            ax.set_aspect("equal")
            ax.set_xlim(-half_w, half_w)
            ax.set_xlabel("x (mm)", fontsize=8)
            ax.tick_params(labelsize=7)
        # the close-up hangs from the impacted end: the impactor face, else the column top
        end = face if face is not None else float(np.percentile(pos[:, 2] + dia / 2, 99.9))
        profile = "mushroom_profile" if snap["label"] == "zero_velocity" else "mushroom_profile_residual"
        _profile_outline(ax_side, m, profile, np.inf)
        _profile_outline(ax_zoom, m, profile, np.inf, end - zoom_mm)
        ax_side.set_ylim(0, top)
        ax_zoom.set_ylim(max(end - zoom_mm, 0.0), end + 0.1 * zoom_mm)   # not below the floor
        where = "zero-velocity instant" if snap["label"] == "zero_velocity" else snap["label"]
        n_spl = m.get("n_splashed")
        main = value(m, "main_cluster_fraction")
        state = f"splashed (final): {n_spl if n_spl is not None else 'n/a'}"
        if main is not None and main < MAIN_FRACTION_MIN:
            state = f"BROKE UP (main cluster {100 * main:.0f} %)"
        ax_side.set_title(f"v₀ = {v0:g} m/s\n{where}, t = {snap['time_s'] * 1e3:.2f} ms\n{state}",
                          fontsize=8, color="C3" if state.startswith("BROKE") else "k")
        ax_zoom.set_title("impacted end (close-up)", fontsize=8)
        if k == 0:
            ax_side.set_ylabel("z above the floor (mm)", fontsize=8)
            ax_zoom.set_ylabel("z (mm)", fontsize=8)
            ax_top.set_ylabel("y (mm)", fontsize=8)
            ax_zoom.legend(fontsize=6, loc="lower center")
        up = np.argsort(pos[:, 2])                  # the top balls drawn last
        _balls(ax_top, pos[up, 0], pos[up, 1], dia[up], disp[up], norm)
        if d0 is not None:
            ax_top.add_patch(Circle((0, 0), d0 / 2, fill=False, ls="--", lw=0.7, color="k"))
        if d is not None:
            ax_top.add_patch(Circle((0, 0), d / 2, fill=False, lw=1.0, color="C3"))
        ax_top.set_aspect("equal")
        ax_top.set_xlim(-half_w, half_w)
        ax_top.set_ylim(-half_w, half_w)
        ratio = value(m, "d0_over_d") if snap["label"] == "zero_velocity" else value(m, "d0_over_d_residual")
        ax_top.set_title("top view" + (f", d₀/d = {ratio:.3f}" if ratio is not None else
                                       ", d₀/d undefined"), fontsize=8)
        ax_top.set_xlabel("x (mm)", fontsize=8)
        ax_top.tick_params(labelsize=7)
    if coll is not None:
        cbar = fig.colorbar(coll, cax=fig.add_subplot(grid[:, n]), extend="max")
        cbar.set_label("|displacement| since the start of the impact (mm)")
    fig.suptitle("Fig. 4 - deformed soil column at each impact velocity (DEM): side view, "
                 "impacted end, top view\ndashed: initial outline d₀; red: measured "
                 "diameter profile d(z) and end diameter d; grey: impactor face", fontsize=10)
    save_figure(fig, png_path, pdf_path)


# ------------------------------------------------------------------ calibration (issue 8)
def plot_calibration(tests: Sequence[dict], result: Mapping, png_path, pdf_path,
                     rate_tests: Sequence[dict] = ()) -> None:
    """The virtual compression tests and their Duncan-Chang fits (calibration.py).

    Left: deviator stress q = sigma1 - sigma3 against axial strain, each test with its
    fitted hyperbola q = eps/(a + b eps). Right: the transformed form eps/q against eps with
    the fitted line a + b eps and R^2. A test without a fit is listed with the reason.
    """
    from soilimpact.calibration import hyperbola

    fig = new_figure((11, 5.0))
    ax_q, ax_t = fig.subplots(1, 2)
    fits = {r["sigma3_target_Pa"]: r for r in result["tests"]}
    notes = []
    for k, t in enumerate(sorted(tests, key=lambda t: t["sigma3_target_Pa"])):
        s3 = t["sigma3_target_Pa"]
        c = t["curve"]
        eps = np.asarray(c["axial_strain"], float)
        q = np.asarray(c["deviator_Pa"], float)
        colour = f"C{k}"
        label = "unconfined" if s3 == 0 else f"σ₃ = {s3 / 1e3:g} kPa"
        ax_q.plot(eps, q / 1e3, color=colour, lw=0.8, label=f"DEM, {label}")
        fit = fits.get(s3, {})
        if fit.get("a_per_Pa") is not None:
            lo, hi = fit["fit_strain_range"]
            e = np.linspace(max(lo, 1e-6), hi, 200)
            ax_q.plot(e, hyperbola(e, fit["a_per_Pa"], fit["b_per_Pa"]) / 1e3, "--",
                      color=colour, lw=1.2,
                      label=f"fit: a = {fit['a_per_MPa']:.3g}, b = {fit['b_per_MPa']:.3g} 1/MPa")
            sel = (eps > lo) & (eps <= hi) & (q > 0)
            ax_t.plot(eps[sel], eps[sel] / q[sel] * 1e6, ".", ms=2, color=colour,
                      label=f"DEM, {label}")
            ax_t.plot(e, (fit["a_per_Pa"] + fit["b_per_Pa"] * e) * 1e6, "-", color=colour,
                      lw=1.0, label=f"a + b ε, R² = {fit['r2']:.3f}")
        else:
            notes.append(f"{label}: no Duncan-Chang fit ({fit.get('note')})")
    for t in rate_tests:
        c = t["curve"]
        s3 = t["sigma3_target_Pa"]
        ax_q.plot(c["axial_strain"], np.asarray(c["deviator_Pa"], float) / 1e3, color="0.4",
                  lw=0.6, ls=":", label=f"rate check, σ₃ = {s3 / 1e3:g} kPa, platen "
                                        f"{t['platen_speed_m_s']:g} m/s")
    for chk in result.get("rate_checks", []):
        if chk.get("quasi_static") is False:
            notes.append(f"rate check at σ₃ = {chk['sigma3_target_Pa']:g} Pa: {chk['note']}")
    ax_q.axhline(0.0, color="0.5", lw=0.6)
    ax_q.set_xlabel("axial strain ε = (H₀ − H)/H₀")
    ax_q.set_ylabel("deviator stress σ₁ − σ₃ (kPa)")
    ax_q.set_title("virtual compression tests of the settled column", fontsize=9)
    ax_t.set_xlabel("axial strain ε")
    ax_t.set_ylabel("ε / (σ₁ − σ₃)  (1/MPa)")
    ax_t.set_title("transformed form ε/(σ₁ − σ₃) = a + b ε (Duncan & Chang 1970)", fontsize=9)
    for ax in (ax_q, ax_t):
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="best")
    th = result["theory"]
    chosen = (f"theory evaluated with the σ₃ = {th['sigma3_Pa']:g} Pa fit: "
              f"a = {th['a_per_Pa']:.3g} 1/Pa, b = {th['b_per_Pa']:.3g} 1/Pa"
              + (f" ({th['note']})" if th.get("note") else "")
              if th.get("a_per_Pa") is not None else f"no calibrated theory: {th.get('note')}")
    lines = [chosen] + notes
    fig.text(0.01, 0.0, "\n".join(lines), fontsize=7, va="bottom", color="C3" if notes else "k")
    fig.get_layout_engine().set(rect=(0, 0.035 * len(lines), 1, 1 - 0.035 * len(lines)))
    fig.suptitle("Duncan-Chang a, b measured on the study's DEM material", fontsize=10)
    save_figure(fig, png_path, pdf_path)
