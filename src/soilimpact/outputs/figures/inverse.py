"""The figure of the inverse sweep (issue 8): misfit against bond strength, and eps1(v0)
of every sweep point against Table 1 (its table: soilimpact.outputs.sweeps)."""
from __future__ import annotations

import textwrap
from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from soilimpact.analysis.results import value
from soilimpact.outputs.figures.render import new_figure, save_figure
from soilimpact.outputs.sweeps import CLOSE_MISFIT, _by_v, _nan, inverse_verdict


def plot_inverse(frame: pd.DataFrame, variant_metrics: Mapping[str, Sequence[dict]],
                 table1: pd.DataFrame, png_path, pdf_path):
    """Left: misfit against cb_tenf, one line per friction (zero velocity: filled; end of
    run: open). Right: eps1(v0) of every point against Table 1. Legends below the panels,
    the verdict (inverse_verdict) in the title. Returns the Figure."""
    fig = new_figure((11, 6.4))
    ax_m, ax_e = fig.subplots(1, 2)
    for k, (fric, g) in enumerate(frame.groupby("fric")):
        g = g.sort_values("cb_tenf_N")
        c = f"C{k}"
        ax_m.plot(g["cb_tenf_N"], g["misfit"], "o-", color=c, label=f"fric {fric:g}, zero velocity")
        ax_m.plot(g["cb_tenf_N"], g["misfit_at_end"], "o:", color=c, mfc="white",
                  label=f"fric {fric:g}, end of run")
    ax_m.axhline(CLOSE_MISFIT, color="0.5", ls="--", lw=0.8, label=f"'close': {CLOSE_MISFIT:g}")
    ax_m.set_xscale("log")
    ax_m.set_xlabel("bond tensile strength cb_tenf (N)")
    ax_m.set_ylabel("RMS misfit against Table 1 (–)")
    ax_m.set_title("(a) misfit of each sweep point", fontsize=10, loc="left")
    ax_m.grid(alpha=0.3)
    ax_m.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2,
                frameon=False)
    ax_e.plot(table1["v0_m_s"], table1["eps1"], "k-", lw=2, label="Table 1 (paper)")
    n_lines = 1
    for k, row in enumerate(frame.itertuples()):
        ms = _by_v(variant_metrics[row.point])
        v = sorted(ms)
        for key, ls, mfc in (("eps1", "-", None), ("eps1_at_end", ":", "white")):
            y = [_nan(value(ms[x], key)) for x in v]
            if np.isfinite(y).any():
                n_lines += 1
                ax_e.plot(v, y, ls, marker="o", ms=4, color=f"C{k % 10}", mfc=mfc, lw=0.8,
                          label=f"T {row.cb_tenf_N:g} N, f {row.fric:g}"
                          + (" (end)" if key.endswith("end") else ""))
    ax_e.set_xlabel("impact velocity v₀ (m/s)")
    ax_e.set_ylabel("axial plastic strain |ε₁| (–)")
    ax_e.set_title("(b) |ε₁| of each sweep point against Table 1", fontsize=10, loc="left")
    ax_e.grid(alpha=0.3)
    ax_e.legend(fontsize=6, loc="upper center", bbox_to_anchor=(0.5, -0.14),
                ncol=min(4, max(1, n_lines)), frameon=False)
    fig.suptitle("Inverse sweep: DEM materials against the paper's Table 1\n"
                 + "\n".join(textwrap.wrap(inverse_verdict(frame), 150)), fontsize=8)
    save_figure(fig, png_path, pdf_path)
    return fig
