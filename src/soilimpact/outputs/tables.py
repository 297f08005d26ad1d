"""Tables of the study, written as CSV (for machines) with a Markdown twin (for people).

Table 1 (theory), the comparison of theory and DEM (``write_comparison``) and the claims
table (``write_claims``; the verdicts come from soilimpact.analysis.claims). The last two also get
an HTML twin, which is what the Snakemake report shows inline.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from html import escape

import numpy as np
import pandas as pd

from soilimpact import code_version
from soilimpact.analysis import theory
from soilimpact.analysis.results import by_velocity, ensemble, note, value
from soilimpact.stages.atomic import atomic_write

_V0_FORMAT = {"v0_m_s": "{:g}"}


def markdown_table(frame: pd.DataFrame, float_format: str = "{:.3f}",
                   formats: Mapping[str, str] | None = None) -> str:
    """A GitHub-flavoured Markdown table (pandas' to_markdown needs `tabulate`).

    Floats use `float_format` unless `formats` gives one for their column.
    """
    formats = {column: (formats or {}).get(column, float_format) for column in frame.columns}

    def cell(column: str, value) -> str:
        return formats[column].format(value) if isinstance(value, float) else str(value)

    header = "| " + " | ".join(frame.columns) + " |"
    rule = "|" + "|".join("---" for _ in frame.columns) + "|"
    body = [
        "| " + " | ".join(cell(column, v) for column, v in zip(frame.columns, row)) + " |"
        for row in frame.itertuples(index=False)
    ]
    return "\n".join([header, rule, *body]) + "\n"


def write_table1(
    csv_path,
    md_path,
    paper: Mapping[str, float],
    si: Mapping[str, float],
    velocities_m_s: Sequence[float],
) -> pd.DataFrame:
    """Paper Table 1 (Eqs. 12, 17 in the paper convention) as CSV and Markdown.

    The CSV is the output contract (docs/study.md §5): columns group, v0_m_s, eps1, d0_over_d,
    paper convention, |eps1| positive, full precision. The Markdown twin rounds to the
    paper's three decimals and adds the same equations in consistent SI, labelled as such.
    Returns the paper-convention table.
    """
    table = theory.table1(paper["a"], paper["b"], paper["rho"], velocities_m_s, "paper")
    table_si = theory.table1(si["a"], si["b"], si["rho"], velocities_m_s, "si")
    with atomic_write(csv_path) as handle:
        table.to_csv(handle, index=False, float_format="%.10g", lineterminator="\n")
    text = (
        "# Table 1: deformation of the soil column (theory, Eqs. 12 and 17)\n\n"
        f"Paper convention: a = {paper['a']:g}, b = {paper['b']:g}, rho = {paper['rho']:g} used as "
        "bare numbers (paper §2.3). This is the paper's Table 1; eps1 is |eps1|, positive = "
        "compression.\n\n"
        + markdown_table(table, formats=_V0_FORMAT)
        + "\nThe same equations in consistent SI (not the paper's table): "
        f"a = {si['a']:.3g} 1/Pa, b = {si['b']:.3g} 1/Pa, rho = {si['rho']:g} kg/m^3 "
        "(see README, unit audit).\n\n"
        + markdown_table(table_si, float_format="{:.4f}", formats=_V0_FORMAT)
        + f"\nWritten by soilimpact {code_version()}.\n"
    )
    with atomic_write(md_path) as handle:
        handle.write(text)
    return table


# ------------------------------------------------------------------ theory against DEM
#: DEM metrics the comparison uses, with the label under which a null one is reported.
_DEM_KEYS = {
    "eps1": "DEM eps1 (zero-velocity instant)",
    "eps1_residual": "DEM eps1 (residual)",
    "axial_deformation_mm": "DEM axial deformation (zero-velocity instant)",
    "axial_deformation_residual_mm": "DEM axial deformation (residual)",
    "d0_over_d": "DEM d0/d (zero-velocity instant)",
    "d0_over_d_residual": "DEM d0/d (residual)",
    "d_mm": "DEM end diameter d (zero-velocity instant)",
}

#: Column meanings of tables/comparison.csv (also written below the Markdown twin).
COMPARISON_COLUMNS = {
    "v0_m_s": "impact velocity, m/s",
    "L0_mm": "initial column length used for eps1 -> mm (DEM column_length_mm, else config "
             "column.length_mm)",
    "eps1_theory_paper": "Eq. 12, paper convention (|eps1|, positive = compression)",
    "eps1_theory_si": "Eq. 12, consistent SI",
    "eps1_dem": "DEM eps1 at the impactor's zero-velocity instant (the paper's end of impact)",
    "eps1_dem_residual": "DEM eps1 in the residual state (impactor separated, column at rest)",
    "eps1_diff_paper": "eps1_dem - eps1_theory_paper",
    "eps1_diff_si": "eps1_dem - eps1_theory_si",
    "axial_theory_paper_mm": "eps1_theory_paper * L0, mm",
    "axial_theory_si_mm": "eps1_theory_si * L0, mm",
    "axial_dem_mm": "DEM axial deformation L0 - L at the zero-velocity instant, mm",
    "axial_dem_residual_mm": "DEM axial deformation in the residual state, mm",
    "axial_diff_paper_mm": "axial_dem_mm - axial_theory_paper_mm (the paper's 4.2 mm at 2 m/s "
                           "is this gap)",
    "axial_diff_si_mm": "axial_dem_mm - axial_theory_si_mm",
    "d0_over_d_theory_paper": "Eq. 17, paper convention",
    "d0_over_d_theory_si": "Eq. 17, consistent SI",
    "d0_over_d_dem": "DEM d0/d at the zero-velocity instant",
    "d0_over_d_dem_residual": "DEM d0/d in the residual state",
    "d0_over_d_diff_paper": "d0_over_d_dem - d0_over_d_theory_paper",
    "d0_over_d_diff_si": "d0_over_d_dem - d0_over_d_theory_si",
    "d0_mm": "DEM initial end diameter d0, mm",
    "d_dem_mm": "DEM end diameter d at the zero-velocity instant, mm",
    "d_theory_paper_mm": "d0_mm / d0_over_d_theory_paper, mm",
    "d_theory_si_mm": "d0_mm / d0_over_d_theory_si, mm",
    "n_splashed": "DEM balls outside the main cluster, final state",
    "splashed_mass_fraction": "their mass / column mass",
    "n_replicates": "packings (replicates) run at this velocity; DEM values are their mean",
    "eps1_dem_std": "sample standard deviation of eps1_dem over the replicates",
    "d0_over_d_dem_std": "sample standard deviation of d0_over_d_dem over the replicates",
    "eps1_dem_at_end": "DEM eps1 at the end of a run stopped at impact.max_time_s with the "
                       "impactor still moving down (a lower bound of eps1 at zero velocity)",
    "eps1_dem_at_end_std": "its standard deviation over the replicates",
    "d0_over_d_dem_at_end": "DEM d0/d at the end of such a run (an upper bound of d0/d at zero "
                            "velocity)",
    "d0_over_d_dem_at_end_std": "its standard deviation over the replicates",
    "eps1_theory_calibrated": "Eq. 12, consistent SI, with a, b measured on the DEM material "
                              "(calibration/duncan_chang.json)",
    "eps1_diff_calibrated": "eps1_dem - eps1_theory_calibrated",
    "axial_theory_calibrated_mm": "eps1_theory_calibrated * L0, mm",
    "d0_over_d_theory_calibrated": "Eq. 17, consistent SI, calibrated a, b",
    "d0_over_d_diff_calibrated": "d0_over_d_dem - d0_over_d_theory_calibrated",
}


def _num(x):
    return float("nan") if x is None else float(x)


def comparison_frame(metrics_list: Sequence[Mapping], paper: Mapping[str, float],
                     si: Mapping[str, float], length_mm: float,
                     calibrated: Mapping[str, float] | None = None) -> pd.DataFrame:
    """Theory (both conventions, and with the calibrated a, b) against the DEM, one row per
    velocity (COMPARISON_COLUMNS).

    metrics_list: metrics.json dicts (results.load_metrics) of every replicate; the DEM
    values of a velocity are the mean over the replicates where they are defined, with
    their standard deviation. A null DEM value gives NaN and so do the differences built
    on it. length_mm: the config's column length, the L0 of a velocity whose metrics carry
    no ``column_length_mm``. calibrated: {"a", "b", "rho"} in SI, or None (NaN columns).
    """
    rows = []
    for v0, ms in by_velocity(metrics_list):
        L0 = ensemble(ms, "column_length_mm")[0] or float(length_mm)
        conventions = [("paper", paper, "paper"), ("si", si, "si")]
        if calibrated is not None:
            conventions.append(("calibrated", calibrated, "si"))
        th = {name: (theory.axial_strain(v0, p["a"], p["b"], p["rho"], c),
                     theory.end_diameter_ratio(v0, p["a"], p["b"], p["rho"], c))
              for name, p, c in conventions}
        th.setdefault("calibrated", (float("nan"), float("nan")))
        stats = {k: ensemble(ms, k) for k in (*_DEM_KEYS, "eps1_at_end", "d0_over_d_at_end",
                                               "d0_mm", "n_splashed", "splashed_mass_fraction")}
        dem = {k: _num(mean) for k, (mean, _, _) in stats.items()}
        std = {k: _num(sd) for k, (_, sd, _) in stats.items()}
        d0 = dem["d0_mm"]
        n_spl = stats["n_splashed"][0]
        rows.append({
            "v0_m_s": v0, "L0_mm": L0,
            "eps1_theory_paper": th["paper"][0], "eps1_theory_si": th["si"][0],
            "eps1_dem": dem["eps1"], "eps1_dem_residual": dem["eps1_residual"],
            "eps1_diff_paper": dem["eps1"] - th["paper"][0],
            "eps1_diff_si": dem["eps1"] - th["si"][0],
            "axial_theory_paper_mm": th["paper"][0] * L0, "axial_theory_si_mm": th["si"][0] * L0,
            "axial_dem_mm": dem["axial_deformation_mm"],
            "axial_dem_residual_mm": dem["axial_deformation_residual_mm"],
            "axial_diff_paper_mm": dem["axial_deformation_mm"] - th["paper"][0] * L0,
            "axial_diff_si_mm": dem["axial_deformation_mm"] - th["si"][0] * L0,
            "d0_over_d_theory_paper": th["paper"][1], "d0_over_d_theory_si": th["si"][1],
            "d0_over_d_dem": dem["d0_over_d"], "d0_over_d_dem_residual": dem["d0_over_d_residual"],
            "d0_over_d_diff_paper": dem["d0_over_d"] - th["paper"][1],
            "d0_over_d_diff_si": dem["d0_over_d"] - th["si"][1],
            "d0_mm": d0, "d_dem_mm": dem["d_mm"],
            "d_theory_paper_mm": d0 / th["paper"][1], "d_theory_si_mm": d0 / th["si"][1],
            "n_splashed": pd.NA if n_spl is None else int(round(n_spl)),
            "splashed_mass_fraction": dem["splashed_mass_fraction"],
            "n_replicates": len(ms),
            "eps1_dem_std": std["eps1"], "d0_over_d_dem_std": std["d0_over_d"],
            "eps1_dem_at_end": dem["eps1_at_end"], "eps1_dem_at_end_std": std["eps1_at_end"],
            "d0_over_d_dem_at_end": dem["d0_over_d_at_end"],
            "d0_over_d_dem_at_end_std": std["d0_over_d_at_end"],
            "eps1_theory_calibrated": th["calibrated"][0],
            "eps1_diff_calibrated": dem["eps1"] - th["calibrated"][0],
            "axial_theory_calibrated_mm": th["calibrated"][0] * L0,
            "d0_over_d_theory_calibrated": th["calibrated"][1],
            "d0_over_d_diff_calibrated": dem["d0_over_d"] - th["calibrated"][1],
        })
    frame = pd.DataFrame(rows, columns=list(COMPARISON_COLUMNS))
    frame["n_splashed"] = frame["n_splashed"].astype("Int64")
    return frame


def undefined_notes(metrics_list: Sequence[Mapping],
                    keys: Mapping[str, str] = _DEM_KEYS) -> list[str]:
    """One line per null DEM value: velocity, what, and the metrics' reason."""
    lines = [f"v0 = {m['v0_m_s']:g} m/s: {label} undefined: {note(m, key)}"
             for m in metrics_list for key, label in keys.items() if value(m, key) is None]
    return list(dict.fromkeys(lines))     # one line per reason, whatever the replicates


def check_table1(table1: pd.DataFrame, paper: Mapping[str, float]) -> None:
    """The theory/table1.csv given as input agrees with Eq. 12/17 at these parameters."""
    v0 = table1["v0_m_s"].to_numpy(float)
    eps = theory.axial_strain(v0, paper["a"], paper["b"], paper["rho"], "paper")
    ratio = theory.end_diameter_ratio(v0, paper["a"], paper["b"], paper["rho"], "paper")
    if not (np.allclose(eps, table1["eps1"], rtol=1e-8)
            and np.allclose(ratio, table1["d0_over_d"], rtol=1e-8)):
        raise ValueError("theory/table1.csv disagrees with Eqs. 12/17 at the configured paper "
                         "parameters: the table is stale, rerun rule theory_table")


_COMPARISON_SECTIONS = (
    ("Axial plastic strain |eps1| (Eq. 12)",
     ["v0_m_s", "eps1_theory_paper", "eps1_theory_si", "eps1_theory_calibrated", "n_replicates",
      "eps1_dem", "eps1_dem_std", "eps1_dem_residual", "eps1_dem_at_end", "eps1_dem_at_end_std",
      "eps1_diff_paper", "eps1_diff_si", "eps1_diff_calibrated"]),
    ("Axial deformation in mm (theory: eps1 * L0; the paper quotes a 4.2 mm gap at 2 m/s)",
     ["v0_m_s", "L0_mm", "axial_theory_paper_mm", "axial_theory_si_mm",
      "axial_theory_calibrated_mm", "axial_dem_mm",
      "axial_dem_residual_mm", "axial_diff_paper_mm", "axial_diff_si_mm"]),
    ("End diameter ratio d0/d (Eq. 17)",
     ["v0_m_s", "d0_over_d_theory_paper", "d0_over_d_theory_si", "d0_over_d_theory_calibrated",
      "d0_over_d_dem", "d0_over_d_dem_std", "d0_over_d_dem_residual", "d0_over_d_dem_at_end",
      "d0_over_d_dem_at_end_std", "d0_over_d_diff_paper", "d0_over_d_diff_si",
      "d0_over_d_diff_calibrated", "d0_mm",
      "d_dem_mm", "d_theory_paper_mm", "d_theory_si_mm", "n_splashed", "splashed_mass_fraction"]),
)

_COMPARISON_FORMATS = {"v0_m_s": "{:g}", "n_replicates": "{:d}", "L0_mm": "{:.2f}",
                       "d0_mm": "{:.2f}", "d_dem_mm": "{:.2f}", "d_theory_paper_mm": "{:.2f}",
                       "d_theory_si_mm": "{:.2f}"}


def _display(frame: pd.DataFrame) -> pd.DataFrame:
    """NaN / NA as 'n/a' (undefined), everything else untouched for markdown_table."""
    return frame.astype(object).where(frame.notna(), "n/a")


def write_comparison(csv_path, md_path, html_path, metrics_list, paper, si, length_mm,
                     table1: pd.DataFrame | None = None,
                     calibrated: Mapping[str, float] | None = None,
                     calibrated_note: str | None = None) -> pd.DataFrame:
    """tables/comparison.csv (+ .md and .html twins): theory against DEM per velocity.

    CSV: COMPARISON_COLUMNS, full precision, undefined values empty. The Markdown and HTML
    twins split it into the axial-strain, axial-mm and lateral tables, list every undefined
    DEM value with its reason and define the columns. ``table1`` (theory/table1.csv), if
    given, is checked against the equations first.
    """
    if table1 is not None:
        check_table1(table1, paper)
    frame = comparison_frame(metrics_list, paper, si, length_mm, calibrated)
    with atomic_write(csv_path) as handle:
        frame.to_csv(handle, index=False, float_format="%.10g", lineterminator="\n")
    notes = undefined_notes(metrics_list)
    intro = (f"DEM against the Duncan-Chang theory in both readings of its units: paper "
             f"convention (a = {paper['a']:g}, b = {paper['b']:g}, rho = {paper['rho']:g} as bare "
             "numbers) and "
             f"consistent SI (a = {si['a']:.3g} 1/Pa, b = {si['b']:.3g} 1/Pa, rho = {si['rho']:g} "
             "kg/m^3), and in SI with a, b measured on the DEM material by virtual compression "
             + (f"tests (a = {calibrated['a']:.3g} 1/Pa, b = {calibrated['b']:.3g} 1/Pa, rho = "
                f"{calibrated['rho']:g} kg/m^3)" if calibrated is not None else
                f"tests (none: {calibrated_note or 'no calibration given'})")
             + ". DEM values are means over the replicates (packing seeds), with their sample "
             "standard deviation. Differences are DEM - theory at the impactor's zero-velocity "
             "instant; n/a = undefined (reason below).")
    md = ["# Theory against DEM, per impact velocity\n", intro + "\n"]
    html = [f"<h1>Theory against DEM, per impact velocity</h1><p>{escape(intro)}</p>"]
    for title, cols in _COMPARISON_SECTIONS:
        part = _display(frame[cols])
        md += [f"## {title}\n",
               markdown_table(part, float_format="{:.4f}", formats=_COMPARISON_FORMATS)]
        html += [f"<h2>{escape(title)}</h2>", _html_table(part, _COMPARISON_FORMATS, "{:.4f}")]
    md.append("## Undefined values\n")
    md.append("\n".join(f"* {line}" for line in notes) + "\n" if notes else "None.\n")
    html.append("<h2>Undefined values</h2>")
    html.append("<ul>" + "".join(f"<li>{escape(line)}</li>" for line in notes) + "</ul>"
                if notes else "<p>None.</p>")
    md.append("## Columns\n")
    md.append("\n".join(f"* `{k}`: {v}" for k, v in COMPARISON_COLUMNS.items()) + "\n")
    html.append("<h2>Columns</h2><ul>" + "".join(
        f"<li><code>{k}</code>: {escape(v)}</li>" for k, v in COMPARISON_COLUMNS.items()) + "</ul>")
    footer = f"Written by soilimpact {code_version()}."
    with atomic_write(md_path) as handle:
        handle.write("\n".join(md) + f"\n{footer}\n")
    with atomic_write(html_path) as handle:
        handle.write(_html_page("Theory against DEM", "\n".join(html)
                                + f"<p><small>{escape(footer)}</small></p>"))
    return frame


# ----------------------------------------------------------------------------- claims
def write_claims(csv_path, md_path, html_path, claims: pd.DataFrame) -> pd.DataFrame:
    """tables/claims.csv (+ .md, .html): one row per claim (soilimpact.analysis.claims.evaluate)."""
    with atomic_write(csv_path) as handle:
        claims.to_csv(handle, index=False, lineterminator="\n")
    counts = claims["holds"].value_counts()
    summary = ", ".join(f"{counts.get(k, 0)} {k}" for k in ("yes", "no", "undefined"))
    intro = ("The paper's claims (Jianqiu et al. 2024, §4-5; docs/study.md §6) checked on the "
             f"DEM metrics, each by the rule stated with it. Verdicts: {summary}.")
    cols = ["claim_id", "claim", "holds", "measured", "rule", "note"]
    text = ("# Claims of the paper against the DEM\n\n" + intro + "\n\n"
            + markdown_table(claims[cols].fillna(""))
            + f"\nWritten by soilimpact {code_version()}.\n")
    with atomic_write(md_path) as handle:
        handle.write(text)
    body = (f"<h1>Claims of the paper against the DEM</h1><p>{escape(intro)}</p>"
            + _html_table(claims[cols].fillna(""), {}, "{}", verdicts=True)
            + f"<p><small>Written by soilimpact {escape(code_version())}.</small></p>")
    with atomic_write(html_path) as handle:
        handle.write(_html_page("Claims", body))
    return claims


# ------------------------------------------------------------------------------- HTML
_CSS = """body{font-family:sans-serif;font-size:14px;margin:1em}
table{border-collapse:collapse;margin:0.5em 0 1.5em}
th,td{border:1px solid #bbb;padding:3px 6px;vertical-align:top}
th{background:#eee}td.num{text-align:right;font-family:monospace}
td.yes{background:#d4f4d4}td.no{background:#f8d0d0}td.undefined{background:#eee}"""


def _html_page(title: str, body: str) -> str:
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{escape(title)}</title>"
            f"<style>{_CSS}</style></head><body>{body}</body></html>\n")


def _html_table(frame: pd.DataFrame, formats: Mapping[str, str], float_format: str,
                verdicts: bool = False) -> str:
    """A plain HTML table; numbers right-aligned; with ``verdicts``, the holds cell coloured."""
    head = "".join(f"<th>{escape(str(c))}</th>" for c in frame.columns)
    rows = []
    for row in frame.itertuples(index=False):
        cells = []
        for column, v in zip(frame.columns, row):
            if isinstance(v, float):
                text = formats.get(column, float_format).format(v)
                cells.append(f"<td class='num'>{escape(text)}</td>")
            elif verdicts and column == "holds":
                cells.append(f"<td class='{escape(str(v))}'><b>{escape(str(v))}</b></td>")
            else:
                cells.append(f"<td>{escape(str(v))}</td>")
        rows.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><tr>{head}</tr>{''.join(rows)}</table>"
