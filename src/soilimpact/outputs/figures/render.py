"""What every figure of the study shares: a bare Figure, saving it, and small text helpers.

Figures are built as bare ``matplotlib.figure.Figure`` objects rendered by the Agg (png)
and pdf canvases: no pyplot, so no global figure registry, no display and no backend
switch at import time. Every file goes through atomic_write, so a killed job never leaves
a truncated figure. Every figure function of this package returns its Figure after
writing it, so that the tests can check its layout (soilimpact.outputs.layout).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from soilimpact.analysis.results import value
from soilimpact.stages.atomic import atomic_write

# PDF without a creation date, so the same inputs give the same bytes
_PDF_METADATA = {"CreationDate": None}


def settle_layout(fig, max_passes: int = 4) -> None:
    """Run the figure's layout engine until the axes stop moving (constrained layout of
    nested subfigures needs two or three passes; the first draw alone can leave titles
    overlapping), so that the saved files show the layout the figure settles to."""
    def positions():
        return [tuple(np.round(ax.get_position().bounds, 6)) for ax in fig.get_axes()]

    before = positions()
    for _ in range(max_passes):
        fig.draw_without_rendering()
        now = positions()
        if now == before:
            break
        before = now


def save_figure(fig, png_path, pdf_path, dpi: int = 200) -> None:
    """Write `fig` as png and pdf, each atomically, once its layout has settled (at the
    png's resolution)."""
    own = fig.dpi
    fig.set_dpi(dpi)
    try:
        settle_layout(fig)
    finally:
        fig.set_dpi(own)
    with atomic_write(png_path, "wb") as handle:
        fig.savefig(handle, format="png", dpi=dpi)
    with atomic_write(pdf_path, "wb") as handle:
        fig.savefig(handle, format="pdf", metadata=_PDF_METADATA)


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
