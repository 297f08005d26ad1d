"""Spatial order of the balls in memory (ordering.py, Model.permute_balls).

Reordering the balls must not change the physics: every per-ball array follows its ball,
the contacts are renumbered with their histories, and a pair whose balls swap order is
stored the other way round with its shear force (the force on j) negated. So a run that is
permuted halfway follows the unpermuted one to round-off (only the order of the force sums
changes), ball by ball through ``ball_id``.
"""
import numpy as np
import pytest

from soilimpact.dem import Model, Simulation
from soilimpact.dem.clump import mass_properties_voxel
from soilimpact.dem.neighbours import build_pairs
from soilimpact.dem.ordering import spatial_order


def _cloud(rng, rho, n, box_m, n_clumps=2):
    m = Model()
    m.add_balls(rng.uniform(0.0, 1.0, (n, 3)) * box_m, rng.uniform(0.8e-3, 1.2e-3, n),
                density_kg_m3=rho)
    for _ in range(n_clumps):
        c = rng.uniform(0.0, 1.0, 3) * box_m
        peb = c + rng.normal(scale=0.6e-3, size=(4, 3))
        prad = rng.uniform(0.5e-3, 1.0e-3, 4)
        mass, centre, tensor, _ = mass_properties_voxel(peb, prad, 0.2e-3, density_kg_m3=rho)
        m.add_clump(peb, prad, mass, centre, tensor)
    return m


def test_spatial_order_keeps_pebbles_last_and_brings_neighbours_close(rng, rho):
    box = np.array([20e-3, 20e-3, 150e-3])            # the study's column: tall and thin
    m = _cloud(rng, rho, 3000, box)
    order = spatial_order(m.pos_m, m.body, 2.6e-3)
    assert np.array_equal(np.sort(order), np.arange(m.n_balls))
    n_free = int(np.sum(m.body < 0))
    assert np.array_equal(order[n_free:], np.flatnonzero(m.body >= 0))   # clumps untouched
    z = m.pos_m[order[:n_free], 2]
    assert np.all(np.diff(np.floor((z - z.min()) / 2.6e-3)) >= 0)  # slabs along the long axis
    pi, pj = build_pairs(m.pos_m, m.radius_m, m.body, m.fixed, 2e-4)
    before = np.median(pj - pi)
    m.permute_balls(order)
    pi, pj = build_pairs(m.pos_m, m.radius_m, m.body, m.fixed, 2e-4)
    assert np.median(pj - pi) < before / 5            # ~1000 -> ~60 indices
    with pytest.raises(ValueError, match="cell_m"):
        spatial_order(m.pos_m, m.body, 0.0)


def test_permute_balls_rejects_what_is_not_a_permutation(rng, rho):
    m = _cloud(rng, rho, 10, np.full(3, 5e-3), n_clumps=0)
    for bad in (np.arange(9), np.zeros(10, np.int64), np.arange(10) * 1.0):
        with pytest.raises(ValueError, match="permutation of range\\(10\\)"):
            m.permute_balls(bad)


def _by_id(model, name):
    return getattr(model, name)[np.argsort(model.ball_id)]


def test_a_run_permuted_halfway_follows_the_unpermuted_one(params, rho, rng, jostled_box):
    p = params(fric=0.4, ks_over_kn=0.8, dp_nratio=0.1, dp_sratio=0.1, cb_tenf_N=5.0,
               cb_shearf_N=0.5)
    m = jostled_box(rng, rho)           # with bonds and shear springs below
    a = Simulation(m, p, gravity_m_s2=(0.0, 0.0, -3000.0), dt_s=2e-7, skin_m=2e-4)
    a.install_bonds(gap_m=2e-5)
    a.cycle(4000)
    b = Simulation(m.copy(), p, gravity_m_s2=(0.0, 0.0, -3000.0), dt_s=2e-7, skin_m=2e-4,
                   energy=a.energy.copy(), restore_dt_s=a.dt_s)
    b.fmag = a.fmag.copy()
    order = rng.permutation(m.n_balls)
    b.permute_balls(order)
    mb = b.model
    # the contacts, named by ball ids, hold the same histories (shear as the force on the
    # ball of the larger id)
    def histories(model):
        ii, jj = model.ball_id[model.pair_i], model.ball_id[model.pair_j]
        sign = np.where(ii < jj, 1.0, -1.0)[:, None]
        key = np.minimum(ii, jj) * 1000 + np.maximum(ii, jj)
        k = np.argsort(key)
        return (key[k], (sign * model.pair_shear_N)[k], model.pair_fn_N[k],
                model.pair_bonded[k])
    ha, hb = histories(m), histories(mb)
    assert np.all(mb.pair_i < mb.pair_j)
    assert np.all(np.diff(mb.pair_i * mb.n_balls + mb.pair_j) > 0)   # sorted by (i, j)
    swapped = np.sum(order[mb.pair_i] > order[mb.pair_j])
    loaded = np.count_nonzero(m.pair_shear_N.any(axis=1))
    assert swapped > 10 and loaded > 10 and m.pair_bonded.sum() > 5   # the test has teeth
    for x, y in zip(ha, hb):
        assert np.array_equal(x, y)
    # the reference positions followed their balls: no rebuild is forced
    assert np.array_equal(_by_id(mb, "pos_ref_m"), _by_id(m, "pos_ref_m"))
    a.cycle(3000)
    b.cycle(3000)
    for name in ("pos_m", "vel_m_s", "angvel_rad_s", "wshear_N"):
        da, db = _by_id(m, name), _by_id(mb, name)
        scale = np.abs(da).max()
        assert np.abs(da - db).max() <= 1e-9 * scale, name
    assert np.allclose(a.model.wforce_N, mb.wforce_N, rtol=1e-9, atol=1e-12)
    assert np.sum(m.pair_bonded) == np.sum(mb.pair_bonded)
    assert np.allclose(a.energy, b.energy, rtol=1e-9, atol=1e-15)


def test_sort_balls_orders_a_running_simulation(params, rho, rng):
    m = _cloud(rng, rho, 300, np.array([10e-3, 10e-3, 60e-3]))
    sim = Simulation(m, params(fric=0.3), gravity_m_s2=(0.0, 0.0, -9.81), dt_s=1e-7,
                     max_overlap_fraction=3.0)        # a random cloud overlaps
    ids = m.ball_id.copy()
    order = sim.sort_balls()
    assert np.array_equal(m.ball_id, ids[order])
    sim.cycle(200)                                    # the kernels take the new order
    assert np.isfinite(m.pos_m).all()
    assert np.median(m.pair_j - m.pair_i) < 60
