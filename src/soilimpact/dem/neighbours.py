"""Neighbour search: a sorted cell list feeding a Verlet list with a skin.

``build_pairs`` finds every ball pair whose gap is below ``skin`` (i < j, sorted by i then
j), excluding pebbles of the same clump and pairs of two fixed balls. Balls are binned in
cubic cells of side 2 r_max + skin; the cells are kept sparse (a sort of the cell keys and a
binary search per neighbour cell), so memory stays O(N) even when splashed balls fly far.
Cost is O(N log N) for the sort plus O(N) for the search.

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
    """Pairs (i, j), i < j, with gap < skin; returns (pair_i, pair_j) sorted by (i, j)."""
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
    ny = np.int64((hi[1] - lo[1]) / h) + 3
    nz = np.int64((hi[2] - lo[2]) / h) + 3
    keys, cx, cy, cz = _cell_keys(pos, lo, 1.0 / h, ny, nz)
    order = np.argsort(keys, kind="mergesort")
    skeys = keys[order]

    counts = np.zeros(n, np.int64)
    for sweep in range(2):          # 0: count, 1: fill
        if sweep == 1:
            start = np.zeros(n + 1, np.int64)
            for i in range(n):
                start[i + 1] = start[i] + counts[i]
            pair_i = np.empty(start[n], np.int64)
            pair_j = np.empty(start[n], np.int64)
        for i in range(n):
            c = 0
            for a in range(-1, 2):
                for b in range(-1, 2):
                    for d in range(-1, 2):
                        key = ((cx[i] + a) * ny + (cy[i] + b)) * nz + (cz[i] + d)
                        s = np.searchsorted(skeys, key)
                        while s < n and skeys[s] == key:
                            j = order[s]
                            s += 1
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
                                if sweep == 1:
                                    pair_i[start[i] + c] = i
                                    pair_j[start[i] + c] = j
                                c += 1
            if sweep == 0:
                counts[i] = c
            else:
                seg = pair_j[start[i]:start[i] + c]
                seg.sort()                  # the j of one i in ascending order
    return pair_i, pair_j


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
