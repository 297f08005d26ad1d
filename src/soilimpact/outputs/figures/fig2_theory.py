"""Fig. 2 of the paper: Eq. 12 and Eq. 17 against v0, in both readings of the units."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from soilimpact.analysis import theory
from soilimpact.outputs.figures.render import save_figure


def plot_fig2(
    paper: Mapping[str, float],
    si: Mapping[str, float],
    velocities_m_s: Sequence[float],
    v_max_m_s: float,
    png_path,
    pdf_path,
):
    """Paper Fig. 2: Eq. 12 (|eps1|) and Eq. 17 (d0/d) against v0, in both conventions.

    `paper` and `si` are {"a", "b", "rho"} in the paper's bare numbers and in SI
    (1/Pa, 1/Pa, kg/m^3). Top row: paper convention with the Table 1 points (the paper's
    figure). Bottom row: the same equations in consistent SI, on their own scale, with
    the values at the Table 1 velocities marked. Returns the Figure.
    """
    rows = (
        ("paper", paper, "paper convention (numbers as printed)",
         f"a = {paper['a']:g}, b = {paper['b']:g}, ρ = {paper['rho']:g}"),
        ("si", si, "consistent SI",
         f"a = {si['a']:.3g} 1/Pa, b = {si['b']:.3g} 1/Pa, ρ = {si['rho']:g} kg/m³"),
    )
    fig = Figure(figsize=(10, 7.5), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 2, sharex=True)
    for row, (convention, p, label, values) in enumerate(rows):
        curves = theory.theory_curves(p["a"], p["b"], p["rho"], v_max_m_s, convention)
        points = theory.table1(p["a"], p["b"], p["rho"], velocities_m_s, convention)
        marker_label = "Table 1" if convention == "paper" else "at the Table 1 velocities"
        ax_eps, ax_d = axes[row]

        ax_eps.plot(curves["v0_m_s"], curves["eps1"], color="C0", label="Eq. 12")
        ax_eps.plot(points["v0_m_s"], points["eps1"], "o", color="C0", mfc="white",
                    label=marker_label)
        if convention == "paper":
            # the asymptote is far off-scale in SI (reached only at hundreds of m/s)
            ax_eps.axhline(theory.eps1_asymptote(p["a"], p["b"], convention), color="0.5", ls="--",
                           lw=0.8, label="asymptote a/b")
        ax_eps.set_ylabel("axial plastic strain |ε₁| (–)")
        ax_eps.set_title(f"Eq. 12, {label}\n{values}", fontsize=9)

        ax_d.plot(curves["v0_m_s"], curves["d0_over_d"], color="C1", label="Eq. 17")
        ax_d.plot(points["v0_m_s"], points["d0_over_d"], "s", color="C1", mfc="white",
                  label=marker_label)
        ax_d.set_ylabel("end diameter ratio d₀/d (–)")
        ax_d.set_title(f"Eq. 17, {label}\n{values}", fontsize=9)

        for ax, column in ((ax_eps, "eps1"), (ax_d, "d0_over_d")):
            for v0, y in zip(points["v0_m_s"], points[column]):
                ax.annotate(f"{y:.3f}", (v0, y), textcoords="offset points", xytext=(4, 5),
                            fontsize=7)
            ax.set_xlim(0, v_max_m_s)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8, loc="best")
    for ax in axes[1]:
        ax.set_xlabel("impact velocity v₀ (m/s)")
    fig.suptitle("Fig. 2 - Duncan-Chang soil column under impact (Jianqiu et al. 2024): "
                 "the same equations in two readings of the units", fontsize=10)
    save_figure(fig, png_path, pdf_path)
    return fig
