"""The layout check (soilimpact.outputs.layout) on hand-made figures, and on every figure the
study makes, drawn from synthetic results (tests/synthetic_results.py): no two texts
overlap, no text leaves the figure or lies over another panel, no legend covers data, and
every axis label carries a unit."""
import numpy as np
import pandas as pd
import pytest

from soilimpact.outputs import layout, sweeps
from soilimpact.outputs.animation import animation_figure, read_frames
from soilimpact.outputs.figures import (
    calibration,
    fig2_theory,
    fig4_shapes,
    fig5_fig6,
    inverse,
    speed_penetration,
)
from soilimpact.outputs.figures.render import new_figure

from synthetic_results import (
    PAPER,
    SI,
    VELOCITIES,
    synthetic_calibration,
    synthetic_metrics,
    write_synthetic_run,
)

CAL = {"a": 7.14e-9, "b": 2.63e-5, "rho": 1800.0, "sigma3_Pa": 20000.0}
EPS = [0.05, 0.09, 0.14, 0.2, 0.26]
RATIO = [0.9, 0.8, 0.7, 0.62, 0.55]


def sentences_on(fig):
    """The figure's free texts other than its title."""
    return [t for t in fig.texts if t is not fig._suptitle]


def problems_matching(fig, *words):
    return [p for p in layout.layout_problems(fig) if all(w in p for w in words)]


# ------------------------------------------------------------------- the check itself
def test_a_clean_figure_passes():
    fig = new_figure((6, 4))
    ax = fig.add_subplot()
    ax.plot([0, 1, 2], [0, 1, 4], "o-", label="data")
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("strain ε (–)")
    fig.legend(loc="outside lower center")
    assert layout.layout_problems(fig) == []


def test_overlapping_texts_are_found():
    fig = new_figure((6, 4))
    ax = fig.add_subplot()
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.text(0.5, 0.5, "first annotation", transform=ax.transAxes)
    ax.text(0.52, 0.5, "second annotation", transform=ax.transAxes)
    assert problems_matching(fig, "overlaps", "first annotation", "second annotation")


def test_a_legend_over_data_is_found():
    fig = new_figure((6, 4))
    ax = fig.add_subplot()
    x = np.linspace(0, 1, 30)
    ax.plot(x, np.full_like(x, 0.5), "s", label="markers across the middle")
    ax.set_ylim(0, 1)
    ax.legend(loc="center")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    assert problems_matching(fig, "legend", "covers")


def test_text_outside_the_figure_is_found():
    fig = new_figure((4, 3))
    ax = fig.add_subplot()
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    fig.text(0.01, 0.01, "a very long sentence on the figure that runs far beyond its right edge")
    assert problems_matching(fig, "outside the figure")


@pytest.mark.parametrize("label, ok", [
    ("impact velocity v₀ (m/s)", True), ("stress [kPa]", True), ("strain ε (–)", True),
    ("end diameter ratio d₀/d (1 = no bulge)", False), ("axial plastic strain |ε₁|", False),
    ("axial plastic strain |ε₁| = (L₀ − L)/L₀", False), ("", False)])
def test_every_axis_label_needs_a_unit(label, ok):
    fig = new_figure((4, 3))
    ax = fig.add_subplot()
    ax.set_xlabel("x (mm)")
    ax.set_ylabel(label)
    assert (problems_matching(fig, "y ") == []) == ok


def test_a_panel_labelled_by_its_neighbour_passes():
    fig = new_figure((6, 3))
    axes = fig.subplots(1, 2, sharey=True)
    for ax in axes:
        ax.set_xlabel("x (mm)")
    axes[0].set_ylabel("z (mm)")
    assert layout.layout_problems(fig) == []


# ------------------------------------------------------------- every figure of the study
@pytest.fixture(scope="module")
def study(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("layout")
    metrics = [synthetic_metrics(v, e * (1 + 0.05 * rep), d * (1 - 0.02 * rep),
                                 decay_length_mm=150.0 * (1 + 0.3 * v))
               for rep in (0, 1) for v, e, d in zip(VELOCITIES, EPS, RATIO)]
    metrics[4].update(eps1=None, eps1_note="synthetic: undefined on purpose")
    runs = []
    for v, e, d in zip(VELOCITIES, EPS, RATIO):
        path = tmp / f"run{v:g}.h5"
        write_synthetic_run(path, e, d, length_mm=60.0, radius_mm=6.0, impactor_radius_mm=20.0,
                            n_pebbles=20, splash=int(5 * v), n_frames=12, v0_m_s=v)
        runs.append(path)
    return tmp, metrics, runs


def test_fig2_layout(study):
    tmp, _, _ = study
    layout.check_layout(fig2_theory.plot_fig2(PAPER, SI, VELOCITIES, 6.0, tmp / "f2.png",
                                              tmp / "f2.pdf"))


@pytest.mark.parametrize("calibrated", [CAL, None])
def test_fig5_and_fig6_layout(study, calibrated):
    tmp, metrics, _ = study
    fig5 = fig5_fig6.plot_fig5(metrics, PAPER, SI, 6.0, 150.0, tmp / "f5.png", tmp / "f5.pdf",
                             calibrated=calibrated, calibrated_note="synthetic: no fit",
                             md_path=tmp / "f5.md")
    fig6 = fig5_fig6.plot_fig6(metrics, PAPER, SI, 6.0, tmp / "f6.png", tmp / "f6.pdf",
                             calibrated=calibrated, calibrated_note="synthetic: no fit",
                             md_path=tmp / "f6.md")
    for fig in (fig5, fig6):
        layout.check_layout(fig)
        assert not sentences_on(fig)    # no sentences on the figure: the caption file says why


def test_fig4_layout(study):
    tmp, metrics, runs = study
    zero = [fig4_shapes.read_state(r, "zero_velocity") for r in runs]
    final = [fig4_shapes.read_state(r, "final") for r in runs]
    final[2] = None                                      # a run without a residual state
    fig = fig4_shapes.plot_fig4(zero, final, metrics[:5], tmp / "f4.png", tmp / "f4.pdf")
    layout.check_layout(fig)
    # one scale: every panel has the same limits and the same size on the page
    panels = [ax for ax in fig.get_axes() if ax.get_xlabel() == "x (mm)"]
    assert len(panels) == 10
    assert len({(ax.get_xlim(), ax.get_ylim()) for ax in panels}) == 1
    sizes = np.array([ax.get_window_extent().size for ax in panels])
    assert np.ptp(sizes, axis=0) == pytest.approx([0, 0], abs=1.0)        # pixels


def test_speed_penetration_layout(study):
    tmp, metrics, _ = study
    layout.check_layout(speed_penetration.plot_speed_penetration(
        metrics[:5], 0.085, 1800.0, 0.01, tmp / "s.png", tmp / "s.pdf", tmp / "s.csv",
        tmp / "s.md", "test"))


def test_calibration_layout(tmp_path):
    tests, rate, result = synthetic_calibration()
    fig = calibration.plot_calibration(tests, result, tmp_path / "c.png", tmp_path / "c.pdf",
                                       rate_tests=rate)
    layout.check_layout(fig)
    assert not sentences_on(fig)


def test_inverse_layout(tmp_path):
    table1 = pd.DataFrame({"group": ["Group 1", "Group 2"], "v0_m_s": [1.0, 2.0],
                           "eps1": [0.322, 0.484], "d0_over_d": [0.721, 0.509]})
    info, per = {}, {}
    for t in (0.01, 1.0, 100.0):
        for f in (0.02, 0.3):
            name = f"inv_{t:g}_{f:g}"
            info[name] = {"cb_tenf_N": t, "fric": f}
            per[name] = [dict(synthetic_metrics(v, 0.3 / t ** 0.2 * v, 0.7), eps1_at_end=0.25 * v,
                              d0_over_d_at_end=0.75) for v in (1.0, 2.0)]
    frame = sweeps.inverse_frame(info, per, table1)
    layout.check_layout(inverse.plot_inverse(frame, per, table1, tmp_path / "i.png",
                                             tmp_path / "i.pdf"))


def test_animation_frame_layout(study):
    _, _, runs = study
    fig, update = animation_figure(read_frames(runs[-1]), 5.0, 0.0)
    for k in (0, 6, 11):
        update(k)
        layout.check_layout(fig)
