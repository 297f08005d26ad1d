"""The misfit of a DEM material against the paper's Table 1 (issues 8 and 30).

One definition for the inverse sweep (soilimpact.outputs.sweeps.inverse_frame) and the
material calibration (soilimpact.stages.material_calibration): the paper's measures eps1
and d0/d at the impactor's zero-velocity instant, per velocity, against Table 1 (paper
convention); RMS_eps1 and RMS_d0/d over the velocities; misfit = sqrt((RMS_eps1^2 +
RMS_d0/d^2) / 2). The misfit is defined only when every velocity has both measures
(``complete``); otherwise it is None with the reason, never a misleading number.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from soilimpact.analysis.results import note, value

#: a material "comes close" to Table 1 when its RMS misfit is below this (eps1 and d0/d
#: are both of order 0.3-0.7 in Table 1, so 0.05 is ~10 %)
CLOSE_MISFIT = 0.05
#: the two measures of the misfit, at the zero-velocity instant
MISFIT_MEASURES = ("eps1", "d0_over_d")


def table1_misfit(metrics: Sequence[Mapping], table1: Mapping[float, tuple[float, float]]) -> dict:
    """Misfit of one material's runs (one metrics dict per velocity) against
    ``table1`` (v0 in m/s -> (eps1, d0/d) of the paper convention).

    Returns misfit, rms_eps1, rms_d0_over_d (None where undefined), complete, reason
    (why the misfit is undefined, "" when it is defined) and per_velocity: a list of
    {v0_m_s, eps1, eps1_table1, d0_over_d, d0_over_d_table1, stop_reason}.
    """
    per, sq, reasons = [], {k: [] for k in MISFIT_MEASURES}, []
    for m in sorted(metrics, key=lambda m: float(m["v0_m_s"])):
        v0 = float(m["v0_m_s"])
        if v0 not in table1:
            raise ValueError(f"no Table 1 value at v0 = {v0:g} m/s")
        row = {"v0_m_s": v0, "stop_reason": m.get("stop_reason")}
        for key, ref in zip(MISFIT_MEASURES, table1[v0]):
            x = value(m, key)
            row[key], row[f"{key}_table1"] = x, float(ref)
            why = f"v0 = {v0:g} m/s: {note(m, key)}"
            if x is None and why not in reasons:
                reasons.append(why)
            if x is not None:
                sq[key].append((x - float(ref)) ** 2)
        per.append(row)
    n = len(per)
    rms = {k: (math.sqrt(sum(s) / n) if n and len(s) == n else None) for k, s in sq.items()}
    complete = bool(n) and not reasons
    misfit = math.sqrt((rms["eps1"] ** 2 + rms["d0_over_d"] ** 2) / 2) if complete else None
    return {
        "misfit": misfit,
        "rms_eps1": rms["eps1"],
        "rms_d0_over_d": rms["d0_over_d"],
        "complete": complete,
        "reason": "; ".join(reasons) if n else "no runs",
        "per_velocity": per,
    }
