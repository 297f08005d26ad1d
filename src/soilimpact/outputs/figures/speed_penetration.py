"""The impactor's speed against its penetration, against a column without strength.

``plot_speed_penetration``: v/v0 against x/L0 for every velocity, with the closed forms of
a column without strength (theory.speed_thrown_aside, theory.speed_snowplow) and the decay
lengths fitted to each run; ``strengthless_fit_frame`` / ``write_strengthless_fit``: the
table of fitted against predicted decay lengths (tables/strengthless_fit.csv, .md).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from matplotlib import colormaps
from matplotlib.figure import Figure

from soilimpact.analysis import theory
from soilimpact.analysis.results import value
from soilimpact.outputs.figures.render import (
    _fmt,
    column_length_mm,
    markdown_rows,
    new_figure,
    save_figure,
)
from soilimpact.stages.atomic import atomic_write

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


#: the fit covers the sweep, travel up to this fraction of L0: beyond it the grains pushed
#: ahead jam against the floor and stop the impactor within a few mm, which neither closed
#: form describes (measured at paper scale: v/v0 drops from ~0.4 to 0 past x ~ 0.92 L0)
SWEEP_FRACTION = 0.85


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
        L0_mm = value(m, "column_length_mm")
        if L0_mm is not None:
            keep = x <= SWEEP_FRACTION * L0_mm * 1e-3
            x, v = x[keep], v[keep]
        row = {"v0_m_s": v0, "n_points": int(x.size),
               "L0_mm": L0_mm,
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
            f"over the sweep, x <= {SWEEP_FRACTION:g} L0 (further down the grains pushed "
            "ahead jam against the floor and stop the impactor within a few mm; metrics "
            "speed_vs_penetration; theory.fit_decay_length), with the RMS speed residual. A column "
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
