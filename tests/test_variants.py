"""Study variants (issue 8): overlays, replicates, the sweep and their aliases."""
from pathlib import Path

import pytest
import yaml

from soilimpact.stages.config import ConfigError, load_config
from soilimpact.stages.variants import STUDY, canonical, deep_merge, packing_owner, study_variants

REPO = Path(__file__).resolve().parents[1]
OVERLAYS = REPO / "config" / "overlays"


@pytest.fixture
def cfg():
    return load_config(REPO / "config" / "ci.yaml")


def test_deep_merge_changes_only_the_overlay_keys(cfg):
    merged = deep_merge(cfg, {"material": {"fric": 0.5}})
    assert merged["material"]["fric"] == 0.5
    assert merged["material"]["emod_Pa"] == cfg["material"]["emod_Pa"]
    assert cfg["material"]["fric"] == 0.02            # the base is not modified


def test_every_variant_of_the_reduced_config(cfg):
    v = study_variants(cfg, OVERLAYS)
    assert [n for n in v if v[n]["kind"] == "replicate"] == ["rep1"]
    assert v["rep1"]["config"]["seed"] == cfg["seed"] + 1
    sens = [n for n in v if v[n]["kind"] == "sensitivity"]
    assert sens == [f"sens_{o}" for o in cfg["sensitivity"]["overlays"]]
    assert v["sens_kratio_ks_over_kn"]["config"]["material"]["kratio_definition"] == "ks_over_kn"
    assert v["sens_impactor_flat"]["config"]["impact"]["impactor_shape"] == "flat"
    inv = [n for n in v if v[n]["kind"] == "inverse"]
    assert len(inv) == len(cfg["inverse"]["cb_tenf_N"]) * len(cfg["inverse"]["fric"])
    for n in v:                                          # each merged config is a study config
        load_config(v[n]["config"])


def test_equal_inputs_share_their_runs(cfg):
    v = study_variants(cfg, OVERLAYS)
    alias = canonical(v, cfg)
    # the x100 overlay (cb_tenf 1 N, no shear limit) is the sweep point T = 1 N, f = 0.02
    assert alias["inv_tenf1_fric0.02"] == "sens_bonds_x100"
    assert alias["inv_tenf0.01_fric0.02"] == "sens_shearf_no_limit"
    assert alias["rep1"] == "rep1" and alias["sens_impactor_flat"] == "sens_impactor_flat"
    # a flat impactor changes the impact only: it uses the study's packing
    assert packing_owner(v, cfg, "sens_impactor_flat") == STUDY
    assert packing_owner(v, cfg, "sens_bonds_x10") == "sens_bonds_x10"


def _overlay(tmp_path, name, data):
    d = tmp_path / "overlays"
    d.mkdir(exist_ok=True)
    (d / f"{name}.yaml").write_text(yaml.safe_dump(data))
    return d


def test_bad_overlays_are_named(cfg, tmp_path):
    cfg = dict(cfg, sensitivity={"overlays": ["missing"]})
    with pytest.raises(ConfigError, match="missing.yaml does not exist"):
        study_variants(cfg, tmp_path)
    cfg["sensitivity"] = {"overlays": ["bad"]}
    d = _overlay(tmp_path, "bad", {"description": "x", "material": {"fric": -1}})
    with pytest.raises(ConfigError, match=r"overlays/bad.yaml.*\n.*material.fric"):
        study_variants(cfg, d)
    _overlay(tmp_path, "bad", {"description": "x", "outdir": "elsewhere"})
    with pytest.raises(ConfigError, match="may not change"):
        study_variants(cfg, d)
    _overlay(tmp_path, "bad", {"material": {"fric": 0.1}})
    with pytest.raises(ConfigError, match="description"):
        study_variants(cfg, d)
