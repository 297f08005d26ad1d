"""Duncan-Chang calibration (issue 8): the fit against its closed form, the stress
measurement against a spring chain, and the rate check."""
import math

import numpy as np
import pytest

from soilimpact.analysis.fits import calibrate, fit_duncan_chang, hyperbola, rate_check
from soilimpact.stages.calibration import compression_test, cylinder_pressure

from synthetic_column import lattice_column

CAL = {"sigma3_Pa": [0.0], "theory_sigma3_Pa": 0.0, "platen_speed_m_s": 0.01,
       "rate_check_speed_factor": 2.0, "rate_check_tolerance": 0.1, "max_axial_strain": 0.002,
       "fit_strain_min": 0.0, "local_damping": 0.7, "density_scaling": "none", "servo_gain": 0.5,
       "servo_interval_steps": 10, "record_interval_steps": 20,
       "max_consolidation_steps": 100000}
DEM_SI = {"timestep_safety": 0.8, "steps_per_contact": 20.0,
          "verlet_skin_m": 2e-4, "max_overlap_fraction": 0.5,
          "checkpoint_interval_steps": 10 ** 6, "progress_interval_s": 10.0}


def test_fit_recovers_a_and_b_of_an_exact_hyperbola():
    a, b = 1.1e-7, 7.0e-5                      # E_i = 9.1 MPa, q_ult = 14.3 kPa
    eps = np.linspace(0.0, 0.1, 400)
    fit = fit_duncan_chang(eps, hyperbola(eps, a, b), 0.005, 0.1)
    assert fit["a_per_Pa"] == pytest.approx(a, rel=1e-9)
    assert fit["b_per_Pa"] == pytest.approx(b, rel=1e-9)
    assert fit["r2"] == pytest.approx(1.0, abs=1e-12)
    assert fit["E_i_Pa"] == pytest.approx(1 / a) and fit["q_ult_Pa"] == pytest.approx(1 / b)
    assert fit["n_points"] == int(np.sum((eps > 0.005) & (eps <= 0.1)))


def test_fit_is_undefined_without_strength():
    eps = np.linspace(0, 0.1, 100)
    fit = fit_duncan_chang(eps, np.zeros_like(eps), 0.005, 0.1)
    assert fit["a_per_Pa"] is None and fit["b_per_Pa"] is None and "not positive" in fit["note"]
    # a softening curve (q falls with eps) gives b < 0: no Duncan-Chang parameters
    fit = fit_duncan_chang(eps, 1e4 * np.exp(-20 * eps) + 1.0, 0.005, 0.1)
    assert fit["a_per_Pa"] is None and "positive" in fit["note"]


def test_cylinder_pressure_of_a_ring_of_overlapping_balls():
    n, r, R, H, emod, overlap = 24, 1e-3, 5e-3, 2e-3, 1e8, 2e-6
    phi = np.arange(n) * 2 * math.pi / n
    rho = R - r + overlap
    pos = np.column_stack([rho * np.cos(phi), rho * np.sin(phi), np.full(n, 1e-3)])
    p, k = cylinder_pressure(pos, np.full(n, r), R, H, emod)
    kn = math.pi * r * emod                    # PFC ball-wall: A E*/L, rbar = L = r
    assert k == pytest.approx(n * kn)
    assert p == pytest.approx(n * kn * overlap / (2 * math.pi * R * H), rel=1e-9)


def test_the_curve_ends_where_the_loading_stopped(tmp_path):
    """With records far apart (one per 10^6 cycles) the curve still ends at the stop, at
    an axial strain of at least max_axial_strain, not at the last record before it."""
    path = tmp_path / "stack.h5"
    lattice_column(path, radius_m=1e-3, column_radius_m=1e-3, n_layers=5)
    res = compression_test(path, 0.0, dict(CAL, record_interval_steps=10 ** 6), DEM_SI)
    eps = res["curve"]["axial_strain"]
    assert len(eps) == 2 and eps[0] == 0.0
    assert CAL["max_axial_strain"] <= eps[-1] < 1.1 * CAL["max_axial_strain"]


@pytest.mark.parametrize("scaled", ["none", "full", "rotational"])
def test_unconfined_compression_of_a_ball_stack_follows_its_springs(tmp_path, scaled):
    """Five touching balls on the floor (the lowest fixed) under the platen: quasi-static,
    the platen force is the series stiffness (platen-ball pi r E*, ball-ball pi r E*/2)
    times its travel, and sigma1 = F / (pi r^2 / (1 - eps)); with density scaling too
    (PFC's, or of the rotation only: the balls' moments of inertia raised past the
    rotational bound of ks = 100 kn, a 1.5x longer step, the same answer)."""
    r, n = 1e-3, 5
    path = tmp_path / "stack.h5"
    lattice_column(path, radius_m=r, column_radius_m=r, n_layers=n)
    res = compression_test(path, 0.0, dict(CAL, density_scaling=scaled), DEM_SI)
    if scaled != "none":
        ref = compression_test(path, 0.0, CAL, DEM_SI)
        assert res["density_scaling"]["mode"] == scaled
        assert res["density_scaling"]["inertia_factor_max"] > 1.0
        assert res["dt_s"] > 1.2 * ref["dt_s"]
        assert res["load_steps"] < ref["load_steps"] / 1.2
    else:
        assert res["density_scaling"] is None
    emod = 1e8
    k = 1.0 / (1.0 / (math.pi * r * emod) + (n - 1) / (math.pi * r * emod / 2))
    eps = np.asarray(res["curve"]["axial_strain"])
    s1 = np.asarray(res["curve"]["sigma1_Pa"])
    h0 = res["h0_m"]
    assert h0 == pytest.approx(2 * r * n, rel=1e-9)
    assert eps[-1] >= CAL["max_axial_strain"]
    late = eps > 0.5 * CAL["max_axial_strain"]
    expected = k * eps[late] * h0 * (1 - eps[late]) / (math.pi * r ** 2)
    np.testing.assert_allclose(s1[late], expected, rtol=0.03)
    assert res["curve"]["deviator_Pa"] == res["curve"]["sigma1_Pa"]     # sigma3 = 0


def test_rate_check_and_the_choice_of_the_theory_test():
    eps = np.linspace(0, 0.1, 200)
    main = {"sigma3_target_Pa": 0.0, "platen_speed_m_s": 0.05, "inertial_number": 1e-4,
            "strain_rate_per_s": 0.3, "n_bonds_start": 0, "n_bonds_end": 0,
            "curve": {"axial_strain": list(eps), "deviator_Pa": list(hyperbola(eps, 1e-7, 1e-4)),
                      "sigma3_Pa": [0.0] * eps.size}}
    fast = dict(main, platen_speed_m_s=0.1,
                curve=dict(main["curve"], deviator_Pa=list(hyperbola(eps, 1e-7, 0.5e-4))))
    cfg = dict(CAL, max_axial_strain=0.1, fit_strain_min=0.005)
    out = calibrate([main], cfg, 1800.0, rate_tests=[fast])
    assert out["theory"]["a_per_Pa"] == pytest.approx(1e-7, rel=1e-9)
    assert out["theory"]["rho_kg_m3"] == 1800.0
    chk = out["rate_checks"][0]
    assert chk["b_per_Pa_ratio"] == pytest.approx(0.5, rel=1e-9)
    assert chk["quasi_static"] is False and out["theory"]["quasi_static"] is False
    assert "not quasi-static" in out["theory"]["note"]
    same = rate_check(out["tests"][0], out["tests"][0], 0.1)
    assert same["quasi_static"] is True


def test_no_theory_parameters_when_the_chosen_test_has_no_strength():
    eps = np.linspace(0, 0.1, 50)
    t = {"sigma3_target_Pa": 0.0, "platen_speed_m_s": 0.05, "inertial_number": 1e-4,
         "strain_rate_per_s": 0.3, "n_bonds_start": 0, "n_bonds_end": 0,
         "curve": {"axial_strain": list(eps), "deviator_Pa": [0.0] * 50, "sigma3_Pa": [0.0] * 50}}
    out = calibrate([t], dict(CAL, max_axial_strain=0.1), 1800.0)
    assert out["theory"]["a_per_Pa"] is None
    assert "no fit" in out["theory"]["note"]


def test_the_nearest_fitted_test_stands_in_for_a_preferred_one_without_strength():
    eps = np.linspace(0, 0.1, 50)
    base = {"platen_speed_m_s": 0.05, "inertial_number": 1e-4, "strain_rate_per_s": 0.3,
            "n_bonds_start": 0, "n_bonds_end": 0}
    flat = dict(base, sigma3_target_Pa=0.0, curve={"axial_strain": list(eps),
                                                    "deviator_Pa": [0.0] * 50,
                                                    "sigma3_Pa": [0.0] * 50})
    tests = [flat] + [dict(base, sigma3_target_Pa=s3, curve={
        "axial_strain": list(eps), "deviator_Pa": list(hyperbola(eps, 1e-7, b)),
        "sigma3_Pa": [s3] * 50}) for s3, b in ((5000.0, 1e-4), (20000.0, 3e-5))]
    out = calibrate(tests, dict(CAL, max_axial_strain=0.1), 1800.0)
    th = out["theory"]
    assert th["sigma3_Pa"] == 5000.0 and th["preferred_sigma3_Pa"] == 0.0
    assert th["b_per_Pa"] == pytest.approx(1e-4, rel=1e-9)
    assert "stands in" in th["note"]
