"""Shared set-up for the DEM engine tests (closed-form checks of src/soilimpact/dem).

Helpers are fixtures (not imports), so the suite works under any pytest import mode.
"""

# numba's cache is keyed on the engine's sources by soilimpact.dem itself
# (src/soilimpact/dem/_numba_cache.py), so edited kernels are never run stale.

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from soilimpact.dem import ContactParams, Model  # noqa: E402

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


def make_jostled_box(rng, rho):
    """27 balls on a 3 x 3 x 3 lattice, touching, with random velocities and spins, in a
    box of six frictional planes: contacts open and close, shear springs load."""
    m = Model()
    g = (np.arange(3) + 0.5) * 2.05e-3
    X, Y, Z = np.meshgrid(g, g, g, indexing="ij")
    centres = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
    m.add_balls(centres, rng.uniform(0.99e-3, 1.03e-3, 27), density_kg_m3=rho)
    m.vel_m_s[:] = rng.normal(size=(27, 3)) * 0.3
    m.angvel_rad_s[:] = rng.normal(size=(27, 3)) * 300.0
    for k in range(3):
        n = np.zeros(3)
        n[k] = 1.0
        m.add_plane(np.zeros(3), n, fric=0.4)
        m.add_plane(np.full(3, 6.2e-3), -n, fric=0.4)
    return m


@pytest.fixture
def jostled_box():
    """Factory: ``jostled_box(rng, rho)`` -> Model (see make_jostled_box)."""
    return make_jostled_box
