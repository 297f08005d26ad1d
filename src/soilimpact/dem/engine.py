"""One DEM cycle and the loop that runs it: neighbours -> forces -> law of motion.

``advance`` (njit) runs up to ``n`` cycles without returning to Python and stops early when
the Verlet list must be rebuilt or something blew up; it is the plain reference loop.
``Simulation`` runs the same cycle with the fast kernels (``serial.py``, ``parallel.py``;
same law, same force sums, same trajectories; one thread or numba threads, bit-identical
for any thread count) and orchestrates: it rebuilds neighbour lists (carrying contact
histories) and the per-rebuild data of the kernels, updates the automatic time step,
evaluates stop conditions every ``check_every`` cycles, logs progress and writes
checkpoints.
"""
import logging
import os
import time
from dataclasses import dataclass

import numba
import numpy as np
from numba import njit

from . import energy as en
from . import parallel, serial
from .bundles import Balls, Clumps, Control, Pairs, Scratch, Walls, law_params
from .clump import bodies_kinetic_energy, integrate_bodies, place_pebbles
from .contact_lists import BALL_BLOCK, NBS, prepare_pairs, prepare_walls
from .forces import (
    ERR_NONFINITE,
    ERR_OVERLAP,
    pair_forces,
    pairs_dashpot_power,
    wall_forces,
    walls_dashpot_power,
)
from .integrate import (
    contact_duration,
    integrate_balls,
    integrate_walls,
    kinetic_energy,
    stiffness_timestep,
)
from .neighbours import (
    build_pairs,
    carry_history,
    displacement_weights,
    max_displacement2,
    rebuild_needed,
)
from .ordering import spatial_order
from .parallel import SCHED_PAR, SCHED_SER, SCHED_SIZE
from .rolling import reference_rolling
from .serial import NEED_NONE, NEED_REBUILD, NEED_WALLS

log = logging.getLogger("soilimpact.dem")

#: How often (wall seconds) ``Simulation.run`` asks the thread policy for a thread count.
THREAD_POLL_S = 2.0
_thread_policy = [None]


def set_thread_policy(policy):
    """A process-wide source of the thread count: ``policy()`` -> threads, asked every
    THREAD_POLL_S by ``Simulation.run`` of every simulation whose threads come from the
    environment (``threads=None``), or None to stop asking. The bits do not depend on the
    thread count, so a count changed mid-run changes none (``stages.cores.CoreShare``: a job
    takes the cores the other jobs of its run leave idle)."""
    _thread_policy[0] = policy


class BlowUpError(RuntimeError):
    """The run went numerically wrong; the message names the step, time and balls."""


@dataclass(frozen=True)
class ContactParams:
    """The contact model's parameters, SI, PFC semantics (see contact.py)."""
    emod_Pa: float
    ks_over_kn: float
    fric: float
    dp_nratio: float = 0.0
    dp_sratio: float = 0.0
    dp_mode: int = 0
    cb_tenf_N: float = 0.0
    cb_shearf_N: float = 0.0
    shear_limited: bool = True
    # benchmark-workload law only (0 in the study): constant stiffnesses, LAMMPS dashpot
    kn_const_N_m: float = 0.0
    ks_const_N_m: float = 0.0
    gamma_n_per_s: float = 0.0
    # PFC's rolling resistance (rrlinear, contact.py): |M_r| <= rr_fric Rbar Fn; 0: off
    rr_fric: float = 0.0

    @classmethod
    def from_config(cls, material):
        """From the ``material`` section of the study config (see config/config.yaml)."""
        kr = float(material["kratio"])
        if material["kratio_definition"] == "kn_over_ks":
            ks_over_kn = 1.0 / kr          # PFC: kratio = kn/ks
        else:
            ks_over_kn = kr
        shear_limited = not (material["cb_shearf_N"] == 0
                             and material["cb_shearf_zero_means"] == "no_limit")
        return cls(emod_Pa=float(material["emod_Pa"]), ks_over_kn=ks_over_kn,
                   fric=float(material["fric"]), dp_nratio=float(material["dp_nratio"]),
                   dp_sratio=float(material["dp_sratio"]), dp_mode=int(material["dp_mode"]),
                   cb_tenf_N=float(material["cb_tenf_N"]),
                   cb_shearf_N=float(material["cb_shearf_N"]), shear_limited=shear_limited,
                   rr_fric=float(material.get("rr_fric", 0.0)))


@njit(cache=True)
def advance(n, balls, clumps, walls, pairs, law, control, energy, err, dwt):
    """Run up to n cycles; returns (cycles done, rebuild needed). The bundles of bundles.py:
    balls, clumps, walls, pairs (the Verlet list, int64), law (LawParams), control; dwt:
    the balls' displacement weights of the rebuild test (neighbours.displacement_weights)."""
    pos = balls.pos
    vel = balls.vel
    angvel = balls.angvel
    force = balls.force
    torque = balls.torque
    fmag = balls.fmag
    pos_ref = balls.pos_ref
    wforce = walls.force
    pair_fn = pairs.fn
    pair_bonded = pairs.bonded
    gravity = control.gravity
    local_damping = control.local_damping
    dt = control.dt
    max_overlap_fraction = control.max_overlap_fraction
    half_skin2 = control.half_skin2
    # the contacts the law ran for at the last step (forces.py: the dashpot work): the
    # call opens those active at its start and closes those active at its end
    ran = np.zeros(pairs.i.shape[0], np.uint8)
    for p in range(pairs.i.shape[0]):
        ran[p] = 1 if pair_fn[p] != 0.0 or pair_bonded[p] != 0 else 0
    wfn = np.zeros((pos.shape[0], walls.kind.shape[0]))
    energy[en.E_DASHPOT] -= 0.25 * dt * pairs_dashpot_power(pairs, ran, balls, law, dt)
    done = n
    rebuild = False
    for s in range(n):
        force[:] = 0.0
        torque[:] = 0.0
        fmag[:] = 0.0
        wforce[:] = 0.0
        energy[en.E_STRAIN] = 0.0
        if law.rolling:                            # its moments lead the torque sums
            reference_rolling(pairs, balls, walls, law, dt, energy)
        pair_forces(pairs, balls, ran, law, dt, max_overlap_fraction, energy, err)
        if err[0] != 0:
            return s, False
        wall_forces(walls, balls, wfn, law, dt, max_overlap_fraction, energy, err)
        if err[0] != 0:
            return s, False
        integrate_balls(pos, vel, angvel, force, torque, balls.mass, balls.inertia, balls.fixed,
                        balls.body, gravity, local_damping, dt, energy, err)
        if err[0] != 0:
            return s, False
        integrate_bodies(clumps.bpos, clumps.bvel, clumps.bquat, clumps.bangmom, clumps.bmass,
                         clumps.binertia, pos, vel, angvel, force, torque, balls.body,
                         balls.offset, gravity, local_damping, dt, energy)
        integrate_walls(walls.point, walls.vel, walls.mass, walls.active, wforce, gravity, dt,
                        energy)
        if (max_displacement2(pos, pos_ref) > half_skin2
                and rebuild_needed(pos, pos_ref, dwt, balls.body, True, half_skin2)):
            done = s + 1
            rebuild = True
            break
    energy[en.E_DASHPOT] += 0.25 * dt * (pairs_dashpot_power(pairs, ran, balls, law, dt)
                                         + walls_dashpot_power(wfn, walls, balls, law, dt))
    return done, rebuild


@njit(cache=True)
def active_contacts(pair_i, pair_j, pos, radius, bonded, count_bonds, body, with_body,
                    per_ball):
    """Active contacts of the pair list (overlapping, or bonded when ``count_bonds``):
    their number, and each ball's count added to ``per_ball`` (length 0: not wanted).
    with_body >= 0: only the contacts of clump ``with_body`` with other balls (-2: all)."""
    total = 0
    count = per_ball.shape[0] > 0
    for p in range(pair_i.shape[0]):
        i = pair_i[p]
        j = pair_j[p]
        if with_body >= 0 and (body[i] == with_body) == (body[j] == with_body):
            continue
        dx = pos[j, 0] - pos[i, 0]
        dy = pos[j, 1] - pos[i, 1]
        dz = pos[j, 2] - pos[i, 2]
        rs = radius[i] + radius[j]
        if (count_bonds and bonded[p] > 0) or dx * dx + dy * dy + dz * dz < rs * rs:
            total += 1
            if count:
                per_ball[i] += 1
                per_ball[j] += 1
    return total


class Simulation:
    """A model, its contact parameters and the run controls.

    gravity_m_s2: vector; local_damping: alpha (0 for dynamic stages); timestep_safety and
    steps_per_contact: dt = min(safety * stiffness_timestep, contact_duration /
    steps_per_contact) (recomputed at each neighbour rebuild) unless dt_s is given; skin_m:
    Verlet skin; rebuild_clearance_m: a grain in flight (no neighbour within the skin)
    triggers a rebuild only once it has moved half its clearance, credited up to this, not
    half a skin (neighbours.displacement_weights: the same contacts, fewer rebuilds while
    grains splash; 0 = off, the plain skin test); max_overlap_fraction: blow-up guard. energy and
    restore_dt_s resume a saved run (io.load_state) without recomputing anything.
    threads: numba threads for the cycle (None: the environment variable
    ``SOILIMPACT_THREADS``, else 1); results are bit-identical for any thread count. With
    threads, the ball ranges are re-cut from their measured times every ``rebalance_every``
    cycles (attribute, default 32; 0: static ranges, always parallel) and cycles run on one
    thread while the threads measure slower (``n_rebalances``, ``n_serial_cycles`` count
    both; ``thread_timing()`` says where the threads' time went); this changes no bit
    either. The kernels release the GIL, so separate simulations can run side by side on
    Python threads (one simulation is not to be called from two threads at once).
    Changes made to the model between calls (radii, masses, inertias, walls, bonds,
    velocities, parameters, added or removed balls) are picked up by the next call; balls
    moved by hand by more than half a skin need ``rebuild()``, as in the reference loop.
    """

    def __init__(self, model, params, gravity_m_s2=(0.0, 0.0, 0.0), local_damping=0.0,
                 timestep_safety=0.8, skin_m=2e-4, max_overlap_fraction=0.5, dt_s=None,
                 energy=None, restore_dt_s=None, threads=None, steps_per_contact=20.0,
                 rebuild_clearance_m=0.0):
        self.model = model
        self.params = params
        self.gravity = np.asarray(gravity_m_s2, np.float64).reshape(3).copy()
        self.local_damping = float(local_damping)
        self.timestep_safety = float(timestep_safety)
        self.steps_per_contact = float(steps_per_contact)
        if not self.steps_per_contact > 0.0:
            raise ValueError(f"steps_per_contact must be > 0, not {steps_per_contact}")
        self.skin_m = float(skin_m)
        self.rebuild_clearance_m = float(rebuild_clearance_m)
        if not self.rebuild_clearance_m >= 0.0:
            raise ValueError(f"rebuild_clearance_m must be >= 0, not {rebuild_clearance_m}")
        self.max_overlap_fraction = float(max_overlap_fraction)
        self.fixed_dt = dt_s
        self.dt_s = float(dt_s) if dt_s is not None else 0.0
        self.energy = en.new_energy() if energy is None else np.asarray(energy, np.float64)
        self.err = np.zeros(3, np.int64)
        self.fmag = np.zeros(model.n_balls)
        self.n_rebuilds = 0
        self.n_wall_rebuilds = 0
        self.n_rebalances = 0              # re-cuts of the threads' ball ranges (kernels)
        # cycles between two re-cuts of the threads' ranges from their measured times
        # (0: the static cut of parallel.thread_bounds); the results do not depend on it
        self.rebalance_every = 32
        # the kernels' parallel/serial schedule state and their cycle times (thread_timing)
        self._sched = np.zeros(SCHED_SIZE)
        self.n_serial_cycles = 0           # cycles run serially by the threaded kernels
        self.lost_bonds = 0
        self.threads_from_policy = threads is None     # set_thread_policy may change them
        if threads is None:
            threads = int(os.environ.get("SOILIMPACT_THREADS", "1") or 1)
        self.threads = int(threads)
        self._k = None                     # per-rebuild data of the kernels (see _prepare)
        if model.pos_ref_m.shape[0] != model.n_balls or np.isinf(model.pos_ref_m).any():
            self.rebuild()
        elif restore_dt_s is not None:
            self.dt_s = float(restore_dt_s)
        else:
            self.update_timestep()

    # ---------------------------------------------------------------- neighbours, dt
    def rebuild(self):
        m = self.model
        if self.fmag.shape[0] != m.n_balls:
            self.fmag = np.zeros(m.n_balls)
        new_i, new_j = build_pairs(m.pos_m, m.radius_m, m.body, m.fixed, self.skin_m)
        # the rolling moments are carried only where they may be non-zero
        rolling = self.params.rr_fric > 0.0 or m.pair_rmom_N_m.any()
        old_rmom = m.pair_rmom_N_m if rolling else np.zeros((0, 3))
        shear, fn, bonded, rmom, lost = carry_history(m.pair_i, m.pair_j, m.pair_shear_N,
                                                      m.pair_fn_N, m.pair_bonded, old_rmom,
                                                      new_i, new_j, m.n_balls)
        if lost:
            log.warning("%d bonded pairs separated beyond the Verlet skin: counted broken", lost)
            self.lost_bonds += lost
        m.pair_i, m.pair_j = new_i, new_j
        m.pair_shear_N, m.pair_fn_N, m.pair_bonded, m.pair_rmom_N_m = shear, fn, bonded, rmom
        m.pos_ref_m = m.pos_m.copy()
        self.n_rebuilds += 1
        self.update_timestep()
        self._prepare()

    def sort_balls(self, cell_m=None):
        """Put the balls in spatial order in memory (``ordering.spatial_order``; cells of
        side 2 r_max + skin, the neighbour search's, by default); the same physics, faster
        cycles. Returns the order applied (new index -> old index)."""
        m = self.model
        if cell_m is None:
            cell_m = 2.0 * float(m.radius_m.max()) + self.skin_m if m.n_balls else 1.0
        order = spatial_order(m.pos_m, m.body, cell_m)
        self.permute_balls(order)
        return order

    def permute_balls(self, order):
        """Reorder the balls (new ball k is old ball ``order[k]``, see
        ``Model.permute_balls``) between two cycles; the run goes on unchanged."""
        self.model.permute_balls(order)
        if self.fmag.shape[0] == len(order):
            self.fmag = np.ascontiguousarray(self.fmag[np.asarray(order)])
        self._k = None                     # the kernels' per-pair data are redone

    # ---------------------------------------------------------------- kernel data
    def _pair_key(self):
        p = self.params
        return (p.emod_Pa, p.ks_over_kn, p.dp_nratio, p.dp_sratio, p.kn_const_N_m,
                p.ks_const_N_m, p.gamma_n_per_s)

    def _wall_key(self):
        m = self.model
        return (m.wkind, m.wdir, m.wradius_m, m.wextent_m, m.wmass_kg, m.wactive)

    def _prepare(self):
        """Per-pair constants, offsets and contact lists for the model's current pair list,
        then the wall candidates. Called after every rebuild and whenever their inputs
        changed (``_check_prepared``)."""
        m = self.model
        n, npair = m.n_balls, m.pair_i.shape[0]
        nblk = (n + BALL_BLOCK - 1) // BALL_BLOCK
        # working arrays allocated by numpy (transparent huge pages: fewer TLB misses)
        pi, pj = np.empty(npair, np.uint32), np.empty(npair, np.uint32)
        iptr, inv = np.empty(n + 1, np.int64), np.empty((n, 2))
        if not prepare_pairs(m.pair_i, m.pair_j, m.mass_kg, m.inertia_kg_m2, n, pi, pj,
                                iptr, inv):
            raise ValueError("Model pair list is not sorted by (i, j) with i < j < n_balls")
        self._k = {"pair_i": m.pair_i, "pair_key": self._pair_key(),
                   "radius": m.radius_m.copy(), "mass": m.mass_kg.copy(),
                   "inertia": m.inertia_kg_m2.copy(), "pi": pi, "pj": pj, "iptr": iptr,
                   "inv": inv, "bs": np.empty((n, NBS)), "acc": np.zeros((n, 8)),
                   "lbuf": np.empty(npair, np.uint32), "nwbuf": np.empty(npair, np.uint32),
                   # contact lists per block of balls, sorted into touching / apart / far
                   # apart at the next cycle (nl[2] = 1); nseg: per block, their lengths
                   # and how far ahead the sweep prefetches (contact_lists.classify)
                   "nseg": np.zeros((nblk, 6), np.int64),
                   "alist": np.zeros(npair, np.uint32), "ilist": np.zeros(npair, np.uint32),
                   "flist": np.zeros(npair, np.uint32), "fgap": np.zeros(npair),
                   "bdisp": np.zeros(nblk),        # per block: its balls' largest displacement
                   "gbuf": np.empty(npair, np.uint32),
                   "nl": np.array([0, 0, 1], np.int64), "dwt": self._displacement_weights()}
        self._prepare_walls()

    def _displacement_weights(self):
        """The balls' weights in the rebuild test, from the positions of the last build
        (pos_ref: the same after a resume) and its pair list."""
        m = self.model
        return displacement_weights(m.pos_ref_m, m.radius_m, m.body, m.fixed, m.pair_i,
                                    m.pair_j, self.skin_m, self.rebuild_clearance_m)

    def _prepare_walls(self):
        m, p = self.model, self.params
        # candidates within skin + 2 e: a ball moves < 2 e from here before the next full
        # rebuild (< e from pos_ref, twice; e = skin/2 but for a grain in flight, see
        # displacement_weights), a wall < skin/2 before the next wall rebuild
        k = self._k
        reach = self.skin_m * (1.0 + 1.0 / np.sqrt(k["dwt"]))
        bw_ptr, bw_w, wk, wc_ptr, wc_idx, wc_ball = prepare_walls(
            m.wkind, m.wpoint_m, m.wdir, m.wradius_m, m.wextent_m, m.wmass_kg, m.wactive,
            m.pos_m, m.radius_m, m.mass_kg, m.wshear_N, reach, law_params(p))
        k.update(bw_ptr=bw_ptr, bw_w=bw_w, wk=wk, wc_ptr=wc_ptr, wc_idx=wc_idx, wc_ball=wc_ball,
                 wall_key=tuple(a.copy() for a in self._wall_key()),
                 wpoint_ref=m.wpoint_m.copy(), wshear=m.wshear_N)
        if p.rr_fric > 0.0 and m.wrmom_N_m.shape == m.wshear_N.shape:
            # the rolling moments of the balls out of reach (rolling.fast_rolling)
            far = np.ones(m.wshear_N.shape[:2], bool)
            far[wc_ball, bw_w] = False
            m.wrmom_N_m[far] = 0.0
        # the pebbles a contact can reach (a pair or a wall candidate) and the others, which
        # the fast kernels place only when they could have moved half a skin (finish_step)
        peb = m.body >= 0
        reach = np.zeros(m.n_balls, bool)
        reach[m.pair_i] = True
        reach[m.pair_j] = True
        reach[wc_ball] = True
        k.update(pact=np.flatnonzero(peb & reach).astype(np.int64),
                 pinact=np.flatnonzero(peb & ~reach).astype(np.int64),
                 pwork=np.zeros((m.n_bodies, 9)))
        # the kernels' bundle of these arrays (bundles.Scratch), filled in place by them
        k["scratch"] = Scratch(**{f: k[f] for f in Scratch._fields})
        self.n_wall_rebuilds += 1

    def _check_prepared(self):
        """Redo the per-rebuild data of the kernels when the model (radii, masses, pair
        list, walls) or the contact parameters were changed from outside since."""
        m = self.model
        if m.pos_ref_m.shape[0] != m.n_balls or not np.isfinite(m.pos_ref_m).all():
            self.rebuild()                 # contacts were invalidated (balls added/removed)
            return
        k = self._k
        if (k is None or k["pair_i"] is not m.pair_i or k["pair_key"] != self._pair_key()
                or not np.array_equal(k["radius"], m.radius_m)
                or not np.array_equal(k["mass"], m.mass_kg)
                or not np.array_equal(k["inertia"], m.inertia_kg_m2)):
            self._prepare()
            return
        if (k["wshear"] is not m.wshear_N
                or not all(a.shape == b.shape and np.array_equal(a, b)
                           for a, b in zip(k["wall_key"], self._wall_key()))
                or (m.n_walls and np.max(np.sum((m.wpoint_m - k["wpoint_ref"]) ** 2, axis=1))
                    > (0.5 * self.skin_m) ** 2)):
            self._prepare_walls()

    def update_timestep(self):
        if self.fixed_dt is not None:
            self.dt_s = float(self.fixed_dt)
            return
        m, p = self.model, self.params
        dt = stiffness_timestep(m.pair_i, m.pair_j, m.pair_bonded, m.pos_m, m.radius_m,
                                m.mass_kg, m.inertia_kg_m2, m.body, m.fixed, m.bpos_m,
                                m.bmass_kg, m.binertia_kg_m2, m.wkind, m.wactive, p.emod_Pa,
                                p.ks_over_kn, p.dp_nratio, p.dp_sratio, p.kn_const_N_m,
                                p.ks_const_N_m)
        # every pair of the neighbour list resolved (those about to touch too): the
        # stability bound alone leaves a soft contact a handful of steps
        t_c = contact_duration(m.pair_i, m.pair_j, m.radius_m, m.mass_kg, m.fixed, m.wmass_kg,
                               m.wactive, p.emod_Pa, p.ks_over_kn, p.dp_nratio,
                               p.kn_const_N_m, p.gamma_n_per_s)
        self.dt_s = min(self.timestep_safety * dt, t_c / self.steps_per_contact)

    # ---------------------------------------------------------------- stepping
    def _bundles(self, pair_i, pair_j):
        """The model's state, the law and the controls as the kernels' bundles (bundles.py;
        the pair list's indices as given): built at every call, so that arrays the model
        was given since, and parameters changed since, are the ones the kernels see."""
        m, p = self.model, self.params
        if p.rr_fric > 0.0:
            # the rolling moments' histories fit the pair list and the walls (a model
            # from an older state file, a pair list set by hand): zero where they do not
            if m.pair_rmom_N_m.shape != m.pair_shear_N.shape:
                m.pair_rmom_N_m = np.zeros(m.pair_shear_N.shape)
            if m.wrmom_N_m.shape != m.wshear_N.shape:
                m.wrmom_N_m = np.zeros(m.wshear_N.shape)
        balls = Balls(m.pos_m, m.vel_m_s, m.angvel_rad_s, m.force_N, m.torque_N_m, self.fmag,
                      m.radius_m, m.mass_kg, m.inertia_kg_m2, m.fixed, m.body, m.offset_body_m,
                      m.pos_ref_m)
        clumps = Clumps(m.bpos_m, m.bvel_m_s, m.bquat, m.bangmom_kg_m2_s, m.bmass_kg,
                        m.binertia_kg_m2)
        walls = Walls(m.wkind, m.wpoint_m, m.wdir, m.wradius_m, m.wextent_m, m.wvel_m_s,
                      m.wmass_kg, m.wactive, m.wfric, m.wforce_N, m.wshear_N, m.wrmom_N_m)
        pairs = Pairs(pair_i, pair_j, m.pair_shear_N, m.pair_fn_N, m.pair_bonded,
                      m.pair_rmom_N_m)
        control = Control(self.gravity, float(self.local_damping), float(self.dt_s),
                          float(self.max_overlap_fraction), float((0.5 * self.skin_m) ** 2))
        return balls, clumps, walls, pairs, law_params(p), control

    def _advance(self, n):
        """Up to n cycles in the kernels; returns (cycles done, serial.NEED_*)."""
        self._check_prepared()
        m, k = self.model, self._k
        if self.fmag.shape[0] != m.n_balls:
            self.fmag = np.zeros(m.n_balls)
        balls, clumps, walls, pairs, law, control = self._bundles(k["pi"], k["pj"])
        args = (n, balls, clumps, walls, pairs, k["scratch"], law, control, self.energy,
                self.err)
        threads = max(1, int(self.threads))
        if threads > 1:
            # the balls are cut into `threads` ranges whatever numba's thread count (the
            # bits do not depend on either); numba cannot run more than NUMBA_NUM_THREADS
            numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
            res = parallel.advance_parallel(threads, self.rebalance_every, self._sched, *args)
            self.n_serial_cycles += int(k["nl"][0])
            k["nl"][0] = 0
            self.n_rebalances += int(k["nl"][1])
            k["nl"][1] = 0
            return res
        return serial.advance_serial(*args)

    def _advance_reference(self, n):
        """Up to n cycles of the plain reference loop ``advance`` (for tests)."""
        m = self.model
        done, need = advance(n, *self._bundles(m.pair_i, m.pair_j), self.energy, self.err,
                             self._displacement_weights())
        return done, NEED_REBUILD if need else NEED_NONE

    def cycle(self, n, reference=False):
        """Run exactly n cycles (rebuilding neighbours as needed).

        reference: run the plain reference loop ``advance`` instead of the fast kernels
        (the same trajectory; for tests and debugging).
        """
        m = self.model
        step = self._advance_reference if reference else self._advance
        left = int(n)
        while left > 0:
            done, need = step(left)
            # time and step advance by the cycles actually done, also on a blow-up
            m.step += int(done)
            m.time_s += done * self.dt_s
            if self.err[0] != 0:
                self._raise_blowup()
            left -= int(done)
            if need == NEED_REBUILD:
                self.rebuild()
            elif need == NEED_WALLS:
                self._prepare_walls()
        self.energy[en.E_KINETIC] = self.kinetic_energy()

    def set_threads(self, threads):
        """Run the next cycles on ``threads`` threads (the same bits for any count)."""
        threads = max(1, int(threads))
        if threads != self.threads:
            log.info("step %d: %d -> %d threads", self.model.step, self.threads, threads)
            self.threads = threads

    def _raise_blowup(self):
        m = self.model
        code, i, j = (int(x) for x in self.err)
        ids = [int(m.ball_id[i])]
        if j >= 0 and j != i:
            ids.append(int(m.ball_id[j]))
        if code == ERR_OVERLAP:
            what = (f"overlap beyond {self.max_overlap_fraction} of the smaller radius "
                    f"between ball ids {ids}" + (f" and wall {-1 - j}" if j < 0 else ""))
        elif code == ERR_NONFINITE:
            what = f"non-finite velocity of ball id {ids[0]}"
        else:
            what = f"error code {code} at ball ids {ids}"
        self.err[:] = 0
        raise BlowUpError(f"numerical blow-up at step {m.step}, time {m.time_s:.9g} s "
                          f"(dt {self.dt_s:.3g} s): {what}")

    def run(self, max_steps, stop=None, check_every=1000, progress=None, checkpoint=None,
            label="run"):
        """Cycle until ``stop(sim)`` is true (checked every ``check_every`` cycles) or
        ``max_steps`` cycles have run. Returns True when stopped by the condition.

        progress: seconds between progress log lines (None: silent; with threads, each
        line also says what they gain, ``thread_timing``);
        checkpoint: (every_steps, callable(sim)) or None.
        """
        start_step = self.model.step
        t0 = time.perf_counter()
        last_log = t0
        last_poll = -np.inf
        next_ckpt = None
        if checkpoint is not None:
            next_ckpt = start_step + checkpoint[0]
        while True:
            done = self.model.step - start_step
            if stop is not None and stop(self):
                return True
            if done >= max_steps:
                return False
            n = min(check_every, max_steps - done)
            if next_ckpt is not None:
                n = min(n, max(next_ckpt - self.model.step, 1))
            if _thread_policy[0] is not None and self.threads_from_policy:
                if time.perf_counter() - last_poll >= THREAD_POLL_S:
                    last_poll = time.perf_counter()
                    self.set_threads(_thread_policy[0]())
            self.cycle(n)
            now = time.perf_counter()
            if next_ckpt is not None and self.model.step >= next_ckpt:
                checkpoint[1](self)
                next_ckpt = self.model.step + checkpoint[0]
            if progress is not None and now - last_log >= progress:
                last_log = now
                rate = (self.model.step - start_step) / max(now - t0, 1e-9)
                eta = (max_steps - (self.model.step - start_step)) / max(rate, 1e-9)
                tt = self.thread_timing() if self.threads > 1 else None
                split = ("" if not tt or tt["serial_over_parallel_cycle"] is None else
                         f"; {self.threads:d} threads: cycle gain "
                         f"{tt['serial_over_parallel_cycle']:.2f} (ranges' time / serial cycle "
                         f"{tt['ranges_over_serial_cycle']:.2f}, wait "
                         f"{tt['slowest_over_mean_range']:.3f}, hand-over "
                         f"{tt['cycle_over_slowest_range']:.3f})")
                log.info("%s: step %d, t = %.6g s, dt = %.3g s, %.0f steps/s, "
                         "%.3g particle-steps/s, ETA at most %.0f s%s", label, self.model.step,
                         self.model.time_s, self.dt_s, rate, rate * self.model.n_balls, eta,
                         split)

    # ---------------------------------------------------------------- measures
    def kinetic_energy(self):
        m = self.model
        e = kinetic_energy(m.vel_m_s, m.angvel_rad_s, m.mass_kg, m.inertia_kg_m2, m.body,
                           m.fixed)
        e += bodies_kinetic_energy(m.bvel_m_s, m.bquat, m.bangmom_kg_m2_s, m.bmass_kg,
                                   m.binertia_kg_m2)
        for w in range(m.n_walls):
            if m.wmass_kg[w] > 0 and m.wactive[w]:
                e += 0.5 * m.wmass_kg[w] * float(m.wvel_m_s[w] @ m.wvel_m_s[w])
        return e

    def unbalanced(self):
        """PFC-style unbalanced-force measures of the free balls from the last cycle.

        Returns (aratio, max_unbalanced_N, mean_unbalanced_N): aratio = mean |F_unbal| /
        mean applied force, the applied force of a ball being the sum of its contact-force
        magnitudes plus its weight (dimensionless, as PFC's ``solve ratio-average``).
        """
        m = self.model
        free = (m.body < 0) & (m.fixed == 0)
        if not free.any():
            return 0.0, 0.0, 0.0
        weight = m.mass_kg[free, None] * self.gravity[None, :]
        unbal = np.linalg.norm(m.force_N[free] + weight, axis=1)
        applied = self.fmag[free] + np.linalg.norm(weight, axis=1)
        mean_applied = applied.mean()
        ratio = unbal.mean() / mean_applied if mean_applied > 0 else 0.0
        return float(ratio), float(unbal.max()), float(unbal.mean())

    def install_bonds(self, gap_m=0.0):
        """Bond every ball-ball contact with gap <= gap_m (PFC ``contact method bond gap``)."""
        m = self.model
        if gap_m >= self.skin_m:
            raise ValueError(f"bond gap {gap_m} m must be below the Verlet skin {self.skin_m} m")
        d = np.linalg.norm(m.pos_m[m.pair_j] - m.pos_m[m.pair_i], axis=1)
        gap = d - m.radius_m[m.pair_i] - m.radius_m[m.pair_j]
        sel = gap <= gap_m
        m.pair_bonded[sel] = 1
        if self._k is not None:
            self._k["nl"][2] = 1           # the kernels' contact lists sorted again
        return int(sel.sum())

    def unbond_all(self):
        self.model.pair_bonded[:] = 0

    def thread_timing(self):
        """Where the threaded cycles' time went, summed over this simulation's calls so far
        (the time-stamp counter the threads' schedule reads; on a machine without one the
        ratios are None). The cycles of a parallel window and the serial windows it probes
        ran in the same process, minutes apart at most, so their ratios are free of the
        machine's drift that ratios between runs carry:

        - ``parallel_cycles``, ``serial_cycles``: how many of each;
        - ``serial_over_parallel_cycle``: a serial cycle's mean time over a parallel
          one's, the threads' gain on a cycle;
        - ``ranges_over_serial_cycle``: the ranges' summed time per parallel cycle over
          a serial cycle: 1 if the T ranges together cost one serial cycle; above 1 by the
          decomposition's own work (the cross pairs) and by the ranges running slower
          side by side than one thread alone;
        - ``slowest_over_mean_range``: the wait for the slowest range of each cycle;
        - ``cycle_over_slowest_range``: the hand-over (the serial end of the cycle, the
          threads meeting).

        So serial_over_parallel_cycle = T / (ranges_over_serial_cycle *
        slowest_over_mean_range * cycle_over_slowest_range), T the ranges per cycle.
        """
        s = self._sched
        npar, tpar, tslow, tsum, nrange = s[SCHED_PAR:SCHED_PAR + 5]
        nser, tser = s[SCHED_SER:SCHED_SER + 2]
        out = {"parallel_cycles": int(npar), "serial_cycles": int(nser),
               "serial_over_parallel_cycle": None, "ranges_over_serial_cycle": None,
               "slowest_over_mean_range": None, "cycle_over_slowest_range": None}
        if npar > 0 and tslow > 0 and tsum > 0:
            out["slowest_over_mean_range"] = float((tslow / npar) / (tsum / nrange))
            out["cycle_over_slowest_range"] = float(tpar / tslow)
            if nser > 0 and tser > 0:
                out["serial_over_parallel_cycle"] = float((tser / nser) / (tpar / npar))
                out["ranges_over_serial_cycle"] = float((tsum / npar) / (tser / nser))
        return out

    def contact_count(self):
        """Active ball-ball contacts (overlapping or bonded), per ball and in total."""
        m = self.model
        per_ball = np.zeros(m.n_balls, np.int64)
        total = active_contacts(m.pair_i, m.pair_j, m.pos_m, m.radius_m, m.pair_bonded,
                                True, m.body, -2, per_ball)
        return per_ball, int(total)

    def place_pebbles(self):
        """Re-place pebbles after a clump was moved by hand (set-up)."""
        m = self.model
        place_pebbles(m.bpos_m, m.bvel_m_s, m.bquat, m.bangmom_kg_m2_s, m.binertia_kg_m2,
                      m.pos_m, m.vel_m_s, m.angvel_rad_s, m.body, m.offset_body_m)

    def energy_dict(self):
        d = en.as_dict(self.energy)
        return d
