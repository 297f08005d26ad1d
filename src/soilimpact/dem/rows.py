"""Three-component updates of one row of an (N, k) array: a vector's x, y, z in columns c,
c + 1, c + 2 (forces, torques, shear histories).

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
