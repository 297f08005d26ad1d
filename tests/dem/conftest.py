"""Shared set-up for the DEM engine tests (closed-form checks of src/soilimpact/dem).

Helpers are fixtures (not imports), so the suite works under any pytest import mode.
"""

# numba's cache is keyed on the engine's sources by soilimpact.dem itself
# (src/soilimpact/dem/_numba_cache.py), so edited kernels are never run stale.

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from soilimpact.dem import ContactParams  # noqa: E402

RHO = 2500.0      # grain density used throughout (kg/m^3)
E_STAR = 1e8      # effective modulus, the study's 100 MPa (Pa)


def make_params(**kw):
    """ContactParams with the study's modulus; every value a float, so numba compiles the
    kernels once for the whole suite (an int where a float is expected recompiles them)."""
    base = dict(emod_Pa=E_STAR, ks_over_kn=1.0, fric=0.0, dp_nratio=0.0, dp_sratio=0.0,
                dp_mode=0, cb_tenf_N=0.0, cb_shearf_N=0.0, shear_limited=True)
    base.update(kw)
    for k, v in base.items():
        if k not in ("dp_mode", "shear_limited"):
            base[k] = float(v)
    return ContactParams(**base)


@pytest.fixture
def params():
    """Factory: ``params(dp_nratio=0.2, ...)`` -> ContactParams (E* = 100 MPa, floats)."""
    return make_params


@pytest.fixture
def rho():
    return RHO


@pytest.fixture
def emod():
    return E_STAR


@pytest.fixture
def rng():
    return np.random.default_rng(20240607)
