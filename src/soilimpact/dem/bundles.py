"""The typed bundles the engine hands its numba kernels: named tuples of arrays and scalars.

numba unboxes a ``collections.namedtuple`` argument into its fields (each with its own
type: arrays, floats, ints, bools), so a kernel reads ``balls.pos`` at no cost beyond that
of a separate argument; a hot loop reads the fields into locals before it (``pos =
balls.pos``), so its code is the one it had with separate arguments. engine.py builds the
bundles from the model, the contact parameters and its per-rebuild data (Python
orchestrates); the kernels pass them down. A field keeps its type from call to call (floats
as float64, flags as int or bool), so that a kernel compiles once.

SI units throughout (the model's fields, ``state.Model``, without the unit suffixes).

- ``Balls``: per ball, N rows: pos, vel (m/s), angvel (rad/s), force (N), torque (N m),
  fmag (N: the sum of its contact-force magnitudes), radius (m), mass (kg), inertia
  (kg m^2), fixed (flag), body (its clump, -1: none), offset (m: from its clump's centre,
  in the clump's frame), pos_ref (m: the positions at the last neighbour rebuild);
- ``Clumps``: per rigid body: bpos (m), bvel (m/s), bquat, bangmom (kg m^2/s), bmass (kg),
  binertia (kg m^2, principal);
- ``Walls``: per wall: kind, point (m), dir, radius (m), extent (m), vel (m/s), mass (kg,
  0: driven), active, fric, force (N: of the balls on it), shear (N: ball x wall shear
  history), rmom (N m: ball x wall rolling moment history, rolling.py);
- ``Pairs``: the Verlet pair list and its contact history: i, j (i < j; uint32 in the fast
  kernels), shear (N), fn (N: the linear normal force), bonded (flag), rmom (N m: the
  rolling moment on j, rolling.py);
- ``LawParams``: the contact law's parameters (contact.py; engine.ContactParams): emod
  (Pa), ks_over_kn, kn_const and ks_const (N/m, 0: from emod), beta_n and beta_s (critical
  damping ratios), gamma_n (1/s), fric, dp_mode, tenf and shearf (N: bond strengths),
  shear_limited, rr_fric (rolling resistance coefficient) and rolling (rr_fric > 0: the
  rolling pass of rolling.py runs);
- ``Control``: the run's controls: gravity (m/s^2, vector), local_damping, dt (s),
  max_overlap_fraction (the blow-up guard), half_skin2 (m^2: (skin / 2)^2, a ball's
  displacement that triggers a rebuild);
- ``Scratch``: the fast kernels' per-rebuild data (engine.Simulation._prepare,
  contact_lists.py): wpoint_ref (m: the walls' points at the last wall rebuild), iptr,
  inv, nseg, alist, ilist, flist, fgap, bdisp, nl, bw_ptr, bw_w, wk, wc_ptr, wc_idx,
  wc_ball, bs, acc, lbuf, nwbuf, gbuf; pact and pinact (the pebbles with a pair or a wall
  candidate, and the others: serial.finish_step places only the first every cycle), pwork
  (per clump, filled at a call's start: its position and orientation then, the largest
  displacement and offset of its pebbles of pinact);
- ``Window``: a parallel window's shared state (parallel.py): nt (ranges), s0, s1 (its
  cycles), n (the call's), every (rebalance_every), wstart (first cycle of the window),
  med_ser (ticks: the last serial window's median cycle), ctl, bounds, xg, xgptr, xerr,
  tres, td2, tcyc, tstep, dnow, xlist, xbuf, pe, be, wout.
"""
from collections import namedtuple

Balls = namedtuple("Balls", ["pos", "vel", "angvel", "force", "torque", "fmag", "radius",
                             "mass", "inertia", "fixed", "body", "offset", "pos_ref"])
Clumps = namedtuple("Clumps", ["bpos", "bvel", "bquat", "bangmom", "bmass", "binertia"])
Walls = namedtuple("Walls", ["kind", "point", "dir", "radius", "extent", "vel", "mass",
                             "active", "fric", "force", "shear", "rmom"])
Pairs = namedtuple("Pairs", ["i", "j", "shear", "fn", "bonded", "rmom"])
LawParams = namedtuple("LawParams", ["emod", "ks_over_kn", "kn_const", "ks_const", "beta_n",
                                     "beta_s", "gamma_n", "fric", "dp_mode", "tenf", "shearf",
                                     "shear_limited", "rr_fric", "rolling"])
Control = namedtuple("Control", ["gravity", "local_damping", "dt", "max_overlap_fraction",
                                 "half_skin2"])
Scratch = namedtuple("Scratch", ["wpoint_ref", "iptr", "inv", "nseg", "alist", "ilist",
                                 "flist", "fgap", "bdisp", "nl", "bw_ptr", "bw_w", "wk",
                                 "wc_ptr", "wc_idx", "wc_ball", "bs", "acc", "lbuf", "nwbuf",
                                 "gbuf", "pact", "pinact", "pwork", "dwt"])
Window = namedtuple("Window", ["nt", "s0", "s1", "n", "every", "wstart", "med_ser", "ctl",
                               "bounds", "xg", "xgptr", "xerr", "tres", "td2", "tcyc", "tstep",
                               "dnow", "xlist", "xbuf", "pe", "be", "wout"])


def law_params(p):
    """LawParams of an engine.ContactParams, each field of a fixed type."""
    return LawParams(float(p.emod_Pa), float(p.ks_over_kn), float(p.kn_const_N_m),
                     float(p.ks_const_N_m), float(p.dp_nratio), float(p.dp_sratio),
                     float(p.gamma_n_per_s), float(p.fric), int(p.dp_mode),
                     float(p.cb_tenf_N), float(p.cb_shearf_N), bool(p.shear_limited),
                     float(p.rr_fric), bool(p.rr_fric > 0.0))
