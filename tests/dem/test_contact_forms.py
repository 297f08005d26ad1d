"""The two forms of the contact law in contact.py give the same bits.

``linear_unbonded`` (selects, for the fast kernels' vectorized batches) against
``linear_cbond`` (branches, the reference loop's), unbonded, on a few thousand random
contacts: random normals, overlaps positive and slightly negative (and zero), relative
velocities from rest to 1 m/s, stored shear forces from zero to large, in the tangent
plane or not, friction 0 - 1, every dashpot mode, stiffnesses and dashpot coefficients
over orders of magnitude. Where the branch-free form applies (kn * overlap > 0) every
result is the same float64 bit pattern (signed zeros included); linear_cbond's bond flag
and bond energy are then 0. Likewise ``rotate_shear_select`` against ``rotate_shear``,
for every contact.
"""
import numpy as np
import pytest
from numba import njit

from soilimpact.dem.contact import linear_cbond, linear_unbonded, rotate_shear, rotate_shear_select

N = 4000


@njit(error_model="numpy")
def _unbonded(c, dp_mode, dt):
    out = np.empty((c.shape[0], 9))
    for k in range(c.shape[0]):
        r = linear_unbonded(c[k, 0], c[k, 1], c[k, 2], c[k, 3], c[k, 4], c[k, 5], c[k, 6],
                            c[k, 7], c[k, 8], c[k, 9], c[k, 10], c[k, 11], c[k, 12],
                            c[k, 13], c[k, 14], dp_mode, dt)
        for q in range(9):
            out[k, q] = r[q]
    return out


@njit
def _cbond(c, dp_mode, dt):
    out = np.empty((c.shape[0], 11))
    for k in range(c.shape[0]):
        fn, fsx, fsy, fsz, fdn, fdx, fdy, fdz, bonded, d_slip, d_bond = linear_cbond(
            c[k, 0], c[k, 1], c[k, 2], c[k, 3], c[k, 4], c[k, 5], c[k, 6], c[k, 7], c[k, 8],
            c[k, 9], 0, c[k, 10], c[k, 11], c[k, 12], c[k, 13], c[k, 14], dp_mode,
            (0.0, 0.0, True), dt)
        out[k, 0:8] = (fn, fsx, fsy, fsz, fdn, fdx, fdy, fdz)
        out[k, 8] = bonded
        out[k, 9] = d_slip
        out[k, 10] = d_bond
    return out


@njit
def _rotate(c):
    out = np.empty((c.shape[0], 3))
    for k in range(c.shape[0]):
        out[k, 0], out[k, 1], out[k, 2] = rotate_shear(c[k, 7], c[k, 8], c[k, 9], c[k, 0],
                                                       c[k, 1], c[k, 2])
    return out


@njit(error_model="numpy")
def _rotate_select(c):
    out = np.empty((c.shape[0], 3))
    for k in range(c.shape[0]):
        out[k, 0], out[k, 1], out[k, 2] = rotate_shear_select(c[k, 7], c[k, 8], c[k, 9],
                                                              c[k, 0], c[k, 1], c[k, 2])
    return out


def random_contacts(rng, n=N):
    """(n, 15): normal (3), overlap, relative velocity (3), stored shear force (3), kn, ks,
    cn, cs, fric; SI units."""
    c = np.empty((n, 15))
    nrm = rng.normal(size=(n, 3))
    c[:, 0:3] = nrm / np.linalg.norm(nrm, axis=1)[:, None]
    ov = rng.uniform(1e-9, 1e-4, n)
    neg = rng.random(n) < 0.2                              # slightly apart
    ov[neg] = -rng.uniform(0.0, 1e-5, neg.sum())
    ov[rng.random(n) < 0.01] = 0.0
    c[:, 3] = ov
    c[:, 4:7] = rng.normal(size=(n, 3)) * rng.choice([0.0, 1e-4, 1e-2, 1.0], (n, 1))
    fs = rng.normal(size=(n, 3)) * rng.choice([0.0, 1e-3, 1.0, 30.0], (n, 1))
    tangent = rng.random(n) < 0.3                          # already in the tangent plane
    fs[tangent] -= (fs[tangent] * c[tangent, 0:3]).sum(1)[:, None] * c[tangent, 0:3]
    along = rng.random(n) < 0.02                           # along the normal
    fs[along] = c[along, 0:3] * rng.normal(size=(along.sum(), 1))
    c[:, 7:10] = fs
    c[:, 10] = 10.0 ** rng.uniform(3, 7, n)                # kn (N/m)
    c[:, 11] = c[:, 10] * rng.choice([0.1, 0.7, 1.0, 100.0], n)      # ks (N/m)
    c[:, 12] = rng.uniform(0.0, 5.0, n) * rng.choice([0.0, 1.0], n)  # cn (N s/m)
    c[:, 13] = rng.uniform(0.0, 5.0, n) * rng.choice([0.0, 1.0], n)  # cs (N s/m)
    c[:, 14] = rng.choice([0.0, 0.3, 0.5, 1.0], n)        # fric
    return c


def _bits(a):
    return np.ascontiguousarray(a).view(np.int64)


@pytest.mark.parametrize("dp_mode", [0, 1, 2, 3])
@pytest.mark.parametrize("dt_s", [1e-7, 1e-6])
def test_branch_free_form_gives_the_bits_of_linear_cbond(dp_mode, dt_s):
    c = random_contacts(np.random.default_rng(100 * dp_mode + int(dt_s * 1e7)))
    applies = c[:, 10] * c[:, 3] > 0.0
    assert 0.6 * N < applies.sum() < 0.9 * N               # both kinds present
    fast = _unbonded(c, dp_mode, dt_s)[applies]
    ref = _cbond(c, dp_mode, dt_s)[applies]
    assert np.array_equal(_bits(fast[:, :8]), _bits(ref[:, :8]))     # forces
    assert np.array_equal(_bits(fast[:, 8]), _bits(ref[:, 9]))       # slip energy
    assert not ref[:, 8].any() and not ref[:, 10].any()              # no bond, no bond energy
    # the branches were all taken: sliding and sticking, dashpots cut or not
    assert (ref[:, 9] > 0).any() and (ref[:, 9] == 0).any()
    if dp_mode in (1, 3):
        assert (ref[:, 4] == -ref[:, 0]).any() and (ref[:, 4] != -ref[:, 0]).any()
    if dp_mode in (2, 3):
        cut = (ref[:, 9] > 0) & (c[applies, 13] > 0) & (np.abs(c[applies, 4:7]).sum(1) > 0)
        assert cut.any() and not ref[cut, 5:8].any()


def test_branch_free_rotation_gives_the_bits_of_rotate_shear():
    c = random_contacts(np.random.default_rng(7))
    assert (c[:, 7:10] == 0.0).all(axis=1).any()           # zero histories: 0/0 dropped
    assert np.array_equal(_bits(_rotate_select(c)), _bits(_rotate(c)))
