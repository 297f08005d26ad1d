"""Eqs. 12 and 17 (paper §2) against Table 1, Eq. 9 integrated numerically, and limits."""

import math

import numpy as np
import pytest

from soilimpact.analysis import theory

PAPER = dict(a=0.11, b=0.17, rho=1.8)  # paper §2.3, as printed
SI = dict(a=1.1e-7, b=1.7e-7, rho=1800.0)  # 0.11 and 0.17 MPa^-1, 1800 kg/m^3
VELOCITIES = [1, 2, 3, 4, 5]
# paper Table 1 (docs/study.md §1)
TABLE1_EPS1 = [0.322, 0.484, 0.565, 0.606, 0.626]
TABLE1_D0_OVER_D = [0.721, 0.509, 0.380, 0.300, 0.246]


def test_table1_reproduced_to_three_decimals():
    table = theory.table1(PAPER["a"], PAPER["b"], PAPER["rho"], VELOCITIES)
    assert list(table.columns) == ["group", "v0_m_s", "eps1", "d0_over_d"]
    assert list(table["group"]) == [f"Group {i}" for i in range(1, 6)]
    assert list(table["v0_m_s"]) == VELOCITIES
    assert list(np.round(table["eps1"], 3)) == TABLE1_EPS1
    assert list(np.round(table["d0_over_d"], 3)) == TABLE1_D0_OVER_D


def rk4_eq9(v0, a, b, rho, n_steps=2000):
    """Integrate Eq. 9, d eps/dv = sqrt(rho/a) (a + b eps), from (v0, eps = 0) down to v = 0.

    Eq. 10's limits: the speed falls from v0 to 0 while the strain builds up, so the
    integration runs backwards in v and ends at the (negative) eps1 of Eq. 12.
    """
    k = math.sqrt(rho / a)

    def rate(eps):
        return k * (a + b * eps)

    h = -v0 / n_steps
    eps = 0.0
    for _ in range(n_steps):
        k1 = rate(eps)
        k2 = rate(eps + 0.5 * h * k1)
        k3 = rate(eps + 0.5 * h * k2)
        k4 = rate(eps + h * k3)
        eps += h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return eps


@pytest.mark.parametrize("params, convention", [(PAPER, "paper"), (SI, "si"),
                                                (dict(a=0.3, b=2.0, rho=5.0), "paper")])
@pytest.mark.parametrize("v0", [0.5, 1.0, 3.0, 5.0])
def test_closed_form_matches_numerical_integration_of_eq9(params, convention, v0):
    eps_numeric = rk4_eq9(v0, **params)
    assert eps_numeric < 0  # Eq. 12 as printed: compression negative
    closed = theory.axial_strain(v0, params["a"], params["b"], params["rho"], convention)
    assert closed == pytest.approx(-eps_numeric, rel=1e-10)


def test_b_zero_is_the_linear_limit_exactly():
    v = np.array([0.0, 0.5, 1.0, 5.0, 40.0])
    expected = v * math.sqrt(PAPER["rho"] * PAPER["a"])
    np.testing.assert_array_equal(theory.axial_strain(v, PAPER["a"], 0.0, PAPER["rho"], "paper"),
                                  expected)
    np.testing.assert_allclose(theory.axial_strain(v, PAPER["a"], 1e-9, PAPER["rho"], "paper"),
                               expected, rtol=1e-7)
    assert theory.eps1_asymptote(PAPER["a"], 0.0, "paper") == math.inf


def test_b_zero_eq17_is_finite():
    d = theory.end_diameter_ratio(2.0, PAPER["a"], 0.0, PAPER["rho"], "paper")
    eps = 2.0 * math.sqrt(PAPER["rho"] * PAPER["a"])
    assert d == pytest.approx(math.sqrt(eps / (eps + PAPER["rho"] * 4.0 * PAPER["a"])), rel=1e-14)


@pytest.mark.parametrize("params, convention", [(PAPER, "paper"), (SI, "si")])
def test_asymptote_a_over_b(params, convention):
    a, b, rho = params["a"], params["b"], params["rho"]
    assert theory.eps1_asymptote(a, b, convention) == pytest.approx(a / b, rel=1e-15)
    v = np.linspace(0, 50, 501)
    eps = theory.axial_strain(v, a, b, rho, convention)
    # rising towards a/b, never above it (flat only where exp(-...) underflows to 1 ulp)
    assert np.all(np.diff(eps) >= 0) and np.all(eps <= a / b) and eps[1] < eps[2] < a / b
    # large enough that b sqrt(rho/a) v > 40, so exp(-...) vanishes in double precision
    v_far = 40.0 / (b * math.sqrt(rho / a))
    assert theory.axial_strain(v_far, a, b, rho, convention) == pytest.approx(a / b, rel=1e-15)


def test_eq17_by_hand_at_2_m_s():
    # paper convention, v = 2 m/s, step by step:
    #   sqrt(rho/a) = sqrt(1.8/0.11) = 4.045199 ; b*sqrt(rho/a)*v = 1.375368
    #   |eps1| = (0.11/0.17) (1 - exp(-1.375368)) = 0.647059 * 0.747253 = 0.483517
    #   rho v^2 (a + b|eps1|) = 7.2 * (0.11 + 0.082198) = 1.383825
    #   d0/d = sqrt(0.483517 / (0.483517 + 1.383825)) = sqrt(0.258933) = 0.508855
    assert theory.axial_strain(2.0, **PAPER, convention="paper") == pytest.approx(0.483517,
                                                                                 abs=1e-6)
    assert theory.end_diameter_ratio(2.0, **PAPER, convention="paper") == pytest.approx(
        0.508855, abs=1e-6)


@pytest.mark.parametrize("params, convention", [(PAPER, "paper"), (SI, "si")])
def test_eq17_equals_eq16_with_eq7(params, convention):
    # Eq. 16 in stresses: d0/d = sqrt(sigma1 / (sigma1 + rho v^2)), sigma1 = eps/(a + b eps) (Eq. 7)
    a, b, rho = params["a"], params["b"], params["rho"]
    v = np.array([0.3, 1.0, 2.5, 5.0])
    eps = theory.axial_strain(v, a, b, rho, convention)
    sigma1 = eps / (a + b * eps)
    np.testing.assert_allclose(
        theory.end_diameter_ratio(v, a, b, rho, convention),
        np.sqrt(sigma1 / (sigma1 + rho * v**2)), rtol=1e-13
    )


def test_si_reading_is_far_from_table1():
    # docs/study.md §1 unit audit: consistent SI gives |eps1| ~ 0.014 at 1 m/s, not 0.322
    eps_si = theory.axial_strain(np.array(VELOCITIES, float), **SI, convention="si")
    np.testing.assert_allclose(eps_si, [0.01392, 0.02755, 0.04088, 0.05393, 0.06668], atol=5e-5)
    assert theory.end_diameter_ratio(1.0, **SI, convention="si") == pytest.approx(0.9928, abs=1e-4)


def test_zero_velocity_and_shapes():
    assert theory.axial_strain(0.0, **PAPER, convention="paper") == 0.0
    assert theory.end_diameter_ratio(0.0, **PAPER, convention="paper") == 1.0
    assert isinstance(theory.axial_strain(1, **PAPER, convention="paper"), float)
    grid = np.array([[0.0, 1.0], [2.0, 3.0]])
    assert theory.axial_strain(grid, **PAPER, convention="paper").shape == (2, 2)
    assert theory.end_diameter_ratio(grid, **PAPER, convention="paper").shape == (2, 2)


def test_theory_curves():
    curves = theory.theory_curves(**PAPER, v_max_m_s=6.0, convention="paper", n_points=61)
    assert list(curves.columns) == ["v0_m_s", "eps1", "d0_over_d"]
    assert curves["v0_m_s"].iloc[0] == 0.0 and curves["v0_m_s"].iloc[-1] == 6.0
    assert curves["eps1"].iloc[10] == pytest.approx(0.3217570296, rel=1e-9)  # v = 1
    with pytest.raises(ValueError, match="v_max_m_s"):
        theory.theory_curves(**PAPER, v_max_m_s=0.0, convention="paper")


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(a=0.0), "a"),
        (dict(a=-0.11), "a"),
        (dict(a=math.nan), "a"),
        (dict(a="0.11"), "a"),
        (dict(b=-0.17), "b"),
        (dict(b=math.inf), "b"),
        (dict(rho=0.0), "rho"),
        (dict(rho=-1.8), "rho"),
        (dict(v=-1.0), "v"),
        (dict(v=math.nan), "v"),
        (dict(v=[1.0, math.inf]), "v"),
    ],
)
@pytest.mark.parametrize("function", [theory.axial_strain, theory.end_diameter_ratio])
def test_bad_arguments_name_the_argument(function, kwargs, name):
    args = dict(v=1.0, **PAPER, convention="paper") | kwargs
    with pytest.raises(ValueError, match=rf"^{name} must"):
        function(**args)


@pytest.mark.parametrize("function", [theory.axial_strain, theory.end_diameter_ratio])
def test_convention_is_required(function):
    with pytest.raises(TypeError, match="convention"):
        function(1.0, PAPER["a"], PAPER["b"], PAPER["rho"])
    for wrong in ("SI", "mixed", None):
        with pytest.raises(ValueError, match="convention"):
            function(1.0, PAPER["a"], PAPER["b"], PAPER["rho"], wrong)
    with pytest.raises(ValueError, match="convention"):
        theory.eps1_asymptote(PAPER["a"], PAPER["b"], "MPa")


# ------------------------------------------- the strengthless column (issue 26 item 4)

M_KG, RHO_KG_M3, COLUMN_R_M = 0.085, 1800.0, 0.010     # paper Table 2


def rk4_strengthless(v0, mass_kg, rho, area_m2, carried, t_end_s, n_steps=4000):
    """Integrate the impactor's motion in time from (x, v) = (0, v0); returns x(t), v(t).

    thrown aside: M dv/dt = -rho A v^2; carried (snowplow): d[(M + rho A x) v]/dt = 0,
    i.e. (M + rho A x) dv/dt = -rho A v^2.
    """
    def rate(state):
        x, v = state
        moving_mass = mass_kg + (rho * area_m2 * x if carried else 0.0)
        return np.array([v, -rho * area_m2 * v * v / moving_mass])

    h = t_end_s / n_steps
    state = np.array([0.0, v0])
    out = [state]
    for _ in range(n_steps):
        k1 = rate(state)
        k2 = rate(state + 0.5 * h * k1)
        k3 = rate(state + 0.5 * h * k2)
        k4 = rate(state + h * k3)
        state = state + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(state)
    return np.array(out).T


def test_decay_length_uses_the_column_cross_section():
    """The impactor (r 40 mm) is wider than the column (r 10 mm): its face meets only
    pi R^2 of soil. lambda / H = impactor mass / column mass: with the paper's (0.085 kg
    each, Table 2) lambda is the column length, 150 mm."""
    area = math.pi * COLUMN_R_M**2
    lam = theory.strengthless_decay_length_m(M_KG, RHO_KG_M3, area)
    assert lam == M_KG / (RHO_KG_M3 * area)
    column_mass_kg = RHO_KG_M3 * area * 0.150
    assert lam / 0.150 == pytest.approx(M_KG / column_mass_kg, rel=1e-12)
    assert lam == pytest.approx(0.150, rel=3e-3)
    for bad in (dict(impactor_mass_kg=0.0), dict(bulk_density_kg_m3=-1.0), dict(area_m2=math.nan)):
        args = dict(impactor_mass_kg=M_KG, bulk_density_kg_m3=RHO_KG_M3, area_m2=area) | bad
        with pytest.raises(ValueError, match=f"^{next(iter(bad))} must"):
            theory.strengthless_decay_length_m(**args)


@pytest.mark.parametrize("carried, closed_form", [(False, theory.speed_thrown_aside),
                                                  (True, theory.speed_snowplow)])
@pytest.mark.parametrize("v0", [1.0, 5.0])
def test_strengthless_closed_forms_match_the_integrated_ode(carried, closed_form, v0):
    area = math.pi * COLUMN_R_M**2
    lam = theory.strengthless_decay_length_m(M_KG, RHO_KG_M3, area)
    x, v = rk4_strengthless(v0, M_KG, RHO_KG_M3, area, carried, t_end_s=3.0 * lam / v0)
    assert x[-1] > lam                                  # well into the decay
    np.testing.assert_allclose(closed_form(x, v0, lam), v, rtol=1e-9)


def test_strengthless_speeds_are_array_friendly_and_checked():
    x = np.array([[0.0, 0.1], [0.2, 0.3]])
    assert theory.speed_thrown_aside(x, 2.0, 0.1).shape == (2, 2)
    assert theory.speed_snowplow(x, 2.0, 0.1)[0, 1] == pytest.approx(1.0)
    assert theory.speed_thrown_aside(0.1, 2.0, 0.1) == pytest.approx(2.0 / math.e)
    assert isinstance(theory.speed_snowplow(0.1, 2.0, 0.1), float)
    assert theory.speed_thrown_aside(0.1, 2.0, math.inf) == 2.0      # no soil, no slowing
    with pytest.raises(ValueError, match="x_m"):
        theory.speed_snowplow(-0.1, 2.0, 0.1)
    with pytest.raises(ValueError, match="decay_length_m"):
        theory.speed_thrown_aside(0.1, 2.0, 0.0)


@pytest.mark.parametrize("model, closed_form", [("thrown_aside", theory.speed_thrown_aside),
                                                ("snowplow", theory.speed_snowplow)])
def test_fit_recovers_a_known_decay_length(model, closed_form):
    x = np.linspace(0.0, 0.08, 60)
    v0, lam = 3.0, 0.12
    exact = theory.fit_decay_length(x, closed_form(x, v0, lam), v0, model=model)
    assert exact["decay_length_m"] == pytest.approx(lam, rel=1e-9)
    assert exact["rms_residual"] < 1e-9 and exact["n_points"] == 60
    # noisy, with the tail where the impactor has stopped (v <= 0) skipped
    v = closed_form(x, v0, lam) + np.random.default_rng(1).normal(0.0, 0.02, x.size)
    v = np.concatenate([v, [0.0, -0.01]])
    fit = theory.fit_decay_length(np.concatenate([x, [0.09, 0.1]]), v, v0, model=model)
    assert fit["n_points"] == 60
    assert fit["decay_length_m"] == pytest.approx(lam, rel=0.02)
    assert fit["rms_residual"] == pytest.approx(0.02, rel=0.3)
    # the other limit fits the same curve worse
    other = "snowplow" if model == "thrown_aside" else "thrown_aside"
    worse = theory.fit_decay_length(x, closed_form(x, v0, lam), v0, model=other)
    assert worse["rms_residual"] > 0.01


def test_fit_without_slowing_and_bad_input():
    x = np.linspace(0.0, 0.05, 10)
    assert theory.fit_decay_length(x, np.full(10, 2.0), 2.0)["decay_length_m"] == math.inf
    with pytest.raises(ValueError, match="model"):
        theory.fit_decay_length(x, np.full(10, 2.0), 2.0, model="plough")
    with pytest.raises(ValueError, match="no point"):
        theory.fit_decay_length(x, np.zeros(10), 2.0)
    with pytest.raises(ValueError, match="same length"):
        theory.fit_decay_length(x, np.ones(9), 2.0)
