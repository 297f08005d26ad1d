"""Three-component updates of one row of an (N, k) array: a vector's x, y, z in columns c,
c + 1, c + 2 (forces, torques, shear histories); the offset of two rows' positions.

Inlined by numba (``inline="always"``), so a loop that calls them compiles to the code it
had with the three statements written out: the same operations in the same order, so the
same bits. The values are formed by the caller before the call.
"""
from numba import njit


@njit(cache=True, inline="always")
def add3(a, r, c, x, y, z):
    """a[r, c:c+3] += (x, y, z)."""
    a[r, c] += x
    a[r, c + 1] += y
    a[r, c + 2] += z


@njit(cache=True, inline="always")
def sub3(a, r, c, x, y, z):
    """a[r, c:c+3] -= (x, y, z)."""
    a[r, c] -= x
    a[r, c + 1] -= y
    a[r, c + 2] -= z


@njit(cache=True, inline="always")
def set3(a, r, c, x, y, z):
    """a[r, c:c+3] = (x, y, z)."""
    a[r, c] = x
    a[r, c + 1] = y
    a[r, c + 2] = z


@njit(cache=True, inline="always")
def pair_offset(x, i, j):
    """(dx, dy, dz) = x[j, 0:3] - x[i, 0:3] (positions in the first three columns, as the
    fast kernels' packed rows too) and its squared length dx^2 + dy^2 + dz^2."""
    dx = x[j, 0] - x[i, 0]
    dy = x[j, 1] - x[i, 1]
    dz = x[j, 2] - x[i, 2]
    return dx, dy, dz, dx * dx + dy * dy + dz * dz
