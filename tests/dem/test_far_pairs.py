"""The far pairs of the fast kernels (``contact_lists.classify``, FAR_REL): pairs apart whose
gap exceeds what their balls can have moved since the rebuild (bounded per block of balls)
are not tested for contact until they could touch. They must change no bit: the
trajectories equal the plain reference loop (which tests every pair every cycle) while
balls move fast enough that far pairs are moved back into the tested list many times
between rebuilds, when balls are moved from outside between two calls, and when bonds are
installed on pairs the sweep does not look at. And the lists stay what they claim: per
block a partition of its pairs, a far pair really apart; one fast ball leaves the far pairs
of the other blocks alone.
"""
import dataclasses

import numpy as np
import pytest

from soilimpact import bench
from soilimpact.dem.contact_lists import BALL_BLOCK

N = 500


def _lattice(agitate_m_s, seed=5, bond_strength_N=0.0):
    """A loose lattice of N balls in a 20 mm box (gaps 0 - 0.3 mm), random velocities."""
    rng = np.random.default_rng(seed)
    side = 8
    idx = np.arange(N)
    pos = np.stack([idx % side, (idx // side) % side, idx // side ** 2], axis=1) * 2.3e-3
    pos = pos + 1.4e-3 + rng.uniform(-1e-4, 1e-4, (N, 3))
    rad = rng.uniform(1.0e-3, 1.1e-3, N)
    sims = []
    for threads in (1, 1, 2):
        sim = bench.workload_simulation(bench.workload_model(pos, rad, 0.02), threads)
        sim.model.vel_m_s[:] = np.random.default_rng(seed + 1).normal(0.0, agitate_m_s, (N, 3))
        sim.params = dataclasses.replace(sim.params, cb_tenf_N=bond_strength_N,
                                         cb_shearf_N=bond_strength_N)
        sims.append(sim)
    return sims                  # (fast, reference, fast on two threads)


def _state(sim):
    m = sim.model
    return [m.pos_m, m.vel_m_s, m.angvel_rad_s, m.force_N, m.torque_N_m, m.pair_shear_N,
            m.pair_fn_N, m.pair_bonded, m.wshear_N, m.wforce_N, sim.fmag]


def _assert_same(a, b):
    for x, y in zip(_state(a), _state(b)):
        assert x.shape == y.shape and np.array_equal(x, y)


def _check_lists(sim):
    """Per block: alist, ilist and the far pairs not yet moved back are a partition of the
    block's pairs, alist and ilist ascending, the far ones in ascending gap; every far pair
    with gap > 2 d(now) is apart. Returns the numbers of far pairs, and moved back."""
    m, k = sim.model, sim._k
    nseg, iptr = k["nseg"], k["iptr"]
    d_now = np.sqrt(((m.pos_m - m.pos_ref_m) ** 2).sum(axis=1).max())
    n_far = n_back = 0
    for blk in range(nseg.shape[0]):
        s0 = iptr[blk * BALL_BLOCK]
        s1 = iptr[min(m.n_balls, (blk + 1) * BALL_BLOCK)]
        na, ni, _, fq, fe, _ = nseg[blk]
        a = k["alist"][s0:s0 + na]
        i = k["ilist"][s0:s0 + ni]
        f = k["flist"][s0 + fq:s0 + fe]
        g = k["fgap"][s0 + fq:s0 + fe]
        assert np.all(np.diff(a.astype(np.int64)) > 0) and np.all(np.diff(i.astype(np.int64)) > 0)
        assert np.all(np.diff(g) >= 0)
        every = np.sort(np.concatenate([a, i, f]).astype(np.int64))
        assert np.array_equal(every, np.arange(s0, s1))
        sure = f[g > 2.0 * d_now]
        pi, pj = m.pair_i[sure], m.pair_j[sure]
        dist = np.linalg.norm(m.pos_m[pj] - m.pos_m[pi], axis=1)
        assert np.all(dist > m.radius_m[pi] + m.radius_m[pj])
        n_far += fe - fq
        n_back += fq
    return n_far, n_back


@pytest.mark.slow
def test_far_pairs_change_no_bit_while_they_move_back_between_rebuilds():
    fast, ref, fast2 = _lattice(0.3)
    far_seen = back_seen = 0
    for _ in range(6):
        fast.cycle(60)
        fast2.cycle(60)
        ref.cycle(60, reference=True)
        _assert_same(fast, ref)
        _assert_same(fast2, ref)
        _check_lists(fast2)
        n_far, n_back = _check_lists(fast)
        far_seen = max(far_seen, n_far)
        back_seen = max(back_seen, n_back)
    assert fast.n_rebuilds == ref.n_rebuilds >= 2        # lists made again at rebuilds
    assert far_seen > 100 and back_seen > 50             # both paths taken, many times
    assert fast.contact_count()[1] > 0


def test_a_ball_moved_between_calls_meets_its_far_partner():
    fast, ref, _ = _lattice(0.0)
    fast.cycle(5)
    ref.cycle(5, reference=True)
    k, m = fast._k, fast.model
    nseg, iptr = k["nseg"], k["iptr"]
    blk = int(np.argmax(nseg[:, 4] - nseg[:, 3]))
    s0 = iptr[blk * BALL_BLOCK]
    p = int(k["flist"][s0 + nseg[blk, 4] - 1])        # the block's farthest far pair
    i, j = int(m.pair_i[p]), int(m.pair_j[p])
    gap = np.linalg.norm(m.pos_m[j] - m.pos_m[i]) - m.radius_m[i] - m.radius_m[j]
    assert 0.0 < gap < fast.skin_m
    u = (m.pos_m[j] - m.pos_m[i]) / np.linalg.norm(m.pos_m[j] - m.pos_m[i])
    for sim in (fast, ref):                           # moved into contact by 1 um
        sim.model.pos_m[i] += (gap + 1e-6) * u
    fast.cycle(1)
    ref.cycle(1, reference=True)
    p = np.flatnonzero((m.pair_i == i) & (m.pair_j == j))    # (the list may be rebuilt)
    assert fast.model.pair_fn_N[p] > 0.0              # the contact was found ...
    _assert_same(fast, ref)                           # ... as the reference finds it
    fast.cycle(20)
    ref.cycle(20, reference=True)
    _assert_same(fast, ref)


def test_bonds_installed_on_far_pairs_act_at_once():
    fast, ref, _ = _lattice(0.0, bond_strength_N=1e3)
    fast.cycle(5)
    ref.cycle(5, reference=True)
    k = fast._k
    far = np.concatenate([k["flist"][k["iptr"][b * BALL_BLOCK] + q0:
                                     k["iptr"][b * BALL_BLOCK] + q1]
                          for b, (q0, q1) in enumerate(k["nseg"][:, 3:5])])
    gap_m = 0.5 * fast.skin_m
    assert fast.install_bonds(gap_m) == ref.install_bonds(gap_m) > 0
    assert fast.model.pair_bonded[far].sum() > 10     # bonds on pairs the sweep skipped
    rebuilds = fast.n_rebuilds
    fast.cycle(3)                                     # (the bonds pull hard: a few cycles)
    ref.cycle(3, reference=True)
    _assert_same(fast, ref)
    assert fast.n_rebuilds == rebuilds                # the same pair list
    held = far[fast.model.pair_bonded[far] != 0]
    assert held.size > 10 and np.all(fast.model.pair_fn_N[held] != 0.0)   # ... they pull


def test_one_fast_ball_leaves_the_far_pairs_of_the_other_blocks_alone():
    """The bound is per block (contact_lists.far_threshold): one ball flung at 2 m/s moves 0.4
    skin, twice that exceeds most gaps, yet the other blocks keep most of their far pairs
    (the lattice's slight overlaps set them moving a little too)."""
    fast, ref, _ = _lattice(0.0)
    for sim in (fast, ref):
        sim.model.vel_m_s[0] = (2.0, 0.0, 0.0)
    fast.cycle(1)
    ref.cycle(1, reference=True)
    k = fast._k
    far_before = k["nseg"][:, 4] - k["nseg"][:, 3]
    fast.cycle(39)
    ref.cycle(39, reference=True)
    _assert_same(fast, ref)
    assert fast.n_rebuilds == 1
    m = fast.model
    d_now = np.sqrt(((m.pos_m - m.pos_ref_m) ** 2).sum(axis=1).max())
    gaps = k["fgap"][np.concatenate([np.arange(k["iptr"][b * BALL_BLOCK],
                                               k["iptr"][b * BALL_BLOCK] + k["nseg"][b, 4])
                                     for b in range(k["nseg"].shape[0])])]
    far_after = k["nseg"][:, 4] - k["nseg"][:, 3]
    global_keeps = np.sum(gaps > 2.0 * d_now)       # (what one bound for all would keep)
    assert 2.0 * d_now > np.median(gaps)
    assert far_after[0] < 0.5 * far_before[0]        # the fast ball's block tests most ...
    assert far_after[1:].sum() > 1.5 * global_keeps  # ... the other blocks few of theirs
    _check_lists(fast)
