"""PFC linear contact bond (linearcbond): tensile and shear failure of one bonded pair.

Closed forms (Itasca, linearcbond; docs/study.md §2):
- while bonded the linear law holds in tension too, Fn = kn * overlap (< 0 when stretched),
  kn = pi min(r)^2 E* / (r1 + r2), and the shear force grows as Fs = -ks * du_s;
- tensile failure when -Fn > cb_tenf: both forces drop to zero, and the (now unbonded)
  separated pair carries nothing;
- shear failure when |Fs| > cb_shearf: the bond breaks, the forces are kept within the
  Coulomb / no-tension limits (|Fs| <= mu Fn, Fn >= 0). cb_shearf = 0 therefore breaks a bond
  at the first shear increment (shear_limited True, PFC's reading); shear_limited False
  reads 0 as "no shear limit" and keeps it.

Loading: ball B is fixed (fixed=1) with a prescribed velocity. Ball A, the anchor, cannot be
fixed too (the neighbour search skips fixed-fixed pairs, so they would not be a contact at
all); it is free but 1e12 times heavier than B. "Heavy" has to mean a natural period on the
bond, 2 pi sqrt(m_A / kn) ~ 50 s, far beyond the 0.1 s of loading (a mere 1e6 would let A
follow B); A then moves < 1e-4 of the bond stretch. The pull is slow: the force grows by
kn v dt = 1e-5 cb_tenf per step, so "just before breaking" is within 1e-3 of cb_tenf only if
the threshold and the force are right.
"""
import math

import numpy as np
import pytest

from soilimpact.dem import Model, Simulation
from soilimpact.dem.contact import linear_cbond

R = 1.0e-3
TENF = 0.01          # the study's cb_tenf (N)
DT = 1.0e-6


def bonded_pair(params, rho, velocity_B, overlap=0.0, **kw):
    m = Model()
    m.add_balls([[0.0, 0.0, 0.0]], [R], mass_kg=1e12 * rho * 4.0 / 3.0 * math.pi * R ** 3)
    m.add_balls([[2 * R - overlap, 0.0, 0.0]], [R], density_kg_m3=rho, fixed=[1])
    m.vel_m_s[1] = velocity_B
    sim = Simulation(m, params(**kw), dt_s=DT, skin_m=1e-4)
    assert sim.install_bonds() == 1
    return m, sim


def _last_bonded_value(sim, measure, max_steps=1000):
    """Step one cycle at a time until the bond breaks; the measure of the last bonded step."""
    m = sim.model
    last = measure()
    for _ in range(max_steps):
        sim.cycle(1)
        if m.pair_bonded[0] == 0:
            return last
        last = measure()
    raise AssertionError("the bond never broke")


def test_bond_breaks_in_tension_at_cb_tenf_then_carries_nothing(params, rho, emod):
    """Stretched bond: Fn = kn (d - 2R) in tension; -Fn just before failure = cb_tenf
    (1e-3); after it Fn = Fs = 0 and no force on either ball. cb_shearf = 0 (the study's)
    must not break a bond under pure normal load."""
    kn = math.pi * R * R * emod / (2 * R)
    v = 1e-5 * TENF / (kn * DT)                  # 1e5 steps to failure
    m, sim = bonded_pair(params, rho, [v, 0.0, 0.0], cb_tenf_N=TENF, cb_shearf_N=0.0,
                         shear_limited=True)
    n_break = int(TENF / (kn * v * DT))
    sim.cycle(n_break - 100)                     # well before failure
    assert m.pair_bonded[0] == 1
    stretch = np.linalg.norm(m.pos_m[1] - m.pos_m[0]) - 2 * R
    sim.cycle(1)                                 # the force of this step is at those positions
    assert m.pair_fn_N[0] == pytest.approx(-kn * stretch, rel=1e-9)
    assert m.force_N[1, 0] == pytest.approx(-kn * stretch, rel=1e-9)   # B pulled back
    fn_last = _last_bonded_value(sim, lambda: m.pair_fn_N[0])
    assert -fn_last == pytest.approx(TENF, rel=1e-3)
    assert -fn_last <= TENF
    assert m.pair_fn_N[0] == 0.0 and np.all(m.pair_shear_N[0] == 0.0)
    assert np.all(m.force_N == 0.0)
    sim.cycle(100)                               # separating, unbonded: nothing
    assert m.pair_fn_N[0] == 0.0 and np.all(m.force_N == 0.0)
    assert sim.energy[4] > 0.0                   # the released strain energy is booked


def test_tensile_threshold_is_strict():
    """Exactly at -Fn = cb_tenf the bond holds (strict '>' as documented in contact.py);
    a hair beyond it fails."""
    kn, ks = 2.0, 2.0
    overlap = -TENF / kn                         # Fn = -TENF exactly (binary-exact halving)
    args = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1, kn, ks, 0.0, 0.0, 0.5, 0, (TENF, 0.0, True), DT)
    out = linear_cbond(1.0, 0.0, 0.0, overlap, *args)
    assert out[0] == -TENF and out[8] == 1
    out = linear_cbond(1.0, 0.0, 0.0, overlap * (1 + 1e-12), *args)
    assert out[8] == 0 and out[0] == 0.0


def test_zero_shear_strength_breaks_at_first_shear_increment(params, rho):
    """cb_shearf = 0, shear_limited True: any shear increment breaks the bond in the first
    cycle (and with no compression both forces are then zero)."""
    m, sim = bonded_pair(params, rho, [0.0, 1e-4, 0.0], cb_tenf_N=TENF, cb_shearf_N=0.0,
                         shear_limited=True)
    sim.cycle(1)
    assert m.pair_bonded[0] == 0
    assert np.all(m.pair_shear_N[0] == 0.0) and m.pair_fn_N[0] == 0.0


def test_zero_shear_strength_unlimited_keeps_bond_and_shear_grows(params, rho, emod):
    """cb_shearf = 0, shear_limited False: the bond holds and |Fs| = ks * v * t (1e-6)."""
    v = 1e-4
    m, sim = bonded_pair(params, rho, [0.0, v, 0.0], cb_tenf_N=TENF, cb_shearf_N=0.0,
                         shear_limited=False, ks_over_kn=2.0, fric=0.02)
    ks = 2.0 * math.pi * R * emod / 2
    n = 2000
    sim.cycle(n)
    assert m.pair_bonded[0] == 1
    fs = m.pair_shear_N[0]
    # force on B (piece 2) opposes B's motion relative to A
    assert fs[1] < 0.0
    assert np.linalg.norm(fs) == pytest.approx(ks * v * n * DT, rel=1e-6)
    # far beyond the Coulomb limit of an unbonded contact (which would be 0 here)
    assert np.linalg.norm(fs) > 100 * 0.02 * abs(m.pair_fn_N[0])


def test_shear_failure_at_cb_shearf_keeps_coulomb_limited_force(params, rho, emod):
    """Compressed bond sheared slowly: |Fs| just before failure = cb_shearf (1e-3); after it
    the bond is gone but the contact keeps its (compressive) Fn and |Fs| = mu Fn."""
    shearf, mu = 2e-3, 0.1
    kn = math.pi * R * emod / 2
    ks = kn
    overlap = 0.5 * shearf / (mu * kn)           # mu Fn = cb_shearf / 2 < cb_shearf
    v = 1e-5 * shearf / (ks * DT)
    m, sim = bonded_pair(params, rho, [0.0, v, 0.0], overlap=overlap, cb_tenf_N=TENF,
                         cb_shearf_N=shearf, shear_limited=True, fric=mu)
    sim.cycle(int(shearf / (ks * v * DT)) - 100)
    assert m.pair_bonded[0] == 1
    fs_last = _last_bonded_value(sim, lambda: np.linalg.norm(m.pair_shear_N[0]))
    assert fs_last == pytest.approx(shearf, rel=1e-3) and fs_last <= shearf
    fn = m.pair_fn_N[0]
    assert fn == pytest.approx(kn * overlap, rel=1e-3)
    assert np.linalg.norm(m.pair_shear_N[0]) == pytest.approx(mu * fn, rel=1e-9)
