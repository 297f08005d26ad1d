"""The production DEM cycle: the law and the force sums of ``engine.advance`` (the plain
reference loop over ``forces.pair_forces``, ``forces.wall_forces`` and
``integrate.integrate_balls``), made fast. Same trajectories, bit for bit.

The fast kernels, each module importing only those before it:

- intrinsics.py: LLVM intrinsics (prefetch, cycle counter, atomics, spin-wait hint);
- contact_lists.py: the per-rebuild data, the packed ball rows and the contact lists;
- batches.py: the contact law in vectorized batches (contact.py's two forms of the law);
- sweep.py: one cycle of a range of balls (``range_step``) and the threads' cross pairs;
- serial.py (here): the end of a cycle (``finish_step``: energies, walls, clumps) and
  ``advance_serial``, the cycles on the calling thread;
- parallel.py: the same cycles on numba threads (``advance_parallel``).

Per call: the balls' state is packed into rows (``contact_lists.pack_balls``), the working
state until the end of the call; the contact lists are sorted again where the pair list
or the bonds changed (``contact_lists.classify``); the strain energy is evaluated once,
after the last cycle.

Determinism. Every ball's force, torque and |F| are summed from 0.0 over its pairs in
ascending pair index, then over its walls in wall order: the order of the reference
loop's scatter. Energies are summed per block of ``BALL_BLOCK`` balls (the pairs of the
balls of a block as first index, the walls and the motion of the balls of the block),
then over blocks in order. None of this depends on the thread count: ``advance_serial``
sweeps all balls on one thread (``sweep.range_step`` over [0, N)); ``advance_parallel``
runs the very same code on ranges of balls (parallel.py). So any thread count gives the
same bits (tests/test_bench.py), and the same trajectory as the reference loop; only the
energy sums are associated differently (per block).

``advance_serial`` and ``parallel.advance_parallel`` release the GIL (``nogil``):
separate simulations may run on separate Python threads (benchmarks/corun.py does, to
tell what two threads of one process cost on a machine from what our ranges cost).
"""
import math

import numpy as np
from numba import njit

from .clump import advance_bodies, body_sums, place_listed, place_pebbles
from .contact import ball_ball_stiffness
from .contact_lists import (
    BALL_BLOCK,
    BS_M,
    BS_R,
    BS_V,
    BS_W,
    BS_X,
    block_displacements,
    classify,
    pack_balls,
    unpack_balls,
)
from .forces import ERR_OVERLAP, pair_dashpot_power, wall_dashpot_power
from .integrate import integrate_walls
from .neighbours import displacement2, rebuild_needed
from .rolling import fast_rolling, stored_rolling_energy
from .rows import set3
from .sweep import NX, range_step
from .walls import wall_contact

NEED_NONE = 0
NEED_REBUILD = 1        # some ball moved more than skin/2: full neighbour rebuild
NEED_WALLS = 2          # some wall moved more than skin/2: wall candidates only


@njit(cache=True)
def _place_rows(balls, clumps, sc, idx, d2max):
    """Place the pebbles idx (model arrays and packed rows) and take their displacements
    since the rebuild into bdisp and d2max (returned)."""
    pos, vel, angvel, pos_ref, bs, bdisp = balls.pos, balls.vel, balls.angvel, balls.pos_ref, \
        sc.bs, sc.bdisp
    place_listed(clumps.bpos, clumps.bvel, clumps.bquat, clumps.bangmom, clumps.binertia, pos,
                 vel, angvel, balls.body, balls.offset, idx)
    for q in range(idx.shape[0]):
        i = idx[q]
        for k in range(3):
            bs[i, BS_X + k] = pos[i, k]
            bs[i, BS_V + k] = vel[i, k]
            bs[i, BS_W + k] = angvel[i, k]
        d2 = displacement2(pos, pos_ref, i)
        d2max = max(d2max, d2)
        blk = i // BALL_BLOCK              # (the sweep left the pebbles out)
        bdisp[blk] = max(bdisp[blk], math.sqrt(d2))
    return d2max


@njit(cache=True)
def pebble_start(balls, clumps, sc):
    """At a call's start, per clump (sc.pwork): its position and orientation, and the
    largest displacement since the rebuild and the largest offset of its pebbles out of
    reach (sc.pinact), whose positions are exact now."""
    pwork = sc.pwork
    pwork[:] = 0.0
    for b in range(clumps.bmass.shape[0]):
        for k in range(3):
            pwork[b, k] = clumps.bpos[b, k]
        for k in range(4):
            pwork[b, 3 + k] = clumps.bquat[b, k]
    for q in range(sc.pinact.shape[0]):
        i = sc.pinact[q]
        b = balls.body[i]
        pwork[b, 7] = max(pwork[b, 7], math.sqrt(displacement2(balls.pos, balls.pos_ref, i)))
        o = balls.offset
        pwork[b, 8] = max(pwork[b, 8], math.sqrt(o[i, 0] ** 2 + o[i, 1] ** 2 + o[i, 2] ** 2))


@njit(cache=True)
def _pebbles_stay_near(clumps, pwork, half_skin2):
    """True while no pebble out of reach can have moved half a skin since the rebuild: its
    displacement at the call's start, plus its clump's translation since, plus 2 |dq| times
    its offset (a unit quaternion's change dq turns a vector of length r by at most
    2 |dq| r), with a margin for the placements' rounding."""
    for b in range(clumps.bmass.shape[0]):
        dc = 0.0
        for k in range(3):
            dc += (clumps.bpos[b, k] - pwork[b, k]) ** 2
        dq = 0.0
        for k in range(4):
            dq += (clumps.bquat[b, k] - pwork[b, 3 + k]) ** 2
        bound = (pwork[b, 7] + math.sqrt(dc) + 2.0 * math.sqrt(dq) * pwork[b, 8]) \
            * (1.0 + 1e-9) + 1e-12
        if bound * bound >= half_skin2:
            return False
    return True


@njit(cache=True)
def unpack_state(bs, balls, clumps):
    """A call's end: the packed rows back into the model arrays, and every pebble placed
    from its clump (those out of reach were not, during the call)."""
    unpack_balls(bs, balls.pos, balls.vel, balls.angvel)
    if clumps.bmass.shape[0] > 0:
        place_pebbles(clumps.bpos, clumps.bvel, clumps.bquat, clumps.bangmom, clumps.binertia,
                      balls.pos, balls.vel, balls.angvel, balls.body, balls.offset)


@njit(cache=True)
def finish_step(energy, pe, be, wout, d2max, final, balls, clumps, walls, sc, control):
    """Energies over blocks in block order, the walls' forces and motion,
    the clumps. Returns (NEED_* for the cycle, the largest squared displacement of a ball
    since the last rebuild: d2max, the balls', with the clumps' pebbles). The bundles of
    bundles.py: balls, clumps, walls, sc (Scratch), control.

    The force on a wall is summed every cycle only for a wall with mass (its motion needs
    it); the others' are summed in the last cycle of a call (``final``), as nothing reads
    them before: a serial loop over all wall candidates (a few thousand in W1) saved per
    cycle."""
    (pos, vel, angvel, _force, _torque, fmag, radius, _mass, inertia, fixed, body, _offset,
     pos_ref) = balls
    (wkind, wpoint, wdir, wradius, wextent, wvel, wmass, wactive, wfric, wforce, wshear,
     wrmom) = walls
    (wpoint_ref, iptr, inv, nseg, alist, ilist, flist, fgap, bdisp, nl, bw_ptr, bw_w, wk, wc_ptr,
     wc_idx, wc_ball, bs, acc, lbuf, nwbuf, gbuf, _pact, _pinact, _pwork, _dwt) = sc
    gravity, _local_damping, dt, mof, half_skin2 = control
    pd = 0.0
    ps = 0.0
    pb = 0.0
    for blk in range(pe.shape[0]):
        pd += pe[blk, 0] + pe[blk, 3]
        ps += pe[blk, 1]
        pb += pe[blk, 2]
    t = np.zeros(7)
    for blk in range(be.shape[0]):
        for k in range(7):
            t[k] += be[blk, k]
    energy[2] += pd
    energy[3] += ps
    energy[4] += pb
    energy[2] += t[0]
    energy[3] += t[1]
    energy[4] += t[2]
    energy[6] += t[3]
    energy[5] += t[4]
    energy[7] += t[5]
    energy[8] += t[6]
    for w in range(wkind.shape[0]):
        if not (final or (wmass[w] > 0.0 and wactive[w])):
            continue
        sx = 0.0
        sy = 0.0
        sz = 0.0
        for k in range(wc_ptr[w], wc_ptr[w + 1]):
            c = wc_idx[k]
            sx -= wout[c, 0]
            sy -= wout[c, 1]
            sz -= wout[c, 2]
        set3(wforce, w, 0, sx, sy, sz)
    nbody = clumps.bmass.shape[0]
    d2peb = 0.0                                # the pebbles' largest squared displacement
    if nbody > 0:
        # the pebbles within reach of a contact (sc.pact) give the clumps their forces (the
        # others add exact zeros) and are placed every cycle; the others only once they
        # could have moved half a skin since the rebuild (then all are, and the rebuild is
        # decided on exact displacements as before); every pebble at the call's end
        # (unpack_state): the same bits as placing all of them every cycle
        F, T = body_sums(pos, balls.force, balls.torque, body, clumps.bpos, sc.pact, nbody)
        advance_bodies(F, T, clumps.bpos, clumps.bvel, clumps.bquat, clumps.bangmom,
                       clumps.bmass, clumps.binertia, gravity, control.local_damping, dt,
                       energy)
        d2peb = _place_rows(balls, clumps, sc, sc.pact, d2peb)
        if sc.pinact.shape[0] > 0 and not _pebbles_stay_near(clumps, sc.pwork, half_skin2):
            d2peb = _place_rows(balls, clumps, sc, sc.pinact, d2peb)
    integrate_walls(wpoint, walls.vel, wmass, wactive, wforce, gravity, dt, energy)
    # the sweep's d2max is the other balls': past half a skin, the test of each with its
    # weight (a grain in flight may move farther: neighbours.displacement_weights)
    if d2peb > half_skin2 or (d2max > half_skin2 and rebuild_needed(
            bs, pos_ref, sc.dwt, body, False, half_skin2)):
        return NEED_REBUILD, max(d2max, d2peb)
    d2max = max(d2max, d2peb)
    for w in range(wkind.shape[0]):
        if wactive[w]:
            ex = wpoint[w, 0] - wpoint_ref[w, 0]
            ey = wpoint[w, 1] - wpoint_ref[w, 1]
            ez = wpoint[w, 2] - wpoint_ref[w, 2]
            if ex * ex + ey * ey + ez * ez > half_skin2:
                return NEED_WALLS, d2max
    return NEED_NONE, d2max


@njit(cache=True)
def strain_energy(pairs, radius, law, wout, wc_ball, bw_w, wk, wshear):
    """Energy stored in the linear springs of all contacts (pairs, then walls; bundles.Pairs,
    bundles.LawParams)."""
    pair_i, pair_j, pair_shear, pair_fn, pair_bonded, pair_rmom = pairs
    total = 0.0
    npair = pair_fn.shape[0]
    for b0 in range(0, npair, 1024):
        loc = 0.0
        for p in range(b0, min(npair, b0 + 1024)):
            fn = pair_fn[p]
            s2 = pair_shear[p, 0] ** 2 + pair_shear[p, 1] ** 2 + pair_shear[p, 2] ** 2
            if fn == 0.0 and s2 == 0.0:
                continue
            kn, ks = ball_ball_stiffness(radius[pair_i[p]], radius[pair_j[p]], law.emod,
                                         law.ks_over_kn, law.kn_const, law.ks_const)
            loc += 0.5 * fn * fn / kn + 0.5 * s2 / ks
        total += loc
    loc = 0.0
    for c in range(wc_ball.shape[0]):
        fn = wout[c, 3]
        b = wc_ball[c]
        w = bw_w[c]
        loc += 0.5 * fn * fn / wk[c, 0] + 0.5 * (wshear[b, w, 0] ** 2 + wshear[b, w, 1] ** 2
                                                + wshear[b, w, 2] ** 2) / wk[c, 1]
    return total + loc


@njit(cache=True)
def contacts_dashpot_power(pairs, sc, law, wout, walls, with_walls, dt):
    """The dashpot power of the pairs in contact (alist) and, ``with_walls``, of the wall
    contacts of the last step (wout[:, 3] != 0), at the packed state: a call's opening and
    closing quarters of the dashpot work (forces.py). The bundles of bundles.py: pairs, sc
    (Scratch), law, walls."""
    pair_i, pair_j, pair_shear, pair_fn, pair_bonded, pair_rmom = pairs
    (wpoint_ref, iptr, inv, nseg, alist, ilist, flist, fgap, bdisp, nl, bw_ptr, bw_w, wk, wc_ptr,
     wc_idx, wc_ball, bs, acc, lbuf, nwbuf, gbuf, _pact, _pinact, _pwork, _dwt) = sc
    (wkind, wpoint, wdir, wradius, wextent, wvel, wmass, wactive, wfric, wforce, wshear,
     wrmom) = walls
    total = 0.0
    for blk in range(nseg.shape[0]):
        s0 = iptr[blk * BALL_BLOCK]
        for q in range(nseg[blk, 0]):
            p = alist[s0 + q]
            i = pair_i[p]
            j = pair_j[p]
            total += pair_dashpot_power(
                bs[j, 0] - bs[i, 0], bs[j, 1] - bs[i, 1], bs[j, 2] - bs[i, 2], bs[i, BS_R],
                bs[j, BS_R], bs[i, BS_M], bs[j, BS_M], (bs[i, 3], bs[i, 4], bs[i, 5]),
                (bs[i, 6], bs[i, 7], bs[i, 8]), (bs[j, 3], bs[j, 4], bs[j, 5]),
                (bs[j, 6], bs[j, 7], bs[j, 8]),
                (pair_shear[p, 0], pair_shear[p, 1], pair_shear[p, 2]), pair_bonded[p], law, dt)
    if with_walls:
        for c in range(wc_ball.shape[0]):
            if wout[c, 3] == 0.0:
                continue
            b = wc_ball[c]
            w = bw_w[c]
            r = bs[b, BS_R]
            overlap, nx, ny, nz = wall_contact(
                wkind[w], wpoint[w, 0], wpoint[w, 1], wpoint[w, 2], wdir[w, 0], wdir[w, 1],
                wdir[w, 2], wradius[w], wextent[w, 0], wextent[w, 1], bs[b, 0], bs[b, 1],
                bs[b, 2], r)
            total += wall_dashpot_power(overlap, nx, ny, nz, r, (bs[b, 3], bs[b, 4], bs[b, 5]),
                                        (bs[b, 6], bs[b, 7], bs[b, 8]),
                                        (wvel[w, 0], wvel[w, 1], wvel[w, 2]), wk[c, 0], wk[c, 1],
                                        wk[c, 2], wk[c, 3], wfric[w], law.dp_mode, dt)
    return total


@njit(cache=True)
def close_call(energy, pairs, balls, walls, sc, law, wout, dt):
    """The end of a call of the fast kernels (serial or threaded): the closing quarter of its
    contacts' dashpot work (forces.py) and the energy stored in the springs (and rolling
    springs, rolling.py) at its last state."""
    energy[2] += 0.25 * dt * contacts_dashpot_power(pairs, sc, law, wout, walls, True, dt)
    energy[1] = strain_energy(pairs, balls.radius, law, wout, sc.wc_ball, sc.bw_w, sc.wk,
                              walls.shear)
    if law.rolling:
        energy[1] += stored_rolling_energy(pairs, balls.radius, law, walls.rmom, sc)


@njit(cache=True, inline="always")
def serial_cycle(final, d2now, xlist, xbuf, pe, be, wout, balls, clumps, walls, pairs, sc, law,
                 control, energy, err):
    """One cycle of every ball on the calling thread: range_step over all of them, then
    finish_step (advance_serial, and parallel.advance_parallel's serial cycles). Returns (ok:
    False where an error stopped the cycle, err set; NEED_*, the largest squared
    displacement since the last rebuild)."""
    nb = balls.pos.shape[0]
    if law.rolling:                            # its moments lead the torque sums (rolling.py)
        fast_rolling(pairs, balls, walls, sc, law, control.dt, energy)
    _, d2max, ecode, e1, e2 = range_step(0, nb, nb, final, d2now, xlist, xbuf, pe, be, wout,
                                         balls, walls, pairs, sc, law, control)
    if ecode != 0:
        err[0] = ecode
        err[1] = e1
        err[2] = e2
        if ecode == ERR_OVERLAP:
            return False, NEED_NONE, d2now
    wsum = final or ecode != 0                 # the walls' forces (see finish_step)
    need, d2 = finish_step(energy, pe, be, wout, d2max, wsum, balls, clumps, walls, sc,
                           control)
    return ecode == 0, need, d2


@njit(cache=True, nogil=True)
def advance_serial(n, balls, clumps, walls, pairs, sc, law, control, energy, err):
    """Run up to n cycles on the calling thread; returns (cycles done, NEED_*). The bundles
    of bundles.py: balls, clumps, walls, pairs (uint32 indices), sc (Scratch), law,
    control."""
    (pos, vel, angvel, force, torque, fmag, _radius, _mass, inertia, _fixed, _body, offset,
     pos_ref) = balls
    (wpoint_ref, _iptr, _inv, _nseg, _alist, _ilist, _flist, _fgap, bdisp, nl, bw_ptr, _bw_w, _wk,
     wc_ptr, wc_idx, _wc_ball, bs, _acc, lbuf, nwbuf, gbuf, _pact, _pinact, _pwork, _dwt) = sc
    dt = control.dt
    nb = pos.shape[0]
    nbb = (nb + BALL_BLOCK - 1) // BALL_BLOCK
    sc.acc[:] = 0.0                  # per ball: fx fy fz tx ty tz |F| (one cache line)
    pe = np.zeros((nbb, 4))
    be = np.zeros((nbb, 7))
    pack_balls(pos, vel, angvel, balls.radius, balls.mass, sc.inv, balls.fixed, balls.body, bs)
    pebble_start(balls, clumps, sc)
    xlist = np.zeros(0, np.int64)
    xbuf = np.zeros((0, NX))
    wout = np.zeros((sc.bw_w.shape[0], 4))
    d2now = block_displacements(bs, pos_ref, bdisp)   # (balls may have been moved since)
    if nl[2]:
        classify(pairs.i, pairs.j, pairs.shear, pairs.fn, pairs.bonded, bs, pos_ref, sc.iptr,
                 sc.alist, sc.ilist, sc.flist, sc.fgap, bdisp, sc.nseg)
        nl[2] = 0
    # the call opens its contacts (the walls': at their first step, as wout is 0)
    energy[2] -= 0.25 * dt * contacts_dashpot_power(pairs, sc, law, wout, walls, False, dt)
    done = 0
    need = NEED_NONE
    for s in range(n):
        ok, need, d2now = serial_cycle(s == n - 1, d2now, xlist, xbuf, pe, be, wout, balls,
                                       clumps, walls, pairs, sc, law, control, energy, err)
        if not ok:
            unpack_state(bs, balls, clumps)
            return s, NEED_NONE
        done = s + 1
        if need != NEED_NONE:
            break
    if done > 0:
        close_call(energy, pairs, balls, walls, sc, law, wout, dt)   # ... and closes them
    unpack_state(bs, balls, clumps)
    return done, need
