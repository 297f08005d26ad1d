"""Rigid clumps of overlapping pebbles: mass properties and rigid-body motion.

Mass properties (``mass_properties_voxel``) follow PFC's ``clump ... calculate``: space is cut
into cubic voxels, a voxel counts when its centre lies inside at least one pebble, so the
overlap of pebbles is counted once (the union's volume), and the inertia is summed over
voxels. Optionally the density is chosen so the clump has a prescribed mass.

Motion: translation by the same central differences as balls; rotation by angular momentum
L (space frame), L <- L + T dt, then the orientation quaternion advanced by the midpoint
angular velocity w = R I^-1 R^T L (an explicit second-order scheme that keeps L exactly
when no torque acts and the kinetic energy to O(dt^2)).
"""
import math

import numpy as np
from numba import njit

from .rows import add3, set3


def principal_frame(inertia_tensor):
    """Principal moments, the body->space quaternion and rotation matrix of a tensor."""
    w, v = np.linalg.eigh(0.5 * (inertia_tensor + inertia_tensor.T))
    if np.linalg.det(v) < 0:
        v[:, 2] = -v[:, 2]
    return w, matrix_to_quat(v), v


def matrix_to_quat(m):
    t = np.trace(m)
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    return q / np.linalg.norm(q)


def mass_properties_voxel(centres_m, radii_m, voxel_m, mass_kg=None, density_kg_m3=None):
    """Mass, centre of mass and inertia tensor of the union of spheres.

    Give ``mass_kg`` (density follows from the union volume) or ``density_kg_m3``.
    Returns (mass_kg, centre_m (3,), inertia (3, 3), union_volume_m3).
    """
    c = np.asarray(centres_m, np.float64).reshape(-1, 3)
    r = np.broadcast_to(np.asarray(radii_m, np.float64), (c.shape[0],))
    lo = (c - r[:, None]).min(axis=0)
    hi = (c + r[:, None]).max(axis=0)
    counts = np.ceil((hi - lo) / voxel_m).astype(int)
    inside = _voxel_union(c, r, lo, voxel_m, counts[0], counts[1], counts[2])
    g = [lo[k] + (np.arange(counts[k]) + 0.5) * voxel_m for k in range(3)]
    X, Y, Z = np.meshgrid(*g, indexing="ij")
    pts = np.stack([X[inside], Y[inside], Z[inside]], axis=1)
    vol = pts.shape[0] * voxel_m ** 3
    if vol <= 0:
        raise ValueError("mass_properties_voxel: voxel larger than every pebble")
    if mass_kg is None:
        if density_kg_m3 is None:
            raise ValueError("mass_properties_voxel: give mass_kg or density_kg_m3")
        mass_kg = density_kg_m3 * vol
    dm = mass_kg / pts.shape[0]
    centre = pts.mean(axis=0)
    d = pts - centre
    r2 = (d * d).sum(axis=1)
    # each voxel also has its own inertia (a cube: dm * a^2 / 6 about each axis)
    tensor = (dm * (np.eye(3) * r2.sum() - d.T @ d)
              + np.eye(3) * dm * pts.shape[0] * voxel_m ** 2 / 6)
    return float(mass_kg), centre, tensor, vol


@njit(cache=True)
def _voxel_union(c, r, lo, h, nx, ny, nz):
    inside = np.zeros((nx, ny, nz), np.bool_)
    for p in range(c.shape[0]):
        r2 = r[p] * r[p]
        i0 = max(int((c[p, 0] - r[p] - lo[0]) / h), 0)
        i1 = min(int((c[p, 0] + r[p] - lo[0]) / h) + 1, nx)
        j0 = max(int((c[p, 1] - r[p] - lo[1]) / h), 0)
        j1 = min(int((c[p, 1] + r[p] - lo[1]) / h) + 1, ny)
        k0 = max(int((c[p, 2] - r[p] - lo[2]) / h), 0)
        k1 = min(int((c[p, 2] + r[p] - lo[2]) / h) + 1, nz)
        for i in range(i0, i1):
            dx = lo[0] + (i + 0.5) * h - c[p, 0]
            for j in range(j0, j1):
                dy = lo[1] + (j + 0.5) * h - c[p, 1]
                for k in range(k0, k1):
                    dz = lo[2] + (k + 0.5) * h - c[p, 2]
                    if dx * dx + dy * dy + dz * dz <= r2:
                        inside[i, j, k] = True
    return inside


# ---------------------------------------------------------------- quaternion kernels
@njit(cache=True, inline="always")
def quat_rotate(q0, q1, q2, q3, x, y, z):
    """Rotate vector (x, y, z) by unit quaternion q (body -> space)."""
    # t = 2 q_vec x v ; v' = v + q0 t + q_vec x t
    tx = 2.0 * (q2 * z - q3 * y)
    ty = 2.0 * (q3 * x - q1 * z)
    tz = 2.0 * (q1 * y - q2 * x)
    return (x + q0 * tx + (q2 * tz - q3 * ty),
            y + q0 * ty + (q3 * tx - q1 * tz),
            z + q0 * tz + (q1 * ty - q2 * tx))


@njit(cache=True, inline="always")
def quat_advance(q0, q1, q2, q3, wx, wy, wz, dt):
    """q <- exp(w dt / 2) * q for a space-frame angular velocity w (exact for constant w)."""
    wn = math.sqrt(wx * wx + wy * wy + wz * wz)
    if wn * dt == 0.0:
        return q0, q1, q2, q3
    half = 0.5 * wn * dt
    s = math.sin(half) / wn
    d0 = math.cos(half)
    d1 = wx * s
    d2 = wy * s
    d3 = wz * s
    r0 = d0 * q0 - d1 * q1 - d2 * q2 - d3 * q3
    r1 = d0 * q1 + d1 * q0 + d2 * q3 - d3 * q2
    r2 = d0 * q2 - d1 * q3 + d2 * q0 + d3 * q1
    r3 = d0 * q3 + d1 * q2 - d2 * q1 + d3 * q0
    n = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2 + r3 * r3)
    return r0 / n, r1 / n, r2 / n, r3 / n


@njit(cache=True, inline="always")
def body_angvel(q, inertia, Lx, Ly, Lz):
    """w = R I^-1 R^T L with R the rotation of q."""
    # R^T L: rotate by the conjugate
    bx, by, bz = quat_rotate(q[0], -q[1], -q[2], -q[3], Lx, Ly, Lz)
    bx = bx / inertia[0] if inertia[0] > 0 else 0.0
    by = by / inertia[1] if inertia[1] > 0 else 0.0
    bz = bz / inertia[2] if inertia[2] > 0 else 0.0
    return quat_rotate(q[0], q[1], q[2], q[3], bx, by, bz)


@njit(cache=True)
def body_sums(pos, force, torque, body, bpos, idx, nb):
    """Force and torque on each clump (about its centre) summed over the pebbles ``idx``,
    in their (ascending) order: a pebble without contacts adds exact zeros, so leaving it
    out of ``idx`` gives the same bits."""
    F = np.zeros((nb, 3))
    T = np.zeros((nb, 3))
    for k in range(idx.shape[0]):
        i = idx[k]
        b = body[i]
        rx = pos[i, 0] - bpos[b, 0]
        ry = pos[i, 1] - bpos[b, 1]
        rz = pos[i, 2] - bpos[b, 2]
        fx, fy, fz = force[i, 0], force[i, 1], force[i, 2]
        add3(F, b, 0, fx, fy, fz)
        T[b, 0] += ry * fz - rz * fy + torque[i, 0]
        T[b, 1] += rz * fx - rx * fz + torque[i, 1]
        T[b, 2] += rx * fy - ry * fx + torque[i, 2]
    return F, T


@njit(cache=True)
def advance_bodies(F, T, bpos, bvel, bquat, bangmom, bmass, binertia, gravity, local_damping,
                   dt, energy):
    """Advance each clump one step under the force F and torque T on it.

    energy[E_GRAVITY] and energy[E_LOCAL] are accumulated (indices from energy.py)."""
    for b in range(bmass.shape[0]):
        m = bmass[b]
        for k in range(3):
            f = F[b, k] + m * gravity[k]
            if local_damping > 0.0 and bvel[b, k] != 0.0:
                fd = -local_damping * abs(f) * (1.0 if bvel[b, k] > 0 else -1.0)
                energy[5] += -fd * bvel[b, k] * dt
                f += fd
            bvel[b, k] += f / m * dt
            energy[7] += m * gravity[k] * bvel[b, k] * dt
            bpos[b, k] += bvel[b, k] * dt
        for k in range(3):
            t = T[b, k]
            if local_damping > 0.0:
                w = body_angvel(bquat[b], binertia[b], bangmom[b, 0], bangmom[b, 1], bangmom[b, 2])
                if w[k] != 0.0:
                    t += -local_damping * abs(t) * (1.0 if w[k] > 0 else -1.0)
            bangmom[b, k] += t * dt
        q = bquat[b]
        w0 = body_angvel(q, binertia[b], bangmom[b, 0], bangmom[b, 1], bangmom[b, 2])
        h0, h1, h2, h3 = quat_advance(q[0], q[1], q[2], q[3], w0[0], w0[1], w0[2], 0.5 * dt)
        qh = np.array((h0, h1, h2, h3))
        wh = body_angvel(qh, binertia[b], bangmom[b, 0], bangmom[b, 1], bangmom[b, 2])
        n0, n1, n2, n3 = quat_advance(q[0], q[1], q[2], q[3], wh[0], wh[1], wh[2], dt)
        set3(bquat, b, 0, n0, n1, n2)
        bquat[b, 3] = n3


@njit(cache=True)
def place_listed(bpos, bvel, bquat, bangmom, binertia, pos, vel, angvel, body, offset, idx):
    """Position, velocity and spin of the pebbles ``idx`` from their clump's rigid motion
    (a function of the clump's state alone: placing a pebble later gives the bits it
    would have had)."""
    nb = bpos.shape[0]
    W = np.zeros((nb, 3))
    for b in range(nb):
        w = body_angvel(bquat[b], binertia[b], bangmom[b, 0], bangmom[b, 1], bangmom[b, 2])
        W[b, 0], W[b, 1], W[b, 2] = w[0], w[1], w[2]
    for k in range(idx.shape[0]):
        i = idx[k]
        b = body[i]
        q = bquat[b]
        rx, ry, rz = quat_rotate(q[0], q[1], q[2], q[3], offset[i, 0], offset[i, 1], offset[i, 2])
        set3(pos, i, 0, bpos[b, 0] + rx, bpos[b, 1] + ry, bpos[b, 2] + rz)
        vel[i, 0] = bvel[b, 0] + W[b, 1] * rz - W[b, 2] * ry
        vel[i, 1] = bvel[b, 1] + W[b, 2] * rx - W[b, 0] * rz
        vel[i, 2] = bvel[b, 2] + W[b, 0] * ry - W[b, 1] * rx
        angvel[i, 0], angvel[i, 1], angvel[i, 2] = W[b, 0], W[b, 1], W[b, 2]


@njit(cache=True)
def integrate_bodies(bpos, bvel, bquat, bangmom, bmass, binertia, pos, vel, angvel, force,
                     torque, body, offset, gravity, local_damping, dt, energy):
    """Sum pebble forces onto each clump, advance the clump, then place its pebbles (all
    of them: the reference loop; the fast kernels sum and place the pebbles within reach
    of a contact, serial.finish_step)."""
    nb = bmass.shape[0]
    if nb == 0:
        return
    idx = np.flatnonzero(body >= 0)        # serial sum in index order: deterministic
    F, T = body_sums(pos, force, torque, body, bpos, idx, nb)
    advance_bodies(F, T, bpos, bvel, bquat, bangmom, bmass, binertia, gravity, local_damping,
                   dt, energy)
    place_listed(bpos, bvel, bquat, bangmom, binertia, pos, vel, angvel, body, offset, idx)


@njit(cache=True)
def place_pebbles(bpos, bvel, bquat, bangmom, binertia, pos, vel, angvel, body, offset):
    """Pebble position, velocity and spin from their clump's rigid motion (every pebble)."""
    place_listed(bpos, bvel, bquat, bangmom, binertia, pos, vel, angvel, body, offset,
                 np.flatnonzero(body >= 0))


@njit(cache=True)
def bodies_kinetic_energy(bvel, bquat, bangmom, bmass, binertia):
    e = 0.0
    for b in range(bmass.shape[0]):
        e += 0.5 * bmass[b] * (bvel[b, 0] ** 2 + bvel[b, 1] ** 2 + bvel[b, 2] ** 2)
        w = body_angvel(bquat[b], binertia[b], bangmom[b, 0], bangmom[b, 1], bangmom[b, 2])
        e += 0.5 * (w[0] * bangmom[b, 0] + w[1] * bangmom[b, 1] + w[2] * bangmom[b, 2])
    return e
