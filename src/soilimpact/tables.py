"""Tables of the study, written as CSV (for machines) with a Markdown twin (for people)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import pandas as pd

from soilimpact import code_version, theory
from soilimpact.atomic import atomic_write

_V0_FORMAT = {"v0_m_s": "{:g}"}


def markdown_table(frame: pd.DataFrame, float_format: str = "{:.3f}", formats: Mapping[str, str] | None = None) -> str:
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

    The CSV is the output contract (STUDY §5): columns group, v0_m_s, eps1, d0_over_d,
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
        "bare numbers (paper §2.3). This is the paper's Table 1; eps1 is |eps1|, positive = compression.\n\n"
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
