"""Measurements of the impact (docs/study.md §4) on plain arrays: pure functions, SI units.

Every function takes arrays (ball centres ``pos`` (n, 3), radii, masses, pairs, time
series) and returns numbers; none touches a Simulation, so the same code measures a live
run, a snapshot read back from ``run.h5`` or a hand-made state in a test. The column axis
is the z axis through x = y = 0 and the floor is the plane z = ``floor_z``.

Definitions (also one line each in ``DEFINITIONS``, copied into metrics.json):

* contact: two balls are in contact when they overlap or touch, i.e. their gap is at most
  ``contact_gap`` (default ``CONTACT_GAP_DIAMETERS`` = 1 % of a mean ball diameter, about
  20 um), or when they are bonded (a bond holds balls a little apart in tension). Why not
  gap <= 0 exactly: once gravity is off, the released column's contacts open by well under
  a micrometre (the overlaps of the settled state spring back; with cb_shearf = 0 the
  bonds are gone at the first shear increment), so a strict test splits a column at rest
  into hundreds of "clusters"; 1 % of a diameter joins balls that touch in every practical
  sense and still separates a grain that has flown off (it travels 20 um in a fraction of a
  millisecond). ``contact_gap_m=0`` gives the strict definition.
* main cluster: the largest set of column balls connected through contacts (union-find
  over the contact graph; impactor pebbles are not part of it). Ties go to the set holding
  the lowest ball index.
* column top: top of the highest ball, max(z + r), of the balls considered; L is measured
  from the floor: L = top - floor_z.
* eps1 = (L0 - L) / L0, L0 the initial column length (top of the highest ball of the
  column above the floor), L the length at the instant considered: at the impactor's
  zero-velocity instant the height of the impactor's lowest point above the floor (it
  touches the column top), in the final (residual) state the top of the main cluster.
  Positive = shortening. axial deformation = L0 - L.
* slab: the balls whose centre lies within ``thickness`` below a given top (the top slab:
  two mean ball diameters below the column top).
* outer diameter of a set of balls: d = 2 max(rho + r), rho = sqrt(x^2 + y^2) the radial
  distance of a centre from the column axis. d0 is the same measure on the initial sample.
* end diameter d: outer diameter of the main-cluster balls of the top slab of the main
  cluster. docs/study.md §4's rule when that is not meaningful: if the main cluster holds less than
  ``MAIN_FRACTION_MIN`` of the column balls (the column broke up, most balls detached) or
  does not reach the impactor (its top lies more than a slab below the impactor face), d is
  taken over all column balls at the impacted end, i.e. with centres within a slab below
  or above the impactor face and within the impactor radius plus a slab from the axis; if
  there is no impactor face to locate that end (final state, impactor gone), d is None with
  a note saying why.
* mushroom profile d(z): the outer diameter of the main cluster in consecutive slabs of the
  same thickness laid from the column top down to the floor (the first slab is the top
  slab, so d(z_top) = d); z is the slab centre; an empty slab gives None.
* splashed balls: column balls outside the main cluster; their count and their mass as a
  fraction of the column mass.
* impact force: the contact force of the balls on the impactor (+z pushes it up); peak =
  largest sampled value; impact duration = first contact to the final separation (no
  impactor-ball contact force from then on to the end of the record).
* energy balance error: soilimpact.dem.energy.balance_error between the start and the end
  of the impact stage (relative to the largest energy term).
"""
import math

import numpy as np
from numba import njit

from soilimpact.dem import energy as _energy

MAIN_FRACTION_MIN = 0.5      # below this the column "broke up / most balls detached"
SLAB_DIAMETERS = 2.0         # top slab thickness in mean ball diameters (docs/study.md §4)
CONTACT_GAP_DIAMETERS = 0.01  # balls closer than this (in mean diameters) are in contact

DEFINITIONS = {
    "v0_m_s": "impact velocity of the impactor (downward), m/s",
    "eps1": "(L0 - L)/L0 at the impactor's zero-velocity instant; L0 = initial column length "
            "(top of the highest ball above the floor), L = height of the impactor's lowest "
            "point above the floor (it touches the column top)",
    "eps1_at_end": "(L0 - L_end)/L0, L_end = top of the main cluster above the floor at the "
                   "last instant of the run, whatever ended it",
    "d0_over_d_at_end": "d0 / d at the last instant of the run, whatever ended it",
    "eps1_residual": "(L0 - L_res)/L0, L_res = top of the main cluster above the floor in the "
                     "residual state: the impactor separated and the main cluster at rest, or "
                     "the end of the post-zero window (stop_reason says which); undefined for "
                     "a run truncated at an explicit max_time_s",
    "axial_deformation_mm": "L0 - L at the zero-velocity instant, mm",
    "axial_deformation_residual_mm": "L0 - L_res in the final state, mm",
    "d0_mm": "initial end diameter: 2 max(rho + r) over the main-cluster balls of the top slab "
             "(two mean ball diameters below the column top) of the initial sample, mm",
    "d_mm": "end diameter at the zero-velocity instant, the same measure (docs/study.md §4 "
            "fallback to the balls at the impacted end if the column broke up: see d_method), mm",
    "d_residual_mm": "end diameter in the final state, same measure, mm",
    "d0_over_d": "d0 / d at the zero-velocity instant (Eq. 17's d0/d)",
    "d0_over_d_residual": "d0 / d_residual in the final state",
    "d_method": "main_cluster (top slab of the main cluster) or impacted_end "
                "(docs/study.md §4 rule)",
    "mushroom_profile": "outer diameter d(z) of the main cluster in slabs of two mean ball "
                        "diameters from the column top down, at the zero-velocity instant; "
                        "z_mm = slab centre above the floor",
    "mushroom_profile_residual": "the same in the final state",
    "n_splashed": "column balls outside the main cluster in the final state",
    "splashed_mass_fraction": "their mass / column mass",
    "n_splashed_zero_velocity": "column balls outside the main cluster at the zero-velocity "
                                "instant",
    "main_cluster_fraction": "balls of the main cluster / column balls, final state",
    "main_cluster_fraction_zero_velocity": "the same at the zero-velocity instant",
    "peak_force_N": "largest sampled contact force of the balls on the impactor (z, up), N",
    "peak_force_mean_N": "largest sample-interval mean force, M dv/dt of the impactor, N",
    "impact_duration_s": "first contact to the final separation (no impactor contact force "
                         "from then on), s",
    "time_to_zero_velocity_s": "first contact to the zero-velocity instant, s",
    "energy_balance_error": "dem.energy.balance_error(end, start) of the impact stage",
    "energy": "energy terms at the end of the run (Simulation.energy_dict()), J",
    "energy_start": "energy terms at the start of the impact stage, J",
    "n_pebbles": "pebbles of the clump impactor (0 for the flat disc face)",
    "steps": "DEM cycles of the impact stage",
    "dt_s": "time step at the end of the run (automatic, recomputed at neighbour rebuilds), s",
    "wall_s": "wall-clock seconds of the impact stage (set-up, run and measurement)",
    "free_flight_skipped_s": "simulated time of force-free flight advanced analytically",
    "speed_vs_penetration": "impactor speed against penetration depth L0 - (lowest impactor "
                            "point above the floor), from first contact to zero velocity "
                            "(to the end of a truncated run)",
    "stop_reason": "why the run ended: rest (after zero velocity the impactor separated and "
                   "the main cluster's fastest free ball is slower than "
                   "impact.rest_velocity_m_s), post_zero_window (the window after zero "
                   "velocity, post_zero_window_s, ended first) or max_time (truncated at an "
                   "explicit impact.max_time_s)",
    "truncated": "true when the run stopped at an explicit impact.max_time_s before its end",
    "max_time_s": "the safety cap on simulated time after first contact that applied, s",
    "max_time_auto": "true when max_time_s was derived (20 L0/v0 + 50 elastic transit times)",
    "elastic_transit_time_s": "L0 / c, c = d sqrt(kn/m) of a chain of mean balls: the "
                              "column's elastic transit time (an estimate), s",
    "post_zero_transit_times": "the post-zero window in elastic transit times (config)",
    "post_zero_loading_fraction": "the post-zero window as a fraction of the loading time",
    "post_zero_window_s": "max(post_zero_transit_times x transit, post_zero_loading_fraction x "
                          "time_to_zero_velocity_s): the longest the run goes on after zero "
                          "velocity, s",
    "main_cluster_speed_end_m_s": "fastest free ball of the main cluster at the end, m/s",
    "impactor_in_contact_end": "whether the impactor still touched a ball at the end",
    "slow_speed_fraction": "the fraction of v0 of the slow-speed instant (config)",
    "time_to_slow_speed_s": "first contact to the first sample at which the impactor's "
                            "speed is below slow_speed_fraction x v0, s",
    "penetration_slow_speed_mm": "L0 - L at the slow-speed instant, mm",
    "eps1_slow_speed": "(L0 - L)/L0 at the slow-speed instant (eps1's definition there)",
    "contact_gap_mm": "two balls are in contact (for the clusters) when their gap is at most "
                      "this (1 % of a mean ball diameter) or they are bonded, mm",
    "main_cluster_fraction_initial": "balls of the main cluster / column balls, initial "
                                     "sample",
    "slab_mm": "top-slab thickness, two mean ball diameters, mm",
    "column_length_mm": "L0, top of the highest column ball above the floor at the start, mm",
    "length_zero_velocity_mm": "L, lowest impactor point above the floor at zero velocity, mm",
    "column_aratio_start": "mean unbalanced-force ratio of the column's free balls at the "
                           "start (Simulation.unbalanced); the free-flight skip assumes a "
                           "column at rest",
    "column_max_unbalanced_N_start": "largest unbalanced force of a free column ball at the "
                                     "start, N",
    "impactor_shape": "clump (pebble lattice, paper) or flat (exact rigid disc face)",
    "n_balls": "column balls",
    "n_contact_periods": "separate stretches of impactor contact in the sampled record",
    "impactor_final_vz_m_s": "impactor vz at the end of the run (+ up), m/s",
    "n_bonds_start": "bonded contacts at the start of the impact stage",
    "n_bonds_end": "bonded contacts at the end",
    "time_first_contact_s": "model clock at first contact (includes the skipped flight), s",
    "time_end_s": "model clock at the end of the run, s",
    "d0_packing_mm": "d0 as written by the packing stage (column.h5 meta d0_m), mm",
    "code_version": "soilimpact.code_version() of the run",
    "seed": "packing seed of the column (column.h5 meta)",
    "coefficient_of_restitution": "impactor vz at the end / v0 (0: stopped, > 0: rebounded)",
}


# --------------------------------------------------------------------------- contacts
@njit(cache=True)
def _pairs_within(pos, radius, gap):
    n = pos.shape[0]
    h = 2.0 * radius.max() + max(gap, 0.0) + 1e-12
    lo = np.empty(3)
    for k in range(3):
        lo[k] = pos[:, k].min() - h
    ny = np.int64((pos[:, 1].max() - lo[1]) / h) + 3
    nz = np.int64((pos[:, 2].max() - lo[2]) / h) + 3
    cx = np.empty(n, np.int64)
    cy = np.empty(n, np.int64)
    cz = np.empty(n, np.int64)
    keys = np.empty(n, np.int64)
    for i in range(n):
        cx[i] = np.int64((pos[i, 0] - lo[0]) / h)
        cy[i] = np.int64((pos[i, 1] - lo[1]) / h)
        cz[i] = np.int64((pos[i, 2] - lo[2]) / h)
        keys[i] = (cx[i] * ny + cy[i]) * nz + cz[i]
    order = np.argsort(keys, kind="mergesort")
    skeys = keys[order]
    out_i = np.empty(0, np.int64)
    out_j = np.empty(0, np.int64)
    total = 0
    for sweep in range(2):
        if sweep == 1:
            out_i = np.empty(total, np.int64)
            out_j = np.empty(total, np.int64)
        c = 0
        for i in range(n):
            for a in range(-1, 2):
                for b in range(-1, 2):
                    for d in range(-1, 2):
                        key = ((cx[i] + a) * ny + (cy[i] + b)) * nz + (cz[i] + d)
                        s = np.searchsorted(skeys, key)
                        while s < n and skeys[s] == key:
                            j = order[s]
                            s += 1
                            if j <= i:
                                continue
                            dx = pos[j, 0] - pos[i, 0]
                            dy = pos[j, 1] - pos[i, 1]
                            dz = pos[j, 2] - pos[i, 2]
                            cut = radius[i] + radius[j] + gap
                            if dx * dx + dy * dy + dz * dz <= cut * cut:
                                if sweep == 1:
                                    out_i[c] = i
                                    out_j[c] = j
                                c += 1
        total = c
    return out_i, out_j


def contact_pairs(pos, radius, gap_m=0.0):
    """Ball pairs (i < j) with gap <= ``gap_m`` (gap 0: overlapping or touching)."""
    pos = np.ascontiguousarray(pos, np.float64).reshape(-1, 3)
    radius = np.ascontiguousarray(radius, np.float64).reshape(-1)
    if pos.shape[0] < 2:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return _pairs_within(pos, radius, float(gap_m))


@njit(cache=True)
def _roots(n, pi, pj):
    parent = np.arange(n)
    for p in range(pi.shape[0]):
        a = pi[p]
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        b = pj[p]
        while parent[b] != b:
            parent[b] = parent[parent[b]]
            b = parent[b]
        if a != b:
            if a < b:
                parent[b] = a
            else:
                parent[a] = b
    for i in range(n):
        a = i
        while parent[a] != a:
            a = parent[a]
        parent[i] = a
    return parent


def cluster_labels(n, pair_i, pair_j):
    """Connected components of n nodes joined by the pairs: labels 0, 1, ... by size (0 the
    largest; ties to the component holding the lowest index). Returns (labels, sizes)."""
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    pi = np.ascontiguousarray(pair_i, np.int64)
    pj = np.ascontiguousarray(pair_j, np.int64)
    roots = _roots(int(n), pi, pj)          # root = lowest index of its component
    uniq, inverse, counts = np.unique(roots, return_inverse=True, return_counts=True)
    order = np.lexsort((uniq, -counts))     # largest first, then lowest index
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return rank[inverse], counts[order]


def contact_graph(pos, radius, bonds=None, pairs=None, gap_m=0.0):
    """Pairs in contact (gap <= gap_m, i.e. overlap >= -gap_m) plus bonded pairs, (i, j).

    pairs: candidate pairs (e.g. a Verlet list, a superset of the contacts) to test instead
    of searching all pairs; bonds: (i, j) of bonded pairs, in contact whatever their gap.
    """
    pos = np.asarray(pos, np.float64).reshape(-1, 3)
    radius = np.asarray(radius, np.float64).reshape(-1)
    if pairs is None:
        ci, cj = contact_pairs(pos, radius, gap_m)
    else:
        pi, pj = (np.asarray(a, np.int64) for a in pairs)
        d2 = ((pos[pj] - pos[pi]) ** 2).sum(axis=1)
        touch = d2 <= (radius[pi] + radius[pj] + gap_m) ** 2
        ci, cj = pi[touch], pj[touch]
    if bonds is not None and len(bonds[0]):
        ci = np.concatenate([ci, np.asarray(bonds[0], np.int64)])
        cj = np.concatenate([cj, np.asarray(bonds[1], np.int64)])
    return ci, cj


def main_cluster(pos, radius, bonds=None, pairs=None, gap_m=0.0):
    """Boolean mask of the main cluster: the largest set of balls connected through contacts
    (gap <= gap_m) or bonds. See ``contact_graph`` for ``bonds`` and ``pairs``."""
    n = np.asarray(radius).shape[0]
    if n == 0:
        return np.zeros(0, bool)
    ci, cj = contact_graph(pos, radius, bonds, pairs, gap_m)
    labels, _ = cluster_labels(n, ci, cj)
    return labels == 0


# --------------------------------------------------------------------------- geometry
def column_top(pos, radius, mask=None):
    """max(z + r) over the balls in ``mask`` (all if None); None when there are none."""
    z = np.asarray(pos)[:, 2] + np.asarray(radius)
    if mask is not None:
        z = z[np.asarray(mask, bool)]
    return float(z.max()) if z.size else None


def mean_diameter(radius):
    return float(2.0 * np.mean(radius))


def radial_distance(pos, axis_xy=(0.0, 0.0)):
    pos = np.asarray(pos)
    return np.hypot(pos[:, 0] - axis_xy[0], pos[:, 1] - axis_xy[1])


def outer_diameter(pos, radius, mask=None, axis_xy=(0.0, 0.0)):
    """d = 2 max(rho + r) over the balls in ``mask``; None for an empty set."""
    reach = radial_distance(pos, axis_xy) + np.asarray(radius)
    if mask is not None:
        reach = reach[np.asarray(mask, bool)]
    return float(2.0 * reach.max()) if reach.size else None


def slab_mask(pos, top_z, thickness_m, bottom_z=None):
    """Balls whose centre lies in [top_z - thickness, top_z] (or [bottom_z, top_z])."""
    z = np.asarray(pos)[:, 2]
    lo = top_z - thickness_m if bottom_z is None else bottom_z
    return (z >= lo) & (z <= top_z)


def axial_strain(length0_m, length_m):
    """eps1 = (L0 - L) / L0 (positive: shortening); None if either length is None."""
    if length0_m is None or length_m is None:
        return None
    return float((length0_m - length_m) / length0_m)


def end_diameter(pos, radius, in_main, slab_m, impactor_face_z=None, impactor_radius_m=None,
                 min_main_fraction=MAIN_FRACTION_MIN, axis_xy=(0.0, 0.0)):
    """End diameter d with docs/study.md §4's fallback (see the module docstring).

    Returns a dict: d_m (None if undefined), method ('main_cluster' | 'impacted_end' |
    None), note (None or the reason for a fallback / None value), n_balls (balls measured),
    top_m (the top the slab hangs from).
    """
    pos = np.asarray(pos, np.float64)
    radius = np.asarray(radius, np.float64)
    in_main = np.asarray(in_main, bool)
    n = radius.shape[0]
    frac = in_main.sum() / n if n else 0.0
    top_main = column_top(pos, radius, in_main)
    reason = None
    if frac < min_main_fraction:
        reason = (f"column broke up: the main cluster holds {in_main.sum()} of {n} balls "
                  f"({100 * frac:.0f} % < {100 * min_main_fraction:.0f} %)")
    elif impactor_face_z is not None and top_main < impactor_face_z - slab_m:
        reason = (f"the main cluster (top {top_main * 1e3:.2f} mm) does not reach the impactor "
                  f"face ({impactor_face_z * 1e3:.2f} mm): the impacted end is detached")
    if reason is None:
        sel = in_main & slab_mask(pos, top_main, slab_m)
        return {"d_m": outer_diameter(pos, radius, sel, axis_xy), "method": "main_cluster",
                "note": None, "n_balls": int(sel.sum()), "top_m": top_main}
    if impactor_face_z is None or impactor_radius_m is None:
        return {"d_m": None, "method": None, "n_balls": 0, "top_m": None,
                "note": reason + "; no impactor face to locate the impacted end, so d is "
                                 "not defined"}
    z = pos[:, 2]
    sel = ((z >= impactor_face_z - slab_m) & (z <= impactor_face_z + slab_m)
           & (radial_distance(pos, axis_xy) <= impactor_radius_m + slab_m))
    if not sel.any():
        return {"d_m": None, "method": None, "n_balls": 0, "top_m": None,
                "note": reason + "; and no ball lies at the impacted end"}
    return {"d_m": outer_diameter(pos, radius, sel, axis_xy), "method": "impacted_end",
            "n_balls": int(sel.sum()), "top_m": float(impactor_face_z),
            "note": reason + "; d taken over all balls at the impacted end (docs/study.md §4)"}


def mushroom_profile(pos, radius, mask, slab_m, top_z, floor_z=0.0, axis_xy=(0.0, 0.0)):
    """Outer diameter in consecutive slabs of ``slab_m`` from ``top_z`` down to the floor.

    Returns (z_centre_m, d_m) lists, z ascending; d is None for a slab without balls.
    """
    pos = np.asarray(pos, np.float64)
    mask = np.asarray(mask, bool)
    z = pos[:, 2]
    n_slabs = max(int(math.ceil((top_z - floor_z) / slab_m - 1e-9)), 1)
    z_out, d_out = [], []
    for k in range(n_slabs - 1, -1, -1):          # from the floor up
        hi = top_z - k * slab_m
        lo = hi - slab_m if k < n_slabs - 1 else -np.inf   # the lowest slab takes the rest
        sel = mask & (z >= lo) & (z < hi) if k else mask & (z >= lo)
        z_out.append(float(0.5 * (max(lo, floor_z) + hi)))
        d_out.append(outer_diameter(pos, radius, sel, axis_xy))
    return z_out, d_out


def splashed(mass, in_main):
    """(count, mass fraction) of the balls outside the main cluster."""
    mass = np.asarray(mass, np.float64)
    out = ~np.asarray(in_main, bool)
    total = mass.sum()
    return int(out.sum()), float(mass[out].sum() / total) if total > 0 else 0.0


def ratio(a, b):
    """a / b, None if either is None or b == 0."""
    if a is None or b is None or b == 0:
        return None
    return float(a / b)


# --------------------------------------------------------------------------- time series
def contact_events(time_s, in_contact):
    """First contact, final separation and duration from a sampled contact flag.

    Returns dict first_contact_s, separation_s (first sample of the final contact-free
    stretch), duration_s, n_contact_periods, note (None, or why a value is None).
    """
    t = np.asarray(time_s, np.float64)
    c = np.asarray(in_contact, bool)
    out = {"first_contact_s": None, "separation_s": None, "duration_s": None,
           "n_contact_periods": 0, "note": None}
    if not c.any():
        out["note"] = "the impactor never touched the column"
        return out
    first = int(np.argmax(c))
    out["first_contact_s"] = float(t[first])
    starts = np.flatnonzero(c & ~np.concatenate([[False], c[:-1]]))
    out["n_contact_periods"] = int(starts.size)
    if c[-1]:
        out["note"] = "the impactor was still in contact at the end of the run"
        return out
    last = int(np.flatnonzero(c)[-1])
    out["separation_s"] = float(t[last + 1])
    out["duration_s"] = float(t[last + 1] - t[first])
    return out


def impulse(time_s, force):
    """Trapezoidal integral of a sampled force over time (N s)."""
    t = np.asarray(time_s, np.float64)
    f = np.asarray(force, np.float64)
    if t.size < 2:
        return 0.0
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(t)))


def speed_vs_penetration(length0_m, bottom_height_m, vz_m_s, start=0, stop=None, max_points=200):
    """(penetration_m, speed_m_s) lists, penetration = L0 - lowest impactor point height,
    speed = -vz (downward positive), over samples [start, stop), thinned to max_points."""
    h = np.asarray(bottom_height_m, np.float64)[start:stop]
    v = -np.asarray(vz_m_s, np.float64)[start:stop]
    if h.size > max_points:
        idx = np.unique(np.linspace(0, h.size - 1, max_points).round().astype(int))
        h, v = h[idx], v[idx]
    return [float(x) for x in (length0_m - h)], [float(x) for x in v]


def first_below(time_s, values, threshold, start=0):
    """(index, time) of the first sample at or after ``start`` whose value is below
    ``threshold``, the time interpolated linearly between it and the sample before; None
    if no sample is."""
    v = np.asarray(values, np.float64)
    t = np.asarray(time_s, np.float64)
    hit = np.flatnonzero(v[start:] < threshold)
    if hit.size == 0:
        return None
    i = int(start + hit[0])
    if i == 0 or v[i - 1] == v[i]:
        return i, float(t[i])
    w = (v[i - 1] - threshold) / (v[i - 1] - v[i])
    return i, float(t[i - 1] + w * (t[i] - t[i - 1]))


def energy_balance_error(energy_end, energy_start):
    """Relative energy balance error of the stage (dem.energy.balance_error)."""
    return _energy.balance_error(np.asarray(energy_end, np.float64),
                                 np.asarray(energy_start, np.float64))


# --------------------------------------------------------------------------- one state
def measure_state(pos, radius, mass, bonds=None, pairs=None, slab_m=None, floor_z=0.0,
                  impactor_face_z=None, impactor_radius_m=None,
                  min_main_fraction=MAIN_FRACTION_MIN, contact_gap_m=None):
    """Everything measured on one state of the column balls (pebbles excluded).

    slab_m: top-slab thickness (default SLAB_DIAMETERS mean diameters); contact_gap_m:
    contact tolerance of the clusters (default CONTACT_GAP_DIAMETERS mean diameters).

    Returns dict: in_main (mask), main_fraction, top_m (main-cluster top), length_m
    (top - floor, None if the column broke up), length_note, end (``end_diameter``),
    profile (z_m, d_m), n_splashed, splashed_mass_fraction, splash_note, slab_m.
    """
    pos = np.asarray(pos, np.float64)
    radius = np.asarray(radius, np.float64)
    n = radius.shape[0]
    if slab_m is None:
        slab_m = SLAB_DIAMETERS * mean_diameter(radius)
    if contact_gap_m is None:
        contact_gap_m = CONTACT_GAP_DIAMETERS * mean_diameter(radius)
    in_main = main_cluster(pos, radius, bonds, pairs, contact_gap_m)
    frac = float(in_main.sum() / n) if n else 0.0
    broken = frac < min_main_fraction
    top = column_top(pos, radius, in_main)
    out = {"in_main": in_main, "main_fraction": frac, "top_m": top, "slab_m": float(slab_m),
           "contact_gap_m": float(contact_gap_m)}
    if broken:
        out["length_m"] = None
        out["length_note"] = (f"column broke up: the main cluster holds {in_main.sum()} of {n} "
                              f"balls ({100 * frac:.0f} %), so its top is not the column top")
    else:
        out["length_m"] = top - floor_z
        out["length_note"] = None
    out["end"] = end_diameter(pos, radius, in_main, slab_m, impactor_face_z, impactor_radius_m,
                              min_main_fraction)
    if broken:
        reach = (impactor_radius_m if impactor_radius_m is not None
                 else radial_distance(pos).max()) + slab_m
        pmask = radial_distance(pos) <= reach
        ptop = impactor_face_z if impactor_face_z is not None else column_top(pos, radius, pmask)
        out["profile_note"] = "column broke up: profile over all balls within the impactor radius"
    else:
        pmask, ptop = in_main, top
        out["profile_note"] = None
    out["profile"] = (mushroom_profile(pos, radius, pmask, slab_m, ptop, floor_z)
                      if ptop is not None else ([], []))
    out["n_splashed"], out["splashed_mass_fraction"] = splashed(mass, in_main)
    out["splash_note"] = (None if not broken else
                          "column broke up: the balls outside the main cluster are mostly "
                          "fragments of the column, not splashed grains")
    return out
