"""One cycle of a range of balls in the fast kernels: ``range_step``, and the cross pairs
of the threads' ranges (``cross_group``).

Per cycle, one sweep over the balls in index order, block by block (``range_step``):

- the pairs are visited through the two sorted lists per block of balls of
  contact_lists.py (those in contact at the last cycle and the others; a pair moves
  between them, in place, when it touches or separates), the far pairs waiting until
  their balls could have moved enough to touch (contact_lists.FAR_REL);
- the contacts are processed in batches of ``batches.KB``: geometry gathered into a
  buffer, the law vectorized over the batch (batches.py: the branch-free form
  ``contact.linear_unbonded`` of the law for unbonded contacts, same bits; bonded contacts
  and degenerate lanes are redone by ``contact.linear_cbond`` itself), then the forces
  scattered in ascending pair index;
- as soon as the sweep has passed all pairs of a ball (its terms as second ball j all come
  from lower pair indices), its wall contacts and its law of motion follow, while its
  data is still in cache; the rows ahead of the sweep are prefetched, as far ahead as the
  block's pairs reach in memory (``contact_lists.classify``, PF_MARGIN).

The force/torque/|F| per ball and the linear normal force per pair, which nothing reads
during a call, are stored in the last cycle of a call only (``final``).

The dashpot work is booked to second order as in forces.py: each contact's -F_d . u dt
less its du term (``batches.du_batch``), a quarter of it off at a contact's first step
(found where the pairs apart are tested, and at a wall candidate whose force was 0 at the
last step), a quarter of the dashpot power on at the step that finds it gone, and the
call's contacts opened and closed by ``serial.contacts_dashpot_power``. Only that du term
is in the loop over contacts; the rest is in branches taken once per contact.

Indices into the hot arrays are unsigned (uint32 pair indices, np.uint64 loop positions):
numba emits negative-index wraparound code for every signed index, which costs a
noticeable part of a cycle.
"""
import math

import numpy as np
from numba import njit

from .batches import (
    F_AI,
    F_AJ,
    F_CN,
    F_CS,
    F_FR,
    F_IM,
    F_IR,
    F_KN,
    F_KS,
    F_NX,
    F_OV,
    F_SX,
    F_VX,
    KB,
    KS,
    NF,
    O_BOND,
    O_CX,
    O_CY,
    O_CZ,
    O_DASH,
    O_DU,
    O_FLAG,
    O_FN,
    O_FX,
    O_SLIP,
    O_SX,
    O_SY,
    O_SZ,
    R_MI,
    R_MJ,
    R_RI,
    R_RJ,
    du_batch,
    get3,
    law_batch,
    law_fallback,
    pair_law_batch,
    pair_power_call,
    pair_state_power,
    put3,
    wall_power_call,
)
from .contact import (
    contact_arms,
    dashpot_power,
    normal_cross,
    pair_constants,
    relative_velocity,
    total_force,
    wall_relative_velocity,
)
from .contact_lists import (
    BALL_BLOCK,
    BS_II,
    BS_IM,
    BS_M,
    BS_MII,
    BS_MIM,
    BS_MODE,
    BS_R,
    BS_V,
    BS_W,
    BS_X,
    far_threshold,
    merge_back,
)
from .forces import ERR_NONFINITE, ERR_OVERLAP, dashpot_du_term, pair_law
from .integrate import damped
from .intrinsics import prefetch
from .rows import add3, set3, sub3
from .walls import wall_contact

NX = 14                 # per cross pair: fx fy fz, n x F, ai, aj, |F|, dash, slip, bond, on,
                        # and -F_d . u dt (a contact's first step: forces.py, dashpot work)
PF_CROSS = 16           # cross pairs ahead whose rows cross_group prefetches (their balls
                        # are seldom in cache: benchmarks/RUNS.md, runs I - K)
PF_WALL = 32            # wall candidates ahead whose shear history is prefetched


@njit(cache=True)
def cross_group(xlist, xg, g0, g1, xbuf, pairs, law, bs, dt, mof, acc, final):
    """The cross pairs xlist[xg[g0:g1]] (one range's group: their second balls j are in
    that range), in ascending index: the law (as forces.pair_forces), the contribution to j
    scattered into acc, the rest kept in xbuf for i's range. Returns the first pair with an
    overlap error, or -1. pairs, law: bundles.Pairs, bundles.LawParams."""
    pair_i, pair_j, pair_shear, pair_fn, pair_bonded, pair_rmom = pairs
    for kk in range(g0, g1):
        k = xg[kk]
        if kk + PF_CROSS < g1:
            # the rows of a pair ahead: these pairs straddle the ranges and, in a packing
            # whose order has jumps (W2's tiles), their balls are seldom in cache
            q = xlist[xg[kk + PF_CROSS]]
            qi = pair_i[q]
            qj = pair_j[q]
            prefetch(bs, qi, 0)
            prefetch(bs, qi, 8)
            prefetch(bs, qj, 0)
            prefetch(bs, qj, 8)
            prefetch(acc, qj, 0)
            prefetch(pair_shear, q, 0)
        p = xlist[k]
        i = pair_i[p]
        j = pair_j[p]
        dx = bs[j, 0] - bs[i, 0]
        dy = bs[j, 1] - bs[i, 1]
        dz = bs[j, 2] - bs[i, 2]
        ri = bs[i, BS_R]
        rj = bs[j, BS_R]
        rsum = ri + rj
        d2 = dx * dx + dy * dy + dz * dz
        bonded = pair_bonded[p]
        if bonded == 0 and d2 >= rsum * rsum:
            set3(pair_shear, p, 0, 0.0, 0.0, 0.0)
            pair_fn[p] = 0.0
            for c in range(NX):
                xbuf[k, c] = 0.0
            # the closing quarter, for i's range should the pair have been in contact at the
            # last step (only that range knows; a bond broken then may leave a gap)
            xbuf[k, 9] = 0.25 * dt * pair_power_call(
                dx, dy, dz, ri, rj, bs[i, BS_M], bs[j, BS_M], (bs[i, 3], bs[i, 4], bs[i, 5]),
                (bs[i, 6], bs[i, 7], bs[i, 8]), (bs[j, 3], bs[j, 4], bs[j, 5]),
                (bs[j, 6], bs[j, 7], bs[j, 8]), law, dt)
            continue
        d = math.sqrt(d2)
        overlap = rsum - d
        if overlap > mof * min(ri, rj) or d == 0.0:
            return p
        nx, ny, nz, ai, aj = contact_arms(dx, dy, dz, d, ri, rj, overlap)
        vrx, vry, vrz = relative_velocity(
            (bs[i, 3], bs[i, 4], bs[i, 5]), (bs[i, 6], bs[i, 7], bs[i, 8]),
            (bs[j, 3], bs[j, 4], bs[j, 5]), (bs[j, 6], bs[j, 7], bs[j, 8]), nx, ny, nz, ai, aj)
        kn, ks, cn, cs = pair_constants(ri, rj, bs[i, BS_M], bs[j, BS_M], law)
        fn, fsx, fsy, fsz, fdn, fdx, fdy, fdz, d_slip, d_bond = pair_law(
            p, pairs, (nx, ny, nz), overlap, (vrx, vry, vrz), bonded, (kn, ks, cn, cs), law, dt)
        fx, fy, fz = total_force(nx, ny, nz, fn, fsx, fsy, fsz, fdn, fdx, fdy, fdz)
        cx, cy, cz = normal_cross(nx, ny, nz, fx, fy, fz)
        fm = math.sqrt(fx * fx + fy * fy + fz * fz) if final else 0.0
        add3(acc, j, 0, fx, fy, fz)
        sub3(acc, j, 3, aj * cx, aj * cy, aj * cz)
        acc[j, 6] += fm
        e_dash = dashpot_power(nx, ny, nz, vrx, vry, vrz, fdn, fdx, fdy, fdz) * dt
        im = bs[i, BS_MIM] + bs[j, BS_MIM]
        ir = ai * ai * bs[i, BS_MII] + aj * aj * bs[j, BS_MII]
        set3(xbuf, k, 0, fx, fy, fz)
        set3(xbuf, k, 3, cx, cy, cz)
        xbuf[k, 6] = ai
        xbuf[k, 7] = aj
        xbuf[k, 8] = fm
        xbuf[k, 9] = e_dash - dashpot_du_term(fx, fy, fz, nx, ny, nz, im, ir, cn, cs, dt)
        xbuf[k, 10] = d_slip
        xbuf[k, 11] = d_bond
        xbuf[k, 12] = 1.0
        xbuf[k, 13] = e_dash
    return -1


@njit(cache=True)
def range_step(lo, hi, xhi, final, d2now, xlist, xbuf, pe, be, wout, balls, walls, pairs, sc,
               law, control):
    """One cycle of the balls lo <= b < hi and of the pairs whose first ball is among them
    (pairs to balls at or beyond xhi, the end of the thread's range, taken from xbuf; lo and
    hi at block edges, or hi = N): new contacts among the pairs apart, the pairs
    in contact (as forces.pair_forces), the walls (as forces.wall_forces), the law of
    motion (as integrate.integrate_balls). Touches no ball outside [lo, hi).
    d2now: the largest squared displacement of a ball since the last rebuild, at the start
    of the cycle; bdisp: the largest displacement per block (the far pairs that could touch
    by now are tested again, see contact_lists.FAR_REL; the law of motion updates bdisp).

    Energies go to pe[block] (pairs: dash, slip, bond) and be[block] (walls: dash, slip,
    bond, work; balls: local damping, gravity, fixed supports).
    The block's pair lists are updated in place (see ``contact_lists.classify``).
    Returns (pairs that changed list, max squared displacement since the last rebuild,
    err code, err ball / pair i, err other).

    The bundles of bundles.py: balls, walls, pairs (uint32 indices), sc (Scratch: the
    packed rows bs, the lists, the force sums acc), law, control; their fields are read
    into locals here, before the sweep.
    """
    (pos, _vel, angvel, force, torque, fmag, radius, _mass, inertia, _fixed, body, offset,
     pos_ref) = balls
    (wkind, wpoint, wdir, wradius, wextent, wvel, wmass, wactive, wfric, wforce, wshear,
     wrmom) = walls
    pair_i, pair_j, pair_shear, pair_fn, pair_bonded, pair_rmom = pairs
    (wpoint_ref, iptr, inv, nseg, alist, ilist, flist, fgap, bdisp, nl, bw_ptr, bw_w, wk, wc_ptr,
     wc_idx, wc_ball, bs, acc, lbuf, nwbuf, gbuf, _pact, _pinact, _pwork, _dwt) = sc
    tenf = law.tenf
    shearf = law.shearf
    shear_limited = law.shear_limited
    dp_mode = law.dp_mode
    gravity, local_damping, dt, mof, half_skin2 = control
    if hi <= lo:
        return 0, 0.0, 0, 0, 0
    blk0 = lo // BALL_BLOCK
    blk1 = (hi + BALL_BLOCK - 1) // BALL_BLOCK
    for blk in range(blk0, blk1):
        for c in range(4):
            pe[blk, c] = 0.0
        for c in range(7):
            be[blk, c] = 0.0
    changes = 0
    thr_all = 2.0 * math.sqrt(d2now)               # (FAR_REL: the bound for every pair)
    buf = np.zeros(NF * KS)
    typ = np.zeros(KB, np.int64)
    ge = np.zeros(KB)                              # a lane's closing quarter (forces.py)
    shear_p = law.beta_s != 0.0                    # pairs' shear dashpots (du_batch)
    wsh2 = wshear.reshape((wshear.shape[0], wshear.shape[1] * 3))   # (for prefetch)
    # ---- the sweep, block by block of balls. New contacts among the block's pairs apart
    # at the last cycle, merged into its list of pairs in contact. Then those pairs in
    # ascending index, in batches of KB: (A) geometry into the buffer, (B) the law,
    # vectorized, lanes it flags (or bonded) redone by the full law, (C) stores and sums in
    # ascending pair index. After each batch, the balls whose pairs are all done (those
    # below the first ball of the next batch: their terms as j come from lower pair
    # indices) get their walls, in wall order, and their law of motion, while their data
    # is still in cache.
    cur = -1                                       # block of the running pair energies
    ld = 0.0
    ls = 0.0
    lb = 0.0
    cwb = -1                                       # ... of the running wall energies
    wd = 0.0
    wsl = 0.0
    wb = 0.0
    ww = 0.0
    cmb = -1                                       # ... of the running motion energies
    e_local = 0.0
    e_grav = 0.0
    e_fixed = 0.0
    bd2 = 0.0                                      # ... and of the block's displacement
    d2max = 0.0
    ecode = 0
    eball = 0
    x0 = np.searchsorted(xlist, iptr[lo])
    xp = x0                                        # cross pairs, for the pairs in contact
    xq = x0                                        # ... and for the pairs apart
    nxt = lo                                       # first ball not yet moved
    for blk in range(blk0, blk1):
        b_hi = min(hi, (blk + 1) * BALL_BLOCK)
        s0 = iptr[blk * BALL_BLOCK]                # the block's list segments (classify)
        na = nseg[blk, 0]
        ni = nseg[blk, 1]
        fq = nseg[blk, 3]
        # what the block's pairs may have moved since the rebuild: from the blocks' own
        # displacements (bdisp) while they are all this range's, which only it writes
        thr = thr_all
        if nseg[blk, 5] * BALL_BLOCK < xhi:
            thr = far_threshold(blk, nseg, bdisp)
        if fq < nseg[blk, 4] and fgap[np.uint64(s0 + fq)] <= thr:
            # far pairs that could touch by now: into the pairs apart, ascending
            f1 = fq + 1
            while f1 < nseg[blk, 4] and fgap[np.uint64(s0 + f1)] <= thr:
                f1 += 1
            for a in range(s0 + fq + 1, s0 + f1):       # (a few: insertion sort)
                v = flist[a]
                b = a - 1
                while b >= s0 + fq and flist[b] > v:
                    flist[b + 1] = flist[b]
                    b -= 1
                flist[b + 1] = v
            merge_back(ilist, s0, ni, flist, s0 + fq, s0 + f1)
            ni += f1 - fq
            nseg[blk, 3] = f1
        # pairs apart at the last cycle: new contacts? (those still apart compacted in place)
        nnew = 0
        nrem = 0
        first = 0.0                                # new contacts' first-step quarters
        for q in range(ni):
            p = ilist[np.uint64(s0 + q)]
            j = pair_j[p]
            if j >= xhi:
                while xlist[xq] < p:
                    xq += 1
                act = xbuf[xq, 12] != 0.0
                if act:
                    first -= 0.25 * xbuf[xq, 13]
            else:
                i = pair_i[p]
                dx = bs[j, 0] - bs[i, 0]
                dy = bs[j, 1] - bs[i, 1]
                dz = bs[j, 2] - bs[i, 2]
                rsum = bs[i, BS_R] + bs[j, BS_R]
                act = pair_bonded[p] != 0 or dx * dx + dy * dy + dz * dz < rsum * rsum
                if act:                            # (the law's -F_d . u dt at this state,
                    first -= 0.25 * (dt * pair_state_power(    # the bits of cross_group's)
                        dx, dy, dz, bs[i, BS_R], bs[j, BS_R], bs[i, BS_M], bs[j, BS_M],
                        (bs[i, 3], bs[i, 4], bs[i, 5]), (bs[i, 6], bs[i, 7], bs[i, 8]),
                        (bs[j, 3], bs[j, 4], bs[j, 5]), (bs[j, 6], bs[j, 7], bs[j, 8]),
                        (pair_shear[p, 0], pair_shear[p, 1], pair_shear[p, 2]),
                        pair_bonded[p], law, dt))
            ilist[np.uint64(s0 + nrem)] = p
            nwbuf[np.uint64(s0 + nnew)] = p
            if act:
                nnew += 1
            else:
                nrem += 1
        if nnew > 0:
            # merge the new contacts into the block's list, ascending
            qa = s0
            qe = s0 + na
            qn = s0
            qne = s0 + nnew
            m = s0
            while qa < qe or qn < qne:
                if qn >= qne or (qa < qe and alist[qa] < nwbuf[qn]):
                    lbuf[m] = alist[qa]
                    qa += 1
                else:
                    lbuf[m] = nwbuf[qn]
                    qn += 1
                m += 1
            L = lbuf[s0:m]
            changes += nnew
        else:
            L = alist[s0:s0 + na]
        pe[blk, 3] = first
        nL = L.shape[0]
        nsurv = 0                                  # pairs still in contact (alist, in place)
        ngone = 0                                  # pairs that separated (gbuf)
        q0 = 0
        while True:
            q1 = min(nL, q0 + KB)
            nb_ = q1 - q0
            if nb_ > 0:
                for k in range(nb_):
                    p = L[np.uint64(q0 + k)]
                    i = pair_i[p]
                    j = pair_j[p]
                    if j >= xhi:
                        typ[k] = 2                     # a cross pair: computed before
                        continue
                    dx = bs[j, 0] - bs[i, 0]
                    dy = bs[j, 1] - bs[i, 1]
                    dz = bs[j, 2] - bs[i, 2]
                    ri = bs[i, BS_R]
                    rj = bs[j, BS_R]
                    rsum = ri + rj
                    d2 = dx * dx + dy * dy + dz * dz
                    bonded = pair_bonded[p]
                    if bonded == 0 and d2 >= rsum * rsum:
                        typ[k] = 0                     # contact gone: its closing quarter
                        ge[k] = 0.25 * dt * pair_power_call(
                            dx, dy, dz, ri, rj, bs[i, BS_M], bs[j, BS_M],
                            (bs[i, 3], bs[i, 4], bs[i, 5]), (bs[i, 6], bs[i, 7], bs[i, 8]),
                            (bs[j, 3], bs[j, 4], bs[j, 5]), (bs[j, 6], bs[j, 7], bs[j, 8]),
                            law, dt)
                        continue
                    d = math.sqrt(d2)
                    overlap = rsum - d
                    if overlap > mof * min(ri, rj) or d == 0.0:
                        return changes, 0.0, ERR_OVERLAP, i, j
                    # the normal, the centre -> contact point distances, the velocity of j
                    # relative to i at the contact point
                    nx, ny, nz, ai, aj = contact_arms(dx, dy, dz, d, ri, rj, overlap)
                    vrx, vry, vrz = relative_velocity(
                        (bs[i, 3], bs[i, 4], bs[i, 5]), (bs[i, 6], bs[i, 7], bs[i, 8]),
                        (bs[j, 3], bs[j, 4], bs[j, 5]), (bs[j, 6], bs[j, 7], bs[j, 8]),
                        nx, ny, nz, ai, aj)
                    put3(buf, F_NX, k, nx, ny, nz)
                    buf[F_OV * KS + k] = overlap
                    put3(buf, F_VX, k, vrx, vry, vrz)
                    put3(buf, F_SX, k, pair_shear[p, 0], pair_shear[p, 1], pair_shear[p, 2])
                    buf[R_RI * KS + k] = ri
                    buf[R_RJ * KS + k] = rj
                    buf[R_MI * KS + k] = bs[i, BS_M]
                    buf[R_MJ * KS + k] = bs[j, BS_M]
                    buf[F_AI * KS + k] = ai
                    buf[F_AJ * KS + k] = aj
                    buf[F_IM * KS + k] = bs[i, BS_MIM] + bs[j, BS_MIM]
                    if shear_p:
                        buf[F_IR * KS + k] = ai * ai * bs[i, BS_MII] + aj * aj * bs[j, BS_MII]
                    typ[k] = 3 if bonded != 0 else 1
                pair_law_batch(nb_, buf, law, dt)
                for k in range(nb_):
                    t = typ[k]
                    if t == 3 or (t == 1 and buf[O_FLAG * KS + k] != 0.0):
                        p = L[np.uint64(q0 + k)]
                        pair_bonded[p] = law_fallback(k, buf, pair_bonded[p], tenf, shearf,
                                                      shear_limited, dp_mode, dt)
                du_batch(nb_, buf, shear_p, dt)
                for k in range(nb_):
                    p = L[np.uint64(q0 + k)]
                    i = pair_i[p]
                    blk = i // BALL_BLOCK
                    if blk != cur:
                        if cur >= 0:
                            set3(pe, cur, 0, ld, ls, lb)
                        cur = blk
                        ld = 0.0
                        ls = 0.0
                        lb = 0.0
                    t = typ[k]
                    if t == 0:
                        ld += ge[k]
                        set3(pair_shear, p, 0, 0.0, 0.0, 0.0)  # contact gone: history forgotten
                        pair_fn[p] = 0.0
                        gbuf[np.uint64(s0 + ngone)] = p
                        ngone += 1
                        changes += 1
                        continue
                    if t == 2:
                        # a cross pair: computed before, its part for j already scattered
                        while xlist[xp] < p:
                            xp += 1
                        if xbuf[xp, 12] == 0.0:
                            ld += xbuf[xp, 9]          # (gone: its closing quarter)
                            gbuf[np.uint64(s0 + ngone)] = p
                            ngone += 1
                            changes += 1
                            continue
                        alist[np.uint64(s0 + nsurv)] = p
                        nsurv += 1
                        ai = xbuf[xp, 6]
                        sub3(acc, i, 0, xbuf[xp, 0], xbuf[xp, 1], xbuf[xp, 2])
                        sub3(acc, i, 3, ai * xbuf[xp, 3], ai * xbuf[xp, 4], ai * xbuf[xp, 5])
                        acc[i, 6] += xbuf[xp, 8]
                        ld += xbuf[xp, 9]
                        ls += xbuf[xp, 10]
                        lb += xbuf[xp, 11]
                        continue
                    j = pair_j[p]
                    alist[np.uint64(s0 + nsurv)] = p
                    nsurv += 1
                    pair_shear[p, 0] = buf[O_SX * KS + k]
                    pair_shear[p, 1] = buf[O_SY * KS + k]
                    pair_shear[p, 2] = buf[O_SZ * KS + k]
                    if final:
                        pair_fn[p] = buf[O_FN * KS + k]
                    fx, fy, fz = get3(buf, O_FX, k)
                    cx, cy, cz = get3(buf, O_CX, k)
                    ai = buf[F_AI * KS + k]
                    aj = buf[F_AJ * KS + k]
                    add3(acc, j, 0, fx, fy, fz)
                    sub3(acc, i, 0, fx, fy, fz)
                    sub3(acc, i, 3, ai * cx, ai * cy, ai * cz)
                    sub3(acc, j, 3, aj * cx, aj * cy, aj * cz)
                    if final:
                        fm = math.sqrt(fx * fx + fy * fy + fz * fz)
                        acc[i, 6] += fm
                        acc[j, 6] += fm
                    ld += buf[O_DASH * KS + k] - buf[O_DU * KS + k]
                    ls += buf[O_SLIP * KS + k]
                    lb += buf[O_BOND * KS + k]
            lim = pair_i[L[q1]] if q1 < nL else b_hi
            if lim > nxt:
                # ---- walls of the balls nxt <= b < lim (their candidates are contiguous)
                c_hi = bw_ptr[lim]
                for c0 in range(bw_ptr[nxt], c_hi, KB):
                    nw_ = min(c_hi, c0 + KB) - c0
                    for k in range(nw_):
                        c = c0 + k
                        if c + PF_WALL < wc_ball.shape[0]:
                            prefetch(wsh2, wc_ball[c + PF_WALL], 3 * bw_w[c + PF_WALL])
                        b = wc_ball[c]
                        w = bw_w[c]
                        r = radius[b]
                        overlap, nx, ny, nz = wall_contact(
                            wkind[w], wpoint[w, 0], wpoint[w, 1], wpoint[w, 2], wdir[w, 0],
                            wdir[w, 1], wdir[w, 2], wradius[w], wextent[w, 0], wextent[w, 1],
                            bs[b, 0], bs[b, 1], bs[b, 2], r)
                        if overlap <= 0.0:
                            typ[k] = 0
                            ge[k] = 0.0
                            if wout[c, 3] != 0.0:      # it touched at the last step
                                ge[k] = 0.25 * dt * wall_power_call(
                                    overlap, nx, ny, nz, r, (bs[b, 3], bs[b, 4], bs[b, 5]),
                                    (bs[b, 6], bs[b, 7], bs[b, 8]),
                                    (wvel[w, 0], wvel[w, 1], wvel[w, 2]), wk[c, 0], wk[c, 1],
                                    wk[c, 2], wk[c, 3], wfric[w], dp_mode, dt)
                            continue
                        if overlap > mof * r:
                            return changes, 0.0, ERR_OVERLAP, b, -1 - w   # walls: -1 - index
                        typ[k] = 1
                        a = r - 0.5 * overlap
                        buf[F_IM * KS + k] = bs[b, BS_MIM] + (1.0 / wmass[w] if wmass[w] > 0.0
                                                              else 0.0)
                        buf[F_IR * KS + k] = a * a * bs[b, BS_MII]
                        put3(buf, F_NX, k, nx, ny, nz)
                        buf[F_OV * KS + k] = overlap
                        vrx, vry, vrz = wall_relative_velocity(
                            (bs[b, 3], bs[b, 4], bs[b, 5]), (bs[b, 6], bs[b, 7], bs[b, 8]),
                            (wvel[w, 0], wvel[w, 1], wvel[w, 2]), nx, ny, nz, a)
                        put3(buf, F_VX, k, vrx, vry, vrz)
                        put3(buf, F_SX, k, wshear[b, w, 0], wshear[b, w, 1], wshear[b, w, 2])
                        buf[F_KN * KS + k] = wk[c, 0]
                        buf[F_KS * KS + k] = wk[c, 1]
                        buf[F_CN * KS + k] = wk[c, 2]
                        buf[F_CS * KS + k] = wk[c, 3]
                        buf[F_FR * KS + k] = wfric[w]
                        buf[F_AI * KS + k] = a
                    law_batch(nw_, buf, dp_mode, dt)
                    for k in range(nw_):
                        if typ[k] == 1 and buf[O_FLAG * KS + k] != 0.0:
                            law_fallback(k, buf, 0, 0.0, 0.0, False, dp_mode, dt)
                    du_batch(nw_, buf, True, dt)
                    for k in range(nw_):
                        c = c0 + k
                        b = wc_ball[c]
                        w = bw_w[c]
                        blk = b // BALL_BLOCK
                        if blk != cwb:
                            if cwb >= 0:
                                set3(be, cwb, 0, wd, wsl, wb)
                                be[cwb, 3] = ww
                            cwb = blk
                            wd = 0.0
                            wsl = 0.0
                            wb = 0.0
                            ww = 0.0
                        if typ[k] == 0:
                            wd += ge[k]
                            wshear[b, w, 0] = 0.0
                            wshear[b, w, 1] = 0.0
                            wshear[b, w, 2] = 0.0
                            set3(wout, c, 0, 0.0, 0.0, 0.0)
                            wout[c, 3] = 0.0
                            continue
                        wshear[b, w, 0] = buf[O_SX * KS + k]
                        wshear[b, w, 1] = buf[O_SY * KS + k]
                        wshear[b, w, 2] = buf[O_SZ * KS + k]
                        was = wout[c, 3]               # 0: its first step (forces.py)
                        gx, gy, gz = get3(buf, O_FX, k)
                        a = buf[F_AI * KS + k]
                        add3(acc, b, 0, gx, gy, gz)
                        set3(wout, c, 0, gx, gy, gz)
                        wout[c, 3] = buf[O_FN * KS + k]
                        acc[b, 3] -= a * buf[O_CX * KS + k]
                        acc[b, 4] -= a * buf[O_CY * KS + k]
                        acc[b, 5] -= a * buf[O_CZ * KS + k]
                        if final:
                            acc[b, 6] += math.sqrt(gx * gx + gy * gy + gz * gz)
                        e_dash = buf[O_DASH * KS + k]
                        wd += e_dash - buf[O_DU * KS + k]
                        if was == 0.0:
                            wd -= 0.25 * e_dash
                        wsl += buf[O_SLIP * KS + k]
                        wb += buf[O_BOND * KS + k]
                        if wmass[w] <= 0.0:            # a driven wall does work on the balls
                            ww += (gx * wvel[w, 0] + gy * wvel[w, 1] + gz * wvel[w, 2]) * dt
                # ---- law of motion of the balls nxt <= b < lim (as integrate.integrate_balls)
                for bb in range(nxt, lim):
                    b = np.uint64(bb)                  # (unsigned: no wraparound code)
                    blk = bb // BALL_BLOCK
                    # the leading edge of the sweep's window of second balls j
                    lead = bb + nseg[blk, 2]
                    prefetch(bs, lead, 0)
                    prefetch(bs, lead, 8)
                    prefetch(acc, lead, 0)
                    if blk != cmb:
                        if cmb >= 0:
                            set3(be, cmb, 4, e_local, e_grav, e_fixed)
                            bdisp[cmb] = math.sqrt(bd2)
                        cmb = blk
                        e_local = 0.0
                        e_grav = 0.0
                        e_fixed = 0.0
                        bd2 = 0.0
                    fx = acc[b, 0]
                    fy = acc[b, 1]
                    fz = acc[b, 2]
                    tx = acc[b, 3]
                    ty = acc[b, 4]
                    tz = acc[b, 5]
                    mode = bs[b, BS_MODE]
                    if final or mode == 2.0:
                        set3(force, b, 0, fx, fy, fz)
                        set3(torque, b, 0, tx, ty, tz)
                        fmag[b] = acc[b, 6]
                    for c in range(7):
                        acc[b, c] = 0.0
                    if mode == 2.0:
                        continue                       # a pebble: its clump moves it
                    if mode == 1.0:
                        e_fixed -= (fx * bs[b, 3] + fy * bs[b, 4] + fz * bs[b, 5]) * dt
                        e_fixed -= (tx * bs[b, 6] + ty * bs[b, 7] + tz * bs[b, 8]) * dt
                        for k in range(3):
                            bs[b, BS_X + k] += bs[b, BS_V + k] * dt
                    else:
                        m = bs[b, BS_M]
                        inv_m = bs[b, BS_IM]
                        inv_i = bs[b, BS_II]
                        for k in range(3):
                            f = (fx if k == 0 else (fy if k == 1 else fz)) + m * gravity[k]
                            v = bs[b, BS_V + k]
                            f, de = damped(f, v, local_damping, dt)
                            e_local -= de
                            v += f * inv_m * dt
                            e_grav += m * gravity[k] * v * dt
                            bs[b, BS_V + k] = v
                            bs[b, BS_X + k] += v * dt
                            t = tx if k == 0 else (ty if k == 1 else tz)
                            om = bs[b, BS_W + k]
                            t, de = damped(t, om, local_damping, dt)
                            e_local -= de
                            bs[b, BS_W + k] = om + t * inv_i * dt
                        if ecode == 0 and not (math.isfinite(bs[b, 3]) and math.isfinite(bs[b, 4])
                                               and math.isfinite(bs[b, 5])):
                            ecode = ERR_NONFINITE
                            eball = bb
                    ex = bs[b, 0] - pos_ref[b, 0]
                    ey = bs[b, 1] - pos_ref[b, 1]
                    ez = bs[b, 2] - pos_ref[b, 2]
                    d2 = ex * ex + ey * ey + ez * ez
                    if d2 > d2max:
                        d2max = d2
                    if d2 > bd2:
                        bd2 = d2
                nxt = lim
            if q1 >= nL:
                break
            q0 = q1
        if ngone > 0:
            # the separated pairs into the block's ilist segment
            merge_back(ilist, s0, nrem, gbuf, s0, s0 + ngone)
        nseg[blk, 0] = nsurv
        nseg[blk, 1] = nrem + ngone
    if cur >= 0:
        set3(pe, cur, 0, ld, ls, lb)
    if cwb >= 0:
        set3(be, cwb, 0, wd, wsl, wb)
        be[cwb, 3] = ww
    if cmb >= 0:
        set3(be, cmb, 4, e_local, e_grav, e_fixed)
        bdisp[cmb] = math.sqrt(bd2)
    return changes, d2max, ecode, eball, eball
