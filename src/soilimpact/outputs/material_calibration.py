"""The calibration's tables and its verdict (issue 30; soilimpact.stages.material_calibration).

* ``history_frame``: one row per evaluation (trial order) with its round, parameters,
  objective (the misfit, or the penalty), status and the running best;
* ``best_record``: best.json, the best evaluation with its per-velocity values against
  Table 1 and its provenance;
* ``verdict_text``: verdict.md, computed from the history: is there a material within
  CLOSE_MISFIT of Table 1 in the box, and if not, what the evaluations say about why;
* ``screening_markdown``, ``confirm_frame``: the screening's and the confirmation's tables.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from soilimpact.analysis.misfit import CLOSE_MISFIT
from soilimpact.analysis.results import by_velocity, ensemble
from soilimpact.outputs.tables import markdown_table
from soilimpact.stages.atomic import atomic_write
from soilimpact.stages.config import param_name

#: a best point within this fraction of its range (in its search scale) from a bound of
#: the box "sits at the edge": a larger box might hold a better one
EDGE_FRACTION = 0.05


def history_frame(evaluations: Sequence[Mapping], box: Sequence[Mapping]) -> pd.DataFrame:
    rows = []
    for i, ev in enumerate(sorted(evaluations, key=lambda e: int(e["trial"]))):
        row = {"evaluation": i, "round": int(ev["round"]), "trial": int(ev["trial"])}
        for e in box:
            row[param_name(e)] = float(ev["params"][param_name(e)])
        row.update(
            misfit=float(ev["objective"]),
            status=ev["status"],
            misfit_defined=(float("nan") if ev["misfit"] is None else ev["misfit"]),
            rms_eps1=(float("nan") if ev["rms_eps1"] is None else ev["rms_eps1"]),
            rms_d0_over_d=(float("nan") if ev["rms_d0_over_d"] is None else ev["rms_d0_over_d"]),
            reason=ev["reason"],
            packing_id=ev["packing_id"],
            impact_id=ev["impact_id"],
        )
        rows.append(row)
    frame = pd.DataFrame(rows)
    frame["running_best"] = frame["misfit"].cummin()
    return frame


def best_evaluation(evaluations: Sequence[Mapping]) -> Mapping:
    """The evaluation of least objective (a defined misfit before any penalty; the earlier
    trial on a tie)."""
    return min(
        evaluations, key=lambda e: (e["status"] != "ok", float(e["objective"]), int(e["trial"]))
    )


def best_record(evaluations, box, section, base_cfg, best_cfg, code_version) -> dict:
    ev = best_evaluation(evaluations)
    return {
        "trial": int(ev["trial"]),
        "round": int(ev["round"]),
        "params": ev["params"],
        "config_keys": ev["overlay"],
        "misfit": ev["misfit"],
        "objective": ev["objective"],
        "status": ev["status"],
        "rms_eps1": ev["rms_eps1"],
        "rms_d0_over_d": ev["rms_d0_over_d"],
        "reason": ev["reason"],
        "close_misfit": CLOSE_MISFIT,
        "within_close_misfit": ev["misfit"] is not None and ev["misfit"] < CLOSE_MISFIT,
        "per_velocity": ev["per_velocity"],
        "n_evaluations": len(evaluations),
        "budget_evaluations": section["budget_evaluations"],
        "box": list(box),
        "base_configfile": section["base_configfile"] or "(the study's)",
        "optimizer": {
            "library": "optuna",
            "sampler": "TPE (multivariate, constant liar)",
            "seed": section["seed"],
            "n_startup_trials": section["n_startup_trials"],
            "batch_size": section["batch_size"],
        },
        "packing_seed": best_cfg["seed"],
        "packing_id": ev["packing_id"],
        "impact_id": ev["impact_id"],
        "units": {
            "misfit": "1 (RMS of eps1 and d0/d against Table 1)",
            "eps1": "1",
            "d0_over_d": "1",
            "v0_m_s": "m/s",
            "params": "as the configuration keys (a relative entry: the ratio key / relative_to)",
        },
        "config": best_cfg,
        "code_version": code_version,
    }


def _scaled(e: Mapping, x: float) -> float:
    lo, hi = float(e["low"]), float(e["high"])
    if e["log"]:
        return (math.log10(x) - math.log10(lo)) / (math.log10(hi) - math.log10(lo))
    return (x - lo) / (hi - lo)


def verdict_text(history: pd.DataFrame, best: Mapping, box: Sequence[Mapping]) -> str:
    """verdict.md: every statement computed from the history and the best point."""
    n, ok = len(history), history[history["status"] == "ok"]
    lines = [
        "# Which DEM material reproduces Table 1? Verdict of the calibration\n",
        f"{n} evaluations ({len(ok)} with a defined misfit, {n - len(ok)} with the "
        f"penalty) of the box {', '.join(param_name(e) for e in box)}; misfit = "
        "sqrt((RMS_eps1^2 + RMS_d0/d^2)/2) over the velocities against Table 1, at the "
        "zero-velocity instant.\n",
    ]
    if ok.empty:
        lines.append(
            f"**No evaluation has a defined misfit**: none of the {n} materials gave "
            "eps1 and d0/d at the zero-velocity instant at every velocity, so none "
            "reproduces Table 1. Reasons, first evaluation: "
            f"{history['reason'].iloc[0]}\n"
        )
        return "\n".join(lines)
    m = float(best["misfit"])
    point = ", ".join(f"{k} = {v:.4g}" for k, v in best["params"].items())
    if m < CLOSE_MISFIT:
        lines.append(
            f"**A material within RMS {CLOSE_MISFIT:g} of Table 1 exists in the "
            f"box**: {point} (trial {best['trial']}) has misfit {m:.4f} (eps1 "
            f"{best['rms_eps1']:.4f}, d0/d {best['rms_d0_over_d']:.4f}).\n"
        )
    else:
        lines.append(
            f"**No material within RMS {CLOSE_MISFIT:g} of Table 1 was found** in "
            f"{n} evaluations. The optimizer's best is {point} (trial "
            f"{best['trial']}), misfit {m:.4f} (eps1 {best['rms_eps1']:.4f}, d0/d "
            f"{best['rms_d0_over_d']:.4f}).\n"
        )
        lines.append("Why none closer can be expected, from these evaluations:\n")
        e_min, d_min = ok["rms_eps1"].min(), ok["rms_d0_over_d"].min()
        lines.append(
            f"- Each measure on its own: the smallest RMS miss of eps1 over all "
            f"evaluations is {e_min:.4f}, of d0/d {d_min:.4f}, so the misfit of every "
            "evaluated material is at least sqrt((min RMS_eps1^2 + min RMS_d0/d^2)/2)"
            f" = {math.sqrt((e_min**2 + d_min**2) / 2):.4f}; the best reaches "
            f"{m:.4f}."
        )
        half = n // 2
        if half >= 1:
            before = float(history["running_best"].iloc[half - 1])
            lines.append(
                f"- Convergence: the best misfit after {half} evaluations was "
                f"{before:.4f}, after {n}: {m:.4f} (an improvement of "
                f"{before - m:.4f} over the second half of the budget)."
            )
        per = best["per_velocity"]
        de = [r["eps1"] - r["eps1_table1"] for r in per if r["eps1"] is not None]
        dd = [r["d0_over_d"] - r["d0_over_d_table1"] for r in per if r["d0_over_d"] is not None]
        if de:
            lines.append(
                f"- The best point's eps1 is {_sign_words(de)} (DEM - "
                f"Table 1 from {min(de):+.3f} to {max(de):+.3f}); its d0/d is "
                f"{_sign_words(dd)} (from {min(dd):+.3f} to {max(dd):+.3f})."
            )
        edges = []
        for e in box:
            s = _scaled(e, float(best["params"][param_name(e)]))
            if s <= EDGE_FRACTION or s >= 1 - EDGE_FRACTION:
                edges.append(f"{param_name(e)} at its {'lower' if s < 0.5 else 'upper'} bound")
        lines.append(
            "- "
            + (
                f"The best point sits at the edge of the box ({'; '.join(edges)})"
                ": a material beyond it might come closer."
                if edges
                else "The best point lies inside the box (no parameter within "
                f"{EDGE_FRACTION:.0%} of a bound)."
            )
        )
        lines.append("")
    return "\n".join(lines)


def _sign_words(diffs) -> str:
    if all(x > 0 for x in diffs):
        return "above Table 1's"
    if all(x < 0 for x in diffs):
        return "below Table 1's"
    return "on both sides of Table 1's"


def write_history(path, frame: pd.DataFrame) -> None:
    with atomic_write(path) as fh:
        frame.to_csv(fh, index=False, float_format="%.6g", lineterminator="\n")


def write_json(path, data: Mapping) -> None:
    with atomic_write(path) as fh:
        json.dump(data, fh, indent=1, default=float)
        fh.write("\n")


def write_text(path, text: str) -> None:
    with atomic_write(path) as fh:
        fh.write(text)


def screening_markdown(
    frame: pd.DataFrame, order: Sequence[str], screening: Mapping, code_version: str
) -> str:
    show = frame[
        [
            "output",
            "parameter",
            "mu_star",
            "mu_star_conf",
            "mu",
            "sigma",
            "n_standin",
            "n_undefined",
        ]
    ]
    return "\n".join(
        [
            "# Which micro-parameter matters? Morris screening\n",
            f"Morris elementary effects (SALib), {screening['trajectories']} trajectories on "
            f"{screening['levels']} levels over the calibration's box; outputs eps1 and d0/d at "
            "the zero-velocity instant at each screening velocity (`eps1_v1`: at 1 m/s). A log "
            "parameter is sampled in log10 of its value; every effect is the output's change per "
            "the parameter's whole range in the box (its unit: the output's, here 1), so that "
            "parameters compare. mu*: mean |elementary effect| (influence), sigma: their "
            "spread (non-linearity, interaction). `n_standin`: points whose zero-velocity value "
            "was missing and which stand in with the value at the end of the run; "
            "`n_undefined`: with neither (the design's median stands in).\n",
            "**Ranking** (mu* relative to each output's largest, summed): "
            + ", ".join(order)
            + "\n",
            markdown_table(show, float_format="{:.4f}"),
            f"\nWritten by soilimpact {code_version}.\n",
        ]
    )


def confirm_frame(metrics: Sequence[Mapping], reference: Mapping) -> pd.DataFrame:
    """Per velocity: eps1 and d0/d of the best point over the packing seeds (mean, sample
    standard deviation, n) against Table 1."""
    rows = []
    for v0, ms in by_velocity(metrics):
        e_ref, d_ref = reference[v0]
        row = {"v0_m_s": v0, "eps1_table1": e_ref, "d0_over_d_table1": d_ref}
        for key in ("eps1", "d0_over_d"):
            mean, sd, k = ensemble(ms, key)
            row[f"{key}_mean"] = np.nan if mean is None else mean
            row[f"{key}_sd"] = np.nan if sd is None else sd
            row[f"{key}_n"] = k
            row[f"{key}_min"] = min((m[key] for m in ms if m.get(key) is not None), default=np.nan)
            row[f"{key}_max"] = max((m[key] for m in ms if m.get(key) is not None), default=np.nan)
        rows.append(row)
    return pd.DataFrame(rows)


def confirm_markdown(frame: pd.DataFrame, best: Mapping, n_seeds: int, code_version: str) -> str:
    point = ", ".join(f"{k} = {v:.4g}" for k, v in best["params"].items())
    rms = {}
    for key in ("eps1", "d0_over_d"):
        d = frame[f"{key}_mean"] - frame[f"{key}_table1"]
        rms[key] = float(np.sqrt(np.mean(d**2))) if d.notna().all() else float("nan")
    mis = math.sqrt((rms["eps1"] ** 2 + rms["d0_over_d"] ** 2) / 2)
    return "\n".join(
        [
            "# Confirmation of the calibrated material\n",
            f"The calibration's best point ({point}; misfit {best['objective']:.4f} on the "
            "calibration's "
            f"configuration) on the study's configuration with {n_seeds} packing seeds. Misfit "
            f"of the seeds' mean against Table 1: {mis:.4f} (RMS eps1 {rms['eps1']:.4f}, d0/d "
            f"{rms['d0_over_d']:.4f}; nan where a seed has no zero-velocity measure).\n",
            markdown_table(frame, float_format="{:.4f}", formats={"v0_m_s": "{:g}"}),
            f"\nWritten by soilimpact {code_version}.\n",
        ]
    )
