"""Wall geometry: where a ball touches a plane, a finite disc face or a cylinder's inside.

Each function returns (overlap_m, nx, ny, nz) with n the unit normal pointing from the wall
to the ball; overlap <= 0 means no contact.
"""
import math

from numba import njit

from .state import WALL_CYLINDER, WALL_DISC, WALL_PLANE


@njit(cache=True, inline="always")
def wall_contact(kind, px, py, pz, dx, dy, dz, wradius, lo, hi, x, y, z, r):
    rx = x - px
    ry = y - py
    rz = z - pz
    s = rx * dx + ry * dy + rz * dz                # along the normal / axis
    if kind == WALL_PLANE:
        return r - s, dx, dy, dz
    if kind == WALL_DISC:
        ex = rx - s * dx
        ey = ry - s * dy
        ez = rz - s * dz
        if ex * ex + ey * ey + ez * ez > wradius * wradius or s < -r:
            return 0.0, dx, dy, dz                 # beside or behind the face
        return r - s, dx, dy, dz
    if kind == WALL_CYLINDER:
        if s < lo or s > hi:
            return 0.0, 0.0, 0.0, 1.0
        ex = rx - s * dx
        ey = ry - s * dy
        ez = rz - s * dz
        rho = math.sqrt(ex * ex + ey * ey + ez * ez)
        if rho == 0.0:
            return 0.0, 0.0, 0.0, 1.0
        return r + rho - wradius, -ex / rho, -ey / rho, -ez / rho
    return 0.0, 0.0, 0.0, 1.0


@njit(cache=True, inline="always")
def wall_in_reach(kind, px, py, pz, dx, dy, dz, wradius, lo, hi, x, y, z, r, reach):
    """Could ``wall_contact`` report a contact after the ball and the wall have moved, in
    all, by less than ``reach`` relative to each other? (A conservative test: every
    quantity ``wall_contact`` compares changes by at most the relative displacement.)
    """
    rx = x - px
    ry = y - py
    rz = z - pz
    s = rx * dx + ry * dy + rz * dz
    if kind == WALL_PLANE:
        return r - s > -reach
    if kind == WALL_DISC:
        ex = rx - s * dx
        ey = ry - s * dy
        ez = rz - s * dz
        lim = wradius + reach
        return (ex * ex + ey * ey + ez * ez <= lim * lim and s >= -r - reach
                and r - s > -reach)
    if kind == WALL_CYLINDER:
        if s < lo - reach or s > hi + reach:
            return False
        ex = rx - s * dx
        ey = ry - s * dy
        ez = rz - s * dz
        rho = math.sqrt(ex * ex + ey * ey + ez * ez)
        return r + rho - wradius > -reach
    return False
