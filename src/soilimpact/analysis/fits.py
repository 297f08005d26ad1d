"""The Duncan-Chang fit of a compression curve (Duncan & Chang 1970; paper Eq. 7).

    sigma1 - sigma3 = eps / (a + b eps)   <=>   eps / (sigma1 - sigma3) = a + b eps

so a = 1/E_i (initial tangent modulus) and b = 1/(sigma1 - sigma3)_ult, both in 1/Pa.

``fit_duncan_chang``: least squares of eps/q on eps over the points with
``fit_strain_min`` < eps <= ``max_axial_strain`` and q > 0; R^2 is that of the transformed
linear form. A curve whose deviator never rises above zero, or whose fit gives a <= 0 or
b <= 0, has no Duncan-Chang parameters: they are null with the reason. ``calibrate`` fits
every virtual compression test of the calibration stage (soilimpact.stages.calibration)
and chooses the a, b the theory is evaluated with; ``calibrated_params`` reads them back
from duncan_chang.json. Pure functions on plain numbers and dicts: no DEM.
"""
from __future__ import annotations

import json

import numpy as np


def fit_duncan_chang(eps, q_Pa, eps_min, eps_max):
    """Fit eps/q = a + b eps (see module doc). Returns a dict; a, b null with a note
    when the curve has no hyperbolic part to fit."""
    eps = np.asarray(eps, float)
    q = np.asarray(q_Pa, float)
    out = {"a_per_Pa": None, "b_per_Pa": None, "r2": None, "E_i_Pa": None,
           "q_ult_Pa": None, "n_points": 0, "note": None,
           "q_peak_Pa": float(np.max(q)) if q.size else None,
           "fit_strain_range": [float(eps_min), float(eps_max)]}
    sel = (eps > eps_min) & (eps <= eps_max) & (q > 0) & np.isfinite(q)
    out["n_points"] = int(sel.sum())
    if sel.sum() < 3:
        out["note"] = ("the deviator stress is not positive over the fit range: the material "
                       "has no measurable strength in this test (no hyperbola to fit)")
        return out
    x, y = eps[sel], eps[sel] / q[sel]
    b, a = np.polyfit(x, y, 1)
    fit = a + b * x
    ss_res = float(np.sum((y - fit) ** 2))
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    out["r2"] = 1.0 - ss_res / ss_tot if ss_tot > 0 else None
    if a <= 0 or b <= 0:
        out["note"] = (f"the transformed curve gives a = {a:.3g} 1/Pa, b = {b:.3g} 1/Pa; "
                       "Duncan-Chang needs both positive (a hardening hyperbola)")
        out["a_fit_raw"], out["b_fit_raw"] = float(a), float(b)
        return out
    out.update(a_per_Pa=float(a), b_per_Pa=float(b), E_i_Pa=1.0 / a, q_ult_Pa=1.0 / b)
    return out


def hyperbola(eps, a_per_Pa, b_per_Pa):
    """The fitted deviator stress q(eps) = eps / (a + b eps), Pa."""
    eps = np.asarray(eps, float)
    return eps / (a_per_Pa + b_per_Pa * eps)


def fit_test(t, cal):
    """One compression test's Duncan-Chang fit and conditions, as calibrate() tabulates it."""
    c = t["curve"]
    fit = fit_duncan_chang(c["axial_strain"], c["deviator_Pa"], cal["fit_strain_min"],
                           cal["max_axial_strain"])
    s3 = np.asarray(c["sigma3_Pa"], float)
    return {"sigma3_target_Pa": t["sigma3_target_Pa"],
            "sigma3_measured_mean_Pa": float(s3.mean()) if s3.size else None,
            "sigma3_measured_std_Pa": float(s3.std()) if s3.size else None,
            "platen_speed_m_s": t["platen_speed_m_s"],
            "inertial_number": t["inertial_number"],
            "strain_rate_per_s": t["strain_rate_per_s"],
            "n_bonds_start": t["n_bonds_start"], "n_bonds_end": t["n_bonds_end"],
            **fit,
            "a_per_MPa": None if fit["a_per_Pa"] is None else fit["a_per_Pa"] * 1e6,
            "b_per_MPa": None if fit["b_per_Pa"] is None else fit["b_per_Pa"] * 1e6}


def rate_check(main, check, tolerance):
    """How much the test at the theory's sigma3 changes at another platen speed: the
    ratios of peak deviator and of a, b (check / main). Quasi-static when each is within
    ``tolerance`` of 1."""
    out = {"platen_speed_m_s": check["platen_speed_m_s"],
           "inertial_number": check["inertial_number"], "tolerance": float(tolerance)}
    for key in ("q_peak_Pa", "a_per_Pa", "b_per_Pa"):
        x, y = main.get(key), check.get(key)
        out[f"{key}_ratio"] = (y / x) if (x not in (None, 0) and y is not None) else None
    ratios = [out[f"{k}_ratio"] for k in ("q_peak_Pa", "a_per_Pa", "b_per_Pa")]
    if any(r is None for r in ratios):
        out["quasi_static"] = None
        out["note"] = "a ratio is undefined (no fit at one of the speeds)"
    else:
        out["quasi_static"] = bool(all(abs(r - 1.0) <= tolerance for r in ratios))
        out["note"] = None if out["quasi_static"] else (
            f"the result changes by more than {tolerance:.0%} with the platen speed: "
            "the test is not quasi-static at this rate")
    return out


def calibrate(tests, cal, bulk_density_kg_m3, rate_tests=()):
    """Fit every test and choose the a, b the theory is evaluated with: the test at
    ``theory_sigma3_Pa``, or when that one has no fit the nearest sigma3 that has one
    (``theory.preferred_sigma3_Pa`` and the note say so). tests: compression_test results
    at the main speed; rate_tests: the same sigma3 at another speed (``rate_check``).
    Returns duncan_chang.json's content (without provenance)."""
    rows = [fit_test(t, cal) for t in sorted(tests, key=lambda t: t["sigma3_target_Pa"])]
    checks = []
    for t in rate_tests:
        row = fit_test(t, cal)
        main = [r for r in rows if r["sigma3_target_Pa"] == row["sigma3_target_Pa"]]
        if main:
            checks.append({"sigma3_target_Pa": row["sigma3_target_Pa"], "fit": row,
                           **rate_check(main[0], row, cal["rate_check_tolerance"])})
    want = float(cal["theory_sigma3_Pa"])
    chosen = [r for r in rows if r["sigma3_target_Pa"] == want]
    theory = {"sigma3_Pa": want, "a_per_Pa": None, "b_per_Pa": None,
              "rho_kg_m3": float(bulk_density_kg_m3), "note": None}
    if not chosen:
        theory["note"] = f"no test at calibration.theory_sigma3_Pa = {want:g} Pa"
    elif chosen[0]["a_per_Pa"] is None:
        why = f"the test at sigma3 = {want:g} Pa has no fit: {chosen[0]['note']}"
        fitted = [r for r in rows if r["a_per_Pa"] is not None]
        if fitted:
            # the nearest state to the preferred one that has a hyperbola stands in, and
            # the file says so (its rate dependence was not checked)
            sub = min(fitted, key=lambda r: abs(r["sigma3_target_Pa"] - want))
            theory.update(sigma3_Pa=sub["sigma3_target_Pa"], preferred_sigma3_Pa=want,
                          a_per_Pa=sub["a_per_Pa"], b_per_Pa=sub["b_per_Pa"], r2=sub["r2"],
                          note=f"{why}; the test at sigma3 = {sub['sigma3_target_Pa']:g} Pa, "
                               "the nearest with a fit, stands in")
        else:
            theory["note"] = why
    else:
        theory.update(a_per_Pa=chosen[0]["a_per_Pa"], b_per_Pa=chosen[0]["b_per_Pa"],
                      r2=chosen[0]["r2"])
    for c in checks:
        if c["sigma3_target_Pa"] == theory["sigma3_Pa"]:
            theory["quasi_static"] = c["quasi_static"]
            if c["quasi_static"] is False:
                theory["note"] = ((theory["note"] + "; ") if theory["note"] else "") + c["note"]
    return {"tests": rows, "rate_checks": checks, "theory": theory,
            "units": {"a_per_Pa": "1/Pa", "b_per_Pa": "1/Pa", "a_per_MPa": "1/MPa",
                      "b_per_MPa": "1/MPa", "E_i_Pa": "Pa", "q_ult_Pa": "Pa",
                      "q_peak_Pa": "Pa", "sigma3_target_Pa": "Pa", "rho_kg_m3": "kg/m^3",
                      "strain_rate_per_s": "1/s", "inertial_number": "1",
                      "r2": "1 (of eps/q = a + b eps)"}}


def calibrated_params(calibration_json):
    """{"a", "b", "rho"} for theory.py (consistent SI) from duncan_chang.json, or None
    (with the reason) when the chosen test has no fit."""
    with open(calibration_json) as fh:
        th = json.load(fh)["theory"]
    if th.get("a_per_Pa") is None:
        return None, th.get("note") or "no calibrated parameters"
    return {"a": th["a_per_Pa"], "b": th["b_per_Pa"], "rho": th["rho_kg_m3"],
            "sigma3_Pa": th["sigma3_Pa"]}, None
