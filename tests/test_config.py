"""The configuration contract: schema, consistency checks, SI conversion, Snakemake start-up."""

import copy
import re
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

from soilimpact.stages.config import (
    ConfigError,
    check_consistency,
    load_config,
    nominal_radii_mm,
    numbers_from_command_line,
    si,
    validate_schema,
)

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "config" / "config.yaml"
CI_CONFIG = REPO / "config" / "ci.yaml"


@pytest.fixture
def cfg():
    """A fresh, valid copy of the shipped configuration."""
    with open(CONFIG, encoding="utf-8") as stream:
        return yaml.safe_load(stream)


def with_value(cfg, dotted, value):
    out = copy.deepcopy(cfg)
    *parents, last = dotted.split(".")
    node = out
    for key in parents:
        node = node[key]
    node[last] = value
    return out


def without(cfg, dotted):
    out = copy.deepcopy(cfg)
    *parents, last = dotted.split(".")
    node = out
    for key in parents:
        node = node[key]
    del node[last]
    return out


def keys_of(tree, prefix=""):
    if not isinstance(tree, dict):
        return {prefix}
    return {k for key, value in tree.items() for k in keys_of(value, f"{prefix}{key}.")} | {prefix}


# ------------------------------------------------------------------ shipped configs

def test_shipped_config_is_valid():
    loaded = load_config(CONFIG)
    assert loaded["velocities_m_s"] == [1, 2, 3, 4, 5]
    assert loaded["material"]["emod_Pa"] == 1.0e8  # a float, not the text '1.0e8'
    r_min_mm, r_max_mm = nominal_radii_mm(loaded["column"])
    # docs/study.md §2: "r_min near 0.95 mm" (0.942 mm at the relaxed porosity 0.40 of the config)
    assert r_min_mm == pytest.approx(0.95, abs=0.01)
    assert r_max_mm == pytest.approx(1.3 * r_min_mm)


def test_ci_config_is_valid_reduced_and_has_the_same_keys():
    full, reduced = load_config(CONFIG), load_config(CI_CONFIG)
    assert keys_of(reduced) == keys_of(full)
    assert reduced["outdir"] == "results_ci"
    assert reduced["column"]["n_balls"] < full["column"]["n_balls"]
    assert nominal_radii_mm(reduced["column"])[0] == pytest.approx(0.95, abs=0.005)


def test_load_config_accepts_a_dict_and_leaves_it_alone(cfg):
    before = copy.deepcopy(cfg)
    assert load_config(cfg) == before
    assert cfg == before


# ---------------------------------------------------------------- schema rejections

@pytest.mark.parametrize(
    "dotted, value",
    [
        ("column.n_balls", "many"),  # wrong type
        ("column.n_balls", 5225.5),  # not an integer
        ("seed", True),  # a boolean is not an integer
        ("outdir", 3),
        ("theory.paper_a", [0.11]),
        ("impact.free_flight_skip", "yes"),
        ("column.length_mm", -150.0),  # negative length
        ("column.length_mm", 0.0),
        ("impact.drop_gap_mm", -5.0),
        ("column.generation_porosity", 0.0),  # porosity outside (0, 1)
        ("column.generation_porosity", 1.0),
        ("column.generation_porosity", 1.2),
        ("column.relaxed_porosity_guess", 0),
        ("column.relaxed_porosity_guess", 1),
        ("column.relaxed_porosity_guess", 1.2),
        ("velocities_m_s", []),  # empty velocity list
        ("velocities_m_s", [1, 0]),  # non-positive velocity
        ("velocities_m_s", [-2]),
        ("velocities_m_s", 3),
        ("material.kratio_definition", "ks_per_kn"),  # enums
        ("material.cb_shearf_zero_means", "zero"),
        ("impact.impactor_shape", "sphere"),
        ("column.source", "url"),
        ("theory.paper_b", -0.17),
        ("column.radius_ratio", 0.9),
        ("material.dp_mode", 4),
    ],
)
def test_schema_rejects_and_names_the_key(cfg, dotted, value):
    with pytest.raises(ConfigError, match=re.escape(dotted)):
        load_config(with_value(cfg, dotted, value))


@pytest.mark.parametrize("parent", ["", "column.", "material.", "impact."])
def test_unknown_keys_are_rejected_at_every_level(cfg, parent):
    bad = with_value(cfg, f"{parent}radius_cm", 1.0)
    with pytest.raises(ConfigError, match=re.escape(f"{parent}radius_cm: unknown key")):
        load_config(bad)


@pytest.mark.parametrize("dotted", ["seed", "theory.paper_rho", "column.n_balls",
                                    "settling.max_steps"])
def test_missing_keys_are_rejected(cfg, dotted):
    with pytest.raises(ConfigError, match=re.escape(f"{dotted}: missing")):
        load_config(without(cfg, dotted))


def test_all_problems_reported_at_once(cfg):
    bad = with_value(with_value(cfg, "column.length_mm", -1.0), "material.fric", "high")
    with pytest.raises(ConfigError) as err:
        load_config(bad)
    assert "column.length_mm" in str(err.value) and "material.fric" in str(err.value)


def test_exponent_without_sign_gets_a_hint(cfg):
    # PyYAML reads `1.0e8` (no exponent sign) as a string
    bad = yaml.safe_load(yaml.safe_dump(cfg).replace("100000000.0", "1.0e8"))
    assert bad["material"]["emod_Pa"] == "1.0e8"
    with pytest.raises(ConfigError, match=r"material\.emod_Pa: .*1\.0e\+8"):
        load_config(bad)


def test_integer_valued_floats_become_ints(cfg):
    loaded = load_config(with_value(cfg, "settling.max_steps", 3.0e6))
    assert loaded["settling"]["max_steps"] == 3_000_000
    assert isinstance(loaded["settling"]["max_steps"], int)


def test_schema_defaults_are_filled(tmp_path):
    schema = {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "type": "object",
        "additionalProperties": False,
        "required": ["n"],
        "properties": {"n": {"type": "integer"}, "label": {"type": "string", "default": "x"}},
    }
    path = tmp_path / "schema.yaml"
    path.write_text(yaml.safe_dump(schema))
    from soilimpact.stages.config import validate_schema

    assert validate_schema({"n": 1}, path) == {"n": 1, "label": "x"}


# -------------------------------------------------------------- semantic checks

def test_too_few_balls_do_not_fit_the_mould(cfg):
    # 5 balls filling a 10 mm x 150 mm mould would be 25 mm wide (but thinner than a 30 mm layer)
    with pytest.raises(ConfigError, match=r"^column\.radius_mm: mould radius 10 mm is narrower "
                       r"than the largest ball \(r_min [\d.]+ mm, r_max [\d.]+ mm"):
        check_consistency(with_value(cfg, "column.n_balls", 5))


def test_balls_thicker_than_a_layer(cfg):
    # 150 balls: r_max ~ 3.9 mm fits the 10 mm mould but not a 150/20 = 7.5 mm layer
    bad = with_value(with_value(cfg, "column.n_balls", 150), "column.n_layers", 20)
    with pytest.raises(ConfigError, match=r"^column\.n_balls: 150 balls .* cannot fit the mould "
                       r"volume at porosity [\d.]+"):
        check_consistency(bad)


def test_porosity_below_the_densest_packing(cfg):
    with pytest.raises(ConfigError, match=r"column\.relaxed_porosity_guess: .*densest|denser"):
        check_consistency(with_value(cfg, "column.relaxed_porosity_guess", 0.2))


@pytest.mark.parametrize("velocities", [[1, 2, 2], [1, 1.0], [1, 1.0000001]])
def test_velocities_must_be_unique_output_names(cfg, velocities):
    with pytest.raises(ConfigError, match=r"velocities_m_s"):
        load_config(with_value(cfg, "velocities_m_s", velocities))


def test_velocity_names_follow_the_wildcard(cfg):
    loaded = load_config(with_value(cfg, "velocities_m_s", [0.5, 2.5, 5]))
    assert loaded["velocities_m_s"] == [0.5, 2.5, 5]
    with pytest.raises(ConfigError, match=r"velocities_m_s: 1e-07"):
        check_consistency(with_value(with_value(cfg, "velocities_m_s", [1e-7]),
                                     "theory.curve_v_max_m_s", 6.0))


def test_curve_range_covers_the_velocities(cfg):
    with pytest.raises(ConfigError, match=r"theory\.curve_v_max_m_s"):
        check_consistency(with_value(cfg, "velocities_m_s", [1, 8]))


def test_impactor_must_cover_the_column(cfg):
    with pytest.raises(ConfigError, match=r"impact\.impactor_radius_mm"):
        check_consistency(with_value(cfg, "impact.impactor_radius_mm", 5.0))


def test_source_file_must_exist(cfg, tmp_path):
    from_file = with_value(cfg, "column.source", "file")
    with pytest.raises(ConfigError, match=r"column\.source_file: ''"):
        check_consistency(from_file)
    with pytest.raises(ConfigError, match=r"column\.source_file"):
        check_consistency(with_value(from_file, "column.source_file", str(tmp_path / "absent.txt")))
    packing = tmp_path / "packing.txt"
    packing.write_text("0 0 0 0.001\n")
    check_consistency(with_value(from_file, "column.source_file", str(packing)))


# ------------------------------------------------------------------ SI conversion

def test_si_converts_mm_keys_only(cfg):
    before = copy.deepcopy(cfg)
    converted = si(cfg)
    assert cfg == before  # a copy, the argument untouched
    assert converted["column"]["length_m"] == pytest.approx(0.150)
    assert converted["column"]["radius_m"] == pytest.approx(0.010)
    assert converted["impact"]["drop_gap_m"] == pytest.approx(0.050)
    assert converted["material"]["bond_gap_m"] == 0.0
    assert converted["dem"]["verlet_skin_m"] == pytest.approx(2e-4)
    assert not any(key.endswith("_mm") for key in keys_of(converted) if key)
    # everything else as it was, in the same order
    assert list(converted["column"]) == [k.replace("_mm", "_m") if k.endswith("_mm") else k
                                         for k in cfg["column"]]
    assert converted["velocities_m_s"] == cfg["velocities_m_s"]
    assert converted["material"]["emod_Pa"] == cfg["material"]["emod_Pa"]
    assert converted["theory"] == cfg["theory"]


def test_si_converts_lists_and_nested_dicts():
    assert si({"a": {"gaps_mm": [1.0, 2.5]}, "b_m_s": 3}) == {"a": {"gaps_m": [0.001, 0.0025]},
                                                             "b_m_s": 3}


def test_si_refuses_a_collision():
    with pytest.raises(ConfigError, match="x_mm"):
        si({"x_mm": 1.0, "x_m": 0.001})


# ---------------------------------------------------- Snakemake refuses a bad config

def run_snakemake(config_path, workdir):
    snakemake = shutil.which("snakemake")
    assert snakemake, "snakemake is not installed"
    return subprocess.run(
        [snakemake, "-s", str(REPO / "Snakefile"), "-d", str(workdir), "--configfile",
         str(config_path), "-n", "--cores", "1"],
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.mark.parametrize(
    "dotted, value",
    [("column.length_mm", -150.0), ("column.porosity", 0.3), ("velocities_m_s", [1, 1.0])],
)
def test_snakemake_stops_on_a_bad_config_before_any_job(cfg, tmp_path, dotted, value):
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(with_value(cfg, dotted, value)))
    result = run_snakemake(bad, tmp_path)
    output = result.stdout + result.stderr
    assert result.returncode != 0
    assert dotted in output
    assert "rule theory_table" not in output and "Job stats" not in output
    assert not (tmp_path / cfg["outdir"]).exists()


def test_snakemake_dry_run_accepts_the_ci_config(tmp_path):
    result = run_snakemake(CI_CONFIG, tmp_path)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "theory_table" in result.stdout and "fig2" in result.stdout


def test_the_longest_jobs_get_the_highest_priority(tmp_path):
    """After the packing the jobs share the cores longest first (workflow/rules/common.smk):
    the confined compression tests, then the impacts by falling duration (1 m/s first),
    the unconfined test and last its rate check."""
    result = run_snakemake(REPO / "config" / "config.yaml", tmp_path)
    assert result.returncode == 0, result.stdout + result.stderr
    prio = {}
    for block in re.split(r"\n(?=\[)", result.stdout):       # one block per planned job
        out = re.search(r"output: results/(impact/v[\d.]+|calibration/tests/s[\d.]+Pa_\w+)",
                        block)
        p = re.search(r"priority: (\d+)", block)
        if out:
            prio[out.group(1)] = int(p.group(1)) if p else 0
    imp = [prio[f"impact/v{v}"] for v in (1, 2, 3, 4, 5)]
    confined = [prio["calibration/tests/s5000Pa_main"], prio["calibration/tests/s20000Pa_main"]]
    assert min(confined) > imp[0] > imp[1] > imp[2] >= imp[4]
    assert prio["calibration/tests/s0Pa_main"] > prio["calibration/tests/s0Pa_ratecheck"] > 0


# ------------------------------------- numbers given on the command line (issue 26 item 8)

def test_command_line_numeric_text_becomes_numbers_for_number_keys_only(cfg):
    """What `snakemake --config "velocities_m_s=[1,2.5,6]" "column={n_balls: 100, ...}"`
    hands over: list and mapping elements as text. Number-typed keys get numbers (int
    for integer text, as YAML gives), a string-typed key keeps its text."""
    given = {"velocities_m_s": ["1", "2.5", "6"], "column": {"n_balls": "100", "source_file": "12"},
             "replicates": 2}
    merged = with_value(with_value(with_value(cfg, "velocities_m_s", ["1", "2.5", "6"]),
                                   "column.n_balls", "100"), "column.source_file", "12")
    converted = numbers_from_command_line(merged, given)
    assert converted == ["velocities_m_s.0", "velocities_m_s.1", "velocities_m_s.2",
                         "column.n_balls"]
    assert merged["velocities_m_s"] == [1, 2.5, 6] and type(merged["velocities_m_s"][0]) is int
    assert merged["column"]["n_balls"] == 100 and merged["column"]["source_file"] == "12"
    validate_schema(merged)
    # a key that takes a number or a word ("auto"): numeric text becomes a number, words stay
    for text, value in (("0.1", 0.1), ("auto", "auto")):
        merged = with_value(cfg, "impact.max_time_s", text)
        numbers_from_command_line(merged, {"impact": {"max_time_s": text}})
        assert merged["impact"]["max_time_s"] == value


def test_numeric_text_from_a_config_file_is_still_refused(cfg):
    # only the command line's text is converted: in a file, '1' is a quoting mistake
    text = with_value(cfg, "velocities_m_s", ["1", 2])
    assert numbers_from_command_line(text, {"seed": 1}) == []
    assert numbers_from_command_line(text, None) == []
    with pytest.raises(ConfigError, match=r"velocities_m_s.0: '1' is not of type 'number'"):
        validate_schema(text)


def run_snakemake_dry(workdir, *args):
    return subprocess.run(
        [shutil.which("snakemake"), "-s", str(REPO / "Snakefile"), "-d", str(workdir), "-n",
         "--cores", "1", "--configfile", str(CI_CONFIG), *args],
        capture_output=True, text=True, timeout=300)


def planned_impacts(stdout):
    """The impact folders (v...) of the study's own planned impact jobs."""
    return sorted(re.findall(r"output: results_ci/impact/v([\d.]+)/metrics.json", stdout))


def test_snakemake_adds_a_velocity_and_reruns_one_from_the_command_line(tmp_path):
    """Per-velocity reruns: a velocity added with --config (list elements reach Snakemake as
    text) plans its impact; a target with --forcerun impact plans that velocity's job only."""
    added = run_snakemake_dry(tmp_path, "--config", "velocities_m_s=[1,2,6]")
    assert added.returncode == 0, added.stdout + added.stderr
    assert planned_impacts(added.stdout) == ["1", "2", "6"]
    # a study that has run: its packing is there (stand-ins; a dry run reads no file)
    packing = tmp_path / "results_ci" / "packing"
    packing.mkdir(parents=True)
    for name in ("column.h5", "qa.json"):
        (packing / name).write_text("")
    rerun = run_snakemake_dry(tmp_path, "--forcerun", "impact", "--",
                              "results_ci/impact/v2/metrics.json")
    assert rerun.returncode == 0, rerun.stdout + rerun.stderr
    assert planned_impacts(rerun.stdout) == ["2"]
    assert re.search(r"^impact\s+1$", rerun.stdout, re.M)
    assert re.search(r"^total\s+1$", rerun.stdout, re.M)
