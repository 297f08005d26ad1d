"""Force loops: every ball-ball (and ball-pebble) contact of the Verlet list, then every
ball-wall contact, with the law of ``contact.py``. Serial loops in a fixed order, so the
force sums, and hence trajectories, are bit-reproducible.

Results: ``force``/``torque`` per ball, ``fmag`` (sum of contact-force magnitudes, for the
unbalanced-force ratio), ``wforce`` (force of the balls on each wall), the stored contact
state (shear force, linear normal force, bond flag) and the energy terms. An overlap beyond
``max_overlap_fraction`` of the smaller radius sets ``err`` = (1, ball i, ball j) and stops.
"""
import math

from numba import njit

from .contact import (ball_ball_stiffness, ball_wall_stiffness, dashpot_coefficients,
                      linear_cbond)
from .walls import wall_contact

ERR_OVERLAP = 1
ERR_NONFINITE = 2


@njit(cache=True)
def pair_forces(pair_i, pair_j, pair_shear, pair_fn, pair_bonded, pos, vel, angvel, radius,
                mass, force, torque, fmag, emod, ks_over_kn, fric, beta_n, beta_s, dp_mode,
                tenf, shearf, shear_limited, kn_const, ks_const, gamma_n, dt,
                max_overlap_fraction, energy, err):
    strain = 0.0
    dash = 0.0
    slip = 0.0
    brk = 0.0
    for p in range(pair_i.shape[0]):
        i = pair_i[p]
        j = pair_j[p]
        dx = pos[j, 0] - pos[i, 0]
        dy = pos[j, 1] - pos[i, 1]
        dz = pos[j, 2] - pos[i, 2]
        ri = radius[i]
        rj = radius[j]
        rsum = ri + rj
        d2 = dx * dx + dy * dy + dz * dz
        bonded = pair_bonded[p]
        if bonded == 0 and d2 >= rsum * rsum:
            pair_shear[p, 0] = 0.0                 # contact gone: history forgotten
            pair_shear[p, 1] = 0.0
            pair_shear[p, 2] = 0.0
            pair_fn[p] = 0.0
            continue
        d = math.sqrt(d2)
        overlap = rsum - d
        if overlap > max_overlap_fraction * min(ri, rj) or d == 0.0:
            err[0] = ERR_OVERLAP
            err[1] = i
            err[2] = j
            return
        nx = dx / d
        ny = dy / d
        nz = dz / d
        ai = ri - 0.5 * overlap                    # centre -> contact point distances
        aj = rj - 0.5 * overlap
        # velocity of j relative to i at the contact point
        vix = vel[i, 0] + ai * (angvel[i, 1] * nz - angvel[i, 2] * ny)
        viy = vel[i, 1] + ai * (angvel[i, 2] * nx - angvel[i, 0] * nz)
        viz = vel[i, 2] + ai * (angvel[i, 0] * ny - angvel[i, 1] * nx)
        vjx = vel[j, 0] - aj * (angvel[j, 1] * nz - angvel[j, 2] * ny)
        vjy = vel[j, 1] - aj * (angvel[j, 2] * nx - angvel[j, 0] * nz)
        vjz = vel[j, 2] - aj * (angvel[j, 0] * ny - angvel[j, 1] * nx)
        vrx = vjx - vix
        vry = vjy - viy
        vrz = vjz - viz
        kn, ks = ball_ball_stiffness(ri, rj, emod, ks_over_kn, kn_const, ks_const)
        mc = mass[i] * mass[j] / (mass[i] + mass[j])
        cn, cs = dashpot_coefficients(mc, kn, ks, beta_n, beta_s, gamma_n)
        fn, fsx, fsy, fsz, fdn, fdx, fdy, fdz, bnew, d_slip, d_bond = linear_cbond(
            nx, ny, nz, overlap, vrx, vry, vrz, pair_shear[p, 0], pair_shear[p, 1],
            pair_shear[p, 2], bonded, kn, ks, cn, cs, fric, dp_mode, tenf, shearf,
            shear_limited, dt)
        pair_shear[p, 0] = fsx
        pair_shear[p, 1] = fsy
        pair_shear[p, 2] = fsz
        pair_fn[p] = fn
        pair_bonded[p] = bnew
        fx = (fn + fdn) * nx + fsx + fdx
        fy = (fn + fdn) * ny + fsy + fdy
        fz = (fn + fdn) * nz + fsz + fdz
        force[j, 0] += fx
        force[j, 1] += fy
        force[j, 2] += fz
        force[i, 0] -= fx
        force[i, 1] -= fy
        force[i, 2] -= fz
        cx = ny * fz - nz * fy                     # n x F
        cy = nz * fx - nx * fz
        cz = nx * fy - ny * fx
        torque[i, 0] -= ai * cx
        torque[i, 1] -= ai * cy
        torque[i, 2] -= ai * cz
        torque[j, 0] -= aj * cx
        torque[j, 1] -= aj * cy
        torque[j, 2] -= aj * cz
        fm = math.sqrt(fx * fx + fy * fy + fz * fz)
        fmag[i] += fm
        fmag[j] += fm
        strain += 0.5 * fn * fn / kn + 0.5 * (fsx * fsx + fsy * fsy + fsz * fsz) / ks
        vn = vrx * nx + vry * ny + vrz * nz
        dash -= (fdn * vn + fdx * vrx + fdy * vry + fdz * vrz) * dt
        slip += d_slip
        brk += d_bond
    energy[1] += strain
    energy[2] += dash
    energy[3] += slip
    energy[4] += brk


@njit(cache=True)
def wall_forces(wkind, wpoint, wdir, wradius, wextent, wvel, wmass, wactive, wfric, wforce,
                wshear, pos, vel, angvel, radius, mass, force, torque, fmag, emod, ks_over_kn,
                beta_n, beta_s, dp_mode, kn_const, ks_const, gamma_n, dt,
                max_overlap_fraction, energy, err):
    strain = 0.0
    dash = 0.0
    slip = 0.0
    brk = 0.0
    work = 0.0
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
            vrx = vel[i, 0] - a * (angvel[i, 1] * nz - angvel[i, 2] * ny) - wvel[w, 0]
            vry = vel[i, 1] - a * (angvel[i, 2] * nx - angvel[i, 0] * nz) - wvel[w, 1]
            vrz = vel[i, 2] - a * (angvel[i, 0] * ny - angvel[i, 1] * nx) - wvel[w, 2]
            kn, ks = ball_wall_stiffness(r, emod, ks_over_kn, kn_const, ks_const)
            mc = mass[i] if wmass[w] <= 0.0 else mass[i] * wmass[w] / (mass[i] + wmass[w])
            cn, cs = dashpot_coefficients(mc, kn, ks, beta_n, beta_s, gamma_n)
            fn, fsx, fsy, fsz, fdn, fdx, fdy, fdz, bnew, d_slip, d_bond = linear_cbond(
                nx, ny, nz, overlap, vrx, vry, vrz, wshear[i, w, 0], wshear[i, w, 1],
                wshear[i, w, 2], 0, kn, ks, cn, cs, wfric[w], dp_mode, 0.0, 0.0, False, dt)
            wshear[i, w, 0] = fsx
            wshear[i, w, 1] = fsy
            wshear[i, w, 2] = fsz
            fx = (fn + fdn) * nx + fsx + fdx
            fy = (fn + fdn) * ny + fsy + fdy
            fz = (fn + fdn) * nz + fsz + fdz
            force[i, 0] += fx
            force[i, 1] += fy
            force[i, 2] += fz
            wforce[w, 0] -= fx
            wforce[w, 1] -= fy
            wforce[w, 2] -= fz
            torque[i, 0] -= a * (ny * fz - nz * fy)
            torque[i, 1] -= a * (nz * fx - nx * fz)
            torque[i, 2] -= a * (nx * fy - ny * fx)
            fmag[i] += math.sqrt(fx * fx + fy * fy + fz * fz)
            strain += 0.5 * fn * fn / kn + 0.5 * (fsx * fsx + fsy * fsy + fsz * fsz) / ks
            vn = vrx * nx + vry * ny + vrz * nz
            dash -= (fdn * vn + fdx * vrx + fdy * vry + fdz * vrz) * dt
            slip += d_slip
            brk += d_bond
            if wmass[w] <= 0.0:                    # a driven wall does work on the balls
                work += (fx * wvel[w, 0] + fy * wvel[w, 1] + fz * wvel[w, 2]) * dt
    energy[1] += strain
    energy[2] += dash
    energy[3] += slip
    energy[4] += brk
    energy[6] += work
