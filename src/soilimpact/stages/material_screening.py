"""Which micro-parameter matters? Morris screening of the calibration's box (issue 30).

SALib's Morris design over ``calibrate_material.box`` (``screening.trajectories``
trajectories of k + 1 points on a grid of ``screening.levels`` levels, k the box's
parameters), each point an evaluation of the calibration's base configuration at the
screening's velocities, through the same content-addressed runs as the calibration
(soilimpact.stages.material_calibration). A log entry is sampled and screened in log10 of
its value, so its elementary effects are per decade.

The outputs screened are eps1 and d0/d at the zero-velocity instant at each velocity. A
run without the measure there (the impactor did not stop within the run, a blow-up)
stands in with its value at the end of the run, else the design's median of that output;
the table counts these stand-ins per output, because Morris needs every point's value.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd
from SALib.analyze import morris as morris_analyze
from SALib.sample import morris as morris_sample

from soilimpact.analysis.results import value
from soilimpact.stages.config import param_name

#: the measures screened, each at every screening velocity
SCREENED = ("eps1", "d0_over_d")


def problem(box: Sequence[Mapping]) -> dict:
    """SALib's problem: the box in its screened coordinates (log10 for log entries)."""
    bounds = [
        [math.log10(e["low"]), math.log10(e["high"])]
        if e["log"]
        else [float(e["low"]), float(e["high"])]
        for e in box
    ]
    return {"num_vars": len(box), "names": [param_name(e) for e in box], "bounds": bounds}


def design(box: Sequence[Mapping], screening: Mapping) -> tuple[np.ndarray, list[dict]]:
    """(X in screened coordinates, the points as {parameter name: value}), deterministic
    in ``screening.seed``."""
    x = morris_sample.sample(
        problem(box),
        int(screening["trajectories"]),
        num_levels=int(screening["levels"]),
        seed=int(screening["seed"]),
    )
    points = [
        {param_name(e): float(10.0 ** row[j] if e["log"] else row[j]) for j, e in enumerate(box)}
        for row in x
    ]
    return x, points


def outputs_of(metrics_per_point: Sequence[Sequence[Mapping]], velocities) -> pd.DataFrame:
    """One row per design point, one column per screened output (``eps1_v1``, ...), and
    ``<output>_standin`` flags (True where the zero-velocity value was missing)."""
    rows = []
    for ms in metrics_per_point:
        by_v = {float(m["v0_m_s"]): m for m in ms}
        row = {}
        for v in velocities:
            m = by_v[float(v)]
            for key in SCREENED:
                x = value(m, key)
                name = f"{key}_v{float(v):g}"
                row[f"{name}_standin"] = x is None
                row[name] = value(m, f"{key}_at_end") if x is None else x
            row[f"stop_v{float(v):g}"] = m.get("stop_reason")
        rows.append(row)
    return pd.DataFrame(rows)


def analyze(
    box: Sequence[Mapping], screening: Mapping, x: np.ndarray, outputs: pd.DataFrame, velocities
) -> pd.DataFrame:
    """Morris mu*, mu, sigma (and mu*'s 95 % confidence) of every parameter on every
    screened output: one row per (output, parameter), with the stand-ins counted."""
    prob = problem(box)
    rows = []
    for v in velocities:
        for key in SCREENED:
            name = f"{key}_v{float(v):g}"
            y = outputs[name].to_numpy(float)
            fill = ~np.isfinite(y)
            if fill.all():
                y = np.zeros_like(y)
            elif fill.any():
                y[fill] = np.nanmedian(y)
            res = morris_analyze.analyze(
                prob,
                x,
                y,
                num_levels=int(screening["levels"]),
                seed=int(screening["seed"]),
                print_to_console=False,
            )
            for j, p in enumerate(prob["names"]):
                rows.append(
                    {
                        "output": name,
                        "measure": key,
                        "v0_m_s": float(v),
                        "parameter": p,
                        "mu_star": float(res["mu_star"][j]),
                        "mu": float(res["mu"][j]),
                        "sigma": float(res["sigma"][j]),
                        "mu_star_conf": float(res["mu_star_conf"][j]),
                        "n_standin": int(outputs[f"{name}_standin"].sum()),
                        "n_undefined": int(fill.sum()),
                    }
                )
    return pd.DataFrame(rows)


def ranking(frame: pd.DataFrame) -> list[str]:
    """Parameters by influence: mu* normalised by each output's largest mu*, summed over
    the outputs (so that eps1 and d0/d at every velocity weigh alike)."""
    top = frame.groupby("output")["mu_star"].transform("max").replace(0.0, np.nan)
    score = (frame["mu_star"] / top).fillna(0.0).groupby(frame["parameter"]).sum()
    return list(score.sort_values(ascending=False, kind="stable").index)
