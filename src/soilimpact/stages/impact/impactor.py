"""The impactor (docs/study.md §2.6): a rigid clump of overlapping pebbles or a rigid disc.

* ``clump`` (paper §3.1): a rigid clump of overlapping pebbles on a regular lattice that
  fills a cylinder of the impactor's radius and thickness, the lattice being the one whose
  pebble count is nearest to ``impactor_n_pebbles`` (``pebble_lattice``); its mass
  properties come from ``clump.mass_properties_voxel`` with the prescribed mass; or
* ``flat``: an exact rigid disc face of the impactor's radius (``Model.add_disc`` with the
  impactor's mass: a free translating wall).

``add_impactor`` puts it into a Model above the column; ``Impactor`` is the handle the run
reads it through (height, velocity, force, contacts, tilt).
"""
import logging
import math
from dataclasses import dataclass, field

import numpy as np

from soilimpact.dem.clump import mass_properties_voxel
from soilimpact.dem.engine import active_contacts

log = logging.getLogger("soilimpact.impact")

PEBBLE_RATIO = 0.8        # pebble radius / in-plane lattice spacing (neighbours overlap)
LATTICES = ("triangular", "square")   # in-plane lattices tried; layers stacked straight


def _lattice_points(kind, rho_max):
    """Points (x, y) of a unit lattice with a point at the origin, covering the disc of
    radius rho_max (the index parallelogram's inscribed circle is sqrt(3)/2 n wide)."""
    n = int(rho_max / 0.85) + 2
    i, j = np.meshgrid(np.arange(-n, n + 1), np.arange(-n, n + 1), indexing="ij")
    if kind == "triangular":
        x, y = i + 0.5 * j, (math.sqrt(3.0) / 2.0) * j
    else:
        x, y = i.astype(float), j.astype(float)
    return x.ravel(), y.ravel()


def pebble_lattice(radius_m, thickness_m, target_n, ratio=PEBBLE_RATIO, max_layers=60):
    """Pebble centres filling a cylinder, the regular lattice nearest to ``target_n`` pebbles.

    Lattice: ``n_layers`` identical horizontal layers stacked straight above each other at
    ``layer_spacing`` c; each layer is a triangular (hexagonal) or square lattice of spacing
    a with a point on the axis, keeping the points within R - r_p of the axis; pebble radius
    r_p = ratio * a (ratio 0.8: neighbours overlap by 0.6 a), so the union of pebbles fills
    the cylinder exactly in thickness ((n_layers - 1) c + 2 r_p = thickness) and reaches R
    at most radially. Searched: both lattices, 2..max_layers layers, a such that
    0.7 <= c/a <= 1.4 (layers overlap: c < 2 r_p). Chosen: the count nearest the target,
    then the triangular lattice (a smoother face: its hollows are shallower), then the most
    nearly isotropic spacing (c/a nearest 1).

    Returns (centres (n, 3) with the bottom face at z = 0 and the axis at x = y = 0,
    pebble radius, info dict).
    """
    R, T, N = float(radius_m), float(thickness_m), int(target_n)
    best = None
    a_min = 0.6 * T / (max_layers - 1 + 2.0 * ratio)
    for kind in LATTICES:
        x, y = _lattice_points(kind, R / a_min)
        norms = np.sort(np.hypot(x, y))
        for nz in range(2, max_layers + 1):
            a0 = T / (nz - 1 + 2.0 * ratio)
            a = np.linspace(0.6 * a0, 1.6 * a0, 2001)
            c = (T - 2.0 * ratio * a) / (nz - 1)
            ok = (c > 0) & (c / a >= 0.7) & (c / a <= 1.4) & (c < 2.0 * ratio * a)
            if not ok.any():
                continue
            a, c = a[ok], c[ok]
            counts = nz * np.searchsorted(norms, (R - ratio * a) / a * (1 + 1e-12), "right")
            score = np.abs(c / a - 1.0)
            for q in np.flatnonzero(np.abs(counts - N) == np.abs(counts - N).min()):
                key = (abs(int(counts[q]) - N), LATTICES.index(kind), float(score[q]))
                if best is None or key < best[0]:
                    best = (key, kind, nz, float(a[q]), float(c[q]), int(counts[q]))
    if best is None:
        raise ValueError(f"no pebble lattice fits a cylinder R={R} m, T={T} m")
    _, kind, nz, a, c, count = best
    rp = ratio * a
    x, y = _lattice_points(kind, R / a)
    keep = np.hypot(x, y) <= (R - rp) / a * (1 + 1e-12)
    xy = np.stack([x[keep], y[keep]], axis=1) * a
    centres = np.concatenate([np.column_stack([xy, np.full(len(xy), rp + k * c)])
                              for k in range(nz)])
    if centres.shape[0] != count:
        raise AssertionError("pebble lattice count mismatch")
    info = {"lattice": kind, "n_layers": nz, "spacing_m": a, "layer_spacing_m": c,
            "pebble_radius_m": rp, "pebble_ratio": ratio, "n_pebbles": count,
            "target_n_pebbles": N, "face_hollow_depth_m": _hollow_depth(kind, a, rp)}
    return centres, rp, info


def _hollow_depth(kind, a, rp):
    """Depth of the face's deepest hollow (the centre of a lattice cell) below the pebble
    tips: rp - sqrt(rp^2 - q^2), q = distance of that centre from the nearest pebbles."""
    q = a / math.sqrt(3.0) if kind == "triangular" else a / math.sqrt(2.0)
    return float(rp - math.sqrt(max(rp * rp - q * q, 0.0)))


@dataclass
class Impactor:
    """Handle on the impactor inside a Model: a clump (``body``) or a massive disc wall."""
    shape: str
    mass_kg: float
    radius_m: float
    thickness_m: float
    body: int = -1
    wall: int = -1
    pebbles: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    pebble_radius_m: float = 0.0
    info: dict = field(default_factory=dict)
    quat0: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))

    @property
    def n_pebbles(self):
        return int(self.pebbles.shape[0])

    def bottom_z(self, m):
        """Height of the impactor's lowest point."""
        if self.shape == "flat":
            return float(m.wpoint_m[self.wall, 2])
        return float((m.pos_m[self.pebbles, 2] - m.radius_m[self.pebbles]).min())

    def centre_z(self, m):
        if self.shape == "flat":
            return float(m.wpoint_m[self.wall, 2] + 0.5 * self.thickness_m)
        return float(m.bpos_m[self.body, 2])

    def velocity(self, m):
        return (m.wvel_m_s[self.wall] if self.shape == "flat" else m.bvel_m_s[self.body]).copy()

    def force(self, m):
        """Contact force of the balls on the impactor in the last cycle (N, +z up)."""
        if self.shape == "flat":
            return m.wforce_N[self.wall].copy()
        return m.force_N[self.pebbles].sum(axis=0)

    def n_contacts(self, m):
        """Column balls touching the impactor (overlap > 0)."""
        if self.shape == "flat":
            w = self.wall
            rel = m.pos_m - m.wpoint_m[w]
            s = rel @ m.wdir[w]
            radial2 = (rel ** 2).sum(axis=1) - s ** 2
            touch = (m.body < 0) & (s < m.radius_m) & (s >= -m.radius_m) & \
                (radial2 <= m.wradius_m[w] ** 2)
            return int(touch.sum())
        # overlapping pairs of a pebble with a ball of another body (bonds not counted)
        return int(active_contacts(m.pair_i, m.pair_j, m.pos_m, m.radius_m, m.pair_bonded,
                                   False, m.body, self.body, np.zeros(0, np.int64)))

    def tilt_rad(self, m):
        """Rotation angle of the clump since it was built (0 for the disc)."""
        if self.shape == "flat":
            return 0.0
        dot = abs(float(m.bquat[self.body] @ self.quat0))
        return 2.0 * math.acos(min(dot, 1.0))

    def translate_z(self, m, dz):
        """Move the impactor rigidly along z (set-up only; rebuild neighbours after)."""
        if self.shape == "flat":
            m.wpoint_m[self.wall, 2] += dz
        else:
            m.bpos_m[self.body, 2] += dz
            m.pos_m[self.pebbles, 2] += dz

    def describe(self):
        d = {"shape": self.shape, "mass_kg": self.mass_kg, "radius_m": self.radius_m,
             "thickness_m": self.thickness_m, "n_pebbles": self.n_pebbles,
             "pebble_radius_m": self.pebble_radius_m}
        d.update(self.info)
        return d


def add_impactor(model, impact_si, column_top_m, v0_m_s, fric, axis_xy=(0.0, 0.0)):
    """Add the impactor to ``model``: bottom face ``drop_gap_m`` above ``column_top_m``,
    velocity (0, 0, -v0). ``impact_si`` is the config's impact section after ``si``.

    The column's contact list (its bonds and contact histories) is kept by the engine; the
    pebbles enter it at the next neighbour build (construct the Simulation after this call).
    """
    shape = impact_si["impactor_shape"]
    R = float(impact_si["impactor_radius_m"])
    T = float(impact_si["impactor_thickness_m"])
    M = float(impact_si["impactor_mass_kg"])
    face_z = float(column_top_m + impact_si["drop_gap_m"])
    x0, y0 = axis_xy
    if shape == "flat":
        w = model.add_disc((x0, y0, face_z), (0.0, 0.0, -1.0), R, velocity_m_s=(0, 0, -v0_m_s),
                           fric=fric, mass_kg=M)
        return Impactor("flat", M, R, T, wall=w, info={"face": "exact rigid disc"})
    if shape != "clump":
        raise ValueError(f"impact.impactor_shape: unknown shape {shape!r} (clump | flat)")
    centres, rp, info = pebble_lattice(R, T, impact_si["impactor_n_pebbles"])
    centres = centres + np.array([x0, y0, face_z])
    voxel = min(rp, info["spacing_m"], info["layer_spacing_m"]) / 5.0
    mass, com, tensor, volume = mass_properties_voxel(centres, rp, voxel, mass_kg=M)
    # The lattice is symmetric about its axis and its mid-plane, so the exact centre of mass
    # is the geometric centre and the principal axes are z and any in-plane pair; the voxel
    # sums are off by a fraction of a voxel (the grid is not centred). Shift the tensor to
    # the true centre (parallel axes) and symmetrise it in the plane.
    centre = np.array([x0, y0, face_z + 0.5 * T])
    d = com - centre
    tensor = tensor + mass * (float(d @ d) * np.eye(3) - np.outer(d, d))
    i_plane = 0.5 * (tensor[0, 0] + tensor[1, 1])
    tensor = np.diag([i_plane, i_plane, tensor[2, 2]])
    info.update({"voxel_m": voxel, "union_volume_m3": volume,
                 "union_volume_fraction": volume / (math.pi * R * R * T),
                 "density_kg_m3": mass / volume, "centre_of_mass_m": centre.tolist(),
                 "voxel_centre_of_mass_offset_m": float(np.linalg.norm(d)),
                 "principal_inertia_kg_m2": np.diag(tensor).tolist()})
    # appending keeps the column's contacts and bonds; the pebbles join at the next rebuild
    b = model.add_clump(centres, rp, mass, centre, tensor)
    pebbles = np.flatnonzero(model.body == b)
    model.bvel_m_s[b] = (0.0, 0.0, -v0_m_s)
    model.vel_m_s[pebbles] = (0.0, 0.0, -v0_m_s)
    imp = Impactor("clump", mass, R, T, body=b, pebbles=pebbles, pebble_radius_m=rp, info=info,
                   quat0=model.bquat[b].copy())
    log.info("impactor: clump of %d pebbles (target %d), %s lattice, %d layers, a = %.3f mm, "
             "c = %.3f mm, r_p = %.3f mm, face hollows %.3f mm deep, density %.1f kg/m3",
             imp.n_pebbles, info["target_n_pebbles"], info["lattice"], info["n_layers"],
             info["spacing_m"] * 1e3, info["layer_spacing_m"] * 1e3, rp * 1e3,
             info["face_hollow_depth_m"] * 1e3, info["density_kg_m3"])
    return imp
