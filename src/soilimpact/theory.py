"""Closed forms of the Duncan-Chang soil-column impact model (paper §2, STUDY §1).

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


def theory_curves(a: float, b: float, rho: float, v_max_m_s: float, convention: str, n_points: int = 301) -> pd.DataFrame:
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
