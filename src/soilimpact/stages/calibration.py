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
rate keep the inertial number I = eps_dot d sqrt(rho_s / p) small; it is reported. With
``density_scaling: full`` (PFC's ``model mechanical timestep scale``) the balls' inertial
masses and moments of inertia are raised so that no ball's critical step is below the
median ball's (``dem.integrate.density_scaling``): the step is set by the bulk of the
grains, not by the smallest and by the rotational bound of ks = 100 kn, about twice as long
at paper scale. rho_s in I is then the scaled density; the rate check tests the scaled
dynamics. ``rotational`` raises the moments of inertia only
(``dem.integrate.rotational_scaling``: each ball's rotational step its translational one),
the masses left physical.

Fit: ``soilimpact.analysis.fits`` (``fit_duncan_chang``, ``calibrate``): least squares of
eps/q on eps; a test whose deviator never rises above zero, or whose fit gives a <= 0 or
b <= 0, has no Duncan-Chang parameters: they are null with the reason. ``calibration_job``
writes duncan_chang.json; its figure is ``soilimpact.outputs.figures.calibration``'s, drawn
by the workflow script (workflow/scripts/duncan_chang.py).
"""
from __future__ import annotations

import json
import logging
import math
import os
import time

import numpy as np

from soilimpact import code_version
from soilimpact.analysis import measure
from soilimpact.analysis.fits import calibrate
from soilimpact.dem import Simulation
from soilimpact.dem.contact import ball_wall_stiffness
from soilimpact.dem.integrate import density_scaling, rotational_scaling
from soilimpact.dem.io import load_state
from soilimpact.stages.atomic import atomic_write
from soilimpact.stages.config import si
from soilimpact.stages.provenance import file_sha256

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
#: density scaling (calibration.density_scaling): no ball's critical step below this
#: quantile of the balls' (dem.integrate.density_scaling)
DENSITY_SCALING_QUANTILE = 0.5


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
    mass_kg = m.mass_kg.copy()                 # the grains' own masses (density scaling)
    scaling = None
    mode = cal["density_scaling"]
    if mode == "rotational":
        fi = rotational_scaling(m, params)
        grains = (m.body < 0) & (m.fixed == 0)
        scaling = {"mode": mode, "mass_factor_mean": 1.0, "mass_factor_max": 1.0,
                   "inertia_factor_mean": float(fi[grains].mean()),
                   "inertia_factor_max": float(fi[grains].max()),
                   "balls_scaled_fraction": float(np.mean(fi[grains] > 1.0))}
    elif mode == "full":
        fm, fi = density_scaling(m, params, DENSITY_SCALING_QUANTILE)
        grains = (m.body < 0) & (m.fixed == 0)
        scaling = {"mode": mode, "quantile": DENSITY_SCALING_QUANTILE,
                   "mass_factor_mean": float(fm[grains].mean()),
                   "mass_factor_max": float(fm[grains].max()),
                   "inertia_factor_mean": float(fi[grains].mean()),
                   "inertia_factor_max": float(fi[grains].max()),
                   "balls_scaled_fraction": float(np.mean((fm[grains] > 1.0)
                                                          | (fi[grains] > 1.0)))}
    sim = Simulation(m, params, gravity_m_s2=(0.0, 0.0, 0.0),
                     local_damping=float(cal["local_damping"]),
                     timestep_safety=dem_si["timestep_safety"], skin_m=dem_si["verlet_skin_m"],
                     steps_per_contact=dem_si["steps_per_contact"],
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
    grain_volume = np.sum(4.0 / 3.0 * math.pi * m.radius_m[m.body < 0] ** 3)
    rho_s = float(np.sum(mass_kg[m.body < 0]) / grain_volume)
    rho_inertial = float(np.sum(m.mass_kg[m.body < 0]) / grain_volume)   # (scaled)
    q = np.asarray(curve["deviator_Pa"])
    p_ref = sigma3_Pa if confined else max(float(np.max(q)) if q.size else 0.0, 1e-12)
    strain_rate = speed / h0
    return {
        "sigma3_target_Pa": float(sigma3_Pa),
        "curve": curve,
        "h0_m": h0, "r0_m": r_out0, "n_balls": int(np.sum(m.body < 0)),
        "strain_rate_per_s": strain_rate,
        # of the dynamics the test ran (the inertial masses, density-scaled or not)
        "inertial_number": strain_rate * d_mean * math.sqrt(rho_inertial / p_ref),
        "grain_density_kg_m3": rho_s,
        "density_scaling": scaling,
        "dt_s": sim.dt_s, "consolidation_steps": int(consolidation_steps),
        "load_steps": int(load_steps), "platen_speed_m_s": speed,
        "platen_travel_before_origin_m": h_start - h0,
        "n_bonds_start": n_bonds_start, "n_bonds_end": int(m.pair_bonded.sum()),
        "wall_s": time.perf_counter() - t0,
        "column_seed": meta.get("seed"), "column_code_version": meta.get("code_version"),
    }


# --------------------------------------------------------------------- rule entry points
def compression_job(column_path, sigma3_Pa, cal, dem, out_json, speed_m_s=None):
    """Rule ``compression_test``: one test, written atomically as JSON with provenance."""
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


def read_tests(paths):
    """The compression tests' JSON files (``compression_job``'s outputs), in order."""
    out = []
    for p in paths:
        with open(p) as fh:
            out.append(json.load(fh))
    return out


def calibration_job(test_paths, rate_paths, cal, bulk_density_kg_m3, out_json):
    """Rule ``duncan_chang``: fit all tests and write duncan_chang.json (atomically);
    returns its content. The fit figure is drawn by the rule's script
    (``outputs.figures.calibration.plot_calibration``), not by this stage."""
    tests, rate_tests = read_tests(test_paths), read_tests(rate_paths)
    result = calibrate(tests, cal, bulk_density_kg_m3, rate_tests)
    result.update(code_version=code_version(), calibration_config=cal,
                  column_seed=tests[0].get("column_seed") if tests else None,
                  method="eps/(sigma1 - sigma3) = a + b eps, least squares "
                         "(Duncan & Chang 1970; paper Eq. 7)")
    with atomic_write(out_json) as fh:
        json.dump(result, fh, indent=1)
    return result
