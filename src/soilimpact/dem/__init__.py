"""The soil-impact DEM engine: PFC3D's linear contact bond model on numba kernels.

Layout (one idea per module): state (arrays), ordering (the balls' order in memory),
neighbours (cell + Verlet lists), contact (the law at one contact, its one definition),
rolling (rolling resistance over all contacts), walls (wall geometry), forces (the
reference contact loops), clump (rigid bodies), integrate (law of motion, time step,
density scaling), energy (bookkeeping); the fast kernels: contact_lists (per-rebuild
data), batches (the law over batches), sweep (one cycle over a range of balls), serial and
parallel (the cycles on one or more threads), intrinsics (LLVM), bundles (the typed
bundles the kernels take); engine (the cycle and its orchestration), io (HDF5 state and
checkpoints).
"""
from ._numba_cache import key_numba_cache

key_numba_cache()                       # before any kernel module is compiled or loaded

from .engine import BlowUpError, ContactParams, Simulation  # noqa: E402
from .state import WALL_CYLINDER, WALL_DISC, WALL_PLANE, Model  # noqa: E402

__all__ = ["BlowUpError", "ContactParams", "Simulation", "Model", "WALL_PLANE",
           "WALL_CYLINDER", "WALL_DISC"]
