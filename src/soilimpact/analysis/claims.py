"""The paper's claims (docs/study.md §6) checked on the DEM metrics, each by an explicit rule.

``evaluate(metrics_list, paper, si, length_mm, ball_diameter_mm)`` returns one row per
claim: claim_id, claim (the paper's statement), quantity (what is measured, at which
instant), rule (the test, in words), measured (the numbers the test used), holds
(``yes`` / ``no`` / ``undefined``) and note (why undefined, or a caveat).

Verdicts combine over velocities the way "for every velocity" must: ``no`` as soon as the
defined values already break the rule, otherwise ``undefined`` if any value the rule needs
is null (metrics ``<key>_note`` says why) or there are too few velocities, otherwise
``yes``. A rule on the ordered velocities (growth, shrinking increments) is tested on the
defined ones; its ``no`` stands whatever the undefined ones are (an increasing or concave
sequence stays so on any subsequence), its ``yes`` needs them all.

All DEM values are taken at the impactor's zero-velocity instant (the paper's end of the
impact, docs/study.md §4) except splashing, which counts balls outside the main cluster in the
final state (grains that have flown off).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from soilimpact.analysis import theory
from soilimpact.analysis.measure import SLAB_DIAMETERS
from soilimpact.analysis.results import note, value

YES, NO, UNDEFINED = "yes", "no", "undefined"

#: The paper's largest axial gap (§4.2: "only 4.2 mm", at 2 m/s) on its 150 mm column.
PAPER_AXIAL_GAP_MM = 4.2
PAPER_COLUMN_LENGTH_MM = 150.0
#: Half the last digit of the paper's "4.2 mm": a gap that rounds to 4.2 mm still holds.
GAP_ROUNDING_MM = 0.05
#: "A few" splashed balls: at most this fraction of the column mass (more is a break-up).
FEW_MASS_FRACTION = 0.05
#: Velocities of the splash claim ("v0 = 4.0 m/s, v0 = 5.0 m/s", paper §4.1).
SPLASH_RANGE_M_S = (4.0, 5.0)
AXIAL_GAP_AT_M_S = 2.0
LATERAL_GAP_AT_M_S = 5.0
_V_TOL = 1e-9

COLUMNS = ["claim_id", "claim", "quantity", "rule", "measured", "holds", "note"]


def _fmt(x, spec=".4g"):
    return "n/a" if x is None else format(x, spec)


def _per_v(pairs, spec=".4g", unit=""):
    return "; ".join(f"{v:g} m/s: {_fmt(x, spec)}{unit if x is not None else ''}" for v, x in pairs)


def _undefined_note(metrics_list, keys) -> str | None:
    lines = [f"v0 = {m['v0_m_s']:g} m/s: {note(m, k)}" for m in metrics_list for k in keys
             if value(m, k) is None]
    return "; ".join(lines) or None


def kleene_all(verdicts: Sequence[str]) -> str:
    """no if any no; else undefined if any undefined (or none at all); else yes."""
    if NO in verdicts:
        return NO
    if not verdicts or UNDEFINED in verdicts:
        return UNDEFINED
    return YES


def _monotone(pairs, increasing: bool, min_points: int = 2) -> str:
    """Strictly monotone in v over the defined values (see the module doc for undefined)."""
    defined = [(v, x) for v, x in pairs if x is not None]
    xs = np.array([x for _, x in defined], float)
    steps = np.diff(xs) if increasing else -np.diff(xs)
    if len(defined) >= 2 and np.any(steps <= 0):
        return NO
    if len(defined) < len(pairs) or len(pairs) < min_points:
        return UNDEFINED
    return YES


def _slopes(pairs):
    defined = [(v, x) for v, x in pairs if x is not None]
    return [((v0 + v1) / 2, (x1 - x0) / (v1 - v0))
            for (v0, x0), (v1, x1) in zip(defined, defined[1:])]


# ------------------------------------------------------------------------ the claims
def mushroom(metrics: Mapping, ball_diameter_mm: float):
    """(verdict, d_top - d_mid in mm or None, reason) for one velocity's mushroom_profile.

    d_top: d of the highest slab with balls (the top slab: its d is the end diameter);
    d_mid: d of the slab whose centre is nearest half the top slab's height; holds if
    d_top - d_mid > one mean ball diameter.
    """
    prof = metrics.get("mushroom_profile") or {}
    pts = [(float(z), float(d)) for z, d in zip(prof.get("z_mm") or [], prof.get("d_mm") or [])
           if z is not None and d is not None]
    if len(pts) < 3:
        why = f"{len(pts)} profile slab(s) with balls, the rule needs 3"
        if metrics.get("mushroom_profile_note"):
            why += f"; {metrics['mushroom_profile_note']}"
        return UNDEFINED, None, f"v0 = {metrics['v0_m_s']:g} m/s: {why}"
    z = np.array([p[0] for p in pts])
    d = np.array([p[1] for p in pts])
    top = int(np.argmax(z))
    mid = int(np.argmin(np.abs(z - z[top] / 2)))
    excess = float(d[top] - d[mid])
    return (YES if excess > ball_diameter_mm else NO), excess, None


def _claim_mushroom(metrics_list, ball_diameter_mm):
    results = [mushroom(m, ball_diameter_mm) for m in metrics_list]
    pairs = [(float(m["v0_m_s"]), r[1]) for m, r in zip(metrics_list, results)]
    notes = "; ".join(r[2] for r in results if r[2]) or None
    return {
        "claim_id": "mushroom_end",
        "claim": "The deformed end of the column is mushroom-shaped, larger at the top than "
                 "further down (§4.1, §5), at every impact velocity",
        "quantity": "mushroom_profile d(z) at the zero-velocity instant",
        "rule": "d_top - d_mid > one mean ball diameter D at every v0; d_top = d of the highest "
                "profile slab (the top slab), d_mid = d of the slab whose centre is nearest half "
                "the top slab's height above the floor",
        "measured": f"d_top - d_mid: {_per_v(pairs, '.3g', ' mm')} (D = {ball_diameter_mm:.3g} mm)",
        "holds": kleene_all([r[0] for r in results]), "note": notes,
    }


def _claim_growth(metrics_list, key, claim_id, claim, quantity, increasing, rule):
    pairs = [(float(m["v0_m_s"]), value(m, key)) for m in metrics_list]
    return {"claim_id": claim_id, "claim": claim, "quantity": quantity, "rule": rule,
            "measured": _per_v(pairs), "holds": _monotone(pairs, increasing),
            "note": _undefined_note(metrics_list, [key])}


def _claim_increment(metrics_list):
    pairs = [(float(m["v0_m_s"]), value(m, "eps1")) for m in metrics_list]
    slopes = _slopes(pairs)
    defined = sum(x is not None for _, x in pairs)
    if len(slopes) >= 2 and any(b >= a for (_, a), (_, b) in zip(slopes, slopes[1:])):
        holds = NO
    elif defined < len(pairs) or len(pairs) < 3:
        holds = UNDEFINED
    else:
        holds = YES
    note_text = _undefined_note(metrics_list, ["eps1"])
    if note_text is None and len(pairs) < 3:
        note_text = "fewer than 3 velocities"
    return {
        "claim_id": "axial_increment_shrinks",
        "claim": "The axial deformation grows at a decreasing rate: its increment shrinks as v0 "
                 "grows (§4.2, §5)",
        "quantity": "DEM eps1 at the zero-velocity instant; slopes between consecutive v0",
        "rule": "each slope d eps1/d v0 between consecutive velocities smaller than the one "
                "before (needs >= 3 velocities)",
        "measured": "slopes (1/(m/s)) at mid-interval " + (_per_v(slopes) if slopes else "n/a"),
        "holds": holds, "note": note_text,
    }


def _in_range(v, lo, hi):
    return lo - _V_TOL <= v <= hi + _V_TOL


def _claim_splash(metrics_list):
    lo, hi = SPLASH_RANGE_M_S
    sel = [m for m in metrics_list if _in_range(float(m["v0_m_s"]), lo, hi)]
    verdicts, parts = [], []
    for m in sel:
        n, frac = m.get("n_splashed"), value(m, "splashed_mass_fraction")
        parts.append(f"{m['v0_m_s']:g} m/s: {n if n is not None else 'n/a'} balls, "
                     f"{_fmt(None if frac is None else 100 * frac, '.2g')} % of the mass")
        if n is None or frac is None:
            verdicts.append(UNDEFINED)
        else:
            verdicts.append(YES if n >= 1 and frac <= FEW_MASS_FRACTION else NO)
    notes = _undefined_note(sel, ["n_splashed", "splashed_mass_fraction"])
    if not sel:
        notes = f"no impact velocity in {lo:g}-{hi:g} m/s"
    return {
        "claim_id": "splash_at_4_5",
        "claim": "At the highest velocities (4 and 5 m/s) a few balls at the impacted end "
                 "splash off (§4.1)",
        "quantity": "n_splashed and splashed_mass_fraction (balls outside the main cluster, "
                    "final state)",
        "rule": f"at every v0 in [{lo:g}, {hi:g}] m/s: n_splashed >= 1 and splashed mass "
                f"<= {100 * FEW_MASS_FRACTION:g} % of the column ('a few', not a break-up)",
        "measured": "; ".join(parts) or "n/a",
        "holds": kleene_all(verdicts), "note": notes,
    }


def _claim_no_splash_below(metrics_list):
    lo = SPLASH_RANGE_M_S[0]
    sel = [m for m in metrics_list if float(m["v0_m_s"]) < lo - _V_TOL]
    pairs = [(float(m["v0_m_s"]), m.get("n_splashed")) for m in sel]
    verdicts = [UNDEFINED if n is None else (YES if n == 0 else NO) for _, n in pairs]
    return {
        "claim_id": "no_splash_below_4",
        "claim": "(implied by §4.1: splashing only 'at excessively high velocities') no ball "
                 "splashes below 4 m/s",
        "quantity": "n_splashed (final state)",
        "rule": f"n_splashed = 0 at every v0 < {lo:g} m/s",
        "measured": _per_v(pairs, "d") if pairs else "n/a",
        "holds": kleene_all(verdicts),
        "note": (_undefined_note(sel, ["n_splashed"]) if sel
                 else f"no impact velocity below {lo:g} m/s"),
    }


def _gaps(metrics_list, convention, params, kind, length_mm):
    """|DEM - theory| per velocity: axial in mm (theory eps1 * L0), lateral in d0/d."""
    out = []
    for m in metrics_list:
        v0 = float(m["v0_m_s"])
        if kind == "axial":
            dem = value(m, "axial_deformation_mm")
            L0 = value(m, "column_length_mm") or float(length_mm)
            th = theory.axial_strain(v0, params["a"], params["b"], params["rho"], convention) * L0
        else:
            dem = value(m, "d0_over_d")
            th = theory.end_diameter_ratio(v0, params["a"], params["b"], params["rho"], convention)
        out.append((v0, None if dem is None else abs(dem - th)))
    return out


def _argmax_claim(pairs, at_v):
    """(verdict, velocity of the largest gap or None, reason or None)."""
    if not any(abs(v - at_v) <= _V_TOL for v, _ in pairs):
        return UNDEFINED, None, f"{at_v:g} m/s is not among the impact velocities"
    if len(pairs) < 2:
        return UNDEFINED, None, "fewer than 2 velocities"
    if any(g is None for _, g in pairs):
        return UNDEFINED, None, None
    v_max = max(pairs, key=lambda p: p[1])[0]
    return (YES if abs(v_max - at_v) <= _V_TOL else NO), v_max, None


def _claims_gaps(metrics_list, convention, params, length_mm):
    name = "paper convention" if convention == "paper" else "consistent SI"
    scale = float(length_mm) / PAPER_COLUMN_LENGTH_MM
    limit = PAPER_AXIAL_GAP_MM * scale
    axial = _gaps(metrics_list, convention, params, "axial", length_mm)
    axial_note = _undefined_note(metrics_list, ["axial_deformation_mm"])
    defined = [g for _, g in axial if g is not None]
    if defined and max(defined) > limit + GAP_ROUNDING_MM * scale:
        holds = NO
    elif not defined or len(defined) < len(axial):
        holds = UNDEFINED
    else:
        holds = YES
    limit_text = (f"{PAPER_AXIAL_GAP_MM:g} mm" if scale == 1.0 else
                  f"{PAPER_AXIAL_GAP_MM:g} mm x {length_mm:g}/{PAPER_COLUMN_LENGTH_MM:g} = "
                  f"{limit:.3g} mm")
    rows = [{
        "claim_id": f"axial_gap_max[{convention}]",
        "claim": "Axial deformation: the DEM-theory difference is at most 4.2 mm over the five "
                 f"velocities (§4.2) - against the theory in the {name}",
        "quantity": f"|DEM axial deformation - eps1_theory({convention}) * L0| at the "
                    "zero-velocity instant, mm",
        "rule": f"max over v0 <= {limit_text} (the paper's 4.2 mm on its 150 mm column, scaled "
                "with the column length; + half its last digit for rounding)",
        "measured": "gap " + _per_v(axial, ".3g", " mm"),
        "holds": holds, "note": axial_note,
    }]
    verdict, v_max, why = _argmax_claim(axial, AXIAL_GAP_AT_M_S)
    rows.append({
        "claim_id": f"axial_gap_at_2[{convention}]",
        "claim": f"The largest axial DEM-theory difference is at {AXIAL_GAP_AT_M_S:g} m/s (§4.2) "
                 f"- against the theory in the {name}",
        "quantity": "the same gaps as axial_gap_max",
        "rule": f"the velocity of the largest gap is {AXIAL_GAP_AT_M_S:g} m/s",
        "measured": f"largest at {_fmt(v_max, 'g')} m/s",
        "holds": verdict, "note": why or axial_note,
    })
    lateral = _gaps(metrics_list, convention, params, "lateral", length_mm)
    verdict, v_max, why = _argmax_claim(lateral, LATERAL_GAP_AT_M_S)
    rows.append({
        "claim_id": f"lateral_gap_at_5[{convention}]",
        "claim": f"The largest lateral DEM-theory difference is at {LATERAL_GAP_AT_M_S:g} m/s "
                 f"(§4.2) - against the theory in the {name}",
        "quantity": f"|DEM d0/d - Eq. 17 ({convention})| at the zero-velocity instant",
        "rule": f"the velocity of the largest gap is {LATERAL_GAP_AT_M_S:g} m/s",
        "measured": "gap " + _per_v(lateral, ".3g") + f"; largest at {_fmt(v_max, 'g')} m/s",
        "holds": verdict, "note": why or _undefined_note(metrics_list, ["d0_over_d"]),
    })
    return rows


def evaluate(metrics_list: Sequence[Mapping], paper: Mapping[str, float], si: Mapping[str, float],
             length_mm: float, ball_diameter_mm: float) -> pd.DataFrame:
    """Every claim of docs/study.md §6 against the DEM metrics (one row each, COLUMNS).

    metrics_list: metrics.json dicts sorted by v0 (results.load_metrics); paper, si:
    {"a", "b", "rho"} of the two conventions; length_mm: the nominal column length (config
    column.length_mm; scales the 4.2 mm limit and is L0 where the metrics give none);
    ball_diameter_mm: the mean ball diameter of the mushroom rule.
    """
    metrics_list = sorted(metrics_list, key=lambda m: float(m["v0_m_s"]))
    rows = [
        _claim_mushroom(metrics_list, ball_diameter_mm),
        _claim_growth(metrics_list, "eps1", "axial_grows",
                      "The axial plastic deformation increases with the impact velocity (§4.1, §5)",
                      "DEM eps1 at the zero-velocity instant", True,
                      "eps1 strictly increasing with v0 (>= 2 velocities)"),
        _claim_growth(metrics_list, "d0_over_d", "lateral_grows",
                      "The lateral deformation of the end increases with the impact velocity "
                      "(§4.1, §5)",
                      "DEM d0/d at the zero-velocity instant", False,
                      "d0/d strictly decreasing with v0, i.e. the end diameter d growing "
                      "(>= 2 velocities)"),
        _claim_increment(metrics_list),
        _claim_splash(metrics_list),
        _claim_no_splash_below(metrics_list),
    ]
    for convention, params in (("paper", paper), ("si", si)):
        rows += _claims_gaps(metrics_list, convention, params, length_mm)
    return pd.DataFrame(rows, columns=COLUMNS)


def mean_ball_diameter_mm(metrics_list: Sequence[Mapping], default_mm: float) -> float:
    """D of the mushroom rule: slab_mm / SLAB_DIAMETERS from the metrics (the slab is two
    mean ball diameters thick, measure.py), else ``default_mm`` (e.g. the config's
    nominal mean diameter)."""
    slabs = [value(m, "slab_mm") for m in metrics_list]
    slabs = [s for s in slabs if s is not None]
    return float(np.median(slabs)) / SLAB_DIAMETERS if slabs else float(default_mm)
