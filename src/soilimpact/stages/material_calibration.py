"""Which DEM material reproduces Table 1? The calibration's stage logic (issue 30).

The search box is the configuration's ``calibrate_material.box``: a list of
configuration keys (``material.cb_tenf_N``), each with a range and a log flag; an entry
with ``relative_to`` searches the ratio of its key to another key's value (the bond
shear strength as a multiple of the tensile strength). An evaluation is a variant of the
calibration's base configuration (``calibrate_material.base_configfile``, by default the
reduced column) with the proposal's values merged in: the study's own packing and impact
rules run it, under ``calibrate_material/runs/<packing id>/`` (and ``.../<impact
id>/v<v>/`` for the impacts), where the ids are hashes of the inputs, so that evaluations
with equal inputs (a repeated point, the screening's, the confirmation's) share their runs.

The optimizer is optuna's TPE sampler (multivariate, constant liar) behind the
ask-and-tell interface; its state is an optuna journal file under the outdir. Round k
tells the optimizer round k-1's misfits and asks ``batch_size`` proposals; the trials of a
round carry the round and slot as user attributes, so a round asked again (a killed job,
a rerun) gets the same trials back instead of new ones. The sampler of round k is seeded
with ``seed`` and k, so the proposals are a function of the journal's contents.

An evaluation whose misfit is undefined (an impactor that did not stop within the run, a
blow-up) gets the configured ``penalty_misfit`` and status "penalty", so the optimizer
learns from it (a NaN would make it discard the trial).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

from soilimpact.analysis.misfit import table1_misfit
from soilimpact.analysis.theory import table1
from soilimpact.stages.config import ConfigError, load_config, param_name
from soilimpact.stages.variants import (
    _checked,
    _key,
    deep_merge,
    impact_config,
    packing_config,
)

#: the journal file of the optimizer's state, under the calibration's folder
JOURNAL = "optuna_journal.log"


# ---- the box


def calibration_base(cfg: Mapping, basedir) -> dict:
    """The configuration the evaluations vary: ``base_configfile`` (relative to the
    workflow's folder) read and validated, or ``cfg`` itself when it is ""."""
    name = cfg["calibrate_material"]["base_configfile"]
    if not name:
        return dict(cfg)
    path = Path(basedir) / name
    if not path.is_file():
        raise ConfigError(f"calibrate_material.base_configfile: {name} does not exist")
    try:
        return load_config(path)
    except ConfigError as err:
        raise ConfigError(f"calibrate_material.base_configfile {name}:\n{err}") from err


_REQUIRED = object()


def _get(cfg: Mapping, dotted: str, default=_REQUIRED):
    """The value at a dotted key; ``default`` where an optional key is absent (e.g.
    material.rr_fric, absent = 0 = off)."""
    node = cfg
    for part in dotted.split("."):
        if default is not _REQUIRED and (not isinstance(node, Mapping) or part not in node):
            return default
        node = node[part]
    return node


def overlay_of(params: Mapping[str, float], box: Sequence[Mapping], base: Mapping) -> dict:
    """The configuration keys a proposal sets: {section: {key: value}}; a relative entry's
    value is its ratio times the (proposed or base) value of ``relative_to``."""
    values: dict[str, float] = {}
    for e in box:
        x = float(params[param_name(e)])
        if e["relative_to"]:
            ref = values.get(e["relative_to"], _get(base, e["relative_to"]))
            x *= float(ref)
        values[e["key"]] = x
    overlay: dict = {}
    for dotted, x in values.items():
        node = overlay
        parts = dotted.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        leaf = _get(base, dotted, 0.0)            # an optional key absent: a float
        node[parts[-1]] = (
            int(round(x)) if isinstance(leaf, int) and not isinstance(leaf, bool) else x
        )
    return overlay


def evaluation_config(base: Mapping, overlay: Mapping, where: str) -> dict:
    """``base`` with ``overlay`` merged in, validated like the study's configuration."""
    return _checked(deep_merge(base, overlay), where)


def _digest(obj) -> str:
    return hashlib.sha256(_key(obj).encode()).hexdigest()[:10]


def run_ids(cfg: Mapping) -> tuple[str, str]:
    """(packing id, impact id) of a configuration: hashes of what the packing and the
    impact depend on (variants.PACKING_KEYS, IMPACT_KEYS). The packing depends on the
    whole material section, bond strengths included: the bonds are installed before the
    rest of protocol step 3, during which weak bonds break (cb_tenf 0.01 N: all of them)."""
    return "p" + _digest(packing_config(cfg)), "i" + _digest(impact_config(cfg))


def table1_reference(cfg: Mapping, velocities) -> dict[float, tuple[float, float]]:
    """v0 -> (eps1, d0/d) of Table 1 (Eqs. 12 and 17, paper convention) at ``cfg``'s theory."""
    th = cfg["theory"]
    t = table1(th["paper_a"], th["paper_b"], th["paper_rho"], list(velocities), "paper")
    return {float(r.v0_m_s): (float(r.eps1), float(r.d0_over_d)) for r in t.itertuples()}


def evaluate(metrics: Sequence[Mapping], reference: Mapping, penalty: float) -> dict:
    """The misfit of one evaluation, with the penalty where it is undefined: adds
    ``objective`` (the number told to the optimizer) and ``status`` ("ok" | "penalty")."""
    res = table1_misfit(metrics, reference)
    ok = res["misfit"] is not None and math.isfinite(res["misfit"])
    return {
        **res,
        "objective": res["misfit"] if ok else float(penalty),
        "status": "ok" if ok else "penalty",
    }


# ---- what the optimizer's state depends on


def fingerprint(base: Mapping, section: Mapping) -> str:
    """What the journal's trials depend on: the base configuration's packing and impact
    sections, its velocities and theory, the box and the sampler settings (not the
    budget, which may grow)."""
    keep = {
        k: section[k] for k in ("box", "batch_size", "seed", "n_startup_trials", "penalty_misfit")
    }
    return _digest(
        [packing_config(base), impact_config(base), base["velocities_m_s"], base["theory"], keep]
    )


def proposals_record(proposals: Sequence[Mapping], box, base: Mapping, k: int) -> dict:
    """The round file's content: each proposal with the configuration keys it sets and the
    ids of its runs."""
    rows = []
    for p in proposals:
        ov = overlay_of(p["params"], box, base)
        pk, ik = run_ids(evaluation_config(base, ov, f"calibration trial {p['trial']}"))
        rows.append({**p, "overlay": ov, "packing_id": pk, "impact_id": ik})
    return {"round": k, "proposals": rows}


def read_json(path) -> dict:
    with open(path, encoding="utf-8") as fh:
        return json.load(fh)
