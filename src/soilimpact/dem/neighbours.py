"""Neighbour search: a sorted cell list feeding a Verlet list with a skin.

``build_pairs`` finds every ball pair whose gap is below ``skin`` (i < j, sorted by i then
j), excluding pebbles of the same clump and pairs of two fixed balls. The grains are binned
in cubic cells of side 2 r_max + skin (r_max of the free balls; larger pebbles search the
cells within their own reach). A compact cloud gets a dense cell table (a counting sort:
O(N + cells)); only when splashed balls fly so far that the box would hold more than
DENSE_CELLS_PER_BALL cells per ball (and a million), the cells are kept sparse (a sort of
the cell keys and a binary search per neighbour column), so memory stays bounded. A dense
table of a box swept by an impact's splash (141,588 cells for 9,551 balls and pebbles)
took 2.4 ms a build against 9.3 ms sparse: a zeroed table and a prefix sum cost ~1 ns a
cell, 27 binary searches per ball ~1 us (benchmarks/RUNS.md, run AQ). Either way one pass
over the balls, nine cell columns each (measured 6-8x faster than 27 binary searches per
ball in two passes). Cells sized by the impactor's pebbles (1.8x the grains), as before,
took 1.4x the time of these for the impact's column and impactor (A/B in one process; the
column alone: the same time).

The list is rebuilt only when some ball has moved more than skin/2 since the last build
(then no pair can have closed a gap of ``skin`` unseen), or a grain in flight more than
half its clearance (``displacement_weights``: with nothing within its skin it could not
touch anything sooner). Contact history (shear force, bond flag, normal force) is carried
across a rebuild by merging the two sorted key lists.
"""
import math
from collections import namedtuple

import numpy as np
from numba import njit

from .rows import set3

#: a dense cell table up to this many cells per binned ball (plus 2^20): ~1 MB per 1,000
#: balls at most, and a prefix sum of ~1 ns per cell, cheaper than the sparse table's searches
DENSE_CELLS_PER_BALL = 128

#: a grid of binned balls, as ``_search`` reads it: ``_bin``'s (dense, cstart, skeys, order,
#: sp, cx, cy, cz) and the grid's cells per axis (nx, ny, nz)
Grid = namedtuple("Grid", ["dense", "cstart", "skeys", "order", "sp", "cx", "cy", "cz", "nx",
                           "ny", "nz"])


@njit(cache=True, inline="always")
def bucket_starts(keys, nbuckets):
    """A counting sort's offsets: start[k] the first slot of bucket k (start[nbuckets] the
    number of keys), and a copy of start[:-1] to fill the slots with."""
    start = np.zeros(nbuckets + 1, np.int64)
    for t in range(keys.shape[0]):
        start[keys[t] + 1] += 1
    for k in range(nbuckets):
        start[k + 1] += start[k]
    return start, start[:-1].copy()


@njit(cache=True)
def _bin(pos, radius, members, lo, inv_h, nx, ny, nz):
    """Cell coordinates of every ball in the grid (lo, 1 / inv_h, nx x ny x nz) and the
    ``members`` binned by cell: (dense, cstart, skeys, order, sp, cx, cy, cz). Dense: the
    members of cell k are order[cstart[k]:cstart[k + 1]] (a counting sort); sparse (a box
    far larger than the cloud): order sorted by cell key ``skeys``. sp: x, y, z, r of the
    members in that order, so a search streams through memory."""
    n = pos.shape[0]
    cx = np.empty(n, np.int64)
    cy = np.empty(n, np.int64)
    cz = np.empty(n, np.int64)
    for i in range(n):                       # (non-members may lie outside the grid)
        cx[i] = np.int64(np.floor((pos[i, 0] - lo[0]) * inv_h))
        cy[i] = np.int64(np.floor((pos[i, 1] - lo[1]) * inv_h))
        cz[i] = np.int64(np.floor((pos[i, 2] - lo[2]) * inv_h))
    nm = members.shape[0]
    keys = np.empty(nm, np.int64)
    for t in range(nm):
        i = members[t]
        keys[t] = (cx[i] * ny + cy[i]) * nz + cz[i]
    ncell = nx * ny * nz
    dense = ncell <= DENSE_CELLS_PER_BALL * nm + (1 << 20)
    if dense:
        cstart, fill = bucket_starts(keys, ncell)
        order = np.empty(nm, np.int64)
        for t in range(nm):
            order[fill[keys[t]]] = members[t]
            fill[keys[t]] += 1
        skeys = keys[:0]
    else:
        cstart = np.zeros(0, np.int64)
        o = np.argsort(keys, kind="mergesort")
        order = members[o]
        skeys = keys[o]
    sp = np.empty((nm, 4))
    for t in range(nm):
        j = order[t]
        sp[t, 0] = pos[j, 0]
        sp[t, 1] = pos[j, 1]
        sp[t, 2] = pos[j, 2]
        sp[t, 3] = radius[j]
    return dense, cstart, skeys, order, sp, cx, cy, cz


@njit(cache=True)
def _grid_dims(pos, members, h):
    """A grid of cells of side h over the members' box, one empty cell beyond each face."""
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for i in members:
        for k in range(3):
            lo[k] = min(lo[k], pos[i, k])
            hi[k] = max(hi[k], pos[i, k])
    dims = np.empty(3, np.int64)
    for k in range(3):
        lo[k] -= h
        dims[k] = np.int64((hi[k] + h - lo[k]) / h) + 3
    return lo, dims[0], dims[1], dims[2]


@njit(cache=True)
def _sort_pairs(pair_i, pair_j, n):
    """Sort pairs (i < j) by (i, j): a counting sort by i, then j within each i."""
    m = pair_i.shape[0]
    start, fill = bucket_starts(pair_i, n)
    out_i = np.empty(m, np.int64)
    out_j = np.empty(m, np.int64)
    for p in range(m):
        q = fill[pair_i[p]]
        out_i[q] = pair_i[p]
        out_j[q] = pair_j[p]
        fill[pair_i[p]] += 1
    for k in range(n):
        for q in range(start[k] + 1, start[k + 1]):     # a handful per ball
            v = out_j[q]
            r = q
            while r > start[k] and out_j[r - 1] > v:
                out_j[r] = out_j[r - 1]
                r -= 1
            out_j[r] = v
    return out_i, out_j


@njit(cache=True, inline="always")
def _cell_run(dense, cstart, skeys, k0, k1):
    """The members of the consecutive cells k0 .. k1 of a grid (``_bin``): order[s:e]."""
    if dense:
        return cstart[k0], cstart[k1 + 1]
    s = np.searchsorted(skeys, k0)
    e = s
    while e < skeys.shape[0] and skeys[e] <= k1:
        e += 1
    return s, e


@njit(cache=True)
def _search(pos, radius, body, fixed, skin, searchers, reach, above_i, grid, jb, pair_i,
            pair_j, m):
    """Pairs of each ball i of ``searchers`` with the members binned in ``grid`` (a Grid)
    within gap ``skin``:
    the cells within ``reach[k]`` cells of i (clamped to the grid), one run of consecutive
    keys per cell column; i's own clump and fixed-fixed pairs excluded; only j > i where
    ``above_i[k]``. Appends (min, max) to pair_i, pair_j from m on, each i's j sorted;
    returns (pair_i, pair_j, m). One call per pass: no array-taking call per ball (numba
    reference-counts array arguments at every call)."""
    dense = grid.dense
    cstart = grid.cstart
    skeys = grid.skeys
    order = grid.order
    sp = grid.sp
    cx = grid.cx
    cy = grid.cy
    cz = grid.cz
    nx = grid.nx
    ny = grid.ny
    nz = grid.nz
    for k in range(searchers.shape[0]):
        i = searchers[k]
        xi, yi, zi, ri = pos[i, 0], pos[i, 1], pos[i, 2], radius[i]
        rc = reach[k]
        a0, a1 = max(cx[i] - rc, 0), min(cx[i] + rc, nx - 1)
        b0, b1 = max(cy[i] - rc, 0), min(cy[i] + rc, ny - 1)
        c0, c1 = max(cz[i] - rc, 0), min(cz[i] + rc, nz - 1)
        if a0 > a1 or b0 > b1 or c0 > c1:
            continue                         # out of reach of every member
        only_above = above_i[k]
        c = 0
        for a in range(a0, a1 + 1):
            for b in range(b0, b1 + 1):
                s, e = _cell_run(dense, cstart, skeys, (a * ny + b) * nz + c0,
                                 (a * ny + b) * nz + c1)
                for t in range(s, e):
                    j = order[t]
                    if only_above and j <= i:
                        continue
                    if body[i] >= 0 and body[i] == body[j]:
                        continue
                    if fixed[i] and fixed[j]:
                        continue
                    dx = sp[t, 0] - xi
                    dy = sp[t, 1] - yi
                    dz = sp[t, 2] - zi
                    cut = ri + sp[t, 3] + skin
                    if dx * dx + dy * dy + dz * dz < cut * cut:
                        q = c                # insertion into the sorted j of this i
                        while q > 0 and jb[q - 1] > j:
                            jb[q] = jb[q - 1]
                            q -= 1
                        jb[q] = j
                        c += 1
        if c == 0:
            continue
        if m + c > pair_i.shape[0]:          # (outside the search loops)
            cap = max(2 * pair_i.shape[0], m + c)
            grown_i = np.empty(cap, np.int64)
            grown_j = np.empty(cap, np.int64)
            grown_i[:m] = pair_i[:m]
            grown_j[:m] = pair_j[:m]
            pair_i = grown_i
            pair_j = grown_j
        for q in range(c):
            pair_i[m + q] = min(i, jb[q])
            pair_j[m + q] = max(i, jb[q])
        m += c
    return pair_i, pair_j, m


@njit(cache=True)
def build_pairs(pos, radius, body, fixed, skin):
    """Pairs (i, j), i < j, with gap < skin; returns (pair_i, pair_j) sorted by (i, j).

    The cells fit the free balls (side 2 r + skin, r the largest free ball): balls larger
    than that (the impactor's pebbles, 1.8x the grains) would otherwise make every cell
    5x the volume and every grain test 5x the candidates. Two passes of ``_search``: every
    ball against the grains (a grain searches the 27 cells around it, j > i; the three
    cells (a, b, c - 1 .. c + 1) of a column have consecutive keys, so nine runs per ball;
    a large ball the cells within r_large + r + skin), then the large balls against each
    other in a second grid fitting the largest. A large pebble after which only pebbles of
    its own clump follow (the impactor, added last) has no large-large pair j > i and is
    not searched for one. With no large ball the pairs come out sorted; else they are
    sorted at the end.
    """
    n = pos.shape[0]
    if n < 2:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    r_small = 0.0
    for i in range(n):
        if body[i] < 0 and radius[i] > r_small:
            r_small = radius[i]
    r_max = radius.max()
    if r_small == 0.0:                       # clumps only
        r_small = r_max
    n_big = 0
    for i in range(n):
        if radius[i] > r_small:
            n_big += 1
    small = np.empty(n - n_big, np.int64)
    big = np.empty(n_big, np.int64)
    a_s = 0
    a_b = 0
    for i in range(n):
        if radius[i] > r_small:
            big[a_b] = i
            a_b += 1
        else:
            small[a_s] = i
            a_s += 1
    h = 2.0 * r_small + skin
    lo, nx, ny, nz = _grid_dims(pos, small, h)
    dense, cstart, skeys, order, sp, cx, cy, cz = _bin(pos, radius, small, lo, 1.0 / h,
                                                       nx, ny, nz)
    reach = np.ones(n, np.int64)
    above = np.ones(n, np.bool_)
    for k in range(n_big):
        i = big[k]
        reach[i] = np.int64(np.ceil((radius[i] + r_small + skin) / h))
        above[i] = False                     # grains do not search for large balls
    jb = np.empty(n, np.int64)               # the j of the current i (never grows)
    pair_i = np.empty(8 * n, np.int64)
    pair_j = np.empty(8 * n, np.int64)
    grid = Grid(dense, cstart, skeys, order, sp, cx, cy, cz, nx, ny, nz)
    pair_i, pair_j, m = _search(pos, radius, body, fixed, skin, np.arange(n), reach, above,
                                grid, jb, pair_i, pair_j, 0)
    if n_big == 0:
        return pair_i[:m].copy(), pair_j[:m].copy()
    # large-large: tail[k], the clump every large ball of big[k:] belongs to, or -2
    tail = np.empty(n_big, np.int64)
    for k in range(n_big - 1, -1, -1):
        bk = body[big[k]]
        tail[k] = bk if bk >= 0 and (k == n_big - 1 or tail[k + 1] == bk) else -2
    searchers = np.empty(n_big, np.int64)
    n_s = 0
    for k in range(n_big - 1):
        if not (body[big[k]] >= 0 and tail[k + 1] == body[big[k]]):
            searchers[n_s] = big[k]
            n_s += 1
    if n_s > 0:
        searchers = searchers[:n_s]
        hb = 2.0 * r_max + skin
        lob, nbx, nby, nbz = _grid_dims(pos, big, hb)
        dn, cst, sk, orb, spb, bx, by, bz = _bin(pos, radius, big, lob, 1.0 / hb, nbx, nby,
                                                 nbz)
        grid_b = Grid(dn, cst, sk, orb, spb, bx, by, bz, nbx, nby, nbz)
        pair_i, pair_j, m = _search(pos, radius, body, fixed, skin, searchers,
                                    np.ones(n_s, np.int64), np.ones(n_s, np.bool_), grid_b, jb,
                                    pair_i, pair_j, m)
    return _sort_pairs(pair_i[:m], pair_j[:m], n)


@njit(cache=True)
def carry_history(old_i, old_j, old_shear, old_fn, old_bonded, old_rmom, new_i, new_j, n_balls):
    """Copy each surviving pair's history (shear force, normal force, bond flag and, where
    old_rmom has a row per old pair, the rolling moment; rolling.py) into the new list;
    count bonds that were lost. Returns (shear, fn, bonded, rmom, lost bonds).

    Both lists are sorted by the key i * n + j, so a single merge pass suffices.
    """
    m = new_i.shape[0]
    shear = np.zeros((m, 3))
    fn = np.zeros(m)
    bonded = np.zeros(m, np.uint8)
    rmom = np.zeros((m, 3))
    with_rmom = old_rmom.shape[0] == old_i.shape[0]
    lost_bonds = 0
    p = 0
    for q in range(old_i.shape[0]):
        ko = old_i[q] * n_balls + old_j[q]
        while p < m and new_i[p] * n_balls + new_j[p] < ko:
            p += 1
        if p < m and new_i[p] * n_balls + new_j[p] == ko:
            set3(shear, p, 0, old_shear[q, 0], old_shear[q, 1], old_shear[q, 2])
            fn[p] = old_fn[q]
            bonded[p] = old_bonded[q]
            if with_rmom:
                set3(rmom, p, 0, old_rmom[q, 0], old_rmom[q, 1], old_rmom[q, 2])
        elif old_bonded[q]:
            lost_bonds += 1
    return shear, fn, bonded, rmom, lost_bonds


@njit(cache=True, inline="always")
def displacement2(pos, pos_ref, i):
    """Squared displacement of ball i since the last build (pos: x, y, z in its first three
    columns, as the fast kernels' packed rows too)."""
    dx = pos[i, 0] - pos_ref[i, 0]
    dy = pos[i, 1] - pos_ref[i, 1]
    dz = pos[i, 2] - pos_ref[i, 2]
    return dx * dx + dy * dy + dz * dz


@njit(cache=True)
def max_displacement2(pos, pos_ref):
    """Largest squared displacement since the last build."""
    m = 0.0
    for i in range(pos.shape[0]):
        d2 = displacement2(pos, pos_ref, i)
        if d2 > m:
            m = d2
    return m


@njit(cache=True)
def displacement_weights(pos, radius, body, fixed, pair_i, pair_j, skin, cap):
    """Per ball, the weight w of its squared displacement in the rebuild test (a rebuild
    when some ball has w d^2 > (skin / 2)^2), for the pair list (pair_i, pair_j) just built
    from ``pos`` with ``skin``.

    The list holds every pair with a gap below the skin, so it stays complete while
    e_i + e_j < g_ij for every pair left out (e a ball's displacement since the build, g
    the gap at the build). A free grain with no pair in the list (a grain in flight) has
    its clearance c_i = min_j g_ij >= skin; every ball may move half of max(skin, c), the
    others' c capped at the skin: e_i + e_j <= (c_i + c_j) / 2 <= g_ij. So a grain in
    flight may move half its clearance (credited up to ``cap``) instead of half a skin, and
    w = (skin / max(skin, c))^2, slightly raised against rounding; w = 1 for every other
    ball (pebbles, fixed balls, grains with a listed pair) and everywhere when cap <= skin.
    The contacts are the same; only when rebuilds fall changes. The clearance is taken
    to every other ball (pebbles and fixed balls too), in cells of side 2 r_max + cap.
    """
    n = pos.shape[0]
    w = np.ones(n)
    if n < 2 or not cap > skin:
        return w
    listed = np.zeros(n, np.bool_)
    for p in range(pair_i.shape[0]):
        listed[pair_i[p]] = True
        listed[pair_j[p]] = True
    searchers = np.flatnonzero((body < 0) & (fixed == 0) & ~listed)
    if searchers.shape[0] == 0:
        return w
    h = 2.0 * radius.max() + cap
    members = np.arange(n)
    lo, nx, ny, nz = _grid_dims(pos, members, h)
    dense, cstart, skeys, order, sp, cx, cy, cz = _bin(pos, radius, members, lo, 1.0 / h,
                                                       nx, ny, nz)
    for i in searchers:
        xi, yi, zi, ri = pos[i, 0], pos[i, 1], pos[i, 2], radius[i]
        c = cap
        for a in range(max(cx[i] - 1, 0), min(cx[i] + 1, nx - 1) + 1):
            for b in range(max(cy[i] - 1, 0), min(cy[i] + 1, ny - 1) + 1):
                s, e = _cell_run(dense, cstart, skeys, (a * ny + b) * nz + max(cz[i] - 1, 0),
                                 (a * ny + b) * nz + min(cz[i] + 1, nz - 1))
                for t in range(s, e):
                    if order[t] == i:
                        continue
                    dx = sp[t, 0] - xi
                    dy = sp[t, 1] - yi
                    dz = sp[t, 2] - zi
                    reach = ri + sp[t, 3] + c
                    d2 = dx * dx + dy * dy + dz * dz
                    if d2 < reach * reach:
                        c = max(math.sqrt(d2) - ri - sp[t, 3], 0.0)
        if c > skin:
            # the clearance lowered by 1e-9 of itself and 1e-15 m: against the rounding
            # of the gaps and of the test
            w[i] = (skin / max(skin, c * (1.0 - 1e-9) - 1e-15)) ** 2
    return w


@njit(cache=True)
def rebuild_needed(pos, pos_ref, weight, body, with_pebbles, half_skin2):
    """Whether some ball has weight * displacement^2 > (skin / 2)^2 (``displacement_weights``;
    the pebbles only ``with_pebbles``: the fast kernels test them apart, serial.finish_step)."""
    for i in range(pos.shape[0]):
        if ((with_pebbles or body[i] < 0)
                and weight[i] * displacement2(pos, pos_ref, i) > half_skin2):
            return True
    return False
