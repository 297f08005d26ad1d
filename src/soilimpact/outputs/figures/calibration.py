"""The figure of the calibration (issue 8): the virtual compression tests and their fits."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure

from soilimpact.analysis.fits import hyperbola
from soilimpact.outputs.figures.render import new_figure, save_figure


def plot_calibration(tests: Sequence[dict], result: Mapping, png_path, pdf_path,
                     rate_tests: Sequence[dict] = ()) -> Figure:
    """The virtual compression tests and their Duncan-Chang fits (stages/calibration.py,
    analysis/fits.py).

    Left: deviator stress q = sigma1 - sigma3 against axial strain, each test with its
    fitted hyperbola q = eps/(a + b eps). Right: the transformed form eps/q against eps with
    the fitted line a + b eps and R^2. A test without a fit says so in the legend; the
    reasons are in duncan_chang.json (each test's ``note``, ``theory.note``).
    """
    fig = new_figure((11, 5.4))
    ax_q, ax_t = fig.subplots(1, 2)
    fits = {r["sigma3_target_Pa"]: r for r in result["tests"]}
    handles: dict[str, object] = {}
    for k, t in enumerate(sorted(tests, key=lambda t: t["sigma3_target_Pa"])):
        s3 = t["sigma3_target_Pa"]
        c = t["curve"]
        eps = np.asarray(c["axial_strain"], float)
        q = np.asarray(c["deviator_Pa"], float)
        colour = f"C{k}"
        label = "unconfined" if s3 == 0 else f"σ₃ = {s3 / 1e3:g} kPa"
        fit = fits.get(s3, {})
        has_fit = fit.get("a_per_Pa") is not None
        (h,) = ax_q.plot(eps, q / 1e3, color=colour, lw=0.8)
        handles[f"DEM, {label}" + ("" if has_fit else " (no Duncan-Chang fit)")] = h
        if has_fit:
            lo, hi = fit["fit_strain_range"]
            e = np.linspace(max(lo, 1e-6), hi, 200)
            (h,) = ax_q.plot(e, hyperbola(e, fit["a_per_Pa"], fit["b_per_Pa"]) / 1e3, "--",
                             color=colour, lw=1.2)
            handles[f"fit, {label}: a = {fit['a_per_MPa']:.3g} 1/MPa, "
                    f"b = {fit['b_per_MPa']:.3g} 1/MPa, R² = {fit['r2']:.3f}"] = h
            sel = (eps > lo) & (eps <= hi) & (q > 0)
            ax_t.plot(eps[sel], eps[sel] / q[sel] * 1e6, ".", ms=2, color=colour)
            ax_t.plot(e, (fit["a_per_Pa"] + fit["b_per_Pa"] * e) * 1e6, "-", color=colour, lw=1.0)
    checks = {chk["sigma3_target_Pa"]: chk for chk in result.get("rate_checks", [])}
    for t in rate_tests:
        c = t["curve"]
        s3 = t["sigma3_target_Pa"]
        chk = checks.get(s3, {})
        (h,) = ax_q.plot(c["axial_strain"], np.asarray(c["deviator_Pa"], float) / 1e3,
                         color="0.4", lw=0.6, ls=":")
        status = {True: "quasi-static", False: "NOT quasi-static"}.get(chk.get("quasi_static"),
                                                                       "undecided")
        handles[f"rate check, σ₃ = {s3 / 1e3:g} kPa, platen {t['platen_speed_m_s']:g} m/s "
                f"({status})"] = h
    ax_q.axhline(0.0, color="0.5", lw=0.6)
    ax_q.set_xlabel("axial strain ε = (H₀ − H)/H₀ (–)")
    ax_q.set_ylabel("deviator stress σ₁ − σ₃ (kPa)")
    ax_q.set_title("(a) virtual compression tests of the settled column", fontsize=10, loc="left")
    ax_t.set_xlabel("axial strain ε (–)")
    ax_t.set_ylabel("ε / (σ₁ − σ₃) (1/MPa)")
    ax_t.set_title("(b) transformed form ε/(σ₁ − σ₃) = a + b ε", fontsize=10, loc="left")
    for ax in (ax_q, ax_t):
        ax.grid(alpha=0.3)
    if not ax_t.lines:
        ax_t.text(0.5, 0.5, "no test has a fit", transform=ax_t.transAxes, ha="center",
                  va="center", color="C3")
    th = result["theory"]
    chosen = (f"theory curves use the σ₃ = {th['sigma3_Pa'] / 1e3:g} kPa fit"
              if th.get("a_per_Pa") is not None else "no calibrated theory curve")
    fig.legend(list(handles.values()), list(handles.keys()), loc="outside lower center",
               ncol=2, fontsize=8, frameon=False)
    fig.suptitle(f"Duncan-Chang a, b measured on the study's DEM material ({chosen})",
                 fontsize=11)
    save_figure(fig, png_path, pdf_path)
    return fig
