"""Study variants: the same pipeline on a changed configuration (issue 8).

A variant is the study's config with an overlay merged in; its packing and impacts run
under ``variants/<name>/`` with the same rules and scripts as the study itself.

* replicates ``rep<r>`` (r = 1 .. replicates-1): seed + r; replicate 0 is the study;
* sensitivity ``sens_<overlay>``: ``config/overlays/<overlay>.yaml`` (keys to change plus a
  ``description``), one per reading of docs/study.md §2 that the paper leaves open;
* inverse sweep ``inv_tenf<T>_fric<F>``: bond tensile strength T (N) and friction F on the
  ``inverse.cb_shearf_zero_means`` reading.

Variants whose packing or impact inputs equal another's (or the study's) share its runs:
``canonical`` maps each variant to the one whose outputs stand for it. Every merged config
is validated like the study's own, so a bad overlay stops Snakemake before any job, with
the overlay's file named.
"""
from __future__ import annotations

import copy
import json
from collections.abc import Mapping
from pathlib import Path

import yaml

from soilimpact.stages.config import ConfigError, check_consistency, validate_schema

#: config sections the packing depends on (a change there means a new packing)
PACKING_KEYS = ("seed", "column", "material", "dem", "settling")
#: config sections an impact depends on besides its column
IMPACT_KEYS = ("material", "impact", "dem")
#: top-level keys an overlay may not change (they describe the study, not the material)
FORBIDDEN_OVERLAY_KEYS = ("outdir", "replicates", "velocities_m_s", "sensitivity", "inverse",
                          "calibration", "theory", "calibrate_material")
STUDY = ""   # the study itself, replicate 0


def deep_merge(base: Mapping, overlay: Mapping) -> dict:
    """Copy of ``base`` with ``overlay``'s keys replacing (dicts merged key by key)."""
    out = copy.deepcopy(dict(base))
    for key, value in overlay.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def load_overlay(path) -> tuple[dict, str]:
    """(overlay dict, description) from an overlay file; ConfigError naming the file."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"sensitivity.overlays: overlay file {path} does not exist")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as err:
        raise ConfigError(f"overlay {path} is not valid YAML: {err}") from err
    if not isinstance(data, dict) or not isinstance(data.get("description"), str):
        raise ConfigError(f"overlay {path}: expected a mapping with a 'description' string "
                          "and the config keys to change")
    description = data.pop("description")
    bad = [k for k in data if k in FORBIDDEN_OVERLAY_KEYS]
    if bad:
        raise ConfigError(f"overlay {path}: may not change {bad} (only the material, sample, "
                          "impact and numerical keys)")
    if not data:
        raise ConfigError(f"overlay {path}: changes nothing")
    return data, description


def packing_config(cfg: Mapping) -> dict:
    return {k: cfg[k] for k in PACKING_KEYS}


def impact_config(cfg: Mapping) -> dict:
    return {k: cfg[k] for k in IMPACT_KEYS}


def _key(d) -> str:
    def norm(x):
        if isinstance(x, Mapping):
            return {k: norm(v) for k, v in x.items()}
        if isinstance(x, list):
            return [norm(v) for v in x]
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            return x
        return float(x)                # 1 and 1.0 are the same parameter
    return json.dumps(norm(d), sort_keys=True)


def _checked(cfg, where):
    try:
        validate_schema(cfg)
        check_consistency(cfg)
    except ConfigError as err:
        raise ConfigError(f"{where}: the merged configuration is invalid:\n{err}") from err
    return cfg


def study_variants(cfg: Mapping, overlay_dir) -> dict[str, dict]:
    """Every variant of the study config: name -> {"kind", "description", "overlay",
    "config"} (see module doc). ``overlay_dir``: where the sensitivity overlays live."""
    out: dict[str, dict] = {}
    for r in range(1, int(cfg["replicates"])):
        ov = {"seed": int(cfg["seed"]) + r}
        out[f"rep{r}"] = {"kind": "replicate", "replicate": r,
                          "description": f"replicate {r}: packing seed + {r}", "overlay": ov}
    for name in cfg["sensitivity"]["overlays"]:
        path = Path(overlay_dir) / f"{name}.yaml"
        ov, description = load_overlay(path)
        out[f"sens_{name}"] = {"kind": "sensitivity", "overlay_name": name,
                               "overlay_file": f"{Path(overlay_dir).name}/{name}.yaml",
                               "description": description, "overlay": ov}
    inv = cfg["inverse"]
    for tenf in inv["cb_tenf_N"]:
        for fric in inv["fric"]:
            ov = {"material": {"cb_tenf_N": float(tenf), "fric": float(fric),
                               "cb_shearf_zero_means": inv["cb_shearf_zero_means"]}}
            out[f"inv_tenf{tenf:g}_fric{fric:g}"] = {
                "kind": "inverse", "cb_tenf_N": float(tenf), "fric": float(fric),
                "description": f"cb_tenf = {tenf:g} N, fric = {fric:g} "
                               f"({inv['cb_shearf_zero_means']})", "overlay": ov}
    for name, v in out.items():
        where = (f"overlay {v['overlay_file']}" if v["kind"] == "sensitivity"
                 else f"variant {name}")
        v["config"] = _checked(deep_merge(cfg, v["overlay"]), where)
    return out


def canonical(variants: Mapping[str, dict], cfg: Mapping) -> dict[str, str]:
    """name -> the variant (or STUDY) whose runs stand for it: the first one with the same
    packing and impact inputs, the study itself first."""
    seen = {_key([packing_config(cfg), impact_config(cfg)]): STUDY}
    out = {}
    for name, v in variants.items():
        k = _key([packing_config(v["config"]), impact_config(v["config"])])
        out[name] = seen.setdefault(k, name)
    return out


def packing_owner(variants: Mapping[str, dict], cfg: Mapping, name: str) -> str:
    """The variant (or STUDY) whose packing this variant's impacts use."""
    target = _key(packing_config(variants[name]["config"]))
    if _key(packing_config(cfg)) == target:
        return STUDY
    for other, v in variants.items():
        if _key(packing_config(v["config"])) == target:
            return other
    return name
