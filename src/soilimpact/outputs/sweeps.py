"""Tables of the variant runs (issue 8; soilimpact.stages.variants).

* ``sensitivity_frame``: how far each sensitivity overlay moves eps1 and d0/d from the
  study, per velocity.
* ``inverse_frame``: the misfit of each (bond strength, friction) point of the inverse
  sweep against the paper's Table 1 (its figure: soilimpact.outputs.figures.inverse).

Measures. The paper's measures are eps1 and d0/d at the impactor's zero-velocity instant.
A run that stopped at ``impact.max_time_s`` with the impactor still moving has none; it
has the values at the end of the run (``*_at_end``: a lower bound of eps1 and an upper
bound of d0/d at zero velocity). Both are tabulated, each with its own differences, and
a misfit is only called a misfit when every velocity has the paper's measure.
"""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from soilimpact.analysis.results import by_velocity, load_metrics, note, value
from soilimpact.outputs.tables import markdown_table
from soilimpact.stages.atomic import atomic_write

#: a sweep point "comes close" to Table 1 when its RMS misfit is below this (eps1 and d0/d
#: are both of order 0.3-0.7 in Table 1, so 0.05 is ~10 %)
CLOSE_MISFIT = 0.05
MEASURES = ("eps1", "d0_over_d", "eps1_at_end", "d0_over_d_at_end")


def metrics_by_variant(names: Sequence[str], files: Sequence, n_velocities: int) -> dict:
    """name -> its metrics dicts, from the rule's flat input list (``n_velocities`` files
    per variant, in the order of ``names``)."""
    files = list(files)
    return {n: load_metrics(files[i * n_velocities:(i + 1) * n_velocities])
            for i, n in enumerate(names)}


def _by_v(metrics_list) -> dict[float, dict]:
    return {v: ms[0] for v, ms in by_velocity(metrics_list)}


def _nan(x):
    return float("nan") if x is None else float(x)


def sensitivity_frame(base_metrics: Sequence[dict], variants: Mapping[str, dict],
                      variant_metrics: Mapping[str, Sequence[dict]]) -> pd.DataFrame:
    """One row per (overlay, velocity): the study's and the overlay's eps1 and d0/d (at
    zero velocity and at the end), and their differences overlay - study."""
    base = _by_v(base_metrics)
    rows = []
    for name, info in variants.items():
        mine = _by_v(variant_metrics[name])
        for v0 in sorted(base):
            b, m = base[v0], mine.get(v0, {})
            row = {"overlay": info.get("overlay_name", name), "description": info["description"],
                   "v0_m_s": v0, "stop_reason_study": b.get("stop_reason"),
                   "stop_reason_overlay": m.get("stop_reason")}
            for key in MEASURES:
                xb, xm = value(b, key), value(m, key)
                row[f"{key}_study"] = _nan(xb)
                row[f"{key}_overlay"] = _nan(xm)
                row[f"{key}_change"] = _nan(xm) - _nan(xb)
            row["splashed_mass_fraction_study"] = _nan(value(b, "splashed_mass_fraction"))
            row["splashed_mass_fraction_overlay"] = _nan(value(m, "splashed_mass_fraction"))
            row["n_bonds_start_overlay"] = m.get("n_bonds_start")
            row["note_overlay"] = (note(m, "eps1") if value(m, "eps1") is None else "")
            rows.append(row)
    return pd.DataFrame(rows)


def write_sensitivity(csv_path, md_path, frame: pd.DataFrame, code_version: str) -> None:
    with atomic_write(csv_path) as fh:
        frame.to_csv(fh, index=False, float_format="%.6g", lineterminator="\n")
    cols = ["overlay", "v0_m_s", "stop_reason_overlay", "eps1_overlay", "eps1_change",
            "eps1_at_end_study", "eps1_at_end_overlay", "eps1_at_end_change",
            "d0_over_d_overlay", "d0_over_d_change", "d0_over_d_at_end_study",
            "d0_over_d_at_end_overlay", "d0_over_d_at_end_change",
            "splashed_mass_fraction_overlay", "n_bonds_start_overlay"]
    show = frame[cols].astype(object).where(frame[cols].notna(), "n/a")
    descriptions = frame.drop_duplicates("overlay")[["overlay", "description"]]
    summary = []
    for overlay, g in frame.groupby("overlay", sort=False):
        for key in ("eps1", "eps1_at_end", "d0_over_d", "d0_over_d_at_end"):
            ch = g[f"{key}_change"].to_numpy(float)
            if np.isfinite(ch).any():
                summary.append({"overlay": overlay, "measure": key,
                                "largest |change|": float(np.nanmax(np.abs(ch))),
                                "at v0 (m/s)": float(
                                    g["v0_m_s"].to_numpy()[np.nanargmax(np.abs(ch))])})
    text = ["# Sensitivity of the DEM result to the ambiguous readings of docs/study.md §2\n",
            "Each overlay (config/overlays/<name>.yaml) changes one reading of the paper's "
            "parameters and reruns packing and impacts; changes are overlay - study. "
            "`eps1`, `d0_over_d`: at the impactor's zero-velocity instant (the paper's "
            "measure; n/a when the run stopped at impact.max_time_s with the impactor still "
            "moving); `*_at_end`: at the end of the run.\n",
            "## Overlays\n", markdown_table(descriptions),
            "## Largest change per overlay\n",
            markdown_table(pd.DataFrame(summary)) if summary else "No measure is defined for "
            "both the study and an overlay.\n",
            "## Per velocity\n", markdown_table(show, float_format="{:.4f}",
                                                formats={"v0_m_s": "{:g}"}),
            f"\nWritten by soilimpact {code_version}.\n"]
    with atomic_write(md_path) as fh:
        fh.write("\n".join(text))


def inverse_frame(variants: Mapping[str, dict], variant_metrics: Mapping[str, Sequence[dict]],
                  table1: pd.DataFrame) -> pd.DataFrame:
    """One row per sweep point: eps1 and d0/d per velocity against Table 1 (paper
    convention), and the RMS misfits (see module doc)."""
    ref = {float(r.v0_m_s): (float(r.eps1), float(r.d0_over_d)) for r in table1.itertuples()}
    rows = []
    for name, info in variants.items():
        mine = _by_v(variant_metrics[name])
        row = {"point": name, "cb_tenf_N": info["cb_tenf_N"], "fric": info["fric"]}
        sq = {"eps1": [], "d0_over_d": [], "eps1_at_end": [], "d0_over_d_at_end": []}
        complete = True
        for v0 in sorted(mine):
            m = mine[v0]
            e_ref, d_ref = ref.get(v0, (math.nan, math.nan))
            for key, r in (("eps1", e_ref), ("d0_over_d", d_ref), ("eps1_at_end", e_ref),
                           ("d0_over_d_at_end", d_ref)):
                x = value(m, key)
                row[f"{key}_v{v0:g}"] = _nan(x)
                if x is None:
                    if key in ("eps1", "d0_over_d"):
                        complete = False
                else:
                    sq[key].append((x - r) ** 2)
            row[f"stop_v{v0:g}"] = m.get("stop_reason")
        n = len(mine)
        for key in sq:
            row[f"rms_{key}"] = (math.sqrt(np.mean(sq[key])) if len(sq[key]) == n and n
                                 else float("nan"))
        row["misfit"] = (math.sqrt((row["rms_eps1"] ** 2 + row["rms_d0_over_d"] ** 2) / 2)
                         if complete else float("nan"))
        row["misfit_at_end"] = math.sqrt((row["rms_eps1_at_end"] ** 2
                                          + row["rms_d0_over_d_at_end"] ** 2) / 2)
        row["complete"] = complete
        rows.append(row)
    return pd.DataFrame(rows)


def inverse_verdict(frame: pd.DataFrame) -> str:
    """One plain sentence on the sweep's best point."""
    ok = frame[np.isfinite(frame["misfit"])]
    if ok.empty:
        best = (frame.loc[frame["misfit_at_end"].idxmin()]
                if frame["misfit_at_end"].notna().any() else None)
        tail = ("" if best is None else
                f" At the end of the runs, the closest point is cb_tenf = {best.cb_tenf_N:g} N, "
                f"fric = {best.fric:g} (RMS misfit {best.misfit_at_end:.3f}), which is not the "
                "paper's measure.")
        return ("No point of the sweep has eps1 and d0/d at the zero-velocity instant at every "
                "velocity (the impactor did not stop within impact.max_time_s), so no point "
                "reproduces Table 1." + tail)
    best = ok.loc[ok["misfit"].idxmin()]
    close = best.misfit < CLOSE_MISFIT
    return (f"The closest point is cb_tenf = {best.cb_tenf_N:g} N, fric = {best.fric:g}, with an "
            f"RMS misfit of {best.misfit:.3f} against Table 1 (eps1 {best.rms_eps1:.3f}, d0/d "
            f"{best.rms_d0_over_d:.3f}); "
            + (f"it comes close (below {CLOSE_MISFIT:.2f})." if close else
               f"no point in the range comes close (all above {CLOSE_MISFIT:.2f})."))


def write_inverse(csv_path, md_path, frame: pd.DataFrame, code_version: str) -> str:
    verdict = inverse_verdict(frame)
    with atomic_write(csv_path) as fh:
        frame.to_csv(fh, index=False, float_format="%.6g", lineterminator="\n")
    cols = ["cb_tenf_N", "fric", "complete", "rms_eps1", "rms_d0_over_d", "misfit",
            "rms_eps1_at_end", "rms_d0_over_d_at_end", "misfit_at_end"]
    show = frame[cols].astype(object).where(frame[cols].notna(), "n/a")
    text = ["# Inverse sweep: which DEM material comes closest to Table 1?\n",
            "Each point reruns packing and impacts with the bond tensile strength cb_tenf and "
            "ball-ball friction fric shown; misfit = sqrt((RMS_eps1^2 + RMS_d0/d^2)/2) over "
            "the velocities against the paper's Table 1 (paper convention), using the "
            "paper's measures at the impactor's zero-velocity instant (n/a unless every "
            "velocity has them); `*_at_end`: the same with the values at the end of the run.\n",
            f"**Verdict.** {verdict}\n", markdown_table(show, float_format="{:.4f}"),
            f"\nWritten by soilimpact {code_version}.\n"]
    with atomic_write(md_path) as fh:
        fh.write("\n".join(text))
    return verdict
