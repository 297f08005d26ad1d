"""Sensitivity and inverse-sweep tables (issue 8) on hand-made metrics."""
import math

import pandas as pd
import pytest

from soilimpact.outputs.figures.inverse import plot_inverse
from soilimpact.outputs.sweeps import (
    inverse_frame,
    inverse_verdict,
    sensitivity_frame,
    write_inverse,
    write_sensitivity,
)

TABLE1 = pd.DataFrame({"group": ["paper"] * 2, "v0_m_s": [1.0, 2.0], "eps1": [0.322, 0.484],
                       "d0_over_d": [0.721, 0.509]})


def _m(v0, eps1=None, d=None, eps_end=None, d_end=None):
    m = {"v0_m_s": v0, "eps1": eps1, "d0_over_d": d, "eps1_at_end": eps_end,
         "d0_over_d_at_end": d_end, "stop_reason": "rest" if eps1 is not None else "max_time",
         "splashed_mass_fraction": 0.1, "n_bonds_start": 10}
    if eps1 is None:
        m["eps1_note"] = "the impactor did not reach zero velocity within impact.max_time_s"
    return m


def test_sensitivity_changes_are_overlay_minus_study(tmp_path):
    base = [_m(1.0, eps_end=0.5, d_end=0.4), _m(2.0, eps_end=0.6, d_end=0.3)]
    over = [_m(1.0, eps1=0.2, d=0.8, eps_end=0.25, d_end=0.7), _m(2.0, eps_end=0.7, d_end=0.2)]
    info = {"sens_x": {"overlay_name": "x", "description": "stronger bonds"}}
    f = sensitivity_frame(base, info, {"sens_x": over})
    assert list(f["v0_m_s"]) == [1.0, 2.0]
    assert f.loc[0, "eps1_at_end_change"] == pytest.approx(-0.25)
    assert f.loc[1, "d0_over_d_at_end_change"] == pytest.approx(-0.1)
    assert math.isnan(f.loc[0, "eps1_change"])          # undefined in the study
    assert "max_time" in f.loc[1, "note_overlay"] or "zero velocity" in f.loc[1, "note_overlay"]
    write_sensitivity(tmp_path / "s.csv", tmp_path / "s.md", f, "test")
    md = (tmp_path / "s.md").read_text()
    assert "stronger bonds" in md and "Largest change" in md


def test_inverse_misfit_is_the_rms_against_table1(tmp_path):
    info = {"inv_a": {"cb_tenf_N": 1.0, "fric": 0.02}, "inv_b": {"cb_tenf_N": 10.0, "fric": 0.02}}
    per = {"inv_a": [_m(1.0, 0.30, 0.70, 0.3, 0.7), _m(2.0, 0.50, 0.50, 0.5, 0.5)],
           "inv_b": [_m(1.0, eps_end=0.1, d_end=0.9), _m(2.0, 0.4, 0.6, 0.4, 0.6)]}
    f = inverse_frame(info, per, TABLE1)
    a = f.set_index("point").loc["inv_a"]
    rms_e = math.sqrt(((0.30 - 0.322) ** 2 + (0.50 - 0.484) ** 2) / 2)
    rms_d = math.sqrt(((0.70 - 0.721) ** 2 + (0.50 - 0.509) ** 2) / 2)
    assert a["rms_eps1"] == pytest.approx(rms_e)
    assert a["misfit"] == pytest.approx(math.sqrt((rms_e ** 2 + rms_d ** 2) / 2))
    b = f.set_index("point").loc["inv_b"]
    assert not b["complete"] and math.isnan(b["misfit"])   # one velocity lacks the measure
    assert math.isfinite(b["misfit_at_end"])
    verdict = inverse_verdict(f)
    assert "cb_tenf = 1 N" in verdict and "comes close" in verdict
    write_inverse(tmp_path / "i.csv", tmp_path / "i.md", f, "test")
    plot_inverse(f, per, TABLE1, tmp_path / "i.png", tmp_path / "i.pdf")
    assert (tmp_path / "i.png").stat().st_size > 0


def test_inverse_says_plainly_when_nothing_comes_close():
    info = {"inv_a": {"cb_tenf_N": 1.0, "fric": 0.02}}
    per = {"inv_a": [_m(1.0, 0.9, 0.2), _m(2.0, 0.9, 0.2)]}
    assert "no point in the range comes close" in inverse_verdict(inverse_frame(info, per, TABLE1))
    per = {"inv_a": [_m(1.0, eps_end=0.9, d_end=0.2), _m(2.0, eps_end=0.9, d_end=0.2)]}
    assert "no point reproduces Table 1" in inverse_verdict(inverse_frame(info, per, TABLE1))
