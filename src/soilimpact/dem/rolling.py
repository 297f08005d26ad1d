"""Rolling resistance over all contacts: the pass of one cycle (``contact.rolling_resistance``,
PFC's ``rrlinear``), in the reference loop (``reference_rolling``, engine.advance) and in
the fast kernels (``fast_rolling``, serial.serial_cycle and parallel.py's cycles).

A contact's rolling moment depends on the state at the start of the cycle only (positions,
spins, its stored moment), not on the force law's results, so it has a pass of its own
before the force loops, and its moments lead each ball's torque sum: the pairs in pair
order, then the walls in wall order, added to 0.0 (balls.torque in the reference loop; the
sums ``acc`` that the sweep then adds to in the fast kernels, in the order of the
reference's). The same code on the same operands in the same order: the same bits on
every path (tests/dem/test_rolling_resistance.py). With rr_fric = 0 (LawParams.rolling
False) no pass runs and no array of it is read: every other bit is that of the engine
without it. Every ball-ball, ball-pebble and ball-wall contact carries it (a pebble's
moment goes to its clump with its torque).

The pass is serial: in the threaded kernels it runs on the thread that opens a cycle (the
rolling case is not the one the threads are tuned for).

Energies: the rolling springs' |M|^2 / 2 k_r is stored energy (E_STRAIN), the excess over
the moment limit is dissipated as slip (E_SLIP), the moment of a contact that stops being
compressed is released (E_BOND, as the unbonded shear force's). A pair that separates
forgets its moment unbooked, as its shear force (the limit rr_fric Rbar Fn has brought it
near zero by then).

Time step: k_r = ks Rbar^2 adds at most the shear spring's ks a^2 to a ball's rotational
stiffness (ball-wall: Rbar = a = R; ball-ball: Rbar ~ R / 2), so it lowers the rotational
stability bound sqrt(I / k) by at most sqrt(2); the engine's step (at most that bound,
``dem.timestep_safety`` <= 1, where leapfrog is stable to twice it) stays stable, so
``integrate.stiffness_timestep`` leaves it out.
"""
import math

from numba import njit

from .contact import (
    ball_ball_stiffness,
    ball_wall_stiffness,
    contact_arms,
    rolling_energy,
    rolling_resistance,
)
from .contact_lists import BS_W
from .energy import E_BOND, E_SLIP, E_STRAIN
from .rows import pair_offset
from .walls import wall_contact


@njit(cache=True, inline="always")
def pair_rolling_stiffness(ri, rj, law):
    """(kn, k_r, Rbar) of a ball pair: Rbar = 1 / (1/ri + 1/rj), k_r = ks Rbar^2."""
    kn, ks = ball_ball_stiffness(ri, rj, law.emod, law.ks_over_kn, law.kn_const, law.ks_const)
    rbar = ri * rj / (ri + rj)
    return kn, ks * rbar * rbar, rbar


@njit(cache=True)
def pairs_rolling(pair_i, pair_j, rmom, x, w, w0, radius, law, dt, tq, t0):
    """The rolling moments of every pair (positions x[:, 0:3], spins w[:, w0:w0 + 3], the
    moments' history rmom), +M added to tq[j, t0:t0 + 3] and -M to tq[i, ...] in pair order.
    Returns (stored, slip, released) energies (J)."""
    rr_fric = law.rr_fric
    stored = slip = rel = 0.0                       # J: the energy terms of the pass
    for p in range(pair_i.shape[0]):
        i, j = pair_i[p], pair_j[p]
        dx, dy, dz, d2 = pair_offset(x, i, j)
        ri, rj = radius[i], radius[j]
        rsum = ri + rj
        if d2 >= rsum * rsum or d2 == 0.0:          # apart (d = 0: the force loop's error)
            rmom[p, 0] = 0.0
            rmom[p, 1] = 0.0
            rmom[p, 2] = 0.0
            continue
        d = math.sqrt(d2)
        overlap = rsum - d
        nx, ny, nz, _, _ = contact_arms(dx, dy, dz, d, ri, rj, overlap)
        kn, kr, rbar = pair_rolling_stiffness(ri, rj, law)
        mx, my, mz, d_slip, d_rel = rolling_resistance(
            nx, ny, nz, w[j, w0] - w[i, w0], w[j, w0 + 1] - w[i, w0 + 1],
            w[j, w0 + 2] - w[i, w0 + 2], rmom[p, 0], rmom[p, 1], rmom[p, 2], kn * overlap, kr,
            rr_fric, rbar, dt)
        rmom[p, 0] = mx
        rmom[p, 1] = my
        rmom[p, 2] = mz
        tq[j, t0] += mx
        tq[j, t0 + 1] += my
        tq[j, t0 + 2] += mz
        tq[i, t0] -= mx
        tq[i, t0 + 1] -= my
        tq[i, t0 + 2] -= mz
        stored += rolling_energy(mx, my, mz, kr)
        slip += d_slip
        rel += d_rel
    return stored, slip, rel


@njit(cache=True, inline="always")
def wall_rolling(rm, b, wl, overlap, nx, ny, nz, w, w0, kn, ks, r, rr_fric, dt, tq, t0):
    """The rolling moment of ball b on wall wl (history rm[b, wl], n from the wall to the
    ball, the wall's spin 0; ball-wall Rbar = r), +M added to tq[b, t0:t0 + 3]. Returns
    (stored, slip, released) energies (J)."""
    if overlap <= 0.0:
        rm[b, wl, 0] = 0.0
        rm[b, wl, 1] = 0.0
        rm[b, wl, 2] = 0.0
        return 0.0, 0.0, 0.0
    kr = ks * r * r
    mx, my, mz, d_slip, d_rel = rolling_resistance(
        nx, ny, nz, w[b, w0], w[b, w0 + 1], w[b, w0 + 2], rm[b, wl, 0], rm[b, wl, 1],
        rm[b, wl, 2], kn * overlap, kr, rr_fric, r, dt)
    rm[b, wl, 0] = mx
    rm[b, wl, 1] = my
    rm[b, wl, 2] = mz
    tq[b, t0] += mx
    tq[b, t0 + 1] += my
    tq[b, t0 + 2] += mz
    return rolling_energy(mx, my, mz, kr), d_slip, d_rel


@njit(cache=True)
def reference_rolling(pairs, balls, walls, law, dt, energy):
    """The pass of one cycle of the reference loop: into balls.torque (zeroed before), every
    pair, then every ball against every active wall (as forces.wall_forces); the energies
    booked (module docstring). The bundles of bundles.py."""
    (pos, vel, angvel, force, torque, fmag, radius, mass, inertia, fixed, body, offset,
     pos_ref) = balls
    stored, slip, rel = pairs_rolling(pairs.i, pairs.j, pairs.rmom, pos, angvel, 0, radius,
                                      law, dt, torque, 0)
    wkind, wpoint, wdir, wradius, wextent, wvel, wmass, wactive, wfric, wforce, wshear, rm = walls
    for wl in range(wkind.shape[0]):
        if not walls.active[wl]:
            continue
        for b in range(pos.shape[0]):
            r = radius[b]
            overlap, nx, ny, nz = wall_contact(
                wkind[wl], wpoint[wl, 0], wpoint[wl, 1], wpoint[wl, 2], wdir[wl, 0],
                wdir[wl, 1], wdir[wl, 2], wradius[wl], wextent[wl, 0], wextent[wl, 1],
                pos[b, 0], pos[b, 1], pos[b, 2], r)
            kn, ks = ball_wall_stiffness(r, law.emod, law.ks_over_kn, law.kn_const,
                                         law.ks_const)
            e0, e1, e2 = wall_rolling(rm, b, wl, overlap, nx, ny, nz, angvel, 0, kn, ks, r,
                                      law.rr_fric, dt, torque, 0)
            stored += e0
            slip += e1
            rel += e2
    energy[E_STRAIN] += stored
    energy[E_SLIP] += slip
    energy[E_BOND] += rel


@njit(cache=True)
def fast_rolling(pairs, balls, walls, sc, law, dt, energy):
    """The pass of one cycle of the fast kernels, at the packed state (sc.bs) into the sums
    sc.acc (all 0.0 at the start of a cycle): every pair, then the wall candidates in
    ascending order (ascending ball, then wall: each ball's walls in wall order, as the
    reference's). Their stiffnesses are the candidates' (sc.wk, contact_lists.prepare_walls:
    the reference's expressions); the others cannot touch and hold no moment
    (engine.Simulation._prepare_walls). Slip and released energies booked; the stored one
    is evaluated at the end of a call (``stored_rolling_energy``)."""
    (wpoint_ref, iptr, inv, nseg, alist, ilist, flist, fgap, bdisp, nl, bw_ptr, bw_w, wk, wc_ptr,
     wc_idx, wc_ball, bs, acc, lbuf, nwbuf, gbuf, _pact, _pinact, _pwork, _dwt) = sc
    radius = balls.radius
    _, slip, rel = pairs_rolling(pairs.i, pairs.j, pairs.rmom, bs, bs, BS_W, radius, law, dt,
                                 acc, 3)
    wkind, wpoint, wdir, wradius, wextent, wvel, wmass, wactive, wfric, wforce, wshear, rm = walls
    for c in range(wc_ball.shape[0]):
        b = wc_ball[c]
        wl = bw_w[c]
        r = radius[b]
        overlap, nx, ny, nz = wall_contact(
            wkind[wl], wpoint[wl, 0], wpoint[wl, 1], wpoint[wl, 2], wdir[wl, 0], wdir[wl, 1],
            wdir[wl, 2], wradius[wl], wextent[wl, 0], wextent[wl, 1], bs[b, 0], bs[b, 1],
            bs[b, 2], r)
        _, e1, e2 = wall_rolling(rm, b, wl, overlap, nx, ny, nz, bs, BS_W, wk[c, 0], wk[c, 1],
                                 r, law.rr_fric, dt, acc, 3)
        slip += e1
        rel += e2
    energy[E_SLIP] += slip
    energy[E_BOND] += rel


@njit(cache=True)
def stored_rolling_energy(pairs, radius, law, wrm, sc):
    """Energy stored in the rolling springs of all contacts (the pairs' moments, then the
    wall candidates'): the fast kernels' part of E_STRAIN at the end of a call."""
    pair_i, pair_j, pair_shear, pair_fn, pair_bonded, rmom = pairs
    total = 0.0
    for p in range(rmom.shape[0]):
        if rmom[p, 0] == 0.0 and rmom[p, 1] == 0.0 and rmom[p, 2] == 0.0:
            continue
        _, kr, _ = pair_rolling_stiffness(radius[pair_i[p]], radius[pair_j[p]], law)
        total += rolling_energy(rmom[p, 0], rmom[p, 1], rmom[p, 2], kr)
    (wpoint_ref, iptr, inv, nseg, alist, ilist, flist, fgap, bdisp, nl, bw_ptr, bw_w, wk, wc_ptr,
     wc_idx, wc_ball, bs, acc, lbuf, nwbuf, gbuf, _pact, _pinact, _pwork, _dwt) = sc
    for c in range(wc_ball.shape[0]):
        b = wc_ball[c]
        wl = bw_w[c]
        r = radius[b]
        total += rolling_energy(wrm[b, wl, 0], wrm[b, wl, 1], wrm[b, wl, 2], wk[c, 1] * r * r)
    return total
