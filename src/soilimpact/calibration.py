"""Duncan-Chang a, b measured on the study's own DEM material (issue 8).

The paper assumes a and b (Eq. 7); it never measures them on its DEM material. Here the
settled column of the packing stage (``packing/column.h5``) is loaded in a virtual
compression test and the hyperbola of Duncan & Chang (1970) is fitted to its curve:

    sigma1 - sigma3 = eps / (a + b eps)   <=>   eps / (sigma1 - sigma3) = a + b eps

so a = 1/E_i (initial tangent modulus) and b = 1/(sigma1 - sigma3)_ult, both in 1/Pa.

Test (``compression_test``). The column stands on its floor with its bottom balls fixed,
gravity zero, as the impact sees it. A rigid frictionless platen (a plane) is put on its
top and driven down at ``platen_speed_m_s`` (strain control) to ``max_axial_strain``.

* sigma3 = 0: unconfined compression (the column's sides are free, as under impact).
* sigma3 > 0: a frictionless cylindrical wall around the column is servo-controlled to
  hold a radial stress sigma3 (its radius is moved by alpha * (p - sigma3) A / k, the
  PFC servo law, plus an integral term, every ``servo_interval_steps`` cycles). The
  lateral stress is settled first, with the platen at rest on the top; then the platen
  comes down, first raising sigma1 to sigma3, and the strain is counted from where the
  deviator q = sigma1 - sigma3 turns positive (the isotropic state).

Stresses. sigma1 = platen force / A; A = pi R^2 with R the confining wall's radius
(sigma3 > 0) or the column's outer radius at the start divided by sqrt(1 - eps)
(unconfined: the constant-volume area correction of ASTM D2166). p, the wall's radial
stress, is the sum of the normal spring forces of the balls touching it over its
contact area 2 pi R H (quasi-static: the dashpots carry nothing at rest).
eps = (H0 - H)/H0 with H the platen height above the floor, H0 at the start of shearing.

Quasi-static. Local damping (``local_damping``, as in PFC's lab tests) and the strain
rate keep the inertial number I = eps_dot d sqrt(rho_s / p) small; it is reported.

Fit (``fit_duncan_chang``): least squares of eps/q on eps over the points with
``fit_strain_min`` < eps <= ``max_axial_strain`` and q > 0; R^2 is that of the transformed
linear form. A test whose deviator never rises above zero, or whose fit gives a <= 0 or
b <= 0, has no Duncan-Chang parameters: they are null with the reason.
"""
from __future__ import annotations

import json
import logging
import math
import os
import time

import numpy as np

from . import measure
from .atomic import atomic_write
from .dem import Simulation
from .dem.contact import ball_wall_stiffness
from .dem.io import load_state
from .provenance import file_sha256

log = logging.getLogger("soilimpact.calibration")

#: relative tolerance on the lateral stress p before the axial loading starts
CONSOLIDATION_TOL = 0.02
#: the wall's radius moves at most this fraction of the mean ball radius per servo update
SERVO_MAX_STEP = 0.02
#: integral gain of the lateral servo, per update
SERVO_INTEGRAL = 0.02
#: the lateral stress counts as settled when its mean over this many servo updates is
#: within CONSOLIDATION_TOL of sigma3
CONSOLIDATION_CHECKS = 50
#: records averaged to find where the deviator turns positive (the strain origin)
ORIGIN_RECORDS = 5


# ------------------------------------------------------------------------ measurement
def wall_normal_stiffness(radius_m, emod_Pa):
    """Ball-wall normal stiffness of the contact law (``contact.ball_wall_stiffness``) for an
    array of radii: the deformability method's kn is proportional to R (pi R E*)."""
    return ball_wall_stiffness(1.0, float(emod_Pa), 1.0)[0] * np.asarray(radius_m)


def cylinder_pressure(pos_m, radius_m, wall_radius_m, height_m, emod_Pa):
    """(radial stress on a z-axis cylinder, total normal stiffness of its contacts).

    Sum of the balls' normal spring forces kn * overlap over the wall's contact area
    2 pi R H. Returns (p_Pa, k_sum_N_m); k_sum is 0 when nothing touches it.
    """
    rho = np.hypot(pos_m[:, 0], pos_m[:, 1])
    overlap = radius_m + rho - wall_radius_m
    touch = overlap > 0
    if not touch.any():
        return 0.0, 0.0
    k = wall_normal_stiffness(radius_m[touch], emod_Pa)
    force = float(np.sum(k * overlap[touch]))
    return force / (2.0 * math.pi * wall_radius_m * height_m), float(k.sum())


# ------------------------------------------------------------------------------- test
def compression_test(column_path, sigma3_Pa, cal, dem_si, progress_s=None, speed_m_s=None):
    """One virtual compression test of the column in ``column_path`` (see module doc).

    cal: the ``calibration`` config section; dem_si: the ``dem`` section in SI;
    speed_m_s: platen speed (default ``cal["platen_speed_m_s"]``; the rate check).
    Returns a dict: the curve (lists, SI) and what the run did.
    """
    t0 = time.perf_counter()
    sim0, meta, _ = load_state(column_path)
    m = sim0.model
    params = sim0.params
    sim = Simulation(m, params, gravity_m_s2=(0.0, 0.0, 0.0),
                     local_damping=float(cal["local_damping"]),
                     timestep_safety=dem_si["timestep_safety"], skin_m=dem_si["verlet_skin_m"],
                     max_overlap_fraction=dem_si["max_overlap_fraction"])
    floor = [w for w in range(m.n_walls) if m.wactive[w] and m.wkind[w] == 0
             and m.wdir[w, 2] > 0.5]
    if not floor:
        raise ValueError(f"{column_path}: no active floor plane (normal +z) in the column")
    z_floor = float(m.wpoint_m[floor[0], 2])
    top = measure.column_top(m.pos_m, m.radius_m)
    r_out0 = float(np.max(np.hypot(m.pos_m[:, 0], m.pos_m[:, 1]) + m.radius_m))
    r_mean = float(m.radius_m.mean())
    emod = float(params.emod_Pa)
    n_bonds_start = int(m.pair_bonded.sum())
    platen = m.add_plane((0.0, 0.0, top), (0.0, 0.0, -1.0))
    confined = sigma3_Pa > 0
    cyl = None
    if confined:
        cyl = m.add_cylinder((0.0, 0.0, z_floor), (0.0, 0.0, 1.0), r_out0,
                             (0.0, 2.0 * (top - z_floor)))
    every = int(cal["servo_interval_steps"])
    alpha = float(cal["servo_gain"])
    free = (m.body < 0) & (m.fixed == 0)

    def height():
        return float(m.wpoint_m[platen, 2]) - z_floor

    def radial(h):
        return cylinder_pressure(m.pos_m[free], m.radius_m[free], float(m.wradius_m[cyl]),
                                 h, emod)

    integral = [0.0]

    def servo_wall(p, k_sum):
        # PFC's servo moves the wall so that the stiffness of its contacts takes up alpha of
        # the stress error; the grains behind those contacts are far more compliant, so
        # alone it lags a dilating sample: an integral term (SERVO_INTEGRAL per update)
        # removes the steady error. At most SERVO_MAX_STEP of a ball radius per update.
        err = p - sigma3_Pa
        integral[0] += err
        area = 2.0 * math.pi * float(m.wradius_m[cyl]) * height()
        k = max(k_sum, float(wall_normal_stiffness(r_mean, emod)))
        step = alpha * (err + SERVO_INTEGRAL * integral[0]) * area / k
        lim = SERVO_MAX_STEP * r_mean
        m.wradius_m[cyl] += min(max(step, -lim), lim)

    speed = float(speed_m_s if speed_m_s is not None else cal["platen_speed_m_s"])
    # -------------------------------------- confined: bring the lateral stress to sigma3
    consolidation_steps = 0
    step0 = m.step
    if confined:
        recent = []

        def confined_ok(s):
            p, k_sum = radial(height())
            recent.append(p)
            del recent[:-CONSOLIDATION_CHECKS]
            if (len(recent) == CONSOLIDATION_CHECKS
                    and abs(np.mean(recent) - sigma3_Pa) < CONSOLIDATION_TOL * sigma3_Pa):
                return True
            servo_wall(p, k_sum)
            return False
        reached = sim.run(int(cal["max_consolidation_steps"]), stop=confined_ok,
                          check_every=every, progress=progress_s,
                          label=f"sigma3 {sigma3_Pa:g} Pa confinement")
        consolidation_steps = m.step - step0
        if not reached:
            raise RuntimeError(
                f"{column_path}: the lateral stress did not settle at sigma3 = {sigma3_Pa:g} Pa "
                f"within calibration.max_consolidation_steps = {cal['max_consolidation_steps']}")
    # ------------------------------------------------------------ strain-controlled load
    # One continuous compression at constant platen speed. Confined, the platen first
    # brings sigma1 up to sigma3 (the isotropic state); shearing, and the strain, start
    # where the deviator q = sigma1 - sigma3 first turns positive (averaged over
    # ORIGIN_RECORDS records: single-ball impacts make the platen force noisy).
    eps_max = float(cal["max_axial_strain"])
    m.wvel_m_s[platen] = (0.0, 0.0, -speed)
    raw = {"height_m": [], "sigma1_Pa": [], "sigma3_Pa": [], "wall_radius_m": [],
           "n_bonds": []}
    record = int(cal["record_interval_steps"])
    state = {"last": None, "h0": None if confined else height()}

    def load(s):
        h = height()
        if confined:
            p, k_sum = radial(h)
            r_w = float(m.wradius_m[cyl])
        else:
            p, k_sum = 0.0, 0.0
            eps_now = 0.0 if state["h0"] is None else (state["h0"] - h) / state["h0"]
            r_w = r_out0 / math.sqrt(max(1.0 - eps_now, 1e-9))
        # the end of the test is recorded too: the curve ends where the loading stopped
        end = state["h0"] is not None and (state["h0"] - h) / state["h0"] >= eps_max
        if end or state["last"] is None or s.model.step - state["last"] >= record:
            state["last"] = s.model.step
            raw["height_m"].append(h)
            raw["sigma1_Pa"].append(float(m.wforce_N[platen, 2]) / (math.pi * r_w ** 2))
            raw["sigma3_Pa"].append(p)
            raw["wall_radius_m"].append(r_w)
            raw["n_bonds"].append(int(m.pair_bonded.sum()))
            if state["h0"] is None and len(raw["height_m"]) >= ORIGIN_RECORDS:
                q = np.subtract(raw["sigma1_Pa"][-ORIGIN_RECORDS:], sigma3_Pa)
                if q.mean() >= 0.0:
                    state["h0"] = raw["height_m"][-ORIGIN_RECORDS]
                    state["origin"] = len(raw["height_m"]) - ORIGIN_RECORDS
        if end:
            return True
        if confined:
            servo_wall(p, k_sum)
        return False
    start = m.step
    h_start = height()
    # the platen may travel up to twice eps_max of the column before sigma1 reaches sigma3
    n_load = int(math.ceil(2.0 * eps_max * h_start / (speed * sim.dt_s))) + 10 * record
    done = sim.run(n_load, stop=load, check_every=every, progress=progress_s,
                   label=f"sigma3 {sigma3_Pa:g} Pa compression")
    if state["h0"] is None:
        raise RuntimeError(f"{column_path}: sigma1 never reached sigma3 = {sigma3_Pa:g} Pa "
                           f"within an axial strain of {2 * eps_max:g}")
    if not done:
        log.warning("sigma3 %g Pa: stopped at the step limit before eps = %g", sigma3_Pa,
                    eps_max)
    o = state.get("origin", 0)
    h0 = state["h0"]
    curve = {"axial_strain": [(h0 - h) / h0 for h in raw["height_m"][o:]],
             "sigma1_Pa": raw["sigma1_Pa"][o:],
             "sigma3_Pa": raw["sigma3_Pa"][o:] if confined else [0.0] * (len(raw["height_m"]) - o),
             "deviator_Pa": [s1 - (sigma3_Pa if confined else 0.0) for s1 in raw["sigma1_Pa"][o:]],
             "wall_radius_m": raw["wall_radius_m"][o:], "height_m": raw["height_m"][o:],
             "n_bonds": raw["n_bonds"][o:]}
    load_steps = m.step - start
    d_mean = 2.0 * r_mean
    rho_s = float(np.sum(m.mass_kg[m.body < 0]) / np.sum(4.0 / 3.0 * math.pi
                                                       * m.radius_m[m.body < 0] ** 3))
    q = np.asarray(curve["deviator_Pa"])
    p_ref = sigma3_Pa if confined else max(float(np.max(q)) if q.size else 0.0, 1e-12)
    strain_rate = speed / h0
    return {
        "sigma3_target_Pa": float(sigma3_Pa),
        "curve": curve,
        "h0_m": h0, "r0_m": r_out0, "n_balls": int(np.sum(m.body < 0)),
        "strain_rate_per_s": strain_rate,
        "inertial_number": strain_rate * d_mean * math.sqrt(rho_s / p_ref),
        "grain_density_kg_m3": rho_s,
        "dt_s": sim.dt_s, "consolidation_steps": int(consolidation_steps),
        "load_steps": int(load_steps), "platen_speed_m_s": speed,
        "platen_travel_before_origin_m": h_start - h0,
        "n_bonds_start": n_bonds_start, "n_bonds_end": int(m.pair_bonded.sum()),
        "wall_s": time.perf_counter() - t0,
        "column_seed": meta.get("seed"), "column_code_version": meta.get("code_version"),
    }


# -------------------------------------------------------------------------------- fit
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


def _fit_row(t, cal):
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
    (``theory.preferred_sigma3_Pa`` and the note say so). tests: compression_test results at the main speed; rate_tests:
    the same sigma3 at another speed (``rate_check``). Returns duncan_chang.json's
    content (without provenance)."""
    rows = [_fit_row(t, cal) for t in sorted(tests, key=lambda t: t["sigma3_target_Pa"])]
    checks = []
    for t in rate_tests:
        row = _fit_row(t, cal)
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


# --------------------------------------------------------------------- rule entry points
def compression_job(column_path, sigma3_Pa, cal, dem, out_json, speed_m_s=None):
    """Rule ``compression_test``: one test, written atomically as JSON with provenance."""
    from . import code_version
    from .config import si

    dem_si = si({"dem": dem})["dem"]
    result = compression_test(column_path, float(sigma3_Pa), cal, dem_si,
                              progress_s=dem_si["progress_interval_s"], speed_m_s=speed_m_s)
    result.update(code_version=code_version(), calibration_config=cal,
                  column_file=os.path.basename(os.fspath(column_path)),
                  column_sha256=file_sha256(column_path),
                  units={"axial_strain": "1", "sigma1_Pa": "Pa", "sigma3_Pa": "Pa",
                         "deviator_Pa": "Pa", "wall_radius_m": "m", "height_m": "m",
                         "h0_m": "m", "r0_m": "m", "dt_s": "s", "wall_s": "s"})
    with atomic_write(out_json) as fh:
        json.dump(result, fh, indent=1)
    s3 = result["curve"]["sigma3_Pa"]
    if sigma3_Pa > 0 and s3 and abs(np.mean(s3) - sigma3_Pa) > 0.1 * sigma3_Pa:
        log.warning("sigma3 %g Pa: the confining stress averaged %.4g Pa during the loading; "
                    "the servo cannot follow at this platen speed (lower "
                    "calibration.platen_speed_m_s)", sigma3_Pa, np.mean(s3))
    log.info("sigma3 %g Pa: %d loading steps, peak deviator %.4g Pa, %.0f s", sigma3_Pa,
             result["load_steps"], max(result["curve"]["deviator_Pa"] or [0.0]),
             result["wall_s"])
    return result


def _read_json(paths):
    out = []
    for p in paths:
        with open(p) as fh:
            out.append(json.load(fh))
    return out


def calibration_job(test_paths, rate_paths, cal, bulk_density_kg_m3, out_json, png_path,
                    pdf_path):
    """Rule ``duncan_chang``: fit all tests, write duncan_chang.json and the fit figure."""
    from . import code_version
    from .figures import plot_calibration

    tests, rate_tests = _read_json(test_paths), _read_json(rate_paths)
    result = calibrate(tests, cal, bulk_density_kg_m3, rate_tests)
    result.update(code_version=code_version(), calibration_config=cal,
                  column_seed=tests[0].get("column_seed") if tests else None,
                  method="eps/(sigma1 - sigma3) = a + b eps, least squares "
                         "(Duncan & Chang 1970; paper Eq. 7)")
    with atomic_write(out_json) as fh:
        json.dump(result, fh, indent=1)
    plot_calibration(tests, result, png_path, pdf_path, rate_tests=rate_tests)
    return result


def calibrated_params(calibration_json):
    """{"a", "b", "rho"} for theory.py (consistent SI) from duncan_chang.json, or None
    (with the reason) when the chosen test has no fit."""
    with open(calibration_json) as fh:
        th = json.load(fh)["theory"]
    if th.get("a_per_Pa") is None:
        return None, th.get("note") or "no calibrated parameters"
    return {"a": th["a_per_Pa"], "b": th["b_per_Pa"], "rho": th["rho_kg_m3"],
            "sigma3_Pa": th["sigma3_Pa"]}, None
