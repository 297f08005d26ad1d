"""Figures of the material calibration (issue 30): convergence, misfit landscape, the
Morris screening's bars and the confirmation at the study's scale (like Fig. 5)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import matplotlib.tri as mtri
import numpy as np
import pandas as pd
from matplotlib.ticker import MaxNLocator

from soilimpact.analysis.misfit import CLOSE_MISFIT
from soilimpact.outputs.figures.render import new_figure, save_figure


def plot_convergence(history: pd.DataFrame, penalty: float, png_path, pdf_path):
    """Misfit per evaluation (penalised ones as crosses at the penalty) and the running
    best, rounds shaded alternately."""
    fig = new_figure((7.5, 4.2))
    ax = fig.subplots()
    x = history["evaluation"].to_numpy()
    ok = (history["status"] == "ok").to_numpy()
    for r, g in history.groupby("round"):
        if r % 2:
            ax.axvspan(g["evaluation"].min() - 0.5, g["evaluation"].max() + 0.5, color="0.93", lw=0)
    ax.plot(x[ok], history["misfit"][ok], "o", color="C0", ms=5, label="misfit of an evaluation")
    if (~ok).any():
        ax.plot(
            x[~ok],
            history["misfit"][~ok],
            "x",
            color="C3",
            ms=6,
            label=f"no zero-velocity measure: penalty {penalty:g}",
        )
    ax.step(x, history["running_best"], where="post", color="k", lw=1.5, label="running best")
    ax.axhline(CLOSE_MISFIT, color="0.4", ls="--", lw=0.8, label=f"close: {CLOSE_MISFIT:g}")
    ax.set_xlim(x.min() - 0.5, x.max() + 0.5)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    top = float(history["misfit"].max())
    ax.set_ylim(0.0, 1.08 * max(top, CLOSE_MISFIT))
    ax.set_xlabel("evaluation (trial order; shading: rounds)")
    ax.set_ylabel("RMS misfit against Table 1 (–)")
    ax.set_title("Convergence of the material calibration", fontsize=10, loc="left")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, frameon=False)
    save_figure(fig, png_path, pdf_path)
    return fig


def plot_landscape(
    history: pd.DataFrame,
    box: Sequence[Mapping],
    axes: Sequence[str],
    source: str,
    best: Mapping,
    png_path,
    pdf_path,
):
    """Misfit over the two parameters ``axes``: the evaluations coloured by misfit, a
    triangulated contour of the defined misfits beneath (from 6 points on), penalised
    evaluations as crosses, the best as a star. ``source`` says how the axes were chosen."""
    entries = {(e["key"] + (f"/{e['relative_to']}" if e["relative_to"] else "")): e for e in box}
    px, py = axes
    fig = new_figure((7.0, 5.6))
    ax = fig.subplots()
    ok = history[history["status"] == "ok"]
    bad = history[history["status"] != "ok"]
    # triangulated in the search scale (log10 for a log entry), drawn in the values
    tx = _scale(ok[px].to_numpy(float), entries[px])
    ty = _scale(ok[py].to_numpy(float), entries[py])
    vmin = float(ok["misfit"].min()) if len(ok) else 0.0
    vmax = float(ok["misfit"].max()) if len(ok) else 1.0
    if len(ok) >= 6:
        try:
            tri = mtri.Triangulation(tx, ty)
            ax.tricontourf(
                (10**tri.x if entries[px]["log"] else tri.x),
                (10**tri.y if entries[py]["log"] else tri.y),
                tri.triangles,
                ok["misfit"].to_numpy(float),
                levels=12,
                cmap="viridis_r",
                alpha=0.45,
                vmin=vmin,
                vmax=vmax,
            )
        except (ValueError, RuntimeError):  # collinear points: no triangulation
            pass
    sc = ax.scatter(
        ok[px],
        ok[py],
        c=ok["misfit"],
        cmap="viridis_r",
        vmin=vmin,
        vmax=vmax,
        s=36,
        edgecolors="k",
        linewidths=0.5,
        zorder=3,
        label="evaluation",
    )
    if len(bad):
        ax.scatter(
            bad[px],
            bad[py],
            marker="x",
            color="C3",
            s=36,
            zorder=3,
            label="no zero-velocity measure (penalty)",
        )
    ax.scatter(
        [best["params"][px]],
        [best["params"][py]],
        marker="*",
        s=260,
        color="gold",
        edgecolors="k",
        zorder=4,
        label=f"best: misfit {best['objective']:.3f}",
    )
    for p, setx in ((px, True), (py, False)):
        e = entries[p]
        pad = (e["high"] / e["low"]) ** 0.04 if e["log"] else 0.04 * (e["high"] - e["low"])
        lo, hi = (
            (e["low"] / pad, e["high"] * pad) if e["log"] else (e["low"] - pad, e["high"] + pad)
        )
        (ax.set_xlim if setx else ax.set_ylim)(lo, hi)
        if e["log"]:
            (ax.set_xscale if setx else ax.set_yscale)("log")
    ax.set_xlabel(_label(entries[px]))
    ax.set_ylabel(_label(entries[py]))
    fig.colorbar(sc, ax=ax, label="RMS misfit against Table 1 (–)")
    ax.set_title(
        f"Misfit landscape over the two most influential parameters ({source})",
        fontsize=9,
        loc="left",
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=3, frameon=False)
    save_figure(fig, png_path, pdf_path)
    return fig


def _scale(x, e: Mapping):
    return np.log10(x) if e["log"] else x


#: units of the searchable keys, for the axes (the key's own suffix otherwise)
_UNITS = {"_N": "N", "_Pa": "Pa", "_mm": "mm", "_m_s": "m/s", "_kg": "kg", "_s": "s"}


def _label(e: Mapping) -> str:
    key = e["key"].split(".")[-1]
    if e["relative_to"]:
        return f"{key} / {e['relative_to'].split('.')[-1]} (–)"
    unit = next((u for suf, u in _UNITS.items() if key.endswith(suf)), "–")
    return f"{key} ({unit})"


def plot_screening(frame: pd.DataFrame, order: Sequence[str], png_path, pdf_path):
    """One panel per screened output: mu* per parameter (bars, with its 95 % confidence)
    and sigma (diamonds), parameters in the ranking's order."""
    outputs = list(dict.fromkeys(frame["output"]))
    ncol = 2
    nrow = -(-len(outputs) // ncol)
    fig = new_figure((9.0, 1.2 + 2.1 * nrow + 0.25 * len(order) * nrow))
    axs = np.atleast_1d(fig.subplots(nrow, ncol, squeeze=False)).ravel()
    y = np.arange(len(order))
    for ax, name in zip(axs, outputs):
        g = frame[frame["output"] == name].set_index("parameter").loc[list(order)]
        ax.barh(
            y,
            g["mu_star"],
            xerr=g["mu_star_conf"],
            color="C0",
            alpha=0.8,
            error_kw={"lw": 0.8, "capsize": 2},
            label="mu* (±95 %)",
        )
        ax.plot(g["sigma"], y, "D", color="C1", ms=4, label="sigma")
        ax.set_yticks(y, labels=[p.replace("material.", "") for p in order], fontsize=7)
        ax.invert_yaxis()
        v = g["v0_m_s"].iloc[0]
        what = "ε₁" if g["measure"].iloc[0] == "eps1" else "d₀/d"
        ax.set_title(f"{what} at v₀ = {v:g} m/s", fontsize=9, loc="left")
        ax.set_xlabel(f"elementary effect on {what} per box range (–)", fontsize=8)
        top = float(np.nanmax(np.r_[g["mu_star"] + g["mu_star_conf"], g["sigma"], 1e-6]))
        ax.set_xlim(0.0, 1.08 * top)
        ax.grid(alpha=0.3, axis="x")
    for ax in axs[len(outputs) :]:
        ax.set_visible(False)
    axs[0].legend(fontsize=7, loc="lower right")
    fig.suptitle("Morris screening of the calibration's box", fontsize=10)
    save_figure(fig, png_path, pdf_path)
    return fig


def plot_confirmation(
    frame: pd.DataFrame, per_seed: Sequence[Mapping], table1: pd.DataFrame, png_path, pdf_path
):
    """Like Fig. 5: eps1 and d0/d against v0, Table 1 against the best point's packing
    seeds (mean, error bars the seeds' range, each seed a small marker)."""
    fig = new_figure((10.0, 4.4))
    axs = fig.subplots(1, 2)
    for ax, key, what in (
        (axs[0], "eps1", "axial plastic strain |ε₁| (–)"),
        (axs[1], "d0_over_d", "end diameter ratio d₀/d (–)"),
    ):
        ax.plot(table1["v0_m_s"], table1[key], "k-", lw=2, label="Table 1 (paper)")
        mean = frame[f"{key}_mean"].to_numpy(float)
        err = np.vstack([mean - frame[f"{key}_min"], frame[f"{key}_max"] - mean])
        ax.errorbar(
            frame["v0_m_s"],
            mean,
            yerr=np.nan_to_num(err),
            fmt="o-",
            color="C0",
            capsize=3,
            label="calibrated DEM, mean (bars: range of the seeds)",
        )
        for i, ms in enumerate(per_seed):
            # side by side around v0 (a small offset), so that no seed hides another
            dx = 0.03 * (i - (len(per_seed) - 1) / 2) * float(np.ptp(frame["v0_m_s"]) or 1.0)
            xs = [m["v0_m_s"] + dx for m in ms if m.get(key) is not None]
            ys = [m[key] for m in ms if m.get(key) is not None]
            ax.plot(xs, ys, "s", ms=3, color=f"C{i + 1}", mfc="none", label=f"packing seed {i + 1}")
        ax.set_xlabel("impact velocity v₀ (m/s)")
        ax.set_ylabel(what)
        ax.grid(alpha=0.3)
        ax.legend(
            fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, frameon=False
        )
    fig.suptitle("The calibrated material at the study's scale against Table 1", fontsize=10)
    save_figure(fig, png_path, pdf_path)
    return fig
