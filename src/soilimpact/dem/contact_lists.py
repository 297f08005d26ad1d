"""The fast kernels' bookkeeping of balls and contacts, per neighbour rebuild and per call.

Per neighbour rebuild (``prepare_pairs``, ``prepare_walls``): uint32 copies of the pair
indices, first-index offsets, 1/m and 1/I, and per-wall candidate lists (the balls within
reach of each active wall; the others cannot touch it before the next wall rebuild, are
not visited, and have the zero wall shear history the reference would give them).

Per call: the balls' state is packed row by row (``pack_balls``: position, velocity, spin,
radius, mass, 1/m, 1/I; two cache lines) and is the working state until the end of the
call, when it is written back to the model arrays (``unpack_balls``).

The contact lists (``classify``): per block of ``BALL_BLOCK`` balls, its pairs (first ball
in the block) sorted into those in contact at the last cycle and the others, so the sweep
(sweep.py) need not test the "in contact?" branch of every pair (mispredicted for about a
third of them, which costs more than a contact); the others are only tested for a new
contact, and not even that while they are too far apart to touch (FAR_REL). A pair moves
between the lists, in place, when it touches or separates (``merge_back``).
"""
import math

import numpy as np
from numba import njit

from .contact import wall_constants
from .neighbours import displacement2
from .rows import set3
from .walls import wall_in_reach

BALL_BLOCK = 128        # balls per energy block (and granule of the threads' ranges)

# packed ball row, the working state of the balls during a call: x y z, v, w, r, m, 1/m,
# 1/I, mode (0 free, 1 fixed, 2 pebble), and 1/m, 1/I of a ball that moves (0 when fixed:
# forces.dashpot_du_term); 16 doubles, two cache lines
BS_X, BS_V, BS_W, BS_R, BS_M, BS_IM, BS_II, BS_MODE = 0, 3, 6, 9, 10, 11, 12, 13
BS_MIM, BS_MII = 14, 15
NBS = 16

# The sweep prefetches the rows of the balls ahead of it, as far ahead as the second balls
# j of the pairs it is about to gather reach: per block, the largest j - i of its pairs
# (``classify``, in nseg[:, 2]) plus PF_MARGIN. No fixed distance fits every ball order:
# the pairs of a packing sorted into slabs reach far beyond those of a tiled one
# (benchmarks/RUNS.md, Run V).
PF_MARGIN = BALL_BLOCK  # rows beyond the reach: the balls of the next batch of contacts
PF_CAP = 2048           # pairs farther apart are left out of the reach (their rows would
                        # leave the L2 cache before the sweep gets there: a tile border of
                        # W2's file order, the impactor's pebbles at the end)
# Far pairs. Let e_i(t) be how far ball i has moved from its reference position (the last
# rebuild's). A pair apart at a classify (time tc) with gap D - ri - rj stays apart at any
# later t with e_i(t) + e_j(t) < g = D - ri - rj - e_i(tc) - e_j(tc): each ball moved at
# most e(tc) + e(t) since tc. e(t) is bounded per block of balls (``bdisp``, kept by the
# law of motion): for the pairs of block k, by bdisp[k] plus the largest bdisp of the
# blocks their second balls are in (``far_threshold``), so a few fast balls (a rattler,
# the impactor) keep only their own blocks' pairs tested. Such pairs wait in ``flist`` in
# ascending g, untested, and range_step moves those with g at or below the bound into
# ilist at the start of their block; a block whose pairs reach into another thread's range
# takes the bound of all balls, 2 max e(t). The same contacts, so the same bits
# (tests/dem/test_far_pairs.py). A settled packing moves little between rebuilds and keeps
# most of its pairs apart far for thousands of cycles (benchmarks/RUNS.md, Runs X - AB).
# FAR_REL: a relative margin on the gap against the rounding of the distance test
# (d^2 < (ri + rj)^2).
FAR_REL = 1e-9


@njit(cache=True)
def prepare_pairs(pair_i, pair_j, mass, inertia, n_balls, pi, pj, iptr, inv):
    """Fill pi, pj (uint32 copies of the pair indices), iptr (N+1: the pairs of first index
    b are iptr[b]:iptr[b+1]) and inv (N, 2) = 1/m, 1/I. Returns False when the pairs are
    not sorted by (i, j) with i < j < N. (The caller allocates: numpy's large arrays get
    transparent huge pages, numba's do not.)
    """
    npair = pair_i.shape[0]
    iptr[:] = 0
    ok = n_balls < 2 ** 31
    for p in range(npair):
        i = pair_i[p]
        j = pair_j[p]
        if i >= j or i < 0 or j >= n_balls:
            ok = False
            break
        if p > 0 and (pair_i[p - 1] > i or (pair_i[p - 1] == i and pair_j[p - 1] >= j)):
            ok = False
            break
        pi[p] = i
        pj[p] = j
        iptr[i + 1] += 1
    for b in range(n_balls):
        iptr[b + 1] += iptr[b]
    for b in range(n_balls):                # (pebbles have no inertia of their own)
        inv[b, 0] = 1.0 / mass[b] if mass[b] != 0.0 else np.inf
        inv[b, 1] = 1.0 / inertia[b] if inertia[b] != 0.0 else np.inf
    return ok


@njit(cache=True)
def pack_balls(pos, vel, angvel, radius, mass, inv, fixed, body, bs):
    """The balls' packed rows from the model arrays (start of a call)."""
    for b in range(pos.shape[0]):
        for k in range(3):
            bs[b, BS_X + k] = pos[b, k]
            bs[b, BS_V + k] = vel[b, k]
            bs[b, BS_W + k] = angvel[b, k]
        bs[b, BS_R] = radius[b]
        bs[b, BS_M] = mass[b]
        bs[b, BS_IM] = inv[b, 0]
        bs[b, BS_II] = inv[b, 1]
        bs[b, BS_MODE] = 2.0 if body[b] >= 0 else (1.0 if fixed[b] else 0.0)
        bs[b, BS_MIM] = 0.0 if fixed[b] else inv[b, 0]
        bs[b, BS_MII] = 0.0 if fixed[b] else inv[b, 1]


@njit(cache=True)
def unpack_balls(bs, pos, vel, angvel):
    """Positions, velocities and spins back into the model arrays (end of a call)."""
    for b in range(pos.shape[0]):
        for k in range(3):
            pos[b, k] = bs[b, BS_X + k]
            vel[b, k] = bs[b, BS_V + k]
            angvel[b, k] = bs[b, BS_W + k]


@njit(cache=True)
def prepare_walls(wkind, wpoint, wdir, wradius, wextent, wmass, wactive, pos, radius, mass,
                  wshear, reach, law):
    """Ball-wall candidates within ``reach[b]`` (gap < reach) of the active walls, their
    constants under ``law`` (bundles.LawParams).

    Returns (bw_ptr (N+1), bw_w (C): the candidate walls of ball b, ascending, are
    bw_w[bw_ptr[b]:bw_ptr[b+1]]; wk (C, 4) = kn, ks, cn, cs; wc_ptr (W+1), wc_idx (C): the
    candidates of wall w in ascending ball order; wc_ball (C)). The shear history of every
    other (ball, active wall) is set to zero.
    """
    n = pos.shape[0]
    nw = wkind.shape[0]
    bw_ptr = np.zeros(n + 1, np.int64)
    for sweep in range(2):
        if sweep == 1:
            for b in range(n):
                bw_ptr[b + 1] += bw_ptr[b]
            ncand = bw_ptr[n]
            bw_w = np.empty(ncand, np.uint32)
            wc_ball = np.empty(ncand, np.uint32)
            wk = np.empty((ncand, 4))
            wcount = np.zeros(nw + 1, np.int64)
        for b in range(n):
            c = bw_ptr[b]
            for w in range(nw):
                if not wactive[w]:
                    continue
                inside = wall_in_reach(wkind[w], wpoint[w, 0], wpoint[w, 1], wpoint[w, 2],
                                       wdir[w, 0], wdir[w, 1], wdir[w, 2], wradius[w],
                                       wextent[w, 0], wextent[w, 1], pos[b, 0], pos[b, 1],
                                       pos[b, 2], radius[b], reach[b])
                if not inside:
                    if sweep == 1:
                        wshear[b, w, 0] = 0.0
                        wshear[b, w, 1] = 0.0
                        wshear[b, w, 2] = 0.0
                    continue
                if sweep == 0:
                    bw_ptr[b + 1] += 1
                else:
                    bw_w[c] = w
                    wc_ball[c] = b
                    kn, ks, cn, cs = wall_constants(radius[b], mass[b], wmass[w], law)
                    set3(wk, c, 0, kn, ks, cn)
                    wk[c, 3] = cs
                    wcount[w + 1] += 1
                    c += 1
    wc_ptr = np.zeros(nw + 1, np.int64)
    for w in range(nw):
        wc_ptr[w + 1] = wc_ptr[w] + wcount[w + 1]
    wc_idx = np.empty(ncand, np.int64)
    fill = wc_ptr[:nw].copy()
    for c in range(ncand):                 # ascending c = ascending ball
        w = bw_w[c]
        wc_idx[fill[w]] = c
        fill[w] += 1
    return bw_ptr, bw_w, wk, wc_ptr, wc_idx, wc_ball


@njit(cache=True)
def block_displacements(bs, pos_ref, bdisp):
    """bdisp[k]: the largest displacement of a ball of block k from its reference position
    (the last rebuild's); returns the largest squared displacement of any ball."""
    bdisp[:] = 0.0
    d2max = 0.0
    for b in range(bs.shape[0]):
        d2 = displacement2(bs, pos_ref, b)
        d2max = max(d2max, d2)
        blk = b // BALL_BLOCK
        bdisp[blk] = max(bdisp[blk], math.sqrt(d2))
    return d2max


@njit(cache=True, inline="always")
def far_threshold(blk, nseg, bdisp):
    """What the balls of block blk and of their partners' blocks (up to nseg[blk, 5]) may
    have moved, together, since the rebuild: the far pairs of block blk with a gap above it
    cannot touch (FAR_REL)."""
    m = bdisp[blk]
    for c in range(blk + 1, nseg[blk, 5] + 1):
        m = max(m, bdisp[c])
    return bdisp[blk] + m


@njit(cache=True)
def classify(pair_i, pair_j, pair_shear, pair_fn, pair_bonded, bs, pos_ref, iptr, alist, ilist,
             flist, fgap, bdisp, nseg):
    """Sort the pairs into touching-or-bonded (``alist``), apart (``ilist``) and far apart
    (``flist``) at the current positions, per block of balls: the pairs of block k (first
    ball in it) occupy [s0, s1) = [iptr[k * BALL_BLOCK], iptr[(k + 1) * BALL_BLOCK]) of the
    three arrays, the first nseg[k, 0] of alist's segment and the first nseg[k, 1] of
    ilist's, ascending; nseg[k, 2] is how far ahead of its balls the sweep prefetches (see
    PF_MARGIN); flist's segment holds nseg[k, 4] far pairs in ascending ``fgap``, of which
    the first nseg[k, 3] have since been moved to ilist; nseg[k, 5] is the last block of
    the second balls of its pairs (see FAR_REL). Fills bdisp (block_displacements).
    The history of a pair apart is forgotten, as the reference does."""
    nb = bs.shape[0]
    block_displacements(bs, pos_ref, bdisp)
    for blk in range(nseg.shape[0]):
        s0 = iptr[blk * BALL_BLOCK]
        s1 = iptr[min(nb, (blk + 1) * BALL_BLOCK)]
        jmax = blk * BALL_BLOCK
        for p in range(s0, s1):
            jmax = max(jmax, np.int64(pair_j[p]))
        nseg[blk, 5] = jmax // BALL_BLOCK
        thr = far_threshold(blk, nseg, bdisp)
        na = 0
        ni = 0
        nf = 0
        reach = 0
        for p in range(s0, s1):
            i = pair_i[p]
            j = pair_j[p]
            if j - i <= PF_CAP and j - i > reach:
                reach = j - i
            dx = bs[j, 0] - bs[i, 0]
            dy = bs[j, 1] - bs[i, 1]
            dz = bs[j, 2] - bs[i, 2]
            rsum = bs[i, BS_R] + bs[j, BS_R]
            d2 = dx * dx + dy * dy + dz * dz
            if pair_bonded[p] != 0 or d2 < rsum * rsum:
                alist[s0 + na] = np.uint32(p)
                na += 1
                continue
            set3(pair_shear, p, 0, 0.0, 0.0, 0.0)
            pair_fn[p] = 0.0
            # the gap less what both balls have moved since the rebuild (FAR_REL)
            ei = math.sqrt(displacement2(bs, pos_ref, i))
            ej = math.sqrt(displacement2(bs, pos_ref, j))
            g = math.sqrt(d2) - rsum * (1.0 + FAR_REL) - ei - ej
            if g > thr:
                flist[s0 + nf] = np.uint32(p)
                fgap[s0 + nf] = g
                nf += 1
            else:
                ilist[s0 + ni] = np.uint32(p)
                ni += 1
        if nf > 1:
            # ascending gap: the sweep moves them to ilist from the front (range_step)
            order = np.argsort(fgap[s0:s0 + nf])
            fp = flist[s0:s0 + nf].copy()
            fg = fgap[s0:s0 + nf].copy()
            for q in range(nf):
                flist[s0 + q] = fp[order[q]]
                fgap[s0 + q] = fg[order[q]]
        set3(nseg, blk, 0, na, ni, reach)
        nseg[blk, 3] = 0
        nseg[blk, 4] = nf
    # the larger of a block's reach and the next one's: the rows are prefetched one by one
    # as the sweep moves, so a jump up from one block to the next leaves rows out
    for blk in range(nseg.shape[0]):
        nxt = nseg[blk + 1, 2] if blk + 1 < nseg.shape[0] else 0
        nseg[blk, 2] = max(nseg[blk, 2], nxt) + PF_MARGIN


@njit(cache=True)
def merge_back(dst, s0, n, src, a0, a1):
    """Merge the ascending src[a0:a1] into the ascending dst[s0:s0 + n], from the back, in
    place: dst[s0:s0 + n + a1 - a0] ascending (dst has room)."""
    qi = s0 + n - 1
    qg = a1 - 1
    m = s0 + n + a1 - a0 - 1
    while qg >= a0:
        if qi >= s0 and dst[qi] > src[qg]:
            dst[m] = dst[qi]
            qi -= 1
        else:
            dst[m] = src[qg]
            qg -= 1
        m -= 1
