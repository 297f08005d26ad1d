"""Load, validate and convert the study configuration (config/config.yaml).

Three layers, each usable alone:

* `validate_schema(cfg)`: the JSON schema (workflow/schemas/config.schema.yaml): types,
  ranges, enums, no unknown key, every key present. Errors name the dotted key.
* `check_consistency(cfg)`: what a JSON schema cannot say (balls against the mould,
  distinct velocities, an existing packing file, ...). The Snakefile calls it too.
* `si(cfg)`: the single unit conversion of the project, `*_mm` keys -> `*_m` keys.

`load_config` does the first two on a file or a dict and returns a checked copy.
Keys keep the units of their names throughout: a config dict is in mm where a key says
`_mm`; code that computes calls `si()` once and works in SI from then on.
"""

from __future__ import annotations

import copy
import math
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import jsonschema
import yaml

#: Where the schema lives in the source tree (src layout: src/soilimpact/stages/ -> repo root).
DEFAULT_SCHEMA_PATH = (Path(__file__).resolve().parents[3] / "workflow" / "schemas"
                       / "config.schema.yaml")

#: Output folders are named v{v:g}; this is the Snakefile's wildcard constraint for v.
VELOCITY_NAME_PATTERN = re.compile(r"\d+(\.\d+)?")

#: Lowest porosity any packing of equal non-overlapping spheres can have (Kepler, fcc/hcp).
DENSEST_SPHERE_POROSITY = 1.0 - math.pi / math.sqrt(18.0)


class ConfigError(ValueError):
    """A configuration value is invalid; the message starts with the dotted key."""


# ---------------------------------------------------------------------------- loading

def load_config(path_or_dict: str | Path | Mapping, schema_path: str | Path | None = None) -> dict:
    """Read (if a path), validate and consistency-check a study configuration.

    Returns a new dict (the argument is never modified), in the units of its key names.
    Raises ConfigError naming every offending key.
    """
    if isinstance(path_or_dict, Mapping):
        cfg = copy.deepcopy(dict(path_or_dict))
    else:
        path = Path(path_or_dict)
        try:
            with open(path, encoding="utf-8") as stream:
                cfg = yaml.safe_load(stream)
        except OSError as err:
            raise ConfigError(f"config file {path}: {err.strerror}") from err
        except yaml.YAMLError as err:
            raise ConfigError(f"config file {path} is not valid YAML: {err}") from err
    validate_schema(cfg, schema_path)
    check_consistency(cfg)
    return cfg


def load_schema(schema_path: str | Path | None = None) -> dict:
    path = Path(schema_path) if schema_path is not None else DEFAULT_SCHEMA_PATH
    if not path.is_file():
        raise ConfigError(
            f"config schema not found at {path}; pass schema_path= when the package is "
            "used outside its source tree"
        )
    with open(path, encoding="utf-8") as stream:
        return yaml.safe_load(stream)


def validate_schema(cfg: Any, schema_path: str | Path | None = None) -> Any:
    """Validate `cfg` in place against the schema, filling defaults of optional keys.

    Integer-valued floats of integer keys (`3.0e+6` steps) become ints, so that code
    downstream can count with them. Returns `cfg`. All errors are reported at once.
    """
    schema = load_schema(schema_path)
    validator_cls = jsonschema.validators.validator_for(
        schema, default=jsonschema.Draft202012Validator)
    validator_cls.check_schema(schema)
    validator = _with_defaults(validator_cls)(schema)
    errors = sorted(validator.iter_errors(cfg), key=lambda e: [str(p) for p in e.absolute_path])
    if errors:
        lines = [line for err in errors for line in _explain(err, schema)]
        raise ConfigError(lines[0] if len(lines) == 1
                          else "invalid configuration:\n  " + "\n  ".join(lines))
    _integers_to_int(cfg, schema, schema)
    return cfg


#: Numeric text as `snakemake --config` may hand it over ('1', '2.5', '1e8', '-3').
_NUMBER_TEXT = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")
_INTEGER_TEXT = re.compile(r"[+-]?\d+")


def numbers_from_command_line(cfg: Any, command_line: Mapping | None,
                              schema_path: str | Path | None = None) -> list[str]:
    """Numeric text given on the command line for number-typed keys, made numbers, in place.

    `snakemake --config "velocities_m_s=[1,2,6]"` hands the list's elements over as text
    ('1', '2', '6'; only a bare top-level value is parsed as a number). Where such text
    stands in `cfg` for a key the schema types as a number or an integer, and the same
    text is in `command_line` (Snakemake's `workflow.config_settings.config`) at the same
    place, it becomes an int ('1') or a float ('2.5', '1.0e8'), as YAML in a file would
    give. Text from a config file is never touched: the schema refuses it there.
    Returns the dotted keys converted.
    """
    if not command_line:
        return []
    root = load_schema(schema_path)
    converted: list[str] = []

    def walk(node, given, schema, path):
        schema = _subschema(root, schema)
        if isinstance(node, dict) and isinstance(given, Mapping):
            for key, value in given.items():
                if key in node:
                    sub = schema.get("properties", {}).get(key, {})
                    node[key] = walk(node[key], value, sub, path + [key])
            return node
        if isinstance(node, list) and isinstance(given, list) and len(node) == len(given):
            return [walk(item, item_given, schema.get("items", {}), path + [k])
                    for k, (item, item_given) in enumerate(zip(node, given))]
        if (isinstance(node, str) and node == given and _NUMBER_TEXT.fullmatch(node.strip())
                and _takes_a_number(root, schema)):
            converted.append(_dotted(path))
            text = node.strip()
            return int(text) if _INTEGER_TEXT.fullmatch(text) else float(text)
        return node

    walk(cfg, command_line, root, [])
    return converted


def _takes_a_number(root: dict, schema: dict) -> bool:
    """Whether `schema` admits a number: its type, or a branch of oneOf / anyOf
    (`impact.max_time_s`: "auto" or a number)."""
    schema = _subschema(root, schema)
    types = schema.get("type")
    if {"number", "integer"} & set(types if isinstance(types, list) else [types]):
        return True
    return any(_takes_a_number(root, branch)
               for branch in schema.get("oneOf", []) + schema.get("anyOf", []))


def _with_defaults(validator_cls):
    """The jsonschema FAQ recipe (also Snakemake's): `properties` fills `default`s."""
    validate_properties = validator_cls.VALIDATORS["properties"]

    def properties_with_defaults(validator, properties, instance, schema):
        if isinstance(instance, dict):
            for key, subschema in properties.items():
                if "default" in subschema:
                    instance.setdefault(key, copy.deepcopy(subschema["default"]))
        yield from validate_properties(validator, properties, instance, schema)

    return jsonschema.validators.extend(validator_cls, {"properties": properties_with_defaults})


def _dotted(path) -> str:
    return ".".join(str(p) for p in path)


def _subschema(root: dict, schema: dict) -> dict:
    """Follow a local `$ref` (only `#/$defs/...` is used in our schema)."""
    ref = schema.get("$ref")
    if ref and ref.startswith("#/"):
        target = root
        for part in ref[2:].split("/"):
            target = target[part]
        return {**target, **{k: v for k, v in schema.items() if k != "$ref"}}
    return schema


def _schema_at(root: dict, path) -> dict:
    """The (property) schema that describes the instance at `path`, for its description."""
    schema = root
    for part in path:
        schema = _subschema(root, schema)
        if isinstance(part, int):
            schema = schema.get("items", {})
        else:
            schema = schema.get("properties", {}).get(part, {})
    return schema


def _explain(err: jsonschema.ValidationError, root: dict) -> list[str]:
    """One line per problem, each starting with the dotted key it concerns."""
    path = list(err.absolute_path)
    if err.validator == "additionalProperties" and isinstance(err.instance, dict):
        known = set(err.schema.get("properties", {}))
        return [
            f"{_dotted(path + [key])}: unknown key (allowed here: {', '.join(sorted(known))})"
            for key in err.instance
            if key not in known
        ]
    if err.validator == "required" and isinstance(err.instance, dict):
        return [
            f"{_dotted(path + [key])}: missing (every key is required; see config/config.yaml)"
            for key in err.validator_value
            if key not in err.instance
        ]
    where = _dotted(path) or "config"
    line = f"{where}: {err.message}"
    description = _schema_at(root, path).get("description")
    if description:
        line += f" -- {description}"
    if (err.validator == "type" and isinstance(err.instance, str)
            and _looks_like_number(err.instance)):
        # PyYAML (YAML 1.1) reads 1.0e8 as text: its float syntax wants an exponent sign
        line += (f" (YAML reads {err.instance!r} as text: write e.g. 1.0e+8 with the exponent "
                 "sign)")
    return [line]


def _looks_like_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _integers_to_int(instance, schema: dict, root: dict) -> None:
    schema = _subschema(root, schema)
    if isinstance(instance, dict):
        for key, sub in schema.get("properties", {}).items():
            if key in instance:
                if (_subschema(root, sub).get("type") == "integer"
                        and isinstance(instance[key], float)):
                    instance[key] = int(instance[key])
                else:
                    _integers_to_int(instance[key], sub, root)
    elif isinstance(instance, list) and "items" in schema:
        for item in instance:
            _integers_to_int(item, schema["items"], root)


# ------------------------------------------------------------------- semantic checks

def nominal_radii_mm(column: Mapping) -> tuple[float, float]:
    """(r_min, r_max) in mm such that `n_balls` relaxed balls fill the mould (docs/study.md §2).

    Radii are uniform in [r_min, q r_min] (q = radius_ratio), so E[r^3] =
    r_min^3 (q^4 - 1) / (4 (q - 1)); the balls' volume equals (1 - porosity) of the mould
    at the relaxed porosity guess. Paper column: r_min ~ 0.952 mm.
    """
    q = float(column["radius_ratio"])
    mean_cube_factor = 1.0 if q == 1.0 else (q**4 - 1.0) / (4.0 * (q - 1.0))
    mould_volume_mm3 = math.pi * column["radius_mm"] ** 2 * column["length_mm"]
    solid_volume_mm3 = (1.0 - column["relaxed_porosity_guess"]) * mould_volume_mm3
    r_min_mm = (solid_volume_mm3
                / (column["n_balls"] * 4.0 / 3.0 * math.pi * mean_cube_factor)) ** (1.0 / 3.0)
    return r_min_mm, q * r_min_mm


def velocity_name(v_m_s: float) -> str:
    """The `{v}` of output paths (impact/v{v}/...): `{:g}`, e.g. 1 -> "1", 2.5 -> "2.5"."""
    return f"{v_m_s:g}"


def check_consistency(cfg: Mapping) -> None:
    """Checks beyond the schema. `cfg` must already satisfy the schema.

    Raises ConfigError naming the key at fault (all problems at once).
    """
    problems = (_velocity_problems(cfg) + _column_problems(cfg["column"]) + _impact_problems(cfg)
                + _calibration_problems(cfg["calibration"])
                + box_problems(cfg["calibrate_material"]))
    if problems:
        raise ConfigError(problems[0] if len(problems) == 1
                          else "inconsistent configuration:\n  " + "\n  ".join(problems))


def _velocity_problems(cfg: Mapping) -> list[str]:
    problems = []
    names: dict[str, list] = {}
    for v in cfg["velocities_m_s"]:
        name = velocity_name(v)
        names.setdefault(name, []).append(v)
        # the name must round-trip, else two close velocities share one folder
        if not VELOCITY_NAME_PATTERN.fullmatch(name) or float(name) != v:
            problems.append(
                f"velocities_m_s: {v!r} m/s does not survive its output name v{name} "
                "(use at most 6 significant digits and no exponent)"
            )
    for name, group in names.items():
        if len(group) > 1:
            problems.append(f"velocities_m_s: velocities must be unique, {group} all give the "
                            f"output folder v{name}")
    v_max = max(cfg["velocities_m_s"])
    if cfg["theory"]["curve_v_max_m_s"] < v_max:
        problems.append(
            f"theory.curve_v_max_m_s: {cfg['theory']['curve_v_max_m_s']:g} m/s is below the "
            f"largest impact velocity {v_max:g} m/s, which Fig. 2 must show"
        )
    return problems


def _column_problems(column: Mapping) -> list[str]:
    problems = []
    porosity = column["relaxed_porosity_guess"]
    if porosity < DENSEST_SPHERE_POROSITY:
        problems.append(
            f"column.relaxed_porosity_guess: {column['n_balls']} balls cannot fit the mould "
            f"volume at porosity {porosity:g} without overlapping: no packing of spheres is "
            f"denser than porosity {DENSEST_SPHERE_POROSITY:.4f}"
        )
    r_min_mm, r_max_mm = nominal_radii_mm(column)
    sizing = (f"r_min {r_min_mm:.3g} mm, r_max {r_max_mm:.3g} mm for {column['n_balls']} balls "
              f"at porosity {porosity:g}")
    if column["radius_mm"] <= r_max_mm:
        problems.append(
            f"column.radius_mm: mould radius {column['radius_mm']:g} mm is narrower than the "
            f"largest ball ({sizing})"
        )
    if column["n_balls"] < column["n_layers"]:
        problems.append(f"column.n_layers: {column['n_layers']} layers for only "
                        f"{column['n_balls']} balls")
    layer_mm = column["length_mm"] / column["n_layers"]
    if 2.0 * r_max_mm > layer_mm:
        problems.append(
            f"column.n_balls: {column['n_balls']} balls of r_min {r_min_mm:.3g} mm cannot fit "
            f"the mould volume at porosity {porosity:g} in {column['n_layers']} layers: the "
            f"largest diameter {2 * r_max_mm:.3g} mm exceeds the layer thickness {layer_mm:.3g} mm"
        )
    if column["source"] == "file":
        source_file = column["source_file"]
        if not source_file or not Path(source_file).is_file():
            problems.append(
                f"column.source_file: {source_file!r} is not an existing file, but "
                "column.source is 'file' "
                "(relative paths are taken from the working directory)"
            )
    return problems


def _impact_problems(cfg: Mapping) -> list[str]:
    # The theory's rigid plane covers the whole end (paper Fig. 1); a narrower impactor
    # would punch into the column and d0/d would measure something else.
    impact, column = cfg["impact"], cfg["column"]
    if impact["impactor_radius_mm"] < column["radius_mm"]:
        return [
            f"impact.impactor_radius_mm: {impact['impactor_radius_mm']:g} mm is smaller than "
            f"the column radius {column['radius_mm']:g} mm; the impactor must cover the column end"
        ]
    return []


def _calibration_problems(cal: Mapping) -> list[str]:
    problems = []
    if cal["theory_sigma3_Pa"] not in cal["sigma3_Pa"]:
        problems.append(f"calibration.theory_sigma3_Pa: {cal['theory_sigma3_Pa']:g} Pa is not "
                        f"one of calibration.sigma3_Pa {cal['sigma3_Pa']}")
    if cal["fit_strain_min"] >= cal["max_axial_strain"]:
        problems.append(f"calibration.fit_strain_min: {cal['fit_strain_min']:g} must be below "
                        f"calibration.max_axial_strain {cal['max_axial_strain']:g}")
    if cal["rate_check_speed_factor"] == 1:
        problems.append("calibration.rate_check_speed_factor: 1 would repeat the same test; "
                        "use e.g. 2")
    return problems


# -------------------------------------------------------------------- unit conversion

def si(cfg: Mapping) -> dict:
    """Deep copy with every `<name>_mm` key replaced by `<name>_m` = value / 1000.

    Applies at every depth and to lists of numbers; nothing else changes (other keys,
    key order). The one place where the project converts units.
    """
    if isinstance(cfg, Mapping):
        converted = {}
        for key, value in cfg.items():
            if isinstance(key, str) and key.endswith("_mm"):
                new_key = key[: -len("_mm")] + "_m"
                if new_key in cfg:
                    raise ConfigError(f"{key}: both {key} and {new_key} are present; cannot "
                                      "convert to SI")
                converted[new_key] = _mm_to_m(key, value)
            else:
                converted[key] = si(value)
        return converted
    if isinstance(cfg, list):
        return [si(item) for item in cfg]
    return copy.deepcopy(cfg)


def _mm_to_m(key: str, value):
    if isinstance(value, list):
        return [_mm_to_m(key, item) for item in value]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{key}: a length in mm must be a number, not {value!r}")
    return value / 1000.0


# ---- the material calibration's search box (issue 30; stages.material_calibration)

#: sections of the configuration a box may search (the material, the sample's making and
#: the impact); the study's description (outdir, velocities, theory, ...) may not change
BOX_SECTIONS = ("material", "column", "settling", "impact", "dem")

def param_name(entry: Mapping) -> str:
    """The optimizer's (and the history's) name of a box entry: its key, or key/relative_to."""
    return entry["key"] + (f"/{entry['relative_to']}" if entry["relative_to"] else "")


def _schema_leaf(schema: Mapping, dotted: str):
    node = schema
    for part in dotted.split("."):
        props = node.get("properties") if isinstance(node, Mapping) else None
        if not props or part not in props:
            return None
        node = props[part]
        if "$ref" in node:
            ref = node["$ref"].split("/")[-1]
            node = {**schema["$defs"][ref], **{k: v for k, v in node.items() if k != "$ref"}}
    return node


def box_problems(section: Mapping, schema: Mapping | None = None) -> list[str]:
    """What is wrong with ``calibrate_material``'s box, one line per problem naming the key
    (an unknown or non-numeric configuration key, an empty or inverted range, a log range
    through zero, a budget that is not whole rounds)."""
    schema = load_schema() if schema is None else schema
    problems, names = [], []
    for i, e in enumerate(section["box"]):
        where = f"calibrate_material.box[{i}]"
        for k in ("key", "relative_to"):
            key = e[k]
            if k == "relative_to" and not key:
                continue
            leaf = _schema_leaf(schema, key)
            if key.split(".")[0] not in BOX_SECTIONS:
                problems.append(f"{where}.{k}: {key} is not in a section a box may search "
                                f"({', '.join(BOX_SECTIONS)})")
            elif leaf is None:
                problems.append(f"{where}.{k}: {key} is not a configuration key (the schema "
                                "workflow/schemas/config.schema.yaml does not know it)")
            elif leaf.get("type") not in ("number", "integer"):
                problems.append(f"{where}.{k}: {key} is not a numeric key")
        if not e["low"] < e["high"]:
            problems.append(f"{where}: low {e['low']:g} must be below high {e['high']:g}")
        if e["log"] and e["low"] <= 0:
            problems.append(f"{where}: a log range needs low > 0, got {e['low']:g}")
        names.append(param_name(e))
    if len(set(names)) != len(names):
        problems.append(f"calibrate_material.box: a parameter appears twice ({names})")
    keys = [e["key"] for e in section["box"]]
    for i, e in enumerate(section["box"]):
        if e["relative_to"] and e["relative_to"] in keys and keys.index(e["relative_to"]) > i:
            problems.append(f"calibrate_material.box[{i}].relative_to: {e['relative_to']} "
                            "must come before the entry that refers to it")
    if section["budget_evaluations"] % section["batch_size"]:
        problems.append(f"calibrate_material.budget_evaluations: "
                        f"{section['budget_evaluations']} is not a whole number of rounds of "
                        f"batch_size {section['batch_size']}")
    return problems
