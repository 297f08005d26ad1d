"""Force loops: every ball-ball (and ball-pebble) contact of the Verlet list, then every
ball-wall contact, with the law of ``contact.py``. Serial loops in a fixed order, so the
force sums, and hence trajectories, are bit-reproducible.

Results: ``force``/``torque`` per ball, ``fmag`` (sum of contact-force magnitudes, for the
unbalanced-force ratio), ``wforce`` (force of the balls on each wall), the stored contact
state (shear force, linear normal force, bond flag) and the energy terms. An overlap beyond
``max_overlap_fraction`` of the smaller radius sets ``err`` = (1, ball i, ball j) and stops.

Dashpot work. A dashpot force F_d(t_n) changes the velocities from t_n - dt/2 to
t_n + dt/2 as an impulse, whose work is F_d . (u_- + u_+)/2 dt (u the relative velocity at
the contact); the loops have u_- only, and F_d . u_- dt alone is first order, its error
concentrated where the dashpot switches on and off (~ 1 / steps per contact). With a
constant c, F_d = -c u_- and the difference telescopes over a contact's steps (per
direction, cn and cs): sum c u_- . du dt/2 = c dt/4 (|u_last|^2 - |u_first|^2 - sum |du|^2),
du = u_+ - u_-. So the work is booked as F_d . u_- dt - c dt/4 |du|^2 each step, du the
change its own force makes (``dashpot_du_term``: exact for an isolated contact, second
order in a packing), less a quarter of F_d . u_- dt at a contact's first step, plus a
quarter of the dashpot power P = -F_d . u at the step that finds it gone
(``pair_dashpot_power``, ``wall_dashpot_power``): second order, without the velocities
after the step, which the loops over contacts do not have. A call opens the contacts active
at its start and closes those active at its end the same way (``ran``, ``wfn``: the law ran
for it at the last step). Second order for a constant dashpot (dp_mode 0, the engine's
default); a dashpot that switches within a contact (dp_mode 1 - 3, bond breakage) leaves a
first-order term at the switch.
"""
import math

from numba import njit

from .contact import (
    contact_arms,
    dashpot_power,
    linear_cbond,
    normal_cross,
    pair_constants,
    relative_velocity,
    spring_energy,
    total_force,
    wall_constants,
    wall_relative_velocity,
)
from .rows import add3, pair_offset, set3, sub3
from .walls import wall_contact

ERR_OVERLAP = 1
ERR_NONFINITE = 2


@njit(cache=True, inline="always")
def pair_dashpot_power(dx, dy, dz, ri, rj, mi, mj, vi, wi, vj, wj, fs, bonded, law, dt):
    """-F_d . u of the law at a ball pair's state (j - i = d; velocities vi, vj and spins
    wi, wj, the stored shear force fs: 3-tuples; the bond flag), touching or not: the
    dashpot's power at a contact's first or last step (module docstring). law: the
    bundles.LawParams."""
    fsx, fsy, fsz = fs
    d = math.sqrt(dx * dx + dy * dy + dz * dz)
    if d == 0.0:
        return 0.0
    overlap = ri + rj - d
    nx, ny, nz, ai, aj = contact_arms(dx, dy, dz, d, ri, rj, overlap)
    vrx, vry, vrz = relative_velocity(vi, wi, vj, wj, nx, ny, nz, ai, aj)
    kn, ks, cn, cs = pair_constants(ri, rj, mi, mj, law)
    r = linear_cbond(nx, ny, nz, overlap, vrx, vry, vrz, fsx, fsy, fsz, bonded, kn, ks, cn,
                     cs, law.fric, law.dp_mode, (law.tenf, law.shearf, law.shear_limited), dt)
    return dashpot_power(nx, ny, nz, vrx, vry, vrz, r[4], r[5], r[6], r[7])


@njit(cache=True, inline="always")
def dashpot_du_term(fx, fy, fz, nx, ny, nz, im, ir, cn, cs, dt):
    """c dt/4 |du|^2 (normal and shear parts), du = dt (F_n im + F_t (im + ir)) the change
    of the contact's relative velocity its own force F makes (im: the two inverse masses,
    ir: a^2 / I of the two, 0 for a fixed ball): the telescoped dashpot work's second-order
    remainder (module docstring), exact for a contact alone."""
    fnn = fx * nx + fy * ny + fz * nz
    tx = fx - fnn * nx
    ty = fy - fnn * ny
    tz = fz - fnn * nz
    dun = dt * fnn * im
    dut = dt * (im + ir)
    return 0.25 * dt * (cn * dun * dun + cs * dut * dut * (tx * tx + ty * ty + tz * tz))


@njit(cache=True, inline="always")
def wall_dashpot_power(overlap, nx, ny, nz, r, v, w, wv, kn, ks, cn, cs, fric, dp_mode, dt):
    """-F_d . u of the law at a ball-wall state, touching or not (as pair_dashpot_power;
    the ball's velocity v and spin w, the wall's velocity wv: 3-tuples)."""
    a = r - 0.5 * overlap
    vrx, vry, vrz = wall_relative_velocity(v, w, wv, nx, ny, nz, a)
    q = linear_cbond(nx, ny, nz, overlap, vrx, vry, vrz, 0.0, 0.0, 0.0, 0, kn, ks, cn, cs,
                     fric, dp_mode, (0.0, 0.0, False), dt)
    return dashpot_power(nx, ny, nz, vrx, vry, vrz, q[4], q[5], q[6], q[7])


@njit(cache=True)
def pairs_dashpot_power(pairs, sel, balls, law, dt):
    """The sum of pair_dashpot_power over the pairs p with sel[p] != 0, at their state
    (bundles.Pairs, bundles.Balls)."""
    pair_i, pair_j, pair_shear, pair_fn, pair_bonded, pair_rmom = pairs
    (pos, vel, angvel, force, torque, fmag, radius, mass, inertia, fixed, body, offset,
     pos_ref) = balls
    total = 0.0
    for p in range(pair_i.shape[0]):
        if sel[p] == 0:
            continue
        i = pair_i[p]
        j = pair_j[p]
        total += pair_dashpot_power(
            pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1], pos[j, 2] - pos[i, 2], radius[i],
            radius[j], mass[i], mass[j], (vel[i, 0], vel[i, 1], vel[i, 2]),
            (angvel[i, 0], angvel[i, 1], angvel[i, 2]), (vel[j, 0], vel[j, 1], vel[j, 2]),
            (angvel[j, 0], angvel[j, 1], angvel[j, 2]),
            (pair_shear[p, 0], pair_shear[p, 1], pair_shear[p, 2]), pair_bonded[p], law, dt)
    return total


@njit(cache=True)
def walls_dashpot_power(wfn, walls, balls, law, dt):
    """The sum of wall_dashpot_power over the ball-wall contacts with wfn != 0
    (bundles.Walls, bundles.Balls)."""
    (wkind, wpoint, wdir, wradius, wextent, wvel, wmass, wactive, wfric, wforce, wshear,
     wrmom) = walls
    (pos, vel, angvel, force, torque, fmag, radius, mass, inertia, fixed, body, offset,
     pos_ref) = balls
    total = 0.0
    for w in range(wkind.shape[0]):
        if not wactive[w]:
            continue
        for i in range(pos.shape[0]):
            if wfn[i, w] == 0.0:
                continue
            r = radius[i]
            overlap, nx, ny, nz = wall_contact(
                wkind[w], wpoint[w, 0], wpoint[w, 1], wpoint[w, 2], wdir[w, 0], wdir[w, 1],
                wdir[w, 2], wradius[w], wextent[w, 0], wextent[w, 1], pos[i, 0], pos[i, 1],
                pos[i, 2], r)
            kn, ks, cn, cs = wall_constants(r, mass[i], wmass[w], law)
            total += wall_dashpot_power(overlap, nx, ny, nz, r,
                                        (vel[i, 0], vel[i, 1], vel[i, 2]),
                                        (angvel[i, 0], angvel[i, 1], angvel[i, 2]),
                                        (wvel[w, 0], wvel[w, 1], wvel[w, 2]), kn, ks, cn, cs,
                                        wfric[w], law.dp_mode, dt)
    return total


@njit(cache=True, inline="always")
def pair_law(p, pairs, n, overlap, vr, bonded, k, law, dt):
    """contact.linear_cbond of pair p (bundles.Pairs) from its stored shear force, its new
    state (shear force, linear normal force, bond flag) stored back; returns (fn, fs, fd:
    normal and shear parts, slip and bond energies). n, vr: the normal and the relative
    velocity (3-tuples), k: (kn, ks, cn, cs), law: the bundles.LawParams."""
    nx, ny, nz = n
    vrx, vry, vrz = vr
    kn, ks, cn, cs = k
    shear = pairs.shear
    fn, fsx, fsy, fsz, fdn, fdx, fdy, fdz, bnew, d_slip, d_bond = linear_cbond(
        nx, ny, nz, overlap, vrx, vry, vrz, shear[p, 0], shear[p, 1], shear[p, 2], bonded, kn,
        ks, cn, cs, law.fric, law.dp_mode, (law.tenf, law.shearf, law.shear_limited), dt)
    set3(shear, p, 0, fsx, fsy, fsz)
    pairs.fn[p] = fn
    pairs.bonded[p] = bnew
    return fn, fsx, fsy, fsz, fdn, fdx, fdy, fdz, d_slip, d_bond


@njit(cache=True)
def pair_forces(pairs, balls, ran, law, dt, max_overlap_fraction, energy, err):
    """Every pair of the Verlet list (bundles.Pairs) on the balls (bundles.Balls), with the
    law of ``law`` (bundles.LawParams). ran[p]: 1 where the law ran for pair p at the last
    step (the dashpot work's first and last steps of a contact, module docstring)."""
    pair_i, pair_j, pair_shear, pair_fn, pair_bonded, pair_rmom = pairs
    (pos, vel, angvel, force, torque, fmag, radius, mass, inertia, fixed, body, offset,
     pos_ref) = balls
    strain = dash = slip = brk = 0.0                # J: the energy terms of the call
    for p in range(pair_i.shape[0]):
        i, j = pair_i[p], pair_j[p]
        dx, dy, dz, d2 = pair_offset(pos, i, j)
        ri, rj = radius[i], radius[j]
        rsum = ri + rj
        bonded = pair_bonded[p]
        if bonded == 0 and d2 >= rsum * rsum:
            if ran[p]:                             # its last step was the one before
                dash += 0.25 * dt * pair_dashpot_power(
                    dx, dy, dz, ri, rj, mass[i], mass[j], (vel[i, 0], vel[i, 1], vel[i, 2]),
                    (angvel[i, 0], angvel[i, 1], angvel[i, 2]),
                    (vel[j, 0], vel[j, 1], vel[j, 2]),
                    (angvel[j, 0], angvel[j, 1], angvel[j, 2]), (0.0, 0.0, 0.0), 0, law, dt)
                ran[p] = 0
            set3(pair_shear, p, 0, 0.0, 0.0, 0.0)  # contact gone: history forgotten
            pair_fn[p] = 0.0
            continue
        d = math.sqrt(d2)
        overlap = rsum - d
        if overlap > max_overlap_fraction * min(ri, rj) or d == 0.0:
            err[0] = ERR_OVERLAP
            err[1] = i
            err[2] = j
            return
        nx, ny, nz, ai, aj = contact_arms(dx, dy, dz, d, ri, rj, overlap)
        # velocity of j relative to i at the contact point
        vrx, vry, vrz = relative_velocity(
            (vel[i, 0], vel[i, 1], vel[i, 2]), (angvel[i, 0], angvel[i, 1], angvel[i, 2]),
            (vel[j, 0], vel[j, 1], vel[j, 2]), (angvel[j, 0], angvel[j, 1], angvel[j, 2]),
            nx, ny, nz, ai, aj)
        kn, ks, cn, cs = pair_constants(ri, rj, mass[i], mass[j], law)
        fn, fsx, fsy, fsz, fdn, fdx, fdy, fdz, d_slip, d_bond = pair_law(
            p, pairs, (nx, ny, nz), overlap, (vrx, vry, vrz), bonded, (kn, ks, cn, cs), law, dt)
        fx, fy, fz = total_force(nx, ny, nz, fn, fsx, fsy, fsz, fdn, fdx, fdy, fdz)
        add3(force, j, 0, fx, fy, fz)
        sub3(force, i, 0, fx, fy, fz)
        cx, cy, cz = normal_cross(nx, ny, nz, fx, fy, fz)
        sub3(torque, i, 0, ai * cx, ai * cy, ai * cz)
        sub3(torque, j, 0, aj * cx, aj * cy, aj * cz)
        fm = math.sqrt(fx * fx + fy * fy + fz * fz)
        fmag[i] += fm
        fmag[j] += fm
        strain += spring_energy(fn, fsx, fsy, fsz, kn, ks)
        e_dash = dashpot_power(nx, ny, nz, vrx, vry, vrz, fdn, fdx, fdy, fdz) * dt
        im = (0.0 if fixed[i] else 1.0 / mass[i]) + (0.0 if fixed[j] else 1.0 / mass[j])
        ir = ((0.0 if fixed[i] else ai * ai / inertia[i])
              + (0.0 if fixed[j] else aj * aj / inertia[j]))
        dash += e_dash - dashpot_du_term(fx, fy, fz, nx, ny, nz, im, ir, cn, cs, dt)
        if not ran[p]:                             # its first step
            dash -= 0.25 * e_dash
            ran[p] = 1
        slip += d_slip
        brk += d_bond
    energy[1] += strain
    energy[2] += dash
    energy[3] += slip
    energy[4] += brk


@njit(cache=True)
def wall_forces(walls, balls, wfn, law, dt, max_overlap_fraction, energy, err):
    """Every ball against every active wall (bundles.Walls, bundles.Balls, the law of
    bundles.LawParams). wfn[i, w]: the linear normal force of ball i on wall w at the last
    step, 0 when apart (the dashpot work's first and last steps of a contact, module
    docstring)."""
    (wkind, wpoint, wdir, wradius, wextent, wvel, wmass, wactive, wfric, wforce, wshear,
     wrmom) = walls
    (pos, vel, angvel, force, torque, fmag, radius, mass, inertia, fixed, body, offset,
     pos_ref) = balls
    strain = dash = slip = brk = work = 0.0         # J: the energy terms of the call
    for w in range(wkind.shape[0]):
        if not wactive[w]:
            continue
        for i in range(pos.shape[0]):
            r = radius[i]
            overlap, nx, ny, nz = wall_contact(
                wkind[w], wpoint[w, 0], wpoint[w, 1], wpoint[w, 2], wdir[w, 0], wdir[w, 1],
                wdir[w, 2], wradius[w], wextent[w, 0], wextent[w, 1], pos[i, 0], pos[i, 1],
                pos[i, 2], r)
            if overlap <= 0.0:
                if wfn[i, w] != 0.0:               # its last step was the one before
                    kn, ks, cn, cs = wall_constants(r, mass[i], wmass[w], law)
                    dash += 0.25 * dt * wall_dashpot_power(
                        overlap, nx, ny, nz, r, (vel[i, 0], vel[i, 1], vel[i, 2]),
                        (angvel[i, 0], angvel[i, 1], angvel[i, 2]),
                        (wvel[w, 0], wvel[w, 1], wvel[w, 2]), kn, ks, cn, cs, wfric[w],
                        law.dp_mode, dt)
                    wfn[i, w] = 0.0
                wshear[i, w, 0] = 0.0
                wshear[i, w, 1] = 0.0
                wshear[i, w, 2] = 0.0
                continue
            if overlap > max_overlap_fraction * r:
                err[0] = ERR_OVERLAP
                err[1] = i
                err[2] = -1 - w                    # walls reported as -1 - wall index
                return
            a = r - 0.5 * overlap
            vrx, vry, vrz = wall_relative_velocity(
                (vel[i, 0], vel[i, 1], vel[i, 2]), (angvel[i, 0], angvel[i, 1], angvel[i, 2]),
                (wvel[w, 0], wvel[w, 1], wvel[w, 2]), nx, ny, nz, a)
            kn, ks, cn, cs = wall_constants(r, mass[i], wmass[w], law)
            fn, fsx, fsy, fsz, fdn, fdx, fdy, fdz, bnew, d_slip, d_bond = linear_cbond(
                nx, ny, nz, overlap, vrx, vry, vrz, wshear[i, w, 0], wshear[i, w, 1],
                wshear[i, w, 2], 0, kn, ks, cn, cs, wfric[w], law.dp_mode, (0.0, 0.0, False), dt)
            wshear[i, w, 0] = fsx
            wshear[i, w, 1] = fsy
            wshear[i, w, 2] = fsz
            fx, fy, fz = total_force(nx, ny, nz, fn, fsx, fsy, fsz, fdn, fdx, fdy, fdz)
            add3(force, i, 0, fx, fy, fz)
            sub3(wforce, w, 0, fx, fy, fz)
            cx, cy, cz = normal_cross(nx, ny, nz, fx, fy, fz)
            sub3(torque, i, 0, a * cx, a * cy, a * cz)
            fmag[i] += math.sqrt(fx * fx + fy * fy + fz * fz)
            strain += spring_energy(fn, fsx, fsy, fsz, kn, ks)
            e_dash = dashpot_power(nx, ny, nz, vrx, vry, vrz, fdn, fdx, fdy, fdz) * dt
            im = ((0.0 if fixed[i] else 1.0 / mass[i])
                  + (1.0 / wmass[w] if wmass[w] > 0.0 else 0.0))
            ir = 0.0 if fixed[i] else a * a / inertia[i]
            dash += e_dash - dashpot_du_term(fx, fy, fz, nx, ny, nz, im, ir, cn, cs, dt)
            if wfn[i, w] == 0.0:                   # its first step
                dash -= 0.25 * e_dash
            wfn[i, w] = fn
            slip += d_slip
            brk += d_bond
            if wmass[w] <= 0.0:                    # a driven wall does work on the balls
                work += (fx * wvel[w, 0] + fy * wvel[w, 1] + fz * wvel[w, 2]) * dt
    energy[1] += strain
    energy[2] += dash
    energy[3] += slip
    energy[4] += brk
    energy[6] += work
