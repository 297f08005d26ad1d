"""Spatial order of the balls in memory (as LAMMPS's ``atom_modify sort``).

The cycle visits the contacts by ball index and gathers both balls' rows: when balls that
touch sit close in memory, those rows share cache lines, and the threads' contiguous ball
ranges become slabs of space with few contacts across their cuts. Balls generated at random
(a layer's cloud) have contact partners ~300 indices away on average; in this order ~50.
Measured on the study's settled column (2 vCPUs, AMD EPYC): 0.92x the time per cycle on one
thread, 0.77x on two.

``spatial_order`` only computes an order; ``Model.permute_balls`` applies it (contacts and
their histories follow their balls), so the physics is the same and only the order of the
floating-point sums changes.
"""
import numpy as np


def spatial_order(pos_m, body, cell_m):
    """A permutation (new index -> old index) that sorts the free balls by cells of side
    ``cell_m``: by the cell along the axis of largest extent, then along the middle axis,
    then by the coordinate along the shortest axis. Pebbles of clumps (``body >= 0``) keep
    their order after all free balls, so a clump stays one contiguous run at the end (the
    neighbour search relies on the impactor's pebbles coming last).
    """
    pos_m = np.asarray(pos_m, np.float64)
    if not (np.isfinite(cell_m) and cell_m > 0):
        raise ValueError(f"spatial_order: cell_m must be a positive length, got {cell_m!r}")
    free = np.flatnonzero(np.asarray(body) < 0)
    pebbles = np.flatnonzero(np.asarray(body) >= 0)
    if free.size == 0:
        return np.arange(pos_m.shape[0])
    p = pos_m[free]
    lo = p.min(axis=0)
    extent = p.max(axis=0) - lo
    major, middle, minor = np.argsort(-extent, kind="stable")
    cell = np.floor((p - lo) / cell_m).astype(np.int64)
    # lexsort: the last key is the primary one; the index breaks exact ties (stable)
    order = np.lexsort((p[:, minor], cell[:, middle], cell[:, major]))
    return np.concatenate([free[order], pebbles])
