"""Neighbour search: a sorted cell list feeding a Verlet list with a skin.

``build_pairs`` finds every ball pair whose gap is below ``skin`` (i < j, sorted by i then
j), excluding pebbles of the same clump and pairs of two fixed balls. Balls are binned in
cubic cells of side 2 r_max + skin. A compact cloud gets a dense cell table (a counting
sort: O(N + cells)); when splashed balls fly far and the box would hold more than ~4 cells
per ball, the cells are kept sparse (a sort of the cell keys and a binary search per
neighbour column), so memory stays O(N). Either way one pass over the balls, nine cell
columns each (measured 6-8x faster than 27 binary searches per ball in two passes).

The list is rebuilt only when some ball has moved more than skin/2 since the last build
(then no pair can have closed a gap of ``skin`` unseen). Contact history (shear force, bond
flag, normal force) is carried across a rebuild by merging the two sorted key lists.
"""
import numpy as np
from numba import njit


@njit(cache=True)
def _cell_keys(pos, lo, inv_h, ny, nz):
    n = pos.shape[0]
    keys = np.empty(n, np.int64)
    cx = np.empty(n, np.int64)
    cy = np.empty(n, np.int64)
    cz = np.empty(n, np.int64)
    for i in range(n):
        a = np.int64((pos[i, 0] - lo[0]) * inv_h)
        b = np.int64((pos[i, 1] - lo[1]) * inv_h)
        c = np.int64((pos[i, 2] - lo[2]) * inv_h)
        cx[i], cy[i], cz[i] = a, b, c
        keys[i] = (a * ny + b) * nz + c
    return keys, cx, cy, cz


@njit(cache=True)
def build_pairs(pos, radius, body, fixed, skin):
    """Pairs (i, j), i < j, with gap < skin; returns (pair_i, pair_j) sorted by (i, j).

    One pass: the three cells (a, b, c - 1 .. c + 1) of a column of the 3 x 3 x 3
    neighbourhood have consecutive keys, so their balls are one run of the sorted keys
    (nine lookups per ball, not 27 binary searches). A pebble after which only pebbles of its own
    clump follow (the impactor, added last) has no pair j > i and is not searched.
    """
    n = pos.shape[0]
    if n < 2:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    rmax = radius.max()
    h = 2.0 * rmax + skin
    lo = np.empty(3)
    hi = np.empty(3)
    for k in range(3):
        lo[k] = pos[:, k].min() - h
        hi[k] = pos[:, k].max() + h
    nx = np.int64((hi[0] - lo[0]) / h) + 3
    ny = np.int64((hi[1] - lo[1]) / h) + 3
    nz = np.int64((hi[2] - lo[2]) / h) + 3
    keys, cx, cy, cz = _cell_keys(pos, lo, 1.0 / h, ny, nz)
    # a compact cloud: every cell's run start by counting sort (no search); balls flung
    # far away make the box huge: then the sorted keys and binary searches (O(N) memory)
    dense = nx * ny * nz <= 4 * n + 4096
    if dense:
        cstart = np.zeros(nx * ny * nz + 1, np.int64)
        for i in range(n):
            cstart[keys[i] + 1] += 1
        for k in range(nx * ny * nz):
            cstart[k + 1] += cstart[k]
        fill = cstart[:-1].copy()
        order = np.empty(n, np.int64)
        for i in range(n):
            order[fill[keys[i]]] = i
            fill[keys[i]] += 1
        skeys = keys[:0]
    else:
        cstart = np.zeros(0, np.int64)
        order = np.argsort(keys, kind="mergesort")
        skeys = keys[order]
    # tail[k]: the clump every ball of k..n-1 belongs to, or -2 (free balls, mixed clumps)
    tail = np.empty(n, np.int64)
    tail[n - 1] = body[n - 1] if body[n - 1] >= 0 else -2
    for k in range(n - 2, -1, -1):
        tail[k] = body[k] if body[k] >= 0 and tail[k + 1] == body[k] else -2

    jb = np.empty(n, np.int64)               # the j of the current i (never grows)
    cap = 8 * n
    pair_i = np.empty(cap, np.int64)
    pair_j = np.empty(cap, np.int64)
    m = 0
    for i in range(n - 1):
        if body[i] >= 0 and tail[i + 1] == body[i]:
            continue                         # only its own clump's pebbles after it
        c = 0
        for a in range(-1, 2):
            for b in range(-1, 2):
                k0 = ((cx[i] + a) * ny + (cy[i] + b)) * nz + (cz[i] - 1)
                k1 = k0 + 2
                if dense:
                    s = cstart[k0]
                    e = cstart[k1 + 1]
                else:
                    s = np.searchsorted(skeys, k0)
                    e = s
                    while e < n and skeys[e] <= k1:
                        e += 1
                for t in range(s, e):
                    j = order[t]
                    if j <= i:
                        continue
                    if body[i] >= 0 and body[i] == body[j]:
                        continue
                    if fixed[i] and fixed[j]:
                        continue
                    dx = pos[j, 0] - pos[i, 0]
                    dy = pos[j, 1] - pos[i, 1]
                    dz = pos[j, 2] - pos[i, 2]
                    cut = radius[i] + radius[j] + skin
                    if dx * dx + dy * dy + dz * dz < cut * cut:
                        # insertion into the sorted j of this i (a handful)
                        q = c
                        while q > 0 and jb[q - 1] > j:
                            jb[q] = jb[q - 1]
                            q -= 1
                        jb[q] = j
                        c += 1
        if c == 0:
            continue
        if m + c > cap:                      # (outside the search loops)
            cap = max(2 * cap, m + c)
            grown_i = np.empty(cap, np.int64)
            grown_j = np.empty(cap, np.int64)
            grown_i[:m] = pair_i[:m]
            grown_j[:m] = pair_j[:m]
            pair_i = grown_i
            pair_j = grown_j
        for q in range(c):
            pair_i[m + q] = i
            pair_j[m + q] = jb[q]
        m += c
    return pair_i[:m].copy(), pair_j[:m].copy()


@njit(cache=True)
def carry_history(old_i, old_j, old_shear, old_fn, old_bonded, new_i, new_j, n_balls):
    """Copy each surviving pair's history into the new list; count bonds that were lost.

    Both lists are sorted by the key i * n + j, so a single merge pass suffices.
    """
    m = new_i.shape[0]
    shear = np.zeros((m, 3))
    fn = np.zeros(m)
    bonded = np.zeros(m, np.uint8)
    lost_bonds = 0
    p = 0
    for q in range(old_i.shape[0]):
        ko = old_i[q] * n_balls + old_j[q]
        while p < m and new_i[p] * n_balls + new_j[p] < ko:
            p += 1
        if p < m and new_i[p] * n_balls + new_j[p] == ko:
            shear[p, 0] = old_shear[q, 0]
            shear[p, 1] = old_shear[q, 1]
            shear[p, 2] = old_shear[q, 2]
            fn[p] = old_fn[q]
            bonded[p] = old_bonded[q]
        elif old_bonded[q]:
            lost_bonds += 1
    return shear, fn, bonded, lost_bonds


@njit(cache=True)
def max_displacement2(pos, pos_ref):
    """Largest squared displacement since the last build."""
    m = 0.0
    for i in range(pos.shape[0]):
        dx = pos[i, 0] - pos_ref[i, 0]
        dy = pos[i, 1] - pos_ref[i, 1]
        dz = pos[i, 2] - pos_ref[i, 2]
        d2 = dx * dx + dy * dy + dz * dz
        if d2 > m:
            m = d2
    return m
