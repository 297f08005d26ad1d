"""End to end: the reduced workflow on a tiny column, through Snakemake, and its wiring.

One module-scoped run of the whole study (packing, impacts at two velocities, theory,
figures, tables) on a column of a few dozen balls; then the partial-rerun behaviour users
rely on: nothing to do when up to date, one new job for one new velocity, impacts (but not
the packing) rerun when a contact parameter changes, only what v2 needs for v2's metrics.
"""
import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]


def tiny_study(outdir):
    cfg = yaml.safe_load((REPO / "config" / "ci.yaml").read_text())
    cfg["outdir"] = str(outdir)
    cfg["velocities_m_s"] = [2, 4]
    cfg["column"].update(length_mm=9.0, radius_mm=4.5, n_balls=60, n_layers=3,
                         relaxed_porosity_guess=0.45)
    cfg["settling"].update(max_steps=20000, rest_steps=2000)
    cfg["impact"].update(impactor_radius_mm=8.0, impactor_thickness_mm=6.0,
                         impactor_n_pebbles=150, drop_gap_mm=5.0, max_time_s=0.004)
    return cfg


def snakemake(cfgfile, *args, check=True):
    cmd = [sys.executable, "-m", "snakemake", "-s", str(REPO / "Snakefile"), "-d", str(REPO),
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


def test_packing_meets_the_relative_criteria(study):
    _, cfg, _ = study
    qa = json.loads((Path(cfg["outdir"]) / "packing" / "qa.json").read_text())
    col = cfg["column"]
    assert qa["n_balls"] == col["n_balls"]
    mass = cfg["column"]["bulk_density_kg_m3"] * 3.141592653589793 * \
        (col["radius_mm"] * 1e-3) ** 2 * col["length_mm"] * 1e-3
    assert qa["mass_kg"] == pytest.approx(mass, rel=1e-9)          # grain density follows
    assert qa["height_mm"] == pytest.approx(col["length_mm"], rel=0.05)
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
