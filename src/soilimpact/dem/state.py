"""Model state as flat arrays (structure of arrays): balls, rigid clumps, walls, contacts.

Nothing here computes physics; it only holds and grows arrays during set-up. The engine's
kernels take these arrays one by one.

Balls: every sphere is a ball, including the pebbles of clumps (``body >= 0``). A pebble's
``mass`` is its clump's mass (the inertial mass a contact sees) and it is moved by its clump,
never integrated on its own.
Walls: one record per wall, ``kind`` WALL_PLANE (infinite plane, balls on the side the normal
points to), WALL_CYLINDER (inside of a cylinder of finite axial extent) or WALL_DISC (a plane
face of finite radius, e.g. a flat impactor). A wall moves with a prescribed velocity, or,
when its mass is > 0, as a free rigid translating body.
"""
from dataclasses import dataclass, field, fields

import numpy as np

WALL_PLANE = 0
WALL_CYLINDER = 1
WALL_DISC = 2


# the per-ball arrays (first axis: the ball), which follow their ball when balls are
# removed or reordered; pos_ref_m is per ball only while the contact list is valid
BALL_ARRAYS = ("pos_m", "vel_m_s", "angvel_rad_s", "radius_m", "mass_kg", "inertia_kg_m2",
               "fixed", "body", "offset_body_m", "ball_id", "force_N", "torque_N_m",
               "wshear_N", "wrmom_N_m")


def _f(*shape):
    return np.zeros(shape, dtype=np.float64)


def _zeros(*shape, dtype=np.float64):
    """A dataclass field whose default is a new array of zeros of that shape."""
    return field(default_factory=lambda: np.zeros(shape, dtype))


def sphere_inertia(mass_kg, radius_m):
    """Moment of inertia of a solid sphere, 2/5 m r^2 (kg m^2): every free ball's, unless a
    stage scales it (``integrate.rotational_scaling``)."""
    return 0.4 * mass_kg * radius_m ** 2


@dataclass
class Model:
    # balls (N)
    pos_m: np.ndarray = _zeros(0, 3)
    vel_m_s: np.ndarray = _zeros(0, 3)
    angvel_rad_s: np.ndarray = _zeros(0, 3)
    radius_m: np.ndarray = _zeros(0)
    mass_kg: np.ndarray = _zeros(0)
    inertia_kg_m2: np.ndarray = _zeros(0)
    fixed: np.ndarray = _zeros(0, dtype=np.uint8)    # 1: velocity and spin held
    body: np.ndarray = _zeros(0, dtype=np.int64)     # clump index, -1 free
    offset_body_m: np.ndarray = _zeros(0, 3)         # pebble offset, body frame
    ball_id: np.ndarray = _zeros(0, dtype=np.int64)  # stable id (output)
    # clumps (B)
    bpos_m: np.ndarray = _zeros(0, 3)
    bvel_m_s: np.ndarray = _zeros(0, 3)
    bquat: np.ndarray = _zeros(0, 4)                 # w, x, y, z body->space
    bangmom_kg_m2_s: np.ndarray = _zeros(0, 3)       # space frame
    bmass_kg: np.ndarray = _zeros(0)
    binertia_kg_m2: np.ndarray = _zeros(0, 3)        # principal, body frame
    # walls (W)
    wkind: np.ndarray = _zeros(0, dtype=np.int64)
    wpoint_m: np.ndarray = _zeros(0, 3)
    wdir: np.ndarray = _zeros(0, 3)                  # plane normal / axis
    wradius_m: np.ndarray = _zeros(0)                # cylinder / disc radius
    wextent_m: np.ndarray = _zeros(0, 2)             # axial range (cylinder)
    wvel_m_s: np.ndarray = _zeros(0, 3)
    wmass_kg: np.ndarray = _zeros(0)                 # 0: prescribed velocity
    wactive: np.ndarray = _zeros(0, dtype=np.uint8)
    wfric: np.ndarray = _zeros(0)
    wforce_N: np.ndarray = _zeros(0, 3)              # force of balls on wall
    wshear_N: np.ndarray = _zeros(0, 0, 3)           # (N, W, 3) history
    wrmom_N_m: np.ndarray = _zeros(0, 0, 3)          # (N, W, 3) rolling moment history
    # ball-ball contacts (P), sorted by (i, j), i < j; rebuilt by neighbours.py
    pair_i: np.ndarray = _zeros(0, dtype=np.int64)
    pair_j: np.ndarray = _zeros(0, dtype=np.int64)
    pair_shear_N: np.ndarray = _zeros(0, 3)
    pair_fn_N: np.ndarray = _zeros(0)                # linear normal force
    pair_bonded: np.ndarray = _zeros(0, dtype=np.uint8)
    pair_rmom_N_m: np.ndarray = _zeros(0, 3)         # rolling moment on j (rolling.py)
    pos_ref_m: np.ndarray = _zeros(0, 3)             # positions at last build
    # scratch, recomputed each step
    force_N: np.ndarray = _zeros(0, 3)
    torque_N_m: np.ndarray = _zeros(0, 3)
    # clock
    time_s: float = 0.0
    step: int = 0

    # ------------------------------------------------------------------ set-up helpers
    @property
    def n_balls(self):
        return self.radius_m.shape[0]

    @property
    def n_walls(self):
        return self.wkind.shape[0]

    @property
    def n_bodies(self):
        return self.bmass_kg.shape[0]

    def add_balls(self, pos_m, radius_m, density_kg_m3=None, mass_kg=None, fixed=None):
        """Append free spheres; returns their indices. Give a density or the masses."""
        pos_m = np.ascontiguousarray(pos_m, dtype=np.float64).reshape(-1, 3)
        radius_m = np.ascontiguousarray(radius_m, dtype=np.float64).reshape(-1)
        n = radius_m.shape[0]
        if pos_m.shape[0] != n:
            raise ValueError("add_balls: pos_m and radius_m lengths differ")
        if np.any(radius_m <= 0) or not np.all(np.isfinite(pos_m)):
            raise ValueError("add_balls: radii must be > 0 and positions finite")
        if mass_kg is None:
            if density_kg_m3 is None:
                raise ValueError("add_balls: give density_kg_m3 or mass_kg")
            mass_kg = density_kg_m3 * 4.0 / 3.0 * np.pi * radius_m ** 3
        mass_kg = np.broadcast_to(np.asarray(mass_kg, np.float64), (n,)).copy()
        start = self.n_balls
        self._append_balls(pos_m, radius_m, mass_kg, sphere_inertia(mass_kg, radius_m),
                           np.full(n, -1, np.int64), _f(n, 3),
                           np.zeros(n, np.uint8) if fixed is None else np.asarray(fixed, np.uint8))
        return np.arange(start, start + n)

    def _append_balls(self, pos, radius, mass, inertia, body, offset, fixed):
        n = radius.shape[0]
        start = self.n_balls
        cat = np.concatenate
        self.pos_m = cat([self.pos_m, pos])
        self.vel_m_s = cat([self.vel_m_s, _f(n, 3)])
        self.angvel_rad_s = cat([self.angvel_rad_s, _f(n, 3)])
        self.radius_m = cat([self.radius_m, radius])
        self.mass_kg = cat([self.mass_kg, mass])
        self.inertia_kg_m2 = cat([self.inertia_kg_m2, inertia])
        self.fixed = cat([self.fixed, fixed.astype(np.uint8)])
        self.body = cat([self.body, body])
        self.offset_body_m = cat([self.offset_body_m, offset])
        next_id = int(self.ball_id.max()) + 1 if self.ball_id.size else 0
        self.ball_id = cat([self.ball_id, np.arange(next_id, next_id + n, dtype=np.int64)])
        self.force_N = cat([self.force_N, _f(n, 3)])
        self.torque_N_m = cat([self.torque_N_m, _f(n, 3)])
        self.wshear_N = cat([self.wshear_N, _f(n, self.n_walls, 3)])
        self.wrmom_N_m = cat([self.wrmom_N_m, _f(n, self.n_walls, 3)])
        # existing contacts (and bonds) keep their indices; the new balls' infinite
        # reference position forces a neighbour rebuild, which finds their contacts
        if self.pos_ref_m.shape[0] == start and start > 0:
            self.pos_ref_m = cat([self.pos_ref_m, np.full((n, 3), np.inf)])
        else:
            self.invalidate_contacts()
        return np.arange(start, start + n)

    def add_clump(self, pebble_pos_m, pebble_radius_m, mass_kg, centre_m, inertia_tensor_kg_m2):
        """Append a rigid clump; returns the body index.

        Mass properties are given (see clump.py: ``mass_properties_voxel``), positions of
        pebbles in space at zero rotation; the principal axes define the body frame.
        """
        from .clump import principal_frame
        pebble_pos_m = np.asarray(pebble_pos_m, np.float64).reshape(-1, 3)
        pebble_radius_m = np.broadcast_to(np.asarray(pebble_radius_m, np.float64),
                                          (pebble_pos_m.shape[0],)).copy()
        principal, quat, rot = principal_frame(np.asarray(inertia_tensor_kg_m2, np.float64))
        centre_m = np.asarray(centre_m, np.float64)
        offset = (pebble_pos_m - centre_m) @ rot       # space -> body frame (rot: body->space)
        b = self.n_bodies
        self.bpos_m = np.concatenate([self.bpos_m, centre_m[None]])
        self.bvel_m_s = np.concatenate([self.bvel_m_s, _f(1, 3)])
        self.bquat = np.concatenate([self.bquat, quat[None]])
        self.bangmom_kg_m2_s = np.concatenate([self.bangmom_kg_m2_s, _f(1, 3)])
        self.bmass_kg = np.concatenate([self.bmass_kg, [float(mass_kg)]])
        self.binertia_kg_m2 = np.concatenate([self.binertia_kg_m2, principal[None]])
        n = pebble_radius_m.shape[0]
        # a pebble's own inertia is never used (its clump rotates); 0.4 M r^2 keeps it finite
        self._append_balls(pebble_pos_m, pebble_radius_m, np.full(n, float(mass_kg)),
                           0.4 * float(mass_kg) * pebble_radius_m ** 2,
                           np.full(n, b, np.int64), offset, np.zeros(n, np.uint8))
        return b

    def _add_wall(self, kind, point, direction, radius, extent, velocity, mass, fric):
        d = np.asarray(direction, np.float64)
        d = d / np.linalg.norm(d)
        cat = np.concatenate
        self.wkind = cat([self.wkind, [kind]])
        self.wpoint_m = cat([self.wpoint_m, np.asarray(point, np.float64)[None]])
        self.wdir = cat([self.wdir, d[None]])
        self.wradius_m = cat([self.wradius_m, [float(radius)]])
        self.wextent_m = cat([self.wextent_m, np.asarray(extent, np.float64).reshape(1, 2)])
        self.wvel_m_s = cat([self.wvel_m_s, np.asarray(velocity, np.float64).reshape(1, 3)])
        self.wmass_kg = cat([self.wmass_kg, [float(mass)]])
        self.wactive = cat([self.wactive, np.ones(1, np.uint8)])
        self.wfric = cat([self.wfric, [float(fric)]])
        self.wforce_N = cat([self.wforce_N, _f(1, 3)])
        self.wshear_N = cat([self.wshear_N, _f(self.n_balls, 1, 3)], axis=1)
        self.wrmom_N_m = cat([self.wrmom_N_m, _f(self.n_balls, 1, 3)], axis=1)
        return self.n_walls - 1

    def add_plane(self, point_m, normal, velocity_m_s=(0, 0, 0), fric=0.0, mass_kg=0.0):
        """Infinite plane; balls live on the side ``normal`` points to."""
        return self._add_wall(WALL_PLANE, point_m, normal, 0.0, (0.0, 0.0), velocity_m_s,
                              mass_kg, fric)

    def add_cylinder(self, point_m, axis, radius_m, extent_m, velocity_m_s=(0, 0, 0), fric=0.0):
        """Inside of a cylinder; ``extent_m`` = (lo, hi) of the axial coordinate from
        ``point_m``."""
        return self._add_wall(WALL_CYLINDER, point_m, axis, radius_m, extent_m, velocity_m_s,
                              0.0, fric)

    def add_disc(self, point_m, normal, radius_m, velocity_m_s=(0, 0, 0), fric=0.0, mass_kg=0.0):
        """Plane face of finite radius about ``point_m`` (a flat impactor face)."""
        return self._add_wall(WALL_DISC, point_m, normal, radius_m, (0.0, 0.0), velocity_m_s,
                              mass_kg, fric)

    def remove_wall(self, w):
        """Deactivate wall ``w`` (its contacts and their history vanish)."""
        self.wactive[w] = 0
        self.wshear_N[:, w, :] = 0.0
        self.wrmom_N_m[:, w, :] = 0.0

    def invalidate_contacts(self):
        """Drop the contact list (forces a rebuild); contact histories are lost."""
        self.pair_i = np.zeros(0, np.int64)
        self.pair_j = np.zeros(0, np.int64)
        self.pair_shear_N = _f(0, 3)
        self.pair_fn_N = _f(0)
        self.pair_bonded = np.zeros(0, np.uint8)
        self.pair_rmom_N_m = _f(0, 3)
        self.pos_ref_m = np.full((self.n_balls, 3), np.inf)

    def remove_balls(self, keep_mask):
        """Keep only balls where ``keep_mask`` (free balls only; clumps must be kept whole)."""
        keep_mask = np.asarray(keep_mask, bool)
        if np.any(~keep_mask & (self.body >= 0)):
            raise ValueError("remove_balls: pebbles of a clump cannot be removed one by one")
        for name in BALL_ARRAYS:
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[keep_mask]))
        self.invalidate_contacts()

    def permute_balls(self, order):
        """Reorder the balls: new ball k is old ball ``order[k]`` (a permutation).

        Every per-ball array follows (``ball_id`` too, so outputs still name each ball);
        the contacts are renumbered with their shear and normal forces and bonds, and kept
        sorted by (i, j), i < j: a pair whose two balls swap order is stored the other way
        round, with its shear force (the force on j) and rolling moment (on j) negated. The
        reference positions follow their balls, so no neighbour rebuild is forced. Pebbles
        may move too (their ``body`` follows), but the neighbour search expects each clump's
        pebbles last.
        """
        n = self.n_balls
        order = np.asarray(order)
        if (order.shape != (n,) or not np.issubdtype(order.dtype, np.integer)
                or not np.array_equal(np.sort(order), np.arange(n))):
            raise ValueError(f"permute_balls: order must be a permutation of range({n})")
        for name in BALL_ARRAYS:
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[order]))
        if self.pos_ref_m.shape[0] == n:
            self.pos_ref_m = np.ascontiguousarray(self.pos_ref_m[order])
        new_of_old = np.empty(n, np.int64)
        new_of_old[order] = np.arange(n)
        a, b = new_of_old[self.pair_i], new_of_old[self.pair_j]
        swap = a > b
        ni, nj = np.where(swap, b, a), np.where(swap, a, b)
        shear = np.where(swap[:, None], -self.pair_shear_N, self.pair_shear_N)
        rmom = self.pair_rmom_N_m
        if rmom.shape != self.pair_shear_N.shape:      # (a pair list set by hand)
            rmom = np.zeros_like(self.pair_shear_N)
        rmom = np.where(swap[:, None], -rmom, rmom)
        by_pair = np.lexsort((nj, ni))
        self.pair_i = np.ascontiguousarray(ni[by_pair])
        self.pair_j = np.ascontiguousarray(nj[by_pair])
        self.pair_shear_N = np.ascontiguousarray(shear[by_pair])
        self.pair_fn_N = np.ascontiguousarray(self.pair_fn_N[by_pair])
        self.pair_bonded = np.ascontiguousarray(self.pair_bonded[by_pair])
        self.pair_rmom_N_m = np.ascontiguousarray(rmom[by_pair])

    def copy(self):
        kw = {}
        for f in fields(self):
            v = getattr(self, f.name)
            kw[f.name] = v.copy() if isinstance(v, np.ndarray) else v
        return Model(**kw)

    def array_fields(self):
        return [f.name for f in fields(self) if isinstance(getattr(self, f.name), np.ndarray)]
