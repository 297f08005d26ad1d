"""Figures 4-6, the speed-penetration figure and its fit, the animation, the comparison
and claims tables, the run.h5 readers and the provenance,
from synthetic metrics/run.h5 files in tmp_path (tests/synthetic_results.py)."""
import copy
import math

import numpy as np
import pandas as pd
import pytest

from soilimpact.analysis import claims
from soilimpact.analysis.results import load_metrics, read_snapshot
from soilimpact.analysis.theory import table1
from soilimpact.outputs.animation import read_frames, write_animation
from soilimpact.outputs.figures.fig4_shapes import (
    column_frame,
    outside_frame,
    plot_fig4,
    read_state,
)
from soilimpact.outputs.figures.fig5_fig6 import plot_fig5, plot_fig6
from soilimpact.outputs.figures.speed_penetration import (
    plot_speed_penetration,
    strengthless_fit_frame,
)
from soilimpact.outputs.tables import check_table1, comparison_frame, write_claims, write_comparison
from soilimpact.stages.provenance import read_pins, write_provenance

from synthetic_results import (
    PAPER,
    SI,
    VELOCITIES,
    eps1_by_hand,
    ratio_by_hand,
    synthetic_metrics,
    write_metrics,
    write_synthetic_run,
)

PNG = b"\x89PNG\r\n\x1a\n"
L0 = 150.0
D_BALL = 2.0   # slab_mm 4 / 2


# ------------------------------------------------------------------ synthetic study
# DEM = paper-convention theory + offsets chosen so that every claim holds against the
# paper convention: eps1 increasing and concave, the largest axial gap (3 mm) at 2 m/s,
# d0/d decreasing with its largest gap at 5 m/s, a mushroom at every velocity, a few
# balls splashed at 4 and 5 m/s only.
AXIAL_OFFSET = [0.005, 0.02, 0.01, 0.005, 0.003]     # x 150 mm: 0.75, 3, 1.5, 0.75, 0.45 mm
LATERAL_OFFSET = [0.01, 0.01, 0.02, 0.02, 0.05]
SPLASH = [(0, 0.0), (0, 0.0), (0, 0.0), (2, 0.001), (3, 0.002)]


def study(conv=PAPER, axial=AXIAL_OFFSET, lateral=LATERAL_OFFSET, splash=SPLASH, **kw):
    return [synthetic_metrics(v, eps1_by_hand(v, conv) + a, ratio_by_hand(v, conv) + b,
                              n_splashed=n, splashed_mass_fraction=f, L0_mm=L0, **kw)
            for v, a, b, (n, f) in zip(VELOCITIES, axial, lateral, splash)]


def verdicts(metrics_list):
    table = claims.evaluate(metrics_list, PAPER, SI, L0, D_BALL)
    return dict(zip(table["claim_id"], table["holds"])), table


def at(metrics_list, v):
    return next(m for m in metrics_list if m["v0_m_s"] == v)


# ------------------------------------------------------------------------ the reader
def test_read_snapshot_follows_the_run_layout(tmp_path):
    info = write_synthetic_run(tmp_path / "run.h5", eps1=0.05, d0_over_d=0.8)
    snap = read_snapshot(tmp_path / "run.h5")
    assert snap["label"] == "zero_velocity"
    assert snap["pos_m"].shape == (info["n_column"], 3)            # pebbles left out
    assert snap["radius_m"].shape == (info["n_column"],)
    assert snap["impactor_bottom_z_m"] == pytest.approx(info["face_zero_velocity_m"])
    assert snap["pos_m"][:, 2].max() == pytest.approx(info["top_m"])
    assert np.linalg.norm(snap["displacement_m"], axis=1).max() > 0


def test_read_snapshot_falls_back_to_the_final_state(tmp_path):
    write_synthetic_run(tmp_path / "run.h5", 0.05, 0.8, labels=("initial", "final"))
    assert read_snapshot(tmp_path / "run.h5")["label"] == "final"
    assert read_snapshot(tmp_path / "run.h5", labels=("zero_velocity",)) is None


def test_load_metrics_sorts_by_velocity(tmp_path):
    paths = [write_metrics(tmp_path / f"v{v:g}" / "metrics.json", synthetic_metrics(v, 0.01, 0.99))
             for v in (3.0, 1.0, 2.0)]
    assert [m["v0_m_s"] for m in load_metrics(paths)] == [1.0, 2.0, 3.0]


# ---------------------------------------------------------------------- the figures
def _states(tmp_path, metrics, **kw):
    zero, final = [], []
    for m in metrics:
        path = tmp_path / f"run{m['v0_m_s']:g}.h5"
        write_synthetic_run(path, m["eps1"] / 5 if m["eps1"] else 0.01, 0.9, **kw)
        zero.append(read_state(path, "zero_velocity"))
        final.append(read_state(path, "final"))
    return zero, final


def test_figures_are_written(tmp_path):
    metrics = study()
    zero, final = _states(tmp_path, metrics)
    zero[2] = final[2] = None                                   # a velocity without run.h5
    plot_fig4(zero, final, metrics, tmp_path / "fig4.png", tmp_path / "fig4.pdf")
    plot_fig5(metrics, PAPER, SI, 6.0, L0, tmp_path / "fig5.png", tmp_path / "fig5.pdf",
              md_path=tmp_path / "fig5.md")
    plot_fig6(metrics, PAPER, SI, 6.0, tmp_path / "fig6.png", tmp_path / "fig6.pdf",
              md_path=tmp_path / "fig6.md")
    plot_speed_penetration(metrics, 0.085, 1800.0, 0.01, tmp_path / "sp.png", tmp_path / "sp.pdf",
                           tmp_path / "fit.csv", tmp_path / "fit.md", "test")
    for name in ("fig4", "fig5", "fig6", "sp"):
        png = (tmp_path / f"{name}.png").read_bytes()
        assert png[:8] == PNG and len(png) > 10_000
        assert (tmp_path / f"{name}.pdf").read_bytes()[:5] == b"%PDF-"


def test_figures_survive_undefined_metrics(tmp_path):
    metrics = study()
    at(metrics, 5.0).update(eps1=None, eps1_note="the impactor did not reach zero velocity",
                            d0_over_d=None, d0_over_d_note="column broke up", d0_mm=None,
                            mushroom_profile={"z_mm": [], "d_mm": []},
                            speed_vs_penetration={"penetration_mm": [], "speed_m_s": []},
                            speed_vs_penetration_note="no zero-velocity instant")
    plot_fig5(metrics, PAPER, SI, 6.0, L0, tmp_path / "fig5.png", tmp_path / "fig5.pdf")
    plot_fig6(metrics, PAPER, SI, 6.0, tmp_path / "fig6.png", tmp_path / "fig6.pdf")
    plot_speed_penetration(metrics, 0.085, 1800.0, 0.01, tmp_path / "sp.png", tmp_path / "sp.pdf",
                           tmp_path / "fit.csv", tmp_path / "fit.md", "test")
    zero, final = _states(tmp_path, [at(metrics, 5.0)])
    plot_fig4(zero, final, [at(metrics, 5.0)], tmp_path / "fig4.png", tmp_path / "fig4.pdf")
    for name in ("fig4", "fig5", "fig6", "sp"):
        assert (tmp_path / f"{name}.png").read_bytes()[:8] == PNG
    assert "no zero-velocity instant" in (tmp_path / "fit.md").read_text()


def test_the_caption_file_says_why_a_value_is_missing(tmp_path):
    metrics = study()
    at(metrics, 5.0).update(eps1=None, eps1_note="the impactor did not reach zero velocity")
    at(metrics, 2.0).update(eps1_residual=None, eps1_residual_note="no residual state")
    fig = plot_fig5(metrics, PAPER, SI, 6.0, L0, tmp_path / "f.png", tmp_path / "f.pdf",
                    calibrated=None, calibrated_note="the unconfined test has no fit",
                    md_path=tmp_path / "f.md")
    md = (tmp_path / "f.md").read_text()
    rows = {tuple(c.strip() for c in line.split("|")[1:3]): line for line in md.splitlines()
            if line.startswith("| ") and "v0" not in line}
    assert "the impactor did not reach zero velocity" in rows[("5", "DEM at the impactor's "
                                                                "zero-velocity instant")]
    assert "| no |" in rows[("5", "DEM at the impactor's zero-velocity instant")]
    assert "no residual state" in rows[("2", "DEM in the residual state")]
    assert "| yes |" in rows[("1", "DEM at the impactor's zero-velocity instant")]
    assert "not drawn: the unconfined test has no fit" in md
    # the figure itself draws 4 zero-velocity points and says nothing about the 5th
    markers = [line for ax in fig.axes for line in ax.lines if line.get_marker() == "o"]
    assert all(len(line.get_xdata()) == 4 for line in markers) and markers
    assert [t for t in fig.texts if t is not fig._suptitle] == []


def test_fig4_frame_holds_most_of_the_mass_and_counts_the_rest(tmp_path):
    metrics = study()[:1]
    zero, final = _states(tmp_path, metrics, splash=12, splash_mm=80.0)
    half, top = column_frame([zero[0], final[0]], 12.0, 40.0)
    assert top == pytest.approx(44.0)                    # 1.1 L0
    assert half >= 44.0 / (2 * 2.5)                      # no panel taller than 2.5 widths
    assert half < 80.0                                   # the 12 splashed grains stay out
    n_out, mass = outside_frame(zero[0], half, top)
    assert n_out == 12
    assert mass == pytest.approx(12 / zero[0]["pos_m"].shape[0])   # equal balls
    assert zero[0]["impactor"]["bottom_m"] == pytest.approx(zero[0]["impactor_bottom_z_m"])


def test_strengthless_fit_recovers_the_decay_length():
    """An impactor slowed exactly as a thrown-aside column would (lambda = 150 mm, the
    paper's M/(rho A)): the fit gives that lambda back, the snowplow fit a worse RMS."""
    x = np.linspace(0, 0.06, 40)
    lam = 0.085 / (1800.0 * math.pi * 0.01 ** 2)
    m = synthetic_metrics(3.0, 0.1, 0.9, speed_vs_penetration={
        "penetration_mm": list(1e3 * x + 0.02), "speed_m_s": list(3.0 * np.exp(-x / lam))})
    row = strengthless_fit_frame([m], 0.085, 1800.0, 0.01).iloc[0]
    assert row["lambda_predicted_mm"] == pytest.approx(lam * 1e3)
    assert row["lambda_thrown_aside_mm"] == pytest.approx(lam * 1e3, rel=1e-6)
    assert row["ratio_thrown_aside"] == pytest.approx(1.0, rel=1e-6)
    assert row["rms_thrown_aside_m_s"] < 1e-6 < row["rms_snowplow_m_s"]
    assert row["n_points"] == 40 and row["note"] == ""


def test_an_animation_per_impact(tmp_path):
    info = write_synthetic_run(tmp_path / "run.h5", 0.1, 0.8, n_frames=15, v0_m_s=2.0,
                               impactor_radius_mm=12.0)
    frames = read_frames(tmp_path / "run.h5")
    assert frames["pos_m"].shape == (15, info["n_column"], 3)
    assert frames["impactor_thickness_m"] == pytest.approx(4e-3)
    n = write_animation(tmp_path / "run.h5", tmp_path / "a.gif", v0_m_s=2.0, t0_s=0.0)
    from PIL import Image
    with Image.open(tmp_path / "a.gif") as im:
        assert im.format == "GIF" and n == 15 and im.n_frames >= 10
        duration_s = sum(_durations(im)) / 1e3
    assert 1.0 <= duration_s <= 10.0                     # a few seconds
    write_synthetic_run(tmp_path / "bare.h5", 0.1, 0.8)   # no /frames
    assert read_frames(tmp_path / "bare.h5") is None
    with pytest.raises(ValueError, match="no /frames"):
        write_animation(tmp_path / "bare.h5", tmp_path / "b.gif")
    assert not (tmp_path / "b.gif").exists()


def _durations(im):
    out = []
    for k in range(im.n_frames):
        im.seek(k)
        out.append(im.info.get("duration", 0))
    return out


# ------------------------------------------------------------------ the comparison
def test_comparison_equals_hand_computation(tmp_path):
    metrics = [synthetic_metrics(2.0, 0.03, 0.97, L0_mm=148.0, d0_mm=20.0, n_splashed=1,
                                 splashed_mass_fraction=0.001),
               synthetic_metrics(5.0, None, None, L0_mm=148.0)]
    paths = [write_metrics(tmp_path / f"v{m['v0_m_s']:g}.json", m) for m in metrics]
    t1 = table1(PAPER["a"], PAPER["b"], PAPER["rho"], [2.0, 5.0], "paper")
    frame = write_comparison(tmp_path / "c.csv", tmp_path / "c.md", tmp_path / "c.html",
                             load_metrics(paths), PAPER, SI, 150.0, table1=t1)
    row = {key: frame.loc[0, key] for key in frame.columns}
    e_p, e_s = eps1_by_hand(2, PAPER), eps1_by_hand(2, SI)
    r_p, r_s = ratio_by_hand(2, PAPER), ratio_by_hand(2, SI)
    assert round(e_p, 3) == 0.484 and round(r_p, 3) == 0.509            # Table 1, Group 2
    expected = {
        "v0_m_s": 2.0, "L0_mm": 148.0, "eps1_theory_paper": e_p, "eps1_theory_si": e_s,
        "eps1_dem": 0.03, "eps1_dem_residual": 0.024, "eps1_diff_paper": 0.03 - e_p,
        "eps1_diff_si": 0.03 - e_s, "axial_theory_paper_mm": e_p * 148.0,
        "axial_theory_si_mm": e_s * 148.0, "axial_dem_mm": 0.03 * 148.0,
        "axial_diff_paper_mm": 0.03 * 148.0 - e_p * 148.0,
        "axial_diff_si_mm": 0.03 * 148.0 - e_s * 148.0,
        "d0_over_d_theory_paper": r_p, "d0_over_d_theory_si": r_s, "d0_over_d_dem": 0.97,
        "d0_over_d_diff_paper": 0.97 - r_p, "d0_over_d_diff_si": 0.97 - r_s,
        "d0_mm": 20.0, "d_dem_mm": 20.0 / 0.97, "d_theory_paper_mm": 20.0 / r_p,
        "d_theory_si_mm": 20.0 / r_s, "n_splashed": 1, "splashed_mass_fraction": 0.001,
    }
    for key, want in expected.items():
        assert row[key] == pytest.approx(want, rel=1e-12), key
    # SI at 2 m/s: 0.0275 and 4.1 mm of 150 mm (README)
    assert round(e_s, 4) == 0.0275 and round(e_s * 150, 1) == 4.1
    assert math.isnan(frame.loc[1, "eps1_dem"]) and math.isnan(frame.loc[1, "axial_diff_paper_mm"])
    assert frame.loc[1, "eps1_theory_paper"] == pytest.approx(eps1_by_hand(5, PAPER))
    back = pd.read_csv(tmp_path / "c.csv")
    assert list(back.columns) == list(frame.columns)
    assert back.loc[0, "axial_diff_si_mm"] == pytest.approx(expected["axial_diff_si_mm"], rel=1e-9)
    assert math.isnan(back.loc[1, "eps1_dem"])
    md = (tmp_path / "c.md").read_text()
    assert "n/a" in md and "synthetic: eps1 undefined on purpose" in md
    assert "paper convention" in md and "consistent SI" in md
    assert "<table>" in (tmp_path / "c.html").read_text()


def test_comparison_falls_back_to_the_config_length():
    m = synthetic_metrics(1.0, 0.02, 0.99)
    del m["column_length_mm"]
    frame = comparison_frame([m], PAPER, SI, 40.0)
    assert frame.loc[0, "L0_mm"] == 40.0
    assert frame.loc[0, "axial_theory_si_mm"] == pytest.approx(eps1_by_hand(1, SI) * 40.0)


def test_comparison_averages_the_replicates_and_adds_the_calibrated_theory():
    a, b = synthetic_metrics(2.0, 0.30, 0.70), synthetic_metrics(2.0, 0.34, 0.66)
    cal = {"a": 1.4e-7, "b": 7.0e-5, "rho": 1800.0}
    frame = comparison_frame([a, b], PAPER, SI, 40.0, calibrated=cal)
    assert len(frame) == 1 and frame.loc[0, "n_replicates"] == 2
    assert frame.loc[0, "eps1_dem"] == pytest.approx(0.32)
    assert frame.loc[0, "eps1_dem_std"] == pytest.approx(0.04 / math.sqrt(2))   # ddof = 1
    assert frame.loc[0, "d0_over_d_dem"] == pytest.approx(0.68)
    assert frame.loc[0, "eps1_theory_calibrated"] == pytest.approx(eps1_by_hand(2.0, cal))
    assert math.isnan(comparison_frame([a], PAPER, SI, 40.0).loc[0, "eps1_theory_calibrated"])


def test_a_stale_theory_table_is_refused():
    t1 = table1(PAPER["a"], PAPER["b"], PAPER["rho"], VELOCITIES, "paper")
    check_table1(t1, PAPER)
    with pytest.raises(ValueError, match="stale"):
        check_table1(t1, {**PAPER, "a": 0.12})


# ----------------------------------------------------------------------- the claims
PAPER_CLAIMS = ["mushroom_end", "axial_grows", "lateral_grows", "axial_increment_shrinks",
                "splash_at_4_5", "no_splash_below_4", "axial_gap_max[paper]",
                "axial_gap_at_2[paper]", "lateral_gap_at_5[paper]"]


def test_every_claim_holds_on_the_synthetic_study(tmp_path):
    got, table = verdicts(study())
    assert {k: got[k] for k in PAPER_CLAIMS} == {k: "yes" for k in PAPER_CLAIMS}
    # the same DEM is far from the SI theory (the paper-convention strain is ~20x larger)
    assert got["axial_gap_max[si]"] == "no"
    assert list(table.columns) == claims.COLUMNS
    assert table["rule"].str.len().min() > 20                # every rule is stated
    write_claims(tmp_path / "k.csv", tmp_path / "k.md", tmp_path / "k.html", table)
    assert pd.read_csv(tmp_path / "k.csv")["holds"].tolist() == table["holds"].tolist()
    assert "mushroom_end" in (tmp_path / "k.md").read_text()
    assert "class='yes'" in (tmp_path / "k.html").read_text()


def test_gap_claims_against_the_si_theory():
    got, _ = verdicts(study(conv=SI, axial=[0.001, 0.02, 0.01, 0.005, 0.003],
                            lateral=[-0.001, -0.002, -0.003, -0.004, -0.01]))
    assert got["axial_gap_max[si]"] == "yes" and got["axial_gap_at_2[si]"] == "yes"
    assert got["lateral_gap_at_5[si]"] == "yes"
    assert got["axial_gap_max[paper]"] == "no"


def _broken(change):
    metrics = study()
    change(metrics)
    return verdicts(metrics)[0]


@pytest.mark.parametrize("claim_id, change", [
    ("mushroom_end", lambda ms: at(ms, 3.0).update(
        mushroom_profile={"z_mm": [10.0, 60.0, 110.0, 140.0], "d_mm": [20.0, 20.0, 20.5, 21.5]})),
    ("axial_grows", lambda ms: at(ms, 3.0).update(eps1=at(ms, 2.0)["eps1"] - 0.01)),
    ("lateral_grows", lambda ms: at(ms, 4.0).update(d0_over_d=at(ms, 3.0)["d0_over_d"] + 0.01)),
    ("axial_increment_shrinks", lambda ms: at(ms, 5.0).update(eps1=at(ms, 4.0)["eps1"] + 0.1)),
    ("splash_at_4_5", lambda ms: at(ms, 5.0).update(n_splashed=0)),
    ("splash_at_4_5", lambda ms: at(ms, 4.0).update(splashed_mass_fraction=0.2)),  # a break-up
    ("no_splash_below_4", lambda ms: at(ms, 2.0).update(n_splashed=1)),
    ("axial_gap_max[paper]", lambda ms: at(ms, 2.0).update(
        axial_deformation_mm=at(ms, 2.0)["axial_deformation_mm"] + 1.5)),          # 4.5 mm
    ("axial_gap_at_2[paper]", lambda ms: at(ms, 3.0).update(
        axial_deformation_mm=at(ms, 3.0)["axial_deformation_mm"] + 2.0)),          # 3.5 mm at 3
    ("lateral_gap_at_5[paper]", lambda ms: at(ms, 4.0).update(
        d0_over_d=at(ms, 4.0)["d0_over_d"] - 0.08)),                               # -0.06 at 4
])
def test_each_claim_fails_when_its_rule_is_broken(claim_id, change):
    got = _broken(change)
    assert got[claim_id] == "no"
    others = [k for k in PAPER_CLAIMS if k != claim_id]
    assert sum(got[k] == "no" for k in others) <= 2     # the change is local to the claim


def test_the_axial_gap_limit_is_the_papers_rounded_4_2_mm():
    ok = _broken(lambda ms: at(ms, 2.0).update(
        axial_deformation_mm=at(ms, 2.0)["axial_deformation_mm"] + 1.24))    # 4.24 mm
    bad = _broken(lambda ms: at(ms, 2.0).update(
        axial_deformation_mm=at(ms, 2.0)["axial_deformation_mm"] + 1.26))   # 4.26 mm
    assert ok["axial_gap_max[paper]"] == "yes" and bad["axial_gap_max[paper]"] == "no"


def _null(ms, v, key, why="synthetic: undefined on purpose"):
    at(ms, v).update({key: None, f"{key}_note": why})


@pytest.mark.parametrize("claim_ids, change", [
    (["mushroom_end"], lambda ms: at(ms, 3.0).update(
        mushroom_profile={"z_mm": [], "d_mm": []}, mushroom_profile_note="synthetic: no profile")),
    (["axial_grows", "axial_increment_shrinks"], lambda ms: _null(ms, 3.0, "eps1")),
    (["lateral_grows", "lateral_gap_at_5[paper]"], lambda ms: _null(ms, 3.0, "d0_over_d")),
    (["splash_at_4_5"], lambda ms: _null(ms, 5.0, "n_splashed")),
    (["no_splash_below_4"], lambda ms: _null(ms, 1.0, "n_splashed")),
    (["axial_gap_max[paper]", "axial_gap_at_2[paper]"],
     lambda ms: _null(ms, 4.0, "axial_deformation_mm")),
])
def test_a_null_metric_makes_its_claims_undefined(claim_ids, change):
    metrics = study()
    change(metrics)
    got, table = verdicts(metrics)
    for claim_id in claim_ids:
        assert got[claim_id] == "undefined", claim_id
        assert "synthetic" in table.set_index("claim_id").loc[claim_id, "note"]
    assert all(got[k] == "yes" for k in PAPER_CLAIMS if k not in claim_ids)


def test_a_defined_failure_is_not_masked_by_a_null():
    metrics = study()
    _null(metrics, 5.0, "eps1")
    at(metrics, 3.0)["eps1"] = at(metrics, 2.0)["eps1"] - 0.01
    assert verdicts(metrics)[0]["axial_grows"] == "no"


def test_claims_without_the_velocities_they_name_are_undefined():
    metrics = [m for m in study() if m["v0_m_s"] in (1.0, 3.0)]
    got, _ = verdicts(metrics)
    assert got["splash_at_4_5"] == "undefined"
    assert got["axial_gap_at_2[paper]"] == "undefined"
    assert got["lateral_gap_at_5[paper]"] == "undefined"
    assert got["axial_increment_shrinks"] == "undefined"     # two velocities, one slope


def test_mushroom_rule_by_hand():
    m = synthetic_metrics(1.0, 0.1, 0.8, d0_mm=20.0)
    verdict, excess, _ = claims.mushroom(m, 2.0)
    assert verdict == "yes" and excess == pytest.approx(25.0 - 20.0, abs=1e-6)
    flat = copy.deepcopy(m)
    flat["mushroom_profile"]["d_mm"] = [20.0] * len(flat["mushroom_profile"]["d_mm"])
    assert claims.mushroom(flat, 2.0)[0] == "no"
    assert claims.mushroom(m, 6.0)[0] == "no"               # 5 mm is not > 6 mm


def test_ball_diameter_from_the_slab_or_the_config():
    assert claims.mean_ball_diameter_mm([synthetic_metrics(1, 0.1, 0.9, slab_mm=3.8)], 9.0) == 1.9
    assert claims.mean_ball_diameter_mm([{"v0_m_s": 1.0}], 1.85) == 1.85


# ------------------------------------------------------------------- provenance
def test_provenance_lists_versions_and_config(tmp_path):
    pins = tmp_path / "environment.txt"
    import numpy
    pins.write_text(f"# pins\nnumpy=={numpy.__version__}\nh5py==0.0.1\n-e .\n")
    assert read_pins(pins) == {"numpy": numpy.__version__, "h5py": "0.0.1"}
    text = write_provenance(tmp_path / "provenance.txt", {"outdir": "results", "seed": 7}, pins)
    assert (tmp_path / "provenance.txt").read_text() == text
    assert f"numpy=={numpy.__version__}" in text and "snakemake==" in text
    assert "h5py: installed" in text and "pins 0.0.1" in text        # the mismatch is named
    assert "outdir: results" in text and "seed: 7" in text


# -------------------------------------------------- against the real impact stage
def test_outputs_of_a_real_short_impact(tmp_path):
    """The readers, figures and tables accept what soilimpact.stages.impact actually writes
    (a tiny lattice column, as in test_impact.py): the contract, not a copy of it."""
    from soilimpact.stages.impact import impact_job

    from synthetic_column import DEM, MATERIAL, lattice_column

    tiny_impact = {"impactor_shape": "clump", "impactor_radius_mm": 8.0,
                   "impactor_thickness_mm": 4.0, "impactor_mass_kg": 0.003,
                   "impactor_n_pebbles": 100, "drop_gap_mm": 50.0, "free_flight_skip": True,
                   "rebuild_clearance_mm": 1.0,
                   "max_time_s": 0.004, "rest_velocity_m_s": 0.005}
    lattice_column(tmp_path / "column.h5")
    out = tmp_path / "v1"
    out.mkdir()
    impact_job(tmp_path / "column.h5", 1.0, MATERIAL, tiny_impact, DEM, out / "metrics.json",
               out / "run.h5", out / "run.xdmf", sample_steps=5)
    metrics = load_metrics([out / "metrics.json"])
    snap = read_snapshot(out / "run.h5")
    assert snap is not None and snap["label"] in ("zero_velocity", "final")
    assert snap["pos_m"].shape[0] == metrics[0]["n_balls"]
    assert snap["impactor_bottom_z_m"] is not None
    plot_fig4([read_state(out / "run.h5", "zero_velocity")], [read_state(out / "run.h5", "final")],
              metrics, tmp_path / "fig4.png", tmp_path / "fig4.pdf")
    plot_fig5(metrics, PAPER, SI, 6.0, 10.0, tmp_path / "fig5.png", tmp_path / "fig5.pdf")
    assert (tmp_path / "fig4.png").read_bytes()[:8] == PNG
    frame = comparison_frame(metrics, PAPER, SI, 10.0)
    assert frame.loc[0, "L0_mm"] == pytest.approx(metrics[0]["column_length_mm"])
    if metrics[0]["eps1"] is not None:
        assert frame.loc[0, "axial_dem_mm"] == pytest.approx(metrics[0]["axial_deformation_mm"])
    table = claims.evaluate(metrics, PAPER, SI, 10.0, claims.mean_ball_diameter_mm(metrics, 1.0))
    assert set(table["holds"]) <= {"yes", "no", "undefined"}


# ------------------------------------------------------------ report captions
def test_report_captions_render_cleanly(tmp_path):
    """Every caption (and the report's front page) is valid RST once Jinja has filled it in
    the way `snakemake --report` does: no docutils warning or error, no unknown variable."""
    import io
    from pathlib import Path
    from types import SimpleNamespace

    import jinja2
    import yaml
    from docutils.core import publish_parts

    repo = Path(__file__).resolve().parents[1]
    config = yaml.safe_load((repo / "config" / "ci.yaml").read_text())
    (tmp_path / "provenance.txt").write_text("numpy==1\n")
    snakemake = SimpleNamespace(config=config, params=SimpleNamespace(
                                    paper=PAPER, si=SI, calibration=config["calibration"]),
                                output=SimpleNamespace(txt=str(tmp_path / "provenance.txt")))
    env = jinja2.Environment(undefined=jinja2.StrictUndefined)
    # the link targets Snakemake appends to every caption (one per category)
    links = "\n\n" + "".join(f".. _{c}: javascript:void(0)\n"
                             for c in ("Figures", "Tables", "Provenance", "Calibration"))
    captions = sorted((repo / "workflow" / "report").glob("*.rst"))
    assert {"workflow.rst", "fig4.rst", "fig5.rst", "fig6.rst", "comparison.rst", "claims.rst",
            "provenance.rst", "speed_penetration.rst", "animation.rst"} <= {p.name
                                                                             for p in captions}
    for path in captions:
        text = env.from_string(path.read_text() + links).render(snakemake=snakemake)
        warnings = io.StringIO()
        html = publish_parts(text, writer="html",
                             settings_overrides={"warning_stream": warnings, "report_level": 2,
                                                 "halt_level": 5})["body"]
        assert warnings.getvalue() == "", f"{path.name}: {warnings.getvalue()}"
        assert html.strip(), path.name
    rendered = env.from_string((repo / "workflow" / "report" / "provenance.rst").read_text())
    assert "numpy==1" in publish_parts(rendered.render(snakemake=snakemake), writer="html")["body"]


def test_frames_without_the_impactor_attributes(tmp_path):
    """run.h5 written without the impactor's size on /frames: it is taken from the pebbles
    of the first frame."""
    import h5py
    write_synthetic_run(tmp_path / "run.h5", 0.1, 0.8, n_frames=4, impactor_radius_mm=12.0,
                        n_pebbles=20)
    with h5py.File(tmp_path / "run.h5", "r+") as f:
        for a in ("impactor_radius_m", "impactor_thickness_m", "length0_m"):
            del f["frames"].attrs[a]
    frames = read_frames(tmp_path / "run.h5")
    assert frames["impactor_radius_m"] == pytest.approx(12e-3, rel=0.05)
    assert frames["impactor_thickness_m"] == pytest.approx(2e-3)      # one layer of pebbles
    assert frames["length0_m"] == pytest.approx(40e-3, rel=0.05)
