"""The material calibration (issue 30): its misfit, penalty, box, rounds and screening on
cheap analytic stand-ins (no DEM), and a tiny calibration end to end through Snakemake,
killed and resumed."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import optuna
import pandas as pd
import pytest
import yaml
from test_workflow import planned_jobs, tiny_study

from soilimpact.analysis.misfit import table1_misfit
from soilimpact.outputs.material_calibration import best_evaluation, history_frame, verdict_text
from soilimpact.outputs.sweeps import inverse_frame
from soilimpact.stages.config import ConfigError, load_config, param_name
from soilimpact.stages.material_calibration import (
    evaluate,
    evaluation_config,
    fingerprint,
    overlay_of,
    run_ids,
    table1_reference,
)
from soilimpact.stages.material_optimizer import ask_round, open_study, tell_evaluations
from soilimpact.stages.material_screening import analyze, design, outputs_of, ranking

REPO = Path(__file__).resolve().parents[1]
BOX = [
    {"key": "material.cb_tenf_N", "low": 0.5, "high": 50.0, "log": True, "relative_to": ""},
    {"key": "material.fric", "low": 0.05, "high": 0.5, "log": False, "relative_to": ""},
]


@pytest.fixture
def cfg():
    return load_config(REPO / "config" / "ci.yaml")


def section(cfg, **kw):
    return {**cfg["calibrate_material"], "box": BOX, "batch_size": 2, "n_startup_trials": 2,
            **kw}


def fake_metrics(v0, eps1, d0d, stop="zero_velocity"):
    return {"v0_m_s": v0, "eps1": eps1, "d0_over_d": d0d, "eps1_at_end": eps1,
            "d0_over_d_at_end": d0d, "stop_reason": stop}


def analytic(params):
    """A cheap stand-in of the DEM: the misfit of a bowl around (5 N, 0.3)."""
    return math.hypot(math.log10(params["material.cb_tenf_N"] / 5.0),
                      params["material.fric"] - 0.3)


def test_misfit_is_the_inverse_sweeps(cfg):
    ref = table1_reference(cfg, [1, 2, 3])
    ms = [fake_metrics(v, 0.1 * v, 0.9 - 0.1 * v) for v in (1, 2, 3)]
    mine = table1_misfit(ms, ref)
    t1 = pd.DataFrame([{"v0_m_s": v, "eps1": e, "d0_over_d": d} for v, (e, d) in ref.items()])
    sweep = inverse_frame({"x": {"cb_tenf_N": 1.0, "fric": 0.1}}, {"x": ms}, t1)
    assert mine["misfit"] == pytest.approx(float(sweep["misfit"].iloc[0]), rel=1e-12)
    assert mine["rms_eps1"] == pytest.approx(float(sweep["rms_eps1"].iloc[0]), rel=1e-12)
    assert mine["complete"] and mine["reason"] == ""


def test_an_undefined_misfit_gets_the_penalty_and_says_why(cfg):
    ref = table1_reference(cfg, [1, 2])
    ms = [fake_metrics(1, 0.3, 0.8),
          {**fake_metrics(2, None, None, "blowup"), "eps1_note": "the run stopped with a "
           "numerical blow-up"}]
    res = evaluate(ms, ref, penalty=1.5)
    assert res["misfit"] is None and res["status"] == "penalty"
    assert res["objective"] == 1.5 and "blow-up" in res["reason"]
    ok = evaluate(ms[:1], ref, penalty=1.5)
    assert ok["status"] == "ok" and ok["objective"] == ok["misfit"]


def test_a_box_key_the_schema_does_not_know_stops_at_start_up(cfg):
    bad = json.loads(json.dumps(cfg))
    bad["calibrate_material"]["box"].append(
        {"key": "material.no_such_key", "low": 0.0, "high": 1.0, "log": False, "relative_to": ""})
    with pytest.raises(ConfigError, match=r"box\[\d\]\.key: material.no_such_key is not a "
                       "configuration key"):
        load_config(bad)
    bad = json.loads(json.dumps(cfg))
    bad["calibrate_material"]["box"][2].update(log=True, low=0.0)
    with pytest.raises(ConfigError, match=r"box\[2\]: a log range needs low > 0"):
        load_config(bad)
    bad = json.loads(json.dumps(cfg))
    bad["calibrate_material"]["budget_evaluations"] = 7
    with pytest.raises(ConfigError, match="budget_evaluations: 7 is not a whole number"):
        load_config(bad)


def test_a_relative_entry_scales_with_its_reference(cfg):
    box = [BOX[0], {"key": "material.cb_shearf_N", "low": 0.1, "high": 10.0, "log": True,
                    "relative_to": "material.cb_tenf_N"}]
    ov = overlay_of({"material.cb_tenf_N": 4.0, "material.cb_shearf_N/material.cb_tenf_N": 0.5},
                    box, cfg)
    assert ov == {"material": {"cb_tenf_N": 4.0, "cb_shearf_N": 2.0}}
    merged = evaluation_config(cfg, ov, "test")
    # the bond strengths change the packing (bonds break during step 3's rest) and impact
    assert run_ids(merged)[0] != run_ids(cfg)[0] and run_ids(merged)[1] != run_ids(cfg)[1]
    assert run_ids(evaluation_config(cfg, ov, "again")) == run_ids(merged)


def test_an_optional_key_absent_from_the_base_is_set_by_the_proposal(cfg):
    """material.rr_fric is optional (absent = 0 = off): a box entry on it sets it."""
    assert "rr_fric" not in cfg["material"]
    box = [{"key": "material.rr_fric", "low": 0.0, "high": 0.3, "log": False,
            "relative_to": ""}]
    ov = overlay_of({"material.rr_fric": 0.12}, box, cfg)
    assert ov == {"material": {"rr_fric": 0.12}}
    assert evaluation_config(cfg, ov, "test")["material"]["rr_fric"] == 0.12


def test_a_round_asked_again_gets_its_trials_back(cfg, tmp_path):
    sec = section(cfg)
    fp = fingerprint(cfg, sec)
    journal = tmp_path / "journal.log"
    study = open_study(journal, sec, 0, fp)
    first = ask_round(study, BOX, 0, 2)
    assert [p["trial"] for p in first] == [0, 1]
    # a killed round job: the round asked again, in a new process (a new study object)
    again = ask_round(open_study(journal, sec, 0, fp), BOX, 0, 2)
    assert again == first
    evals = [{"trial": p["trial"], "objective": analytic(p["params"])} for p in first]
    assert tell_evaluations(study, evals) == 2
    assert tell_evaluations(study, evals) == 0            # told once only
    nxt = ask_round(open_study(journal, sec, 1, fp), BOX, 1, 2)
    assert [p["trial"] for p in nxt] == [2, 3]
    assert len(open_study(journal, sec, 1, fp).trials) == 4
    other = section(cfg, seed=sec["seed"] + 1)
    with pytest.raises(ConfigError, match="another calibration setup"):
        open_study(journal, other, 2, fingerprint(cfg, other))


def test_the_optimizer_improves_on_an_analytic_misfit(cfg, tmp_path):
    sec = section(cfg, batch_size=4, n_startup_trials=4)
    fp = fingerprint(cfg, sec)
    evals = []
    for k in range(5):
        study = open_study(tmp_path / "j.log", sec, k, fp)
        tell_evaluations(study, evals[-4:])
        for p in ask_round(study, BOX, k, 4):
            evals.append({"trial": p["trial"], "round": k, "params": p["params"],
                          "objective": analytic(p["params"])})
    first = min(e["objective"] for e in evals[:4])
    best = min(e["objective"] for e in evals)
    assert best < first and best < 0.25


def test_the_verdict_is_computed_from_the_history():
    def ev(trial, misfit, status="ok"):
        return {"trial": trial, "round": trial // 2, "params": {param_name(e): e["low"] * 2
                                                                 for e in BOX},
                "objective": misfit if status == "ok" else 1.0,
                "misfit": misfit if status == "ok" else None, "status": status,
                "rms_eps1": misfit, "rms_d0_over_d": misfit, "reason": "",
                "packing_id": "p", "impact_id": "i", "overlay": {},
                "per_velocity": [{"v0_m_s": 1.0, "eps1": 0.2, "eps1_table1": 0.3,
                                  "d0_over_d": 0.9, "d0_over_d_table1": 0.8}]}

    evals = [ev(0, 0.3), ev(1, None, "penalty"), ev(2, 0.2), ev(3, 0.12)]
    hist = history_frame(evals, BOX)
    assert list(hist["status"]) == ["ok", "penalty", "ok", "ok"]
    assert list(hist["running_best"]) == [0.3, 0.3, 0.2, 0.12]
    best = best_evaluation(evals)
    assert best["trial"] == 3
    text = verdict_text(hist, best, BOX)
    assert "No material within RMS 0.05" in text and "0.1200" in text
    assert "below Table 1's" in text and "above Table 1's" in text
    evals.append(ev(4, 0.03))
    text = verdict_text(history_frame(evals, BOX), best_evaluation(evals), BOX)
    assert "A material within RMS 0.05 of Table 1 exists" in text


def test_morris_screening_finds_the_parameter_that_matters():
    sc = {"trajectories": 6, "levels": 4, "seed": 3}
    x, points = design(BOX, sc)
    assert len(points) == 6 * (len(BOX) + 1)
    assert design(BOX, sc)[1] == points                 # deterministic in its seed
    ms = [[fake_metrics(1.0, 0.1 * math.log10(p["material.cb_tenf_N"]), 0.5)] for p in points]
    frame = analyze(BOX, sc, x, outputs_of(ms, [1.0]), [1.0])
    eps = frame[frame["output"] == "eps1_v1"].set_index("parameter")
    assert eps.loc["material.cb_tenf_N", "mu_star"] > 0.05
    assert eps.loc["material.fric", "mu_star"] == pytest.approx(0.0, abs=1e-12)
    assert ranking(frame)[0] == "material.cb_tenf_N"


# ---- end to end, through Snakemake


def tiny_calibration(outdir):
    cfg = tiny_study(outdir)          # the tiny column of the workflow tests
    cfg["replicates"] = 1
    cfg["calibrate_material"].update(base_configfile="", budget_evaluations=4, batch_size=2,
                                     n_startup_trials=2, box=BOX)
    return cfg


def snakemake(cfgfile, *args):
    cmd = [sys.executable, "-m", "snakemake", "-s", str(REPO / "Snakefile"), "-d", str(REPO),
           "--nolock",  # tests share this directory; an unlock removes all locks
           "--configfile", str(cfgfile), "--cores", "2", *args]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO)
    assert res.returncode == 0, f"{' '.join(cmd)}:\n{res.stdout[-4000:]}\n{res.stderr[-4000:]}"
    return res.stdout + res.stderr


def journal_trials(path):
    storage = optuna.storages.JournalStorage(
        optuna.storages.journal.JournalFileBackend(str(path)))
    study = optuna.load_study(study_name="calibrate_material", storage=storage)
    return [(t.number, t.user_attrs.get("round"), t.state.name) for t in study.trials]


@pytest.mark.workflow
@pytest.mark.slow
def test_a_tiny_calibration_runs_end_to_end_and_resumes(tmp_path):
    cfg = tiny_calibration(tmp_path / "out")
    cfgfile = tmp_path / "config.yaml"
    cfgfile.write_text(yaml.safe_dump(cfg))
    snakemake(cfgfile, "calibrate_material")
    cal = Path(cfg["outdir"]) / "calibrate_material"
    for f in ("best.json", "history.csv", "convergence.png", "convergence.pdf",
              "landscape.png", "landscape.pdf", "verdict.md"):
        assert (cal / f).stat().st_size > 0, f
    hist = pd.read_csv(cal / "history.csv")
    assert len(hist) == 4 and list(hist["round"]) == [0, 0, 1, 1]
    assert set(hist["status"]) <= {"ok", "penalty"}
    assert np.isfinite(hist["misfit"]).all()
    best = json.loads((cal / "best.json").read_text())
    assert best["objective"] == pytest.approx(hist["misfit"].min())
    assert best["units"]["v0_m_s"] == "m/s" and best["code_version"]
    trials = journal_trials(cal / "optuna_journal.log")
    assert [t[:2] for t in trials] == [(0, 0), (1, 0), (2, 1), (3, 1)]
    assert all(t[2] == "COMPLETE" for t in trials)
    # a kill during round 1: its evaluations, the report and round 1's file gone (the
    # impacts' outputs stay: Snakemake keeps a finished job's files)
    round1 = json.loads((cal / "rounds" / "round1.json").read_text())
    (cal / "rounds" / "round1.json").unlink()
    for f in (cal / "evals").glob("r1_*.json"):
        f.unlink()
    (cal / "best.json").unlink()
    snakemake(cfgfile, "calibrate_material")
    assert json.loads((cal / "rounds" / "round1.json").read_text())["proposals"] == \
        round1["proposals"]                             # asked again: the same trials
    assert journal_trials(cal / "optuna_journal.log") == trials
    assert pd.read_csv(cal / "history.csv").equals(hist)
    # the confirmation on the running (here: the same tiny) configuration with two packing
    # seeds: the first seed's runs are the best evaluation's own, so only the second seed's
    # packing and impacts are planned
    jobs = planned_jobs(cfgfile, "confirm_material")
    assert jobs == {"packing_calibration": 1, "impact_calibration": len(cfg["velocities_m_s"]),
                    "confirm_material_table": 1, "confirm_material": 1}
