"""End to end: the reduced workflow on a tiny column, through Snakemake, and its wiring.

One module-scoped run of the whole study (packing, impacts at two velocities, theory,
figures, tables) on a column of a few dozen balls; then the partial-rerun behaviour users
rely on: nothing to do when up to date, one new job for one new velocity, impacts (but not
the packing) rerun when a contact parameter changes, only what v2 needs for v2's metrics.
"""
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
pytestmark = [pytest.mark.workflow, pytest.mark.slow]


def tiny_study(outdir):
    cfg = yaml.safe_load((REPO / "config" / "ci.yaml").read_text())
    cfg["outdir"] = str(outdir)
    cfg["velocities_m_s"] = [2, 4]
    cfg["column"].update(length_mm=9.0, radius_mm=4.5, n_balls=60, n_layers=3,
                         relaxed_porosity_guess=0.45)
    cfg["settling"].update(max_steps=20000, rest_steps=2000)
    cfg["impact"].update(impactor_radius_mm=8.0, impactor_thickness_mm=6.0,
                         impactor_n_pebbles=150, drop_gap_mm=5.0, max_time_s=0.004)
    cfg["calibration"].update(sigma3_Pa=[0, 5000], max_axial_strain=0.02, platen_speed_m_s=0.02)
    return cfg


def snakemake(cfgfile, *args, check=True):
    cmd = [sys.executable, "-m", "snakemake", "-s", str(REPO / "Snakefile"), "-d", str(REPO),
           "--nolock",  # tests share this directory; an unlock removes all locks
           "--configfile", str(cfgfile), "--cores", "2", *args]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO)
    if check and res.returncode != 0:
        raise AssertionError(f"{' '.join(cmd)} failed:\n{res.stdout[-4000:]}\n{res.stderr[-4000:]}")
    return res


def planned_jobs(cfgfile, *targets):
    """Job names Snakemake would run (dry run), from its summary table."""
    res = snakemake(cfgfile, "-n", *targets)
    text = res.stdout + res.stderr
    if "Nothing to be done" in text:
        return {}
    jobs = {}
    in_table = False
    for line in text.splitlines():
        parts = line.split()
        if parts[:2] == ["job", "count"]:
            in_table = True
            continue
        if in_table and len(parts) == 2 and parts[1].isdigit():
            if parts[0] == "total":
                break
            jobs[parts[0]] = int(parts[1])
    return jobs


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    root = tmp_path_factory.mktemp("study")
    cfg = tiny_study(root / "out")
    cfgfile = root / "config.yaml"
    cfgfile.write_text(yaml.safe_dump(cfg))
    snakemake(cfgfile)
    return root, cfg, cfgfile


def test_every_output_of_the_contract_exists(study):
    root, cfg, _ = study
    out = Path(cfg["outdir"])
    expected = ["theory/table1.csv", "figures/fig2_theory.png", "packing/column.h5",
                "packing/qa.json", "tables/comparison.csv", "figures/fig4_shapes.png",
                "figures/fig5_axial.png", "figures/fig6_lateral.png"]
    expected += [f"impact/v{v:g}/{f}" for v in cfg["velocities_m_s"]
                 for f in ("metrics.json", "run.h5", "run.xdmf")]
    missing = [p for p in expected if not (out / p).is_file() or (out / p).stat().st_size == 0]
    assert not missing
    for v in cfg["velocities_m_s"]:
        m = json.loads((out / f"impact/v{v:g}/metrics.json").read_text())
        assert m["v0_m_s"] == v
        for key in ("eps1", "eps1_residual", "axial_deformation_mm", "d0_over_d",
                    "n_splashed", "energy_balance_error"):
            assert key in m
            assert m[key] is not None or f"{key}_note" in m     # undefined says why


def test_the_dem_jobs_share_the_runs_idle_cores(study):
    """share_idle_cores reaches every DEM job of a local run (through the environment) with
    the run's --cores; the lock files are gone once the jobs have ended."""
    _, cfg, _ = study
    out = Path(cfg["outdir"])
    logs = [out / "logs" / "packing.log"] + sorted((out / "logs" / "impact").glob("v*.log"))
    logs += sorted((out / "logs" / "calibration").glob("s*Pa_*.log"))
    assert len(logs) >= 1 + len(cfg["velocities_m_s"])
    cores = min(2, len(os.sched_getaffinity(0)))            # --cores 2, capped by the CPUs
    for path in logs:
        text = path.read_text()
        assert re.search(rf"idle cores shared: \d of this run's {cores} cores", text), path
    assert not list((out / ".core_share").glob("job-*.lock"))


def test_packing_meets_the_relative_criteria(study):
    _, cfg, _ = study
    qa = json.loads((Path(cfg["outdir"]) / "packing" / "qa.json").read_text())
    col = cfg["column"]
    assert qa["n_balls"] == col["n_balls"]
    mass = cfg["column"]["bulk_density_kg_m3"] * 3.141592653589793 * \
        (col["radius_mm"] * 1e-3) ** 2 * col["length_mm"] * 1e-3
    assert qa["mass_kg"] == pytest.approx(mass, rel=1e-9)          # grain density follows
    # the top is the highest ball's (max z + r): on this column, four diameters tall, one
    # ball resting on the surface moves it by more than 5 %, so the bound is 5 % or the
    # largest radius, whichever is larger (the study's 151 mm column: 5 %, 7.5 mm)
    tol_mm = max(0.05 * col["length_mm"], qa["radius_max_mm"])
    assert abs(qa["height_mm"] - col["length_mm"]) <= tol_mm
    assert qa["mean_overlap_over_mean_radius"] < 0.005
    for key in ("porosity", "porosity_per_layer", "coordination_number", "n_bonds",
                "aratio", "max_unbalanced_force_N", "steps", "wall_s"):
        assert key in qa


def test_up_to_date_study_has_nothing_to_do(study):
    _, _, cfgfile = study
    assert planned_jobs(cfgfile) == {}


def test_a_new_velocity_runs_only_that_impact(study, tmp_path):
    _, cfg, _ = study
    cfg = dict(cfg, velocities_m_s=[2, 3, 4])
    f = tmp_path / "more.yaml"
    f.write_text(yaml.safe_dump(cfg))
    jobs = planned_jobs(f, str(Path(cfg["outdir"]) / "impact" / "v3" / "metrics.json"))
    assert jobs == {"impact": 1}


def _changed(cfg, tmp_path, section, key, value):
    cfg = yaml.safe_load(yaml.safe_dump(cfg))
    cfg[section][key] = value
    f = tmp_path / f"{section}_{key}.yaml"
    f.write_text(yaml.safe_dump(cfg))
    return f


def test_a_contact_parameter_reruns_packing_and_impacts_not_the_theory(study, tmp_path):
    _, cfg, _ = study
    jobs = planned_jobs(_changed(cfg, tmp_path, "material", "dp_nratio", 0.25))
    assert jobs.get("impact") == len(cfg["velocities_m_s"])
    assert jobs.get("packing") == 1                   # the sample depends on the contact law
    assert "theory_table" not in jobs and "fig2" not in jobs


def test_an_impact_parameter_reruns_the_impacts_only(study, tmp_path):
    _, cfg, _ = study
    jobs = planned_jobs(_changed(cfg, tmp_path, "impact", "max_time_s", 0.005))
    assert jobs.get("impact") == len(cfg["velocities_m_s"])
    assert "packing" not in jobs and "theory_table" not in jobs


def test_one_velocity_target_needs_nothing_else(study):
    _, cfg, cfgfile = study
    target = Path(cfg["outdir"]) / "impact" / "v2" / "metrics.json"
    target.unlink()
    assert planned_jobs(cfgfile, str(target)) == {"impact": 1}
    snakemake(cfgfile, str(target))
    assert target.is_file()


def test_duncan_chang_calibration_of_the_column(study):
    _, cfg, _ = study
    out = Path(cfg["outdir"]) / "calibration"
    dc = json.loads((out / "duncan_chang.json").read_text())
    assert [t["sigma3_target_Pa"] for t in dc["tests"]] == [0.0, 5000.0]
    confined = dc["tests"][1]
    # the servo holds the confining stress during the loading
    assert confined["sigma3_measured_mean_Pa"] == pytest.approx(5000.0, rel=0.1)
    th = dc["theory"]
    assert th["rho_kg_m3"] == 1800.0
    if th["sigma3_Pa"] != 0.0:               # the unconfined test had no hyperbola
        assert th["preferred_sigma3_Pa"] == 0.0 and "stands in" in th["note"]
        assert th["sigma3_Pa"] == 5000.0 and th["a_per_Pa"] == confined["a_per_Pa"]
    assert th["a_per_Pa"] is not None or th["note"]
    assert len(dc["rate_checks"]) == 1
    assert dc["units"]["a_per_Pa"] == "1/Pa" and "code_version" in dc
    for t in ("s0Pa_main", "s5000Pa_main", "s0Pa_ratecheck"):
        test = json.loads((out / "tests" / f"{t}.json").read_text())
        assert test["curve"]["axial_strain"][-1] >= 0.02
        assert test["column_sha256"] and test["units"]["sigma1_Pa"] == "Pa"
    assert (out / "duncan_chang.png").stat().st_size > 0


def test_replicates_are_independent_packings_in_the_table(study):
    _, cfg, _ = study
    out = Path(cfg["outdir"])
    assert cfg["replicates"] == 2
    import h5py
    seeds = []
    for p in (out / "packing" / "column.h5", out / "variants" / "rep1" / "packing" / "column.h5"):
        with h5py.File(p, "r") as f:
            seeds.append(int(f.attrs["seed"]))
    assert seeds == [cfg["seed"], cfg["seed"] + 1]
    frame = __import__("pandas").read_csv(out / "tables" / "comparison.csv")
    assert list(frame["n_replicates"]) == [2] * len(cfg["velocities_m_s"])
    assert "eps1_theory_calibrated" in frame.columns


def test_sensitivity_and_inverse_targets_plan_every_variant(study):
    _, cfg, cfgfile = study
    from soilimpact.stages.variants import canonical, packing_owner, study_variants
    v = study_variants(cfg, REPO / "config" / "overlays")
    runs = {c for n, c in canonical(v, cfg).items() if v[n]["kind"] != "replicate" and c}
    packings = {packing_owner(v, cfg, n) for n in runs} - {""}
    jobs = planned_jobs(cfgfile, "sensitivity", "inverse")
    assert jobs["impact_variant"] == len(runs) * len(cfg["velocities_m_s"])
    assert jobs["packing_variant"] == len(packings)
    assert jobs["sensitivity_table"] == 1 and jobs["inverse_table"] == 1
    assert "impact" not in jobs                  # the study's own runs are up to date
