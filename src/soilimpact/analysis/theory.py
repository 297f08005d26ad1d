"""Closed forms of the Duncan-Chang soil-column impact model (paper §2, docs/study.md §1).

Eq. 12  axial plastic strain  eps1 = (exp(ln a - b sqrt(rho/a) v) - a) / b
Eq. 17  end diameter ratio    d0/d = sqrt(|eps1| / (|eps1| + rho v^2 (a + b |eps1|)))

Sign convention: Eq. 12 as printed is negative (compression negative). Every function
here returns the magnitude |eps1| >= 0, positive meaning compression:

    |eps1| = (a / b) (1 - exp(-b sqrt(rho/a) v)),   -> a/b as v -> inf,
    |eps1| = v sqrt(rho a)                          for b = 0 (linear soil, the limit b -> 0).

Units. The formulas are dimensionally sound in SI (a, b in 1/Pa, rho in kg/m^3, v in
m/s). The paper evaluates them with a = 0.11, b = 0.17, rho = 1.8 as bare numbers, which
reproduces its Table 1 but is not any consistent unit system. Both readings are the same
arithmetic, so every function takes a required `convention`, "paper" or "si": the caller
states which reading its numbers follow, and results are never mixed up silently.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

CONVENTIONS = ("paper", "si")


def _check_convention(convention: str) -> None:
    if convention not in CONVENTIONS:
        raise ValueError(f"convention must be one of {CONVENTIONS}, got {convention!r}")


def _check_parameters(a: float, b: float, rho: float) -> None:
    for name, value, ok, rule in (
        ("a", a, lambda x: x > 0, "> 0"),
        ("b", b, lambda x: x >= 0, ">= 0"),
        ("rho", rho, lambda x: x > 0, "> 0"),
    ):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise ValueError(f"{name} must be a real number, got {value!r}")
        if not math.isfinite(value) or not ok(value):
            raise ValueError(f"{name} must be finite and {rule}, got {value!r}")


def _velocities(v) -> np.ndarray:
    v_arr = np.asarray(v, dtype=float)
    if not np.all(np.isfinite(v_arr)) or np.any(v_arr < 0):
        raise ValueError(f"v must be finite and >= 0 (an impact speed), got {v!r}")
    return v_arr


def _as_input(result: np.ndarray, v):
    """Scalar in, float out; array in, array out."""
    return float(result) if np.ndim(v) == 0 else result


def _eps1_magnitude(v_arr: np.ndarray, a: float, b: float, rho: float) -> np.ndarray:
    if b == 0:
        return v_arr * math.sqrt(rho * a)  # the exact b -> 0 limit, not 0/0
    # -expm1 keeps full precision when b sqrt(rho/a) v is small (b -> 0, low speed)
    return (a / b) * -np.expm1(-b * math.sqrt(rho / a) * v_arr)


def axial_strain(v, a: float, b: float, rho: float, convention: str):
    """Eq. 12: |eps1|, the maximum axial plastic strain (positive = compression).

    v: impact velocity (scalar or array, >= 0); a, b: Duncan-Chang constants of Eq. 7
    (a > 0, b >= 0); rho: density (> 0); convention: "paper" or "si" (see module doc).
    """
    _check_convention(convention)
    _check_parameters(a, b, rho)
    v_arr = _velocities(v)
    return _as_input(_eps1_magnitude(v_arr, a, b, rho), v)


def end_diameter_ratio(v, a: float, b: float, rho: float, convention: str):
    """Eq. 17: d0/d, initial over deformed end diameter (1 at v = 0, falling with v).

    |eps1| is Eq. 12 at the same v. At v = 0 the ratio is 0/0; its limit is 1 (no
    impact, no bulge) and that is returned.
    """
    _check_convention(convention)
    _check_parameters(a, b, rho)
    v_arr = _velocities(v)
    eps1 = _eps1_magnitude(v_arr, a, b, rho)
    lateral = rho * v_arr**2 * (a + b * eps1)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.sqrt(eps1 / (eps1 + lateral))
    ratio = np.where(v_arr == 0, 1.0, ratio)
    return _as_input(ratio, v)


def eps1_asymptote(a: float, b: float, convention: str) -> float:
    """Limit of |eps1| as v -> infinity: a / b (infinite for b = 0)."""
    _check_convention(convention)
    _check_parameters(a, b, 1.0)
    return math.inf if b == 0 else a / b


def table1(a: float, b: float, rho: float, velocities, convention: str = "paper") -> pd.DataFrame:
    """Paper Table 1: one row per velocity, columns group, v0_m_s, eps1, d0_over_d.

    `group` is "Group 1", "Group 2", ... in the order given. The paper's Table 1 is the
    "paper" convention with a = 0.11, b = 0.17, rho = 1.8 at 1..5 m/s.
    """
    v0 = np.asarray(velocities, dtype=float)
    if v0.ndim != 1 or v0.size == 0:
        raise ValueError(f"velocities must be a non-empty list of speeds, got {velocities!r}")
    return pd.DataFrame(
        {
            "group": [f"Group {i}" for i in range(1, v0.size + 1)],
            "v0_m_s": v0,
            "eps1": axial_strain(v0, a, b, rho, convention),
            "d0_over_d": end_diameter_ratio(v0, a, b, rho, convention),
        }
    )


def theory_curves(a: float, b: float, rho: float, v_max_m_s: float, convention: str,
                  n_points: int = 301) -> pd.DataFrame:
    """Eqs. 12 and 17 sampled on [0, v_max_m_s] for Fig. 2: columns v0_m_s, eps1, d0_over_d."""
    if not (math.isfinite(v_max_m_s) and v_max_m_s > 0):
        raise ValueError(f"v_max_m_s must be finite and > 0, got {v_max_m_s!r}")
    if n_points < 2:
        raise ValueError(f"n_points must be >= 2, got {n_points!r}")
    v0 = np.linspace(0.0, v_max_m_s, n_points)
    return pd.DataFrame(
        {
            "v0_m_s": v0,
            "eps1": axial_strain(v0, a, b, rho, convention),
            "d0_over_d": end_diameter_ratio(v0, a, b, rho, convention),
        }
    )


# ------------------------------------------------------- a column without strength
#
# The literal DEM (every bond broken at the first shear, fric = 0.02) has no strength: the
# impactor of mass M only hands momentum to the grains it meets (issue 26 item 4). Two
# limits, both SI, x the impactor's travel from first contact:
#   thrown aside  M dv/dt = -rho A v^2             ->  v = v0 exp(-x / lambda)
#   snowplow      d[(M + rho A x) v]/dt = 0        ->  v = v0 / (1 + x / lambda)
# with lambda = M / (rho A), the travel over which the impactor meets its own mass of soil.

FIT_MODELS = ("thrown_aside", "snowplow")


def strengthless_decay_length_m(impactor_mass_kg: float, bulk_density_kg_m3: float,
                                area_m2: float) -> float:
    """lambda = M / (rho_bulk A), in m: the impactor's travel through a column without
    strength over which it meets its own mass of soil.

    A is the area of the soil the impactor face meets: for an impactor wider than the
    column (the paper's, and every config's: check_consistency refuses a narrower one)
    that is the column cross-section pi R^2, not the impactor's face.
    """
    for name, value in (("impactor_mass_kg", impactor_mass_kg),
                        ("bulk_density_kg_m3", bulk_density_kg_m3), ("area_m2", area_m2)):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
                or not math.isfinite(value) or value <= 0:
            raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return float(impactor_mass_kg) / (float(bulk_density_kg_m3) * float(area_m2))


def _check_decay(x_m, v0_m_s: float, decay_length_m: float) -> np.ndarray:
    if not (math.isfinite(v0_m_s) and v0_m_s >= 0):
        raise ValueError(f"v0_m_s must be finite and >= 0, got {v0_m_s!r}")
    if not decay_length_m > 0:                    # math.inf allowed: no deceleration
        raise ValueError(f"decay_length_m must be > 0, got {decay_length_m!r}")
    x_arr = np.asarray(x_m, dtype=float)
    if not np.all(np.isfinite(x_arr)) or np.any(x_arr < 0):
        raise ValueError(f"x_m must be finite and >= 0 (travel from first contact), got {x_m!r}")
    return x_arr


def speed_thrown_aside(x_m, v0_m_s: float, decay_length_m: float):
    """v = v0 exp(-x / lambda): grains hit and thrown aside (M dv/dt = -rho A v^2).
    x_m scalar or array (m, >= 0); returns the same shape, in m/s."""
    x_arr = _check_decay(x_m, v0_m_s, decay_length_m)
    return _as_input(v0_m_s * np.exp(-x_arr / decay_length_m), x_m)


def speed_snowplow(x_m, v0_m_s: float, decay_length_m: float):
    """v = v0 / (1 + x / lambda): grains carried along (momentum M v0 shared with the soil
    mass rho A x swept up). x_m scalar or array (m, >= 0); returns m/s, same shape."""
    x_arr = _check_decay(x_m, v0_m_s, decay_length_m)
    return _as_input(v0_m_s / (1.0 + x_arr / decay_length_m), x_m)


def fit_decay_length(x_m, v_m_s, v0_m_s: float, model: str = "thrown_aside") -> dict:
    """Least-squares lambda of `model` ("thrown_aside" or "snowplow") on a measured
    speed-penetration curve, v0 given (the impact speed).

    Both forms are linear in k = 1/lambda once linearised, ln(v0/v) = k x and
    v0/v - 1 = k x; the fit through the origin is weighted so that it minimises the
    residuals in v (to first order: weights v^2 and v^4 / v0^2), then refined by
    Gauss-Newton on the residuals in v themselves. Points with v <= 0 (or non-finite) are
    skipped: the linearised forms need v > 0.

    Returns dict(decay_length_m (m; inf if the curve does not slow down), rms_residual
    (m/s, of v against the fitted curve over the points used), n_points (used)).
    """
    if model not in FIT_MODELS:
        raise ValueError(f"model must be one of {FIT_MODELS}, got {model!r}")
    if not (math.isfinite(v0_m_s) and v0_m_s > 0):
        raise ValueError(f"v0_m_s must be finite and > 0, got {v0_m_s!r}")
    x = np.asarray(x_m, dtype=float).ravel()
    v = np.asarray(v_m_s, dtype=float).ravel()
    if x.shape != v.shape:
        raise ValueError(f"x_m and v_m_s must have the same length, got {x.size} and {v.size}")
    keep = np.isfinite(x) & np.isfinite(v) & (v > 0)
    x, v = x[keep], v[keep]
    if not np.any(x != 0):
        raise ValueError("fit_decay_length: no point with x != 0 and v > 0 to fit lambda on")
    if model == "thrown_aside":
        y, w = np.log(v0_m_s / v), v**2
    else:
        y, w = v0_m_s / v - 1.0, v**4 / v0_m_s**2
    k = max(float(np.sum(w * x * y) / np.sum(w * x * x)), 0.0)

    def curve(k_per_m):
        if model == "thrown_aside":
            f = v0_m_s * np.exp(-k_per_m * x)
            return f, -x * f                         # v and dv/dk
        f = v0_m_s / (1.0 + k_per_m * x)
        return f, -x * f**2 / v0_m_s

    def squares(k_per_m):
        return float(np.sum((v - curve(k_per_m)[0]) ** 2))

    for _ in range(100):                             # Gauss-Newton on the residuals in v
        f, df = curve(k)
        denom = float(np.sum(df * df))
        if denom == 0.0:
            break
        step, now = float(np.sum(df * (v - f))) / denom, squares(k)
        for _ in range(60):                          # halve the step until it does not worsen
            k_new = max(k + step, 0.0)
            if squares(k_new) <= now:
                break
            step *= 0.5
        else:
            break                                    # no step helps: at the minimum
        converged = abs(k_new - k) <= 1e-12 * k
        k = k_new
        if converged:
            break
    f, _ = curve(k)
    return {"decay_length_m": math.inf if k == 0.0 else 1.0 / k,
            "rms_residual": float(np.sqrt(np.mean((v - f) ** 2))),
            "n_points": int(x.size)}
