"""Neighbour search (neighbours.py): exact pair sets, history carried across rebuilds, and
cost linear in N.

Definition checked against brute force: the Verlet list holds every pair (i, j), i < j, with
|x_j - x_i| < r_i + r_j + skin, except two pebbles of the same clump and two fixed balls,
sorted by (i, j). Carrying history across a rebuild must leave the dynamics untouched, so a
run that rebuilds its list every few steps (small skin) and one that never needs to (huge
skin) must be bit-identical: the force loops visit the active contacts in the same (i, j)
order either way, and the inactive pairs of the longer list contribute nothing.
"""
import math
import time

import numpy as np
import pytest

from soilimpact.dem import Model, Simulation
from soilimpact.dem.clump import mass_properties_voxel
from soilimpact.dem.neighbours import build_pairs, carry_history, displacement_weights


def brute_force_pairs(pos, radius, body, fixed, skin):
    n = pos.shape[0]
    i, j = np.triu_indices(n, 1)
    d = pos[j] - pos[i]
    d2 = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2]
    cut = radius[i] + radius[j] + skin
    keep = d2 < cut * cut
    keep &= ~((body[i] >= 0) & (body[i] == body[j]))
    keep &= ~((fixed[i] == 1) & (fixed[j] == 1))
    return i[keep], j[keep]                      # triu_indices: already sorted by (i, j)


def random_model(rng, rho, n_balls, n_clumps, box, n_far=0):
    m = Model()
    r = rng.uniform(0.5e-3, 1.5e-3, n_balls)      # polydisperse: rmax sets the cell size
    x = rng.uniform(0.0, box, (n_balls, 3))
    if n_far:                                     # a few balls splashed far away
        x[:n_far] = rng.uniform(-50 * box, 50 * box, (n_far, 3))
    m.add_balls(x, r, density_kg_m3=rho, fixed=(rng.random(n_balls) < 0.3).astype(np.uint8))
    for _ in range(n_clumps):
        c = rng.uniform(0.0, box, 3)
        peb = c + rng.normal(scale=0.6e-3, size=(4, 3))
        prad = rng.uniform(0.5e-3, 1.0e-3, 4)
        mass, centre, tensor, _ = mass_properties_voxel(peb, prad, 0.2e-3, density_kg_m3=rho)
        m.add_clump(peb, prad, mass, centre, tensor)
    return m


@pytest.mark.parametrize("seed,n_balls,n_clumps,box,n_far", [
    (1, 400, 6, 12e-3, 0),       # dense, with clumps and fixed balls
    (2, 300, 3, 40e-3, 20),      # dilute, with far-flung balls (sparse cells)
    (3, 60, 2, 3e-3, 0),         # everything in a few cells, heavy overlaps
])
def test_build_pairs_equals_brute_force(rho, seed, n_balls, n_clumps, box, n_far):
    """Exactly the brute-force set (gap < skin, i < j, no same-clump, no fixed-fixed pair),
    in (i, j) order."""
    rng = np.random.default_rng(seed)
    m = random_model(rng, rho, n_balls, n_clumps, box, n_far)
    for skin in (0.0, 2e-4, 1e-3):
        pi, pj = build_pairs(m.pos_m, m.radius_m, m.body, m.fixed, skin)
        bi, bj = brute_force_pairs(m.pos_m, m.radius_m, m.body, m.fixed, skin)
        assert bi.size > 0
        assert np.array_equal(pi, bi) and np.array_equal(pj, bj)
    # the exclusions were really exercised
    i, j = np.triu_indices(m.n_balls, 1)
    d = np.linalg.norm(m.pos_m[j] - m.pos_m[i], axis=1)
    near = d < m.radius_m[i] + m.radius_m[j] + 1e-3
    assert np.any(near & (m.body[i] >= 0) & (m.body[i] == m.body[j]))
    assert np.any(near & (m.fixed[i] == 1) & (m.fixed[j] == 1))


def _clump(m, rng, rho, centre, n, spread, r_lo, r_hi):
    peb = centre + rng.normal(scale=spread, size=(n, 3))
    prad = rng.uniform(r_lo, r_hi, n)
    mass, c, tensor, _ = mass_properties_voxel(peb, prad, 0.4e-3, density_kg_m3=rho)
    return m.add_clump(peb, prad, mass, c, tensor)


@pytest.mark.parametrize("pebbles_last", [True, False])
def test_build_pairs_with_pebbles_larger_than_the_grains(rho, pebbles_last):
    """The impact's case: pebbles up to twice the largest grain (searched from the large
    balls, beyond the grains' cells) in a clump far wider than the grains' box, clumps of
    large pebbles touching each other, a clump mixing small and large pebbles; exactly the
    brute-force set. pebbles_last=False adds grains after the clumps, so the large-large
    search runs for every pebble."""
    rng = np.random.default_rng(7)
    m = Model()
    m.add_balls(rng.uniform(0.0, 10e-3, (300, 3)), rng.uniform(0.8e-3, 1.2e-3, 300),
                density_kg_m3=rho, fixed=(rng.random(300) < 0.2).astype(np.uint8))
    # a wide flat clump of large pebbles resting on the grains
    g = np.linspace(-20e-3, 30e-3, 12)
    X, Y = np.meshgrid(g, g, indexing="ij")
    peb = np.stack([X.ravel(), Y.ravel(), np.full(X.size, 12.5e-3)], axis=1)
    prad = np.full(peb.shape[0], 2.2e-3)
    mass, c, tensor, _ = mass_properties_voxel(peb, prad, 1e-3, density_kg_m3=rho)
    m.add_clump(peb, prad, mass, c, tensor)
    _clump(m, rng, rho, np.array([5e-3, 5e-3, 5e-3]), 6, 2e-3, 1.5e-3, 2.4e-3)
    _clump(m, rng, rho, np.array([6e-3, 4e-3, 6e-3]), 6, 2e-3, 1.5e-3, 2.4e-3)
    _clump(m, rng, rho, np.array([3e-3, 8e-3, 3e-3]), 8, 2e-3, 0.5e-3, 2.4e-3)  # mixed
    if not pebbles_last:
        m.add_balls(rng.uniform(0.0, 10e-3, (50, 3)), rng.uniform(0.8e-3, 1.2e-3, 50),
                    density_kg_m3=rho)
    big = m.radius_m > m.radius_m[m.body < 0].max()
    assert big.sum() > 150 and (~big & (m.body >= 0)).any()
    for skin in (0.0, 2e-4, 1e-3):
        pi, pj = build_pairs(m.pos_m, m.radius_m, m.body, m.fixed, skin)
        bi, bj = brute_force_pairs(m.pos_m, m.radius_m, m.body, m.fixed, skin)
        assert np.array_equal(pi, bi) and np.array_equal(pj, bj)
        # every kind of pair is there: grain-pebble, pebble-pebble of two clumps
        grain_peb = (m.body[bi] < 0) & big[bj]
        two_clumps = big[bi] & big[bj] & (m.body[bi] != m.body[bj])
        assert grain_peb.sum() > 10 and two_clumps.sum() > 0


def test_build_pairs_small_inputs():
    """0, 1 and 2 balls: empty lists or the single pair."""
    for n in (0, 1):
        pi, pj = build_pairs(np.zeros((n, 3)), np.full(n, 1e-3), np.full(n, -1, np.int64),
                             np.zeros(n, np.uint8), 1e-4)
        assert pi.size == pj.size == 0
    pos = np.array([[0.0, 0.0, 0.0], [2.05e-3, 0.0, 0.0]])
    body, fixed, r = np.full(2, -1, np.int64), np.zeros(2, np.uint8), np.full(2, 1e-3)
    pi, pj = build_pairs(pos, r, body, fixed, 1e-4)
    assert list(pi) == [0] and list(pj) == [1]
    pi, pj = build_pairs(pos, r, body, fixed, 0.4e-4)        # gap 0.5e-4 > skin
    assert pi.size == 0


def test_carry_history_copies_surviving_pairs_and_counts_lost_bonds(rho, rng):
    """Surviving pairs keep (shear, fn, bonded) exactly, new pairs start at zero, and
    every bonded pair that left the list is counted lost."""
    m = random_model(rng, rho, 300, 0, 10e-3)
    skin = 3e-4
    oi, oj = build_pairs(m.pos_m, m.radius_m, m.body, m.fixed, skin)
    shear = rng.normal(size=(oi.size, 3))
    fn = rng.normal(size=oi.size)
    bonded = (rng.random(oi.size) < 0.5).astype(np.uint8)
    moved = m.pos_m + rng.normal(scale=2e-4, size=m.pos_m.shape)
    ni, nj = build_pairs(moved, m.radius_m, m.body, m.fixed, skin)
    rmom = rng.normal(size=(oi.size, 3))
    s2, f2, b2, r2, lost = carry_history(oi, oj, shear, fn, bonded, rmom, ni, nj, m.n_balls)
    old = {(a, b): k for k, (a, b) in enumerate(zip(oi, oj))}
    survived = 0
    for k, key in enumerate(zip(ni, nj)):
        if key in old:
            q = old[key]
            survived += 1
            assert np.array_equal(s2[k], shear[q]) and f2[k] == fn[q] and b2[k] == bonded[q]
            assert np.array_equal(r2[k], rmom[q])
        else:
            assert np.all(s2[k] == 0.0) and f2[k] == 0.0 and b2[k] == 0 and np.all(r2[k] == 0.0)
    new = set(zip(ni, nj))
    expected_lost = sum(1 for key, q in old.items() if bonded[q] and key not in new)
    assert lost == expected_lost > 0
    assert 0 < survived < len(new)


def test_rebuilds_do_not_change_the_dynamics(params, rho, rng, jostled_box):
    """Small skin (dozens of rebuilds, history carried) vs huge skin (no rebuild): the same
    trajectory to the bit, with friction, shear springs and bonds carrying history."""
    m0 = jostled_box(rng, rho)
    p = params(fric=0.4, ks_over_kn=0.8, dp_nratio=0.1, dp_sratio=0.1, cb_tenf_N=5.0,
               cb_shearf_N=0.5)
    runs = []
    for skin in (3e-5, 5e-3):
        m = m0.copy()
        sim = Simulation(m, p, gravity_m_s2=(0.0, 0.0, -3000.0), dt_s=2e-7, skin_m=skin)
        n_bonds = sim.install_bonds(gap_m=2e-5)
        sim.cycle(20000)
        runs.append((m, sim, n_bonds))
    (ma, sa, na), (mb, sb, nb) = runs
    assert na == nb > 5
    assert 0 < ma.pair_bonded.sum() < na            # bonds held, and some broke
    assert sa.n_rebuilds > 20 and sb.n_rebuilds == 1
    assert np.count_nonzero(ma.pair_shear_N.any(axis=1)) > 5   # history really mattered
    for name in ("pos_m", "vel_m_s", "angvel_rad_s", "wshear_N", "wforce_N"):
        assert np.array_equal(getattr(ma, name), getattr(mb, name)), name
    # the contact histories of the pairs both lists hold are identical
    ka = ma.pair_i * ma.n_balls + ma.pair_j
    kb = mb.pair_i * mb.n_balls + mb.pair_j
    common, ia, ib = np.intersect1d(ka, kb, return_indices=True)
    assert common.size == ka.size                  # the small list is within the big one
    assert np.array_equal(ma.pair_shear_N[ia], mb.pair_shear_N[ib])
    assert np.array_equal(ma.pair_fn_N[ia], mb.pair_fn_N[ib])
    assert np.array_equal(ma.pair_bonded[ia], mb.pair_bonded[ib])
    rest = np.setdiff1d(np.arange(kb.size), ib)    # pairs only the big list holds: idle
    assert not mb.pair_bonded[rest].any() and not mb.pair_shear_N[rest].any()
    # a rebuild ends a kernel call, which closes its contacts' dashpot work and the next one
    # opens them again (forces.py): the same terms, summed in another order
    np.testing.assert_allclose(sa.energy, sb.energy, rtol=1e-12, atol=0.0)


def test_build_pairs_cost_is_linear_in_n():
    """Fixed density (~40 % solid, balls in random order): the CPU time per ball grows
    with n more slowly than n^0.5 from 1k to 10k and 100k balls, i.e. the whole build more
    slowly than n^1.5 (a scaling check, not a speed target; a quadratic search has a
    per-ball exponent of 1: ~10x and ~100x). On a quiet machine the per-ball ratios are
    ~1.5 and ~2.05 (Intel guest, 2 MB L2) or up to ~2.7 at 100k (AMD guest, 512 KiB L2):
    the binary search of the sorted cell keys adds a log N, cache misses the rest. A busy
    machine's cache contention inflates the large sizes (4.8 at 100k measured while two
    other processes ran), so the bound is on the exponent, the sizes are timed in
    interleaved rounds, each size keeps its best time, and up to three rounds are run (a
    quadratic search fails all of them by far)."""
    rng = np.random.default_rng(5)
    clouds = {}
    for n in (1_000, 10_000, 100_000):
        r = rng.uniform(0.9e-3, 1.1e-3, n)
        box = (n * 4.0 / 3.0 * np.pi * 1e-9 / 0.4) ** (1.0 / 3.0)
        clouds[n] = (rng.uniform(0.0, box, (n, 3)), r, np.full(n, -1, np.int64),
                     np.zeros(n, np.uint8))
    build_pairs(*(a[:10] for a in clouds[1_000]), 2e-4)     # compiled / cached
    best = {n: np.inf for n in clouds}
    for _ in range(3):
        for n, (pos, r, body, fixed) in clouds.items():
            for _ in range(3):
                t0 = time.process_time()     # CPU time: robust to a busy machine
                pi, _ = build_pairs(pos, r, body, fixed, 2e-4)
                per_ball = (time.process_time() - t0) / n
                best[n] = min(best[n], per_ball)
                # far off linear: fail now rather than time a quadratic search 9 times
                assert per_ball < 20.0 * best[1_000], f"{n} balls: {per_ball:.3g} s/ball"
            assert 1.0 < pi.size / n < 4.0    # the same density of pairs at every size
        ratios = [best[10_000] / best[1_000], best[100_000] / best[1_000]]
        # per-ball exponent alpha in t/n ~ n^alpha over one and two decades
        alphas = [math.log10(ratios[0]), math.log10(ratios[1]) / 2.0]
        if max(alphas) < 0.5:
            break
    assert max(alphas) < 0.5, f"per-ball cost ratios {ratios}, exponents {alphas}"


def _spray(rng, rho):
    """A heap of 120 touching grains on a frictional floor and ~40 grains shot out of it at
    2 - 6 m/s, some towards the floor and a small clump: grains in flight near and far
    from everything, contacts with the floor, the clump and each other."""
    m = Model()
    g = (np.arange(5) + 0.5) * 2.02e-3
    X, Y, Z = np.meshgrid(g, g, g[:5], indexing="ij")
    heap = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)[:120]
    m.add_balls(heap, rng.uniform(0.98e-3, 1.0e-3, 120), density_kg_m3=rho)
    shot = rng.uniform(-6e-3, 16e-3, (90, 3))
    shot[:, 2] = rng.uniform(2e-3, 18e-3, 90)
    far = np.linalg.norm(shot[:, None, :] - np.vstack([heap, shot])[None], axis=2)
    np.fill_diagonal(far[:, 120:], np.inf)
    shot = shot[far.min(axis=1) > 2.3e-3]                # not overlapping anything
    # and four low beside the heap, flying down onto the floor from a gap of 3.5 skins
    # (1e-4 m): within the half clearance they may move before a rebuild
    shot = np.vstack([shot, [[-3e-3, y, 1.05e-3] for y in (0.0, 3e-3, 6e-3, 9e-3)]])
    n_shot = shot.shape[0]
    r_shot = rng.uniform(0.6e-3, 1.0e-3, n_shot)
    r_shot[-4:] = 0.7e-3
    m.add_balls(shot, r_shot, density_kg_m3=rho)
    d = rng.normal(size=(n_shot, 3))
    d[-4:] = [0.0, 0.0, -1.0]
    m.vel_m_s[120:] = d / np.linalg.norm(d, axis=1)[:, None] * rng.uniform(2, 6, (n_shot, 1))
    m.angvel_rad_s[:] = rng.normal(size=(m.n_balls, 3)) * 100.0
    peb = np.array([5e-3, 5e-3, 20e-3]) + rng.normal(scale=0.8e-3, size=(4, 3))
    prad = np.full(4, 1.2e-3)
    mass, c, tensor, _ = mass_properties_voxel(peb, prad, 0.3e-3, density_kg_m3=rho)
    m.add_clump(peb, prad, mass, c, tensor)
    m.add_plane(np.zeros(3), np.array([0.0, 0.0, 1.0]), fric=0.3)
    return m, n_shot


def test_displacement_weights_credit_half_the_clearance_of_grains_in_flight(params, rho, rng):
    """w = 1 for every ball with a pair within the skin, every pebble and fixed ball; for
    a grain in flight w = (skin / min(cap, clearance))^2 to rounding, the clearance being
    its smallest gap to any other ball (brute force); all 1 with the credit off."""
    m, _ = _spray(rng, rho)
    m.fixed[5] = 1
    skin, cap = 1e-4, 1e-3
    pi, pj = build_pairs(m.pos_m, m.radius_m, m.body, m.fixed, skin)
    w = displacement_weights(m.pos_m, m.radius_m, m.body, m.fixed, pi, pj, skin, cap)
    gap = (np.linalg.norm(m.pos_m[:, None] - m.pos_m[None], axis=2)
           - m.radius_m[:, None] - m.radius_m[None])
    np.fill_diagonal(gap, np.inf)
    clearance = gap.min(axis=1)
    listed = np.zeros(m.n_balls, bool)
    listed[pi] = listed[pj] = True
    free = (m.body < 0) & (m.fixed == 0) & ~listed
    assert np.all(w[~free] == 1.0)
    assert np.all(clearance[free] >= skin) and (clearance[free] > cap).any()
    assert (clearance[free] < cap).any()
    expect = (skin / np.minimum(cap, clearance[free])) ** 2
    np.testing.assert_allclose(w[free], expect, rtol=1e-8)
    assert np.all(w[free] >= expect)                    # rounded towards an earlier rebuild
    off = displacement_weights(m.pos_m, m.radius_m, m.body, m.fixed, pi, pj, skin, 0.0)
    assert np.all(off == 1.0)
    # the floor's candidates reach as far as a ball may move before the next rebuild
    # (twice its allowance, from here) and the wall before its own (half a skin)
    sim = Simulation(m, params(), skin_m=skin, rebuild_clearance_m=cap)
    sim.cycle(1)
    k = sim._k
    gap_floor = m.pos_m[:, 2] - m.radius_m
    allowance = 0.5 * skin / np.sqrt(k["dwt"])
    must = np.flatnonzero(gap_floor < 2 * allowance + 0.5 * skin)
    assert np.isin(must, k["wc_ball"]).all()
    assert (gap_floor[must] > 2 * skin).any()           # beyond the plain reach, too


@pytest.mark.parametrize("reference", [False, True])
def test_grains_in_flight_rebuild_less_and_change_no_bit(params, rho, rng, reference):
    """The spray at a fixed step, with the flight credit (rebuild_clearance_m) and without:
    bit-identical trajectories, wall histories and forces (no contact missed: a late one
    would change every bit after it), with far fewer rebuilds; the fast kernels and the
    reference loop alike, and two threads."""
    m0, n_shot = _spray(rng, rho)
    assert n_shot >= 25
    p = params(fric=0.3, ks_over_kn=0.5, dp_nratio=0.2, dp_sratio=0.05)
    runs = []
    for cap, threads in ((0.0, 1), (1e-3, 1), (1e-3, 2)):
        if reference and threads > 1:
            continue
        m = m0.copy()
        sim = Simulation(m, p, gravity_m_s2=(0.0, 0.0, -9.81), dt_s=5e-8, skin_m=1e-4,
                         rebuild_clearance_m=cap, threads=threads)
        sim.rebalance_every = 0                      # (every cycle on both threads)
        sim.place_pebbles()
        for _ in range(30):
            sim.cycle(200, reference=reference)
        runs.append((m, sim))
    (ma, sa), (mb, sb) = runs[:2]
    for mc, _ in runs[1:]:
        for name in ("pos_m", "vel_m_s", "angvel_rad_s", "wshear_N", "wforce_N", "bpos_m",
                     "bvel_m_s"):
            assert np.array_equal(getattr(ma, name), getattr(mc, name)), name
    moved = np.linalg.norm(ma.pos_m - m0.pos_m, axis=1)
    assert moved[120:].max() > 10 * 1e-4                 # the flights cross many skins
    low = slice(120 + n_shot - 4, 120 + n_shot)          # the four shot down at the floor
    assert np.all(ma.vel_m_s[low, 2] > 0.0)              # ... bounced off it
    assert sb.n_rebuilds < 0.6 * sa.n_rebuilds, (sa.n_rebuilds, sb.n_rebuilds)


def test_the_flight_credit_is_saved_and_restored(params, rho, rng, tmp_path):
    """A state file keeps rebuild_clearance_m: a run resumed from it continues bit for bit
    (its rebuilds fall where they fell)."""
    from soilimpact.dem.io import load_state, save_state
    m, _ = _spray(rng, rho)
    p = params(fric=0.3, ks_over_kn=0.5, dp_nratio=0.2, dp_sratio=0.05)
    sim = Simulation(m, p, gravity_m_s2=(0.0, 0.0, -9.81), skin_m=1e-4,
                     rebuild_clearance_m=1e-3)
    sim.place_pebbles()
    sim.cycle(1500)
    save_state(tmp_path / "s.h5", sim)
    sim.cycle(1500)
    back, _, _ = load_state(tmp_path / "s.h5")
    assert back.rebuild_clearance_m == 1e-3
    back.cycle(1500)
    assert np.array_equal(back.model.pos_m, m.pos_m) and back.dt_s == sim.dt_s
    with pytest.raises(ValueError, match="rebuild_clearance_m"):
        Simulation(m, p, rebuild_clearance_m=-1.0)
