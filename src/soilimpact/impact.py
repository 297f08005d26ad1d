"""The impact stage (docs/study.md §3 step 4 and §4): a rigid tamper dropped on the bonded column.

Scenario. The settled, bonded column of the packing stage (``packing/column.h5``: axis
along z through x = y = 0, floor plane at z = 0, bottom balls fixed, at rest) receives an
impactor whose bottom face is ``drop_gap`` (50 mm) above the column top, moving down at v0.
Gravity is zero and local damping off (paper §3.2, docs/study.md §3). The impactor is

* ``clump`` (paper §3.1): a rigid clump of overlapping pebbles on a regular lattice that
  fills a cylinder of the impactor's radius and thickness, the lattice being the one whose
  pebble count is nearest to ``impactor_n_pebbles`` (``pebble_lattice``); its mass
  properties come from ``clump.mass_properties_voxel`` with the prescribed mass; or
* ``flat``: an exact rigid disc face of the impactor's radius (``Model.add_disc`` with the
  impactor's mass: a free translating wall).

With ``free_flight_skip`` the force-free flight is advanced analytically (uniform motion:
no gravity, nothing in the way, the column at rest) to 1 mm above the column top and the
skipped time is added to the clock and recorded.

Run. (1) approach until first contact (contact force on the impactor > 0); (2) loading
until the impactor's downward velocity first reaches zero (vz >= 0: the "zero-velocity
instant", the paper's end of the impact); (3) on until the impactor has separated (no
impactor-ball contact force) and the column is at rest (its fastest ball that touches
another is below ``rest_velocity``; lone grains fly on for ever without gravity), or until
``max_time`` after first contact. A time series is
sampled every ``sample_steps`` cycles (the stop conditions are checked at the same
instants); snapshots of every ball are kept at the start, first contact, zero velocity and
the end. ``measure.py`` turns them into the metrics (definitions there).

Outputs (``impact_job``): ``run.h5`` (time series, snapshots, provenance), ``run.xdmf``
beside it (ParaView opens the snapshots) and ``metrics.json``, each written atomically.
With a checkpoint path the run is saved every ``dem.checkpoint_interval_steps`` cycles
(``ImpactCheckpointer``), a job started again resumes from it bit-identically, and the
checkpoint is deleted once the outputs are in place.
"""
import contextlib
import json
import logging
import math
import os
import time
from dataclasses import dataclass, field

import h5py
import numpy as np

from . import measure
from .atomic import atomic_write
from .config import si
from .dem import BlowUpError, ContactParams, Simulation
from .dem import energy as en
from .dem.clump import mass_properties_voxel
from .dem.contact import ball_ball_stiffness
from .dem.engine import active_contacts
from .dem.io import StateFileError, load_state, save_state, write_xdmf, xdmf_grid
from .provenance import file_sha256

log = logging.getLogger("soilimpact.impact")

CLEARANCE_M = 1e-3        # the free-flight skip stops the impactor this far above the top
PEBBLE_RATIO = 0.8        # pebble radius / in-plane lattice spacing (neighbours overlap)
SAMPLE_STEPS = 100        # time-series interval = stop-condition check interval, cycles
REST_ARATIO = 1e-3        # a column handed over with a larger unbalanced-force ratio is
                          # reported as not at rest (what the free-flight skip assumes)...
REST_FORCE_FRACTION = 1e-2  # ... if its largest unbalanced force also exceeds this
                          # fraction of a mean grain's weight (forces ~0: ratio meaningless)
LATTICES = ("triangular", "square")   # in-plane lattices tried; layers stacked straight
RUN_FORMAT = "soilimpact-impact-run"
CHECKPOINT_FORMAT = "impact-checkpoint"
# The automatic safety cap on simulated time after first contact (impact.max_time_s: auto):
# a column without strength is swept at a decaying speed (theory.speed_thrown_aside: the
# crossing takes (e - 1) L0/v0 when the impactor weighs as much as the column), a strong one
# bounces within a few elastic transit times. Generous on both, so that only a run that has
# gone wrong reaches it.
CAP_LENGTH_TIMES = 6.0        # ... this many L0 / v0
CAP_TRANSIT_TIMES = 50.0      # ... plus this many elastic transit times of the column
#: defaults of the impact keys a library caller may leave out (config.yaml names them all)
IMPACT_DEFAULTS = {"max_time_s": "auto", "post_zero_transit_times": 20.0,
                   "post_zero_loading_fraction": 0.1, "slow_speed_fraction": 0.05,
                   "frame_interval_s": "auto", "min_frames": 50}
#: the impact keys that do not change a trajectory (left out of the checkpoint's key, so
#: that a run stopped at its cap resumes when the cap is raised)
CAP_KEYS = ("max_time_s",)


class ImpactCapError(RuntimeError):
    """The impactor had not come to zero velocity within the automatic max_time_s: the run
    went wrong or the cap is too short for this material; the message says what to raise."""


def elastic_transit_time_s(radius_m, mass_kg, params, length_m):
    """Time a long-wavelength elastic wave needs to cross ``length_m`` of the column.

    The wave speed is that of a chain of mean balls joined by their normal contact
    stiffness, c = d sqrt(kn / m) (d = 2 r_mean): an estimate of the column's fastest
    signal, used to size time windows (not a measured quantity)."""
    r = float(np.mean(radius_m))
    m = float(np.mean(mass_kg))
    kn, _ = ball_ball_stiffness(r, r, params.emod_Pa, params.ks_over_kn,
                                params.kn_const_N_m, params.ks_const_N_m)
    return float(length_m) / (2.0 * r * math.sqrt(kn / m))


def auto_max_time_s(length0_m, v0_m_s, transit_s):
    """impact.max_time_s = auto: CAP_LENGTH_TIMES L0/v0 + CAP_TRANSIT_TIMES transit times."""
    return CAP_LENGTH_TIMES * length0_m / v0_m_s + CAP_TRANSIT_TIMES * transit_s



# --------------------------------------------------------------------------- impactor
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


# --------------------------------------------------------------------------- the run
def _floor_z(m):
    for w in range(m.n_walls):
        if m.wactive[w] and m.wkind[w] == 0 and m.wdir[w, 2] > 0.99:
            return float(m.wpoint_m[w, 2])
    return 0.0


@dataclass
class ImpactRun:
    """What ``run_impact`` returns: time series, snapshots, events, energies."""
    series: dict
    snapshots: dict
    events: dict
    energy_start: np.ndarray
    energy_end: np.ndarray
    n_column: int
    length0_m: float
    floor_z: float
    free_flight_skipped_s: float
    stop_reason: str
    steps: int
    dt_s: float
    wall_s: float
    n_rebuilds: int = 0
    lost_bonds: int = 0
    frames: list = field(default_factory=list)
    limits: dict = field(default_factory=dict)


SERIES_UNITS = {
    "time_s": "s", "step": "1", "dt_s": "s", "phase": "1 (0 approach, 1 loading, 2 after)",
    "impactor_z_m": "m", "impactor_bottom_z_m": "m", "impactor_vz_m_s": "m/s",
    "impactor_force_x_N": "N", "impactor_force_y_N": "N", "impactor_force_z_N": "N",
    "impactor_force_mean_z_N": "N", "impactor_tilt_rad": "rad", "penetration_m": "m",
    "n_contacts": "1", "n_impactor_contacts": "1", "n_bonds": "1",
    "max_ball_speed_m_s": "m/s", "energy_balance_total_J": "J",
}
for _name in en.NAMES:
    SERIES_UNITS[f"energy_{_name}"] = "J"


class _Recorder:
    """Samples the time series and evaluates the phase's stop condition (a ``stop`` of
    Simulation.run, called every ``check_every`` cycles)."""

    def __init__(self, sim, imp, n_column, length0_m, floor_z, sample_steps, ref_pos,
                 frame_interval_s="auto", min_frames=50):
        self.sim, self.imp, self.nc = sim, imp, n_column
        self.L0, self.floor_z, self.every = length0_m, floor_z, int(sample_steps)
        self.series = {k: [] for k in SERIES_UNITS}
        self.last_step = None
        self.phase = 0
        self.prev_v = None
        self.prev_t = None
        self.contact_gap_m = (measure.CONTACT_GAP_DIAMETERS
                              * measure.mean_diameter(sim.model.radius_m[:n_column]))
        # frames (run.h5 /frames, ParaView): at a fixed interval, or "auto": every check at
        # first, and each time 2 min_frames are held every other one is dropped and the
        # interval doubled, so that min_frames .. 2 min_frames evenly spaced frames cover
        # the run whatever its length
        self.ref_pos = ref_pos
        self.auto_frames = frame_interval_s == "auto"
        self.min_frames = int(min_frames)
        self.frame_dt = 0.0 if self.auto_frames else float(frame_interval_s)
        self.next_frame_t = -math.inf
        self.frames = []

    def record(self, force=False):
        sim, m, imp = self.sim, self.sim.model, self.imp
        if not force and self.last_step is not None and m.step - self.last_step < self.every:
            return
        if self.last_step == m.step:
            return
        self.last_step = m.step
        f = imp.force(m)
        v = imp.velocity(m)
        s = self.series
        s["time_s"].append(m.time_s)
        s["step"].append(m.step)
        s["dt_s"].append(sim.dt_s)
        s["phase"].append(self.phase)
        s["impactor_z_m"].append(imp.centre_z(m))
        bottom = imp.bottom_z(m)
        s["impactor_bottom_z_m"].append(bottom)
        s["impactor_vz_m_s"].append(float(v[2]))
        s["impactor_force_x_N"].append(float(f[0]))
        s["impactor_force_y_N"].append(float(f[1]))
        s["impactor_force_z_N"].append(float(f[2]))
        if self.prev_t is not None and m.time_s > self.prev_t:
            fm = imp.mass_kg * (v[2] - self.prev_v) / (m.time_s - self.prev_t)
        else:
            fm = 0.0
        s["impactor_force_mean_z_N"].append(float(fm))
        self.prev_v, self.prev_t = float(v[2]), m.time_s
        s["impactor_tilt_rad"].append(imp.tilt_rad(m))
        s["penetration_m"].append(self.L0 - (bottom - self.floor_z))
        s["n_contacts"].append(sim.contact_count()[1])
        s["n_impactor_contacts"].append(imp.n_contacts(m))
        s["n_bonds"].append(int(m.pair_bonded.sum()))
        free = m.fixed[: self.nc] == 0
        sp = np.linalg.norm(m.vel_m_s[: self.nc][free], axis=1)
        s["max_ball_speed_m_s"].append(float(sp.max()) if sp.size else 0.0)
        for k, name in enumerate(en.NAMES):
            s[f"energy_{name}"].append(float(sim.energy[k]))
        s["energy_balance_total_J"].append(float(en.balance_total(sim.energy)))
        self.frame(bottom, float(v[2]))

    def frame(self, bottom_z=None, vz=None, force=False):
        """Keep a frame of every ball now if the frame interval has passed (or force)."""
        m = self.sim.model
        if not force and m.time_s < self.next_frame_t:
            return
        if self.frames and self.frames[-1]["step"] == m.step:
            return
        if bottom_z is None:
            bottom_z, vz = self.imp.bottom_z(m), float(self.imp.velocity(m)[2])
        self.frames.append({"time_s": float(m.time_s), "step": int(m.step),
                            "impactor_bottom_z_m": float(bottom_z), "impactor_vz_m_s": vz,
                            "pos_m": m.pos_m.astype(np.float32),
                            "vel_m_s": m.vel_m_s.astype(np.float32),
                            "displacement_m": (m.pos_m - self.ref_pos).astype(np.float32)})
        if self.auto_frames and len(self.frames) >= 2 * self.min_frames:
            self.frames = self.frames[::2]
            self.frame_dt = max(2.0 * self.frame_dt,
                                self.frames[1]["time_s"] - self.frames[0]["time_s"])
        self.next_frame_t = self.frames[-1]["time_s"] + self.frame_dt

    def in_contact(self):
        return bool(np.any(self.imp.force(self.sim.model) != 0.0))

    def main_cluster_speed(self):
        """Fastest free ball of the main cluster (the largest set of column balls joined by
        bonds or contacts within the contact tolerance of measure.py), m/s. Grains flying
        apart touch nothing and, without gravity, never come to rest: they are not in it."""
        m, nc = self.sim.model, self.nc
        sel = (m.pair_i < nc) & (m.pair_j < nc)
        pi, pj = m.pair_i[sel], m.pair_j[sel]
        bonded = m.pair_bonded[sel] > 0
        d2 = ((m.pos_m[pj] - m.pos_m[pi]) ** 2).sum(axis=1)
        touch = bonded | (d2 <= (m.radius_m[pi] + m.radius_m[pj] + self.contact_gap_m) ** 2)
        labels, _ = measure.cluster_labels(nc, pi[touch], pj[touch])
        part = (labels == 0) & (m.fixed[:nc] == 0)
        if not part.any():
            return 0.0
        return float(np.linalg.norm(m.vel_m_s[:nc][part], axis=1).max())

    def state(self):
        """The recorder's scalars (a checkpoint's JSON part; the series and frames go to
        extra())."""
        return {"last_step": self.last_step, "phase": self.phase, "prev_v": self.prev_v,
                "prev_t": self.prev_t, "frame_dt": self.frame_dt,
                "next_frame_t": self.next_frame_t,
                "frames": [{k: v for k, v in f.items() if not isinstance(v, np.ndarray)}
                           for f in self.frames]}

    def extra(self):
        out = {f"ts__{k}": v for k, v in self.arrays().items()}
        for i, f in enumerate(self.frames):
            for k, v in f.items():
                if isinstance(v, np.ndarray):
                    out[f"frame__{i}__{k}"] = v
        return out

    def restore(self, state, extra):
        self.last_step, self.phase = state["last_step"], state["phase"]
        self.prev_v, self.prev_t = state["prev_v"], state["prev_t"]
        for k in self.series:
            self.series[k] = extra[f"ts__{k}"].tolist()
        self.frame_dt, self.next_frame_t = state["frame_dt"], state["next_frame_t"]
        self.frames = []
        for i, meta in enumerate(state["frames"]):
            f = dict(meta)
            for k in ("pos_m", "vel_m_s", "displacement_m"):
                f[k] = np.asarray(extra[f"frame__{i}__{k}"], np.float32)
            self.frames.append(f)

    def arrays(self):
        out = {}
        for k, v in self.series.items():
            dtype = np.int64 if k in ("step", "phase", "n_contacts", "n_impactor_contacts",
                                      "n_bonds") else np.float64
            out[k] = np.asarray(v, dtype)
        return out


def snapshot(sim, ref_pos, label):
    """Every ball (column and pebbles) now: positions, radii, displacement since the start
    of the impact stage, ids, body, fixed flags, velocities and the bonded pairs."""
    m = sim.model
    b = m.pair_bonded > 0
    return {"label": label, "time_s": float(m.time_s), "step": int(m.step),
            "pos_m": m.pos_m.copy(), "radius_m": m.radius_m.copy(),
            "displacement_m": m.pos_m - ref_pos, "ball_id": m.ball_id.copy(),
            "body": m.body.copy(), "fixed": m.fixed.copy(), "vel_m_s": m.vel_m_s.copy(),
            "mass_kg": m.mass_kg.copy(),
            "bond_i": m.pair_i[b].copy(), "bond_j": m.pair_j[b].copy()}


def run_impact(sim, imp, v0_m_s, impact_si, sample_steps=SAMPLE_STEPS, progress=None,
               clearance_m=CLEARANCE_M, checkpointer=None, resume=None):
    """Run the impact stage on ``sim`` (column + impactor, gravity 0, no local damping).

    Returns an ImpactRun. The column balls must be the first balls of the model (the
    impactor's pebbles are appended after them). clearance_m: where the free-flight skip
    leaves the impactor above the column top.

    checkpointer: an ImpactCheckpointer (or None): the run is saved every
    ``checkpointer.every(check_every)`` cycles inside each Simulation.run (whole check
    intervals, so the checks of a resumed run fall where they fall in an uninterrupted
    one). resume: (progress, extra) of a checkpoint (``sim`` then being its state): the
    run goes on from there and ends bit-identical to an uninterrupted one.
    """
    t_wall = time.perf_counter()
    m = sim.model
    nc = int(np.sum(m.body < 0))
    if np.any(m.body[:nc] >= 0):
        raise ValueError("run_impact: the column balls must precede the impactor's pebbles")
    opts = dict(IMPACT_DEFAULTS, **impact_si)
    rest_v = float(opts["rest_velocity_m_s"])

    if resume is None:
        floor_z = _floor_z(m)
        length0 = measure.column_top(m.pos_m[:nc], m.radius_m[:nc]) - floor_z
        ref_pos = m.pos_m.copy()
        rec = _Recorder(sim, imp, nc, length0, floor_z, sample_steps, ref_pos,
                        opts["frame_interval_s"], opts["min_frames"])
        snaps = {"initial": snapshot(sim, ref_pos, "initial")}
        events = {"start_s": float(m.time_s), "start_step": int(m.step)}
        wall_before = 0.0
        skipped = 0.0
        if impact_si["free_flight_skip"]:
            top = measure.column_top(m.pos_m[:nc], m.radius_m[:nc])
            dz = (top + clearance_m) - imp.bottom_z(m)
            if dz < 0:
                skipped = -dz / v0_m_s
                imp.translate_z(m, dz)
                m.time_s += skipped
                sim.rebuild()
                log.info("free flight skipped: %.3f mm in %.6g s (impactor %.3g mm above the "
                         "top)", -dz * 1e3, skipped, clearance_m * 1e3)
        rec.record(force=True)
        sim.cycle(1)                          # energies now hold the start state
        e_start = sim.energy.copy()
        rec.record(force=True)
        # The skip assumes a column at rest: with velocities zeroed at hand-over but forces
        # not in balance the column keeps moving during a flight that the skip leaves out.
        aratio, fmax, _ = sim.unbalanced()
        events.update(column_aratio_start=float(aratio),
                      column_max_unbalanced_N_start=float(fmax))
        grain_weight = float(np.mean(m.mass_kg[:nc])) * 9.81
        if aratio > REST_ARATIO and fmax > REST_FORCE_FRACTION * grain_weight:
            log.warning("the column is not at rest at the start of the impact stage: mean "
                        "unbalanced-force ratio %.3g (> %g), largest unbalanced force %.3g N%s",
                        aratio, REST_ARATIO, fmax,
                        "; the free-flight skip leaves out its motion during the flight"
                        if skipped > 0 else "")
        travel = v0_m_s * sim.dt_s
        margin = max(2.0 * travel * sample_steps, sim.skin_m)
        cur = {"stage": "bulk", "site": None}
    else:
        prog, extra = resume
        floor_z, length0 = prog["floor_z"], prog["length0_m"]
        skipped, travel, margin = prog["skipped_s"], prog["travel_m"], prog["margin_m"]
        events, wall_before = prog["events"], prog["run_wall_s"]
        ref_pos, e_start = extra["ref_pos_m"], extra["energy_start_J"]
        rec = _Recorder(sim, imp, nc, length0, floor_z, sample_steps, ref_pos,
                        opts["frame_interval_s"], opts["min_frames"])
        rec.restore(prog["recorder"], extra)
        snaps = _snapshots_from(prog["snapshots"], extra)
        sim.n_rebuilds, sim.lost_bonds = prog["n_rebuilds"], prog["lost_bonds"]
        cur = {k: prog[k] for k in ("stage", "site", "call_start", "call_max")}
    step0 = events["start_step"]
    pending = [resume is not None]           # the Simulation.run the checkpoint was in
    # time limits (recomputed from the configuration on resume: a raised cap applies)
    transit = elastic_transit_time_s(m.radius_m[:nc], m.mass_kg[:nc], sim.params, length0)
    auto_cap = opts["max_time_s"] == "auto"
    max_time = (auto_max_time_s(length0, v0_m_s, transit) if auto_cap
                else float(opts["max_time_s"]))
    limits = {"max_time_s": max_time, "max_time_auto": auto_cap,
              "elastic_transit_time_s": transit,
              "post_zero_transit_times": float(opts["post_zero_transit_times"]),
              "post_zero_loading_fraction": float(opts["post_zero_loading_fraction"])}

    def save(s):
        prog = dict(cur, floor_z=floor_z, length0_m=length0, skipped_s=skipped,
                    travel_m=travel, margin_m=margin, events=events,
                    run_wall_s=wall_before + time.perf_counter() - t_wall,
                    recorder=rec.state(), n_rebuilds=s.n_rebuilds, lost_bonds=s.lost_bonds,
                    snapshots={k: {"label": v["label"], "time_s": v["time_s"],
                                   "step": v["step"]} for k, v in snaps.items()})
        extra = {"ref_pos_m": ref_pos, "energy_start_J": e_start}
        extra.update(rec.extra())
        for label, snap in snaps.items():
            for k, v in snap.items():
                if isinstance(v, np.ndarray):
                    extra[f"snap__{label}__{k}"] = v
        checkpointer.save(s, prog, extra)

    def seg(site, max_steps, stop, check_every, label):
        """Simulation.run at call site ``site`` (continued where a checkpoint left it)."""
        if pending[0]:
            pending[0] = False
            if cur["site"] != site:
                raise AssertionError(f"checkpoint taken at {cur['site']}, resumed at {site}")
        else:
            cur.update(site=site, call_start=int(m.step), call_max=int(max_steps))
        left = cur["call_max"] - (m.step - cur["call_start"])
        ck = None if checkpointer is None else (checkpointer.every(check_every), save)
        return sim.run(left, stop=stop, check_every=check_every, progress=progress,
                       checkpoint=ck, label=label)

    # (1) approach: bulk flight while the gap exceeds a margin (the column top is re-read at
    # every check: a column that is not quite at rest may rise to meet the impactor), then
    # cycle by cycle to catch the first contact
    def gap():
        return imp.bottom_z(m) - measure.column_top(m.pos_m[:nc], m.radius_m[:nc])

    def stop_bulk(s):
        rec.record()
        return rec.in_contact() or gap() < margin

    def stop_contact(s):
        rec.record()
        return rec.in_contact()

    if cur["stage"] == "bulk":
        rec.phase = 0
        if pending[0]:
            seg("bulk", None, stop_bulk, sample_steps, "impact approach")
        while not rec.in_contact() and gap() >= margin:
            n_bulk = max(int((gap() - margin) / (v0_m_s * sim.dt_s)), 1)
            seg("bulk", n_bulk + sample_steps, stop_bulk, sample_steps, "impact approach")
        cur["stage"] = "fine"
    if cur["stage"] == "fine":
        if pending[0] or not rec.in_contact():
            n_fine = int(10 * (margin + max(gap(), 0.0)) / travel) + 1000
            if not seg("fine", n_fine, stop_contact, 1, "impact approach"):
                raise RuntimeError(f"the impactor did not reach the column within "
                                   f"{cur['call_max']} cycles")
        rec.record(force=True)
        events.update(first_contact_s=float(m.time_s), first_contact_step=int(m.step))
        snaps["first_contact"] = snapshot(sim, ref_pos, "first_contact")
        log.info("first contact at t = %.6g s (step %d)", m.time_s, m.step)
        cur["stage"] = "loading"
    t_contact = events["first_contact_s"]

    def run_until(cond, site, label, t_end):
        """Cycle until cond() or the clock reaches t_end; True if cond() was met."""
        met = [False]

        def stop(s):
            rec.record()
            if cond():
                met[0] = True
                return True
            return s.model.time_s >= t_end

        if pending[0]:
            seg(site, None, stop, sample_steps, label)
        while not met[0] and m.time_s < t_end:
            # whole check intervals: the checks stay on one grid from the stage's start
            # whatever t_end is (a run resumed with a raised cap samples as one never cut)
            left = -(-max(int((t_end - m.time_s) / sim.dt_s), 1) // sample_steps)
            seg(site, (left + 1) * sample_steps, stop, sample_steps, label)
        return met[0]

    t_cap = t_contact + max_time
    # (2) loading until the impactor's downward velocity reaches zero
    if cur["stage"] == "loading":
        rec.phase = 1
        if run_until(lambda: imp.velocity(m)[2] >= 0.0, "loading", "impact loading", t_cap):
            rec.record(force=True)
            events.update(zero_velocity_s=float(m.time_s), zero_velocity_step=int(m.step))
            snaps["zero_velocity"] = snapshot(sim, ref_pos, "zero_velocity")
            log.info("zero velocity at t = %.6g s (%.6g s after first contact), impactor "
                     "bottom %.3f mm above the floor", m.time_s, m.time_s - t_contact,
                     (imp.bottom_z(m) - floor_z) * 1e3)
            cur["stage"] = "rebound"
        elif auto_cap:
            vz = float(imp.velocity(m)[2])
            if checkpointer is not None:      # raising the cap resumes from here
                cur.update(call_start=int(m.step), call_max=0)
                save(sim)
            raise ImpactCapError(
                f"impact v0 = {v0_m_s:g} m/s: the impactor still moved down at {-vz:.3g} m/s "
                f"({-vz / v0_m_s:.1%} of v0), {(length0 - (imp.bottom_z(m) - floor_z)) * 1e3:.1f} mm "
                f"into the {length0 * 1e3:.1f} mm column, when the automatic cap "
                f"impact.max_time_s = auto ({max_time:.4g} s after first contact: "
                f"{CAP_LENGTH_TIMES:g} L0/v0 + {CAP_TRANSIT_TIMES:g} elastic transit times) "
                f"was reached. Set impact.max_time_s to a larger number of seconds (e.g. "
                f"{2 * max_time:.3g}) and run the job again"
                + ("; it resumes from its checkpoint." if checkpointer is not None else "."))
        else:
            cur["stage"] = "max_time"
            log.warning("explicit cap: the impactor did not come to zero velocity within "
                        "impact.max_time_s = %g s; the run is truncated (no zero-velocity "
                        "measures)", max_time)
    if cur["stage"] == "rebound":
        # (3) on until the impactor has separated and the main cluster is at rest, or for a
        # window bounded by physics: grains in free flight (no gravity) never rest
        rec.phase = 2
        loading_s = events["zero_velocity_s"] - t_contact
        window = max(limits["post_zero_transit_times"] * transit,
                     limits["post_zero_loading_fraction"] * loading_s)
        limits["post_zero_window_s"] = window
        t_end = min(events["zero_velocity_s"] + window, t_cap)
        at_rest = run_until(lambda: not rec.in_contact() and rec.main_cluster_speed() < rest_v,
                            "rebound", "impact rebound", t_end)
        if at_rest:
            stop_reason = "rest"
        elif m.time_s >= t_cap and t_end == t_cap:
            stop_reason = "max_time"
        else:
            stop_reason = "post_zero_window"
    else:
        stop_reason = "max_time"
    rec.record(force=True)
    rec.frame(force=True)
    events.update(end_s=float(m.time_s), end_step=int(m.step),
                  main_cluster_speed_end_m_s=rec.main_cluster_speed(),
                  impactor_in_contact_end=rec.in_contact())
    snaps["final"] = snapshot(sim, ref_pos, "final")
    log.info("impact stage ended (%s) at t = %.6g s, %d steps", stop_reason, m.time_s,
             m.step - step0)
    return ImpactRun(series=rec.arrays(), snapshots=snaps, events=events,
                     energy_start=e_start, energy_end=sim.energy.copy(), n_column=nc,
                     length0_m=float(length0), floor_z=floor_z, free_flight_skipped_s=skipped,
                     stop_reason=stop_reason, steps=int(m.step - step0), dt_s=float(sim.dt_s),
                     wall_s=wall_before + time.perf_counter() - t_wall,
                     n_rebuilds=sim.n_rebuilds, lost_bonds=sim.lost_bonds,
                     frames=rec.frames, limits=limits)


def _snapshots_from(meta, extra):
    snaps = {}
    for label, info in meta.items():
        snap = dict(info)
        prefix = f"snap__{label}__"
        for k, v in extra.items():
            if k.startswith(prefix):
                snap[k[len(prefix):]] = v
        snaps[label] = snap
    return snaps


# --------------------------------------------------------------------------- metrics
def _column_state(snap, nc):
    """Column-only arrays of a snapshot (pebbles dropped; bonds among column balls)."""
    bi, bj = snap["bond_i"], snap["bond_j"]
    keep = (bi < nc) & (bj < nc)
    return (snap["pos_m"][:nc], snap["radius_m"][:nc], snap["mass_kg"][:nc],
            (bi[keep], bj[keep]))


def _mm(x):
    return None if x is None else float(x) * 1e3


def _profile_mm(profile):
    z, d = profile
    return {"z_mm": [_mm(v) for v in z], "d_mm": [_mm(v) for v in d]}


#: what each stop_reason of metrics.json means
STOP_REASONS = {
    "rest": "after zero velocity the impactor separated and the main cluster came to rest",
    "post_zero_window": "the post-zero window ended (impactor still touching or the main "
                        "cluster still moving); the residual state is that instant's",
    "max_time": "truncated at an explicit impact.max_time_s: measures past it are null",
}


def impact_metrics(run, imp, v0_m_s, slab_m=None, slow_fraction=IMPACT_DEFAULTS["slow_speed_fraction"]):
    """The metrics of docs/study.md §4 from an ImpactRun (definitions: measure.DEFINITIONS)."""
    nc = run.n_column
    s = run.series
    snaps = run.snapshots
    pos0, r0, mass0, bonds0 = _column_state(snaps["initial"], nc)
    if slab_m is None:
        slab_m = measure.SLAB_DIAMETERS * measure.mean_diameter(r0)
    gap = measure.CONTACT_GAP_DIAMETERS * measure.mean_diameter(r0)
    L0 = run.length0_m
    initial = measure.measure_state(pos0, r0, mass0, bonds0, slab_m=slab_m, floor_z=run.floor_z,
                                    contact_gap_m=gap)
    d0 = initial["end"]["d_m"]
    out = {"v0_m_s": float(v0_m_s), "impactor_shape": imp.shape, "n_pebbles": imp.n_pebbles,
           "n_balls": int(nc), "column_length_mm": _mm(L0), "slab_mm": _mm(slab_m),
           "contact_gap_mm": _mm(gap), "d0_mm": _mm(d0),
           "main_cluster_fraction_initial": initial["main_fraction"],
           "stop_reason": run.stop_reason,
           "truncated": run.stop_reason == "max_time"}
    out.update(run.limits)
    notes = {"d0_mm": initial["end"]["note"],
             "stop_reason": STOP_REASONS.get(run.stop_reason, run.stop_reason)}
    i_fc = int(np.flatnonzero(s["step"] == run.events["first_contact_step"])[0])
    height = s["impactor_bottom_z_m"] - run.floor_z

    # zero-velocity instant
    zv = snaps.get("zero_velocity")
    if zv is not None:
        i_zv = int(np.flatnonzero(s["step"] == zv["step"])[0])
        face = float(s["impactor_bottom_z_m"][i_zv])
        L = face - run.floor_z
        pos, r, mass, bonds = _column_state(zv, nc)
        st = measure.measure_state(pos, r, mass, bonds, slab_m=slab_m, floor_z=run.floor_z,
                                   impactor_face_z=face, impactor_radius_m=imp.radius_m,
                                   contact_gap_m=gap)
        out["eps1"] = measure.axial_strain(L0, L)
        out["axial_deformation_mm"] = _mm(L0 - L)
        out["length_zero_velocity_mm"] = _mm(L)
        out["d_mm"] = _mm(st["end"]["d_m"])
        out["d_method"] = st["end"]["method"]
        notes["d_mm"] = st["end"]["note"]
        out["d0_over_d"] = measure.ratio(d0, st["end"]["d_m"])
        notes["d0_over_d"] = st["end"]["note"] or notes["d0_mm"]
        out["mushroom_profile"] = _profile_mm(st["profile"])
        notes["mushroom_profile"] = st["profile_note"]
        out["n_splashed_zero_velocity"] = st["n_splashed"]
        out["main_cluster_fraction_zero_velocity"] = st["main_fraction"]
        out["time_to_zero_velocity_s"] = float(run.events["zero_velocity_s"]
                                               - run.events["first_contact_s"])
        i_stop = i_zv + 1
    else:
        why = ("truncated: the impactor did not reach zero velocity within the explicit "
               f"impact.max_time_s = {run.limits.get('max_time_s', float('nan')):g} s "
               "(set it to auto for the full run)")
        for k in ("eps1", "axial_deformation_mm", "length_zero_velocity_mm", "d_mm",
                  "d0_over_d", "time_to_zero_velocity_s", "n_splashed_zero_velocity",
                  "main_cluster_fraction_zero_velocity"):
            out[k] = None
            notes[k] = why
        out["d_method"] = None
        out["mushroom_profile"] = {"z_mm": [], "d_mm": []}
        i_stop = None
    # the impactor's speed against its penetration over the whole loading (to the end of a
    # truncated run)
    pen, spd = measure.speed_vs_penetration(L0, height, s["impactor_vz_m_s"], i_fc, i_stop)
    out["speed_vs_penetration"] = {"penetration_mm": [_mm(p) for p in pen], "speed_m_s": spd,
                                   "reaches_zero_velocity": zv is not None}
    # the first instant the speed falls below slow_speed_fraction v0: what the final creep
    # through the last grain layers costs in time and changes in strain
    out["slow_speed_fraction"] = float(slow_fraction)
    slow = measure.first_below(s["time_s"], -s["impactor_vz_m_s"], slow_fraction * v0_m_s,
                               start=i_fc)
    if slow is None:
        for k in ("time_to_slow_speed_s", "penetration_slow_speed_mm", "eps1_slow_speed"):
            out[k] = None
            notes[k] = "the impactor's speed never fell below slow_speed_fraction x v0"
    else:
        i_slow, t_slow = slow
        L_slow = float(height[i_slow])
        out["time_to_slow_speed_s"] = float(t_slow - run.events["first_contact_s"])
        out["penetration_slow_speed_mm"] = _mm(L0 - L_slow)
        out["eps1_slow_speed"] = measure.axial_strain(L0, L_slow)
    notes.setdefault("eps1", None)
    notes.setdefault("time_to_zero_velocity_s", None)

    # final (residual) state
    pos, r, mass, bonds = _column_state(snaps["final"], nc)
    fin = measure.measure_state(pos, r, mass, bonds, slab_m=slab_m, floor_z=run.floor_z,
                                contact_gap_m=gap)
    still = run.stop_reason not in ("rest", "post_zero_window")
    L_res = fin["length_m"]
    # the same measures at the last instant of the run, whatever the run's end
    out["eps1_at_end"] = measure.axial_strain(L0, L_res)
    out["d0_over_d_at_end"] = measure.ratio(d0, fin["end"]["d_m"])
    notes["eps1_at_end"] = fin["length_note"]
    notes["d0_over_d_at_end"] = fin["end"]["note"] or notes["d0_mm"]
    out["main_cluster_speed_end_m_s"] = run.events.get("main_cluster_speed_end_m_s")
    out["impactor_in_contact_end"] = run.events.get("impactor_in_contact_end")
    if still:
        # a run stopped at max_time_s has no residual state (the impactor may still be
        # driving into the column): residual measures are undefined, not that instant's
        res_note = ("truncated: the run ended at impact.max_time_s before the impactor "
                    "separated and the column came to rest: no residual state (see *_at_end)")
        for k in ("eps1_residual", "axial_deformation_residual_mm", "d_residual_mm",
                  "d0_over_d_residual"):
            out[k] = None
            notes[k] = res_note
    else:
        out["eps1_residual"] = out["eps1_at_end"]
        out["axial_deformation_residual_mm"] = None if L_res is None else _mm(L0 - L_res)
        notes["eps1_residual"] = fin["length_note"]
        notes["axial_deformation_residual_mm"] = notes["eps1_residual"]
        out["d_residual_mm"] = _mm(fin["end"]["d_m"])
        out["d0_over_d_residual"] = out["d0_over_d_at_end"]
        notes["d0_over_d_residual"] = notes["d0_over_d_at_end"]
        if run.stop_reason == "post_zero_window":
            moving = (f"residual state at the end of the post-zero window "
                      f"({run.limits.get('post_zero_window_s', float('nan')):.3g} s after zero "
                      f"velocity); the main cluster's fastest ball still moved at "
                      f"{out['main_cluster_speed_end_m_s']:.3g} m/s")
            for k in ("eps1_residual", "d0_over_d_residual"):
                notes[k] = "; ".join(x for x in (notes.get(k), moving) if x)
    out["mushroom_profile_residual"] = _profile_mm(fin["profile"])
    out["n_splashed"] = fin["n_splashed"]
    out["splashed_mass_fraction"] = fin["splashed_mass_fraction"]
    notes["n_splashed"] = fin["splash_note"]
    out["main_cluster_fraction"] = fin["main_fraction"]

    # force, duration, energy
    fz = s["impactor_force_z_N"]
    out["peak_force_N"] = float(fz.max()) if fz.size else None
    out["peak_force_mean_N"] = float(s["impactor_force_mean_z_N"].max()) if fz.size else None
    ev = measure.contact_events(s["time_s"], np.any(
        np.stack([s["impactor_force_x_N"], s["impactor_force_y_N"], fz]) != 0.0, axis=0))
    out["impact_duration_s"] = ev["duration_s"]
    notes["impact_duration_s"] = ev["note"]
    out["n_contact_periods"] = ev["n_contact_periods"]
    out["impactor_final_vz_m_s"] = float(s["impactor_vz_m_s"][-1])
    out["coefficient_of_restitution"] = float(s["impactor_vz_m_s"][-1] / v0_m_s)
    out["energy_balance_error"] = measure.energy_balance_error(run.energy_end, run.energy_start)
    out["energy"] = en.as_dict(run.energy_end)
    out["energy_start"] = en.as_dict(run.energy_start)
    out["n_bonds_start"] = int(s["n_bonds"][0])
    out["n_bonds_end"] = int(s["n_bonds"][-1])
    out["steps"] = run.steps
    out["dt_s"] = run.dt_s
    out["wall_s"] = run.wall_s
    out["free_flight_skipped_s"] = run.free_flight_skipped_s
    out["time_first_contact_s"] = run.events["first_contact_s"]
    out["column_aratio_start"] = run.events.get("column_aratio_start")
    out["column_max_unbalanced_N_start"] = run.events.get("column_max_unbalanced_N_start")
    out["time_end_s"] = run.events["end_s"]
    for k, v in notes.items():
        out[f"{k}_note"] = v
    out["definitions"] = dict(measure.DEFINITIONS)
    return out


# --------------------------------------------------------------------------- checkpoints
class ImpactCheckpointer:
    """Checkpoints of one impact run (``dem.checkpoint_interval_steps``).

    A checkpoint is a DEM state file (dem.io.save_state: the whole model with the impactor,
    contact histories, bonds, energies, dt) whose root attribute ``progress`` (JSON) says
    where the run stood and whose /extra holds what it had accumulated (see run_impact's
    ``save``). It is keyed on a hash of the run's configuration (``key_parts``: config
    sections, v0, sampling, the column file's bytes) and the code version: a checkpoint of
    another configuration or velocity is ignored.
    """

    def __init__(self, path, every_steps, key_parts):
        import hashlib
        from . import __version__
        self.path = os.fspath(path)
        self.every_steps = int(every_steps)
        text = json.dumps(dict(key_parts, version=__version__, format=CHECKPOINT_FORMAT),
                          sort_keys=True, default=str)
        self.key = hashlib.sha256(text.encode()).hexdigest()
        self.t0 = time.perf_counter()
        self.wall_before = 0.0

    def every(self, check_every):
        """Checkpoint interval rounded up to whole check intervals."""
        return max(1, -(-self.every_steps // int(check_every))) * int(check_every)

    def wall_s(self):
        """Wall-clock seconds of this job, earlier (killed) attempts included."""
        return self.wall_before + time.perf_counter() - self.t0

    def save(self, sim, prog, extra):
        prog = dict(prog, job_wall_s=self.wall_s())
        os.makedirs(os.path.dirname(os.path.abspath(self.path)), exist_ok=True)
        save_state(self.path, sim, meta={"stage": CHECKPOINT_FORMAT, "config_key": self.key,
                                         "progress": json.dumps(prog)}, extra=extra)

    def load(self):
        """(sim, progress, extra) from a checkpoint of this configuration, or None."""
        if not os.path.exists(self.path):
            return None
        try:
            sim, meta, extra = load_state(self.path)
        except StateFileError as exc:
            log.warning("ignoring unusable checkpoint: %s", exc)
            return None
        if meta.get("stage") != CHECKPOINT_FORMAT or meta.get("config_key") != self.key:
            log.warning("ignoring checkpoint %s of another configuration or velocity",
                        self.path)
            return None
        prog = meta["progress"]
        prog = json.loads(prog) if isinstance(prog, str) else prog
        self.wall_before = float(prog.get("job_wall_s", 0.0))
        return sim, prog, extra

    def remove(self):
        if os.path.exists(self.path):
            os.remove(self.path)


# --------------------------------------------------------------------------- files
def _unit(name):
    for suffix, unit in (("_m_s", "m/s"), ("_kg_m2", "kg m^2"), ("_kg", "kg"), ("_N", "N"),
                         ("_J", "J"), ("_rad", "rad"), ("_s", "s"), ("_m", "m")):
        if name.endswith(suffix):
            return unit
    return "1"


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o)}")


# metrics.json keys that are wall-clock measurements (they differ between two otherwise
# bit-identical runs, a resumed one included); run.h5 holds none
WALL_CLOCK_KEYS = ("wall_s",)


@contextlib.contextmanager
def _run_file(path, attrs):
    """An open run.h5 at a temporary name with the format and provenance attributes
    (non-scalars as JSON); renamed onto ``path`` when the block ends without error."""
    path = os.fspath(path)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = f"{path}.tmp{os.getpid()}"
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = RUN_FORMAT
            f.attrs["format_version"] = 1
            f.attrs["units"] = "SI: m, kg, s, N, J, rad; per-dataset 'unit' attribute"
            for k, v in attrs.items():
                f.attrs[k] = v if isinstance(v, (str, int, float, np.number)) else \
                    json.dumps(v, default=_json_default)
            yield f
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def write_run(path, run, attrs):
    """run.h5: /timeseries, /snapshots/<label>, provenance attributes; atomic."""
    with _run_file(path, attrs) as f:
        f.attrs["events"] = json.dumps(run.events)
        f.attrs["stop_reason"] = run.stop_reason
        f.attrs["free_flight_skipped_s"] = run.free_flight_skipped_s
        f.attrs["n_column_balls"] = run.n_column
        f.attrs["energy_start_J"] = json.dumps(en.as_dict(run.energy_start))
        f.attrs["energy_end_J"] = json.dumps(en.as_dict(run.energy_end))
        g = f.create_group("timeseries")
        for k, v in run.series.items():
            g.create_dataset(k, data=v).attrs["unit"] = SERIES_UNITS.get(k, _unit(k))
        sg = f.create_group("snapshots")
        for label, snap in run.snapshots.items():
            h = sg.create_group(label)
            h.attrs["time_s"] = snap["time_s"]
            h.attrs["step"] = snap["step"]
            for k, v in snap.items():
                if isinstance(v, np.ndarray):
                    h.create_dataset(k, data=v).attrs["unit"] = _unit(k)
        if run.frames:
            _write_frames(f, run, attrs["impactor"])
        f.attrs["complete"] = 1


FRAME_SCALARS = ("time_s", "step", "impactor_bottom_z_m", "impactor_vz_m_s")


def _write_frames(f, run, impactor):
    """/frames: per-run constants, one index array per scalar, and /frames/<kkkk>/ groups
    of every ball's pos_m, vel_m_s, displacement_m (float32: ParaView and animations)."""
    g = f.create_group("frames")
    first = run.snapshots["initial"]
    g.attrs.update(n_column=run.n_column, floor_z_m=run.floor_z, length0_m=run.length0_m,
                   impactor_radius_m=impactor["radius_m"],
                   impactor_thickness_m=impactor["thickness_m"],
                   units="SI; displacement since the start of the impact stage")
    for k in ("ball_id", "radius_m", "body"):
        g.create_dataset(k, data=first[k]).attrs["unit"] = _unit(k)
    for k in FRAME_SCALARS:
        g.create_dataset(k, data=np.array([fr[k] for fr in run.frames])).attrs["unit"] = \
            SERIES_UNITS.get(k, _unit(k))
    for i, fr in enumerate(run.frames):
        h = g.create_group(f"{i:04d}")
        h.attrs["time_s"], h.attrs["step"] = fr["time_s"], fr["step"]
        for k in ("pos_m", "vel_m_s", "displacement_m"):
            h.create_dataset(k, data=fr[k]).attrs["unit"] = _unit(k)


def xdmf_grids(run):
    """The grids of run.xdmf: every frame and the named snapshots, in time order (a frame
    at a snapshot's instant is left out: the snapshot holds the same state)."""
    snap_steps = {(snap["step"], snap["time_s"]) for snap in run.snapshots.values()}
    grids = [(snap["time_s"], snap["step"],
              xdmf_grid(label, snap["time_s"], snap["radius_m"].shape[0],
                        f"/snapshots/{label}"))
             for label, snap in run.snapshots.items()]
    shared = {"radius_m": "/frames/radius_m", "ball_id": "/frames/ball_id"}
    grids += [(fr["time_s"], fr["step"],
               xdmf_grid(f"frame_{i:04d}", fr["time_s"], fr["pos_m"].shape[0],
                         f"/frames/{i:04d}", shared))
              for i, fr in enumerate(run.frames)
              if (fr["step"], fr["time_s"]) not in snap_steps]
    return [g for _, _, g in sorted(grids, key=lambda x: (x[0], x[1]))]


#: the measures a blown-up run cannot give (all null, with the reason)
BLOWUP_NULL_KEYS = ("eps1", "axial_deformation_mm", "d0_over_d", "eps1_residual",
                    "axial_deformation_residual_mm", "d0_over_d_residual", "eps1_at_end",
                    "d0_over_d_at_end", "n_splashed", "splashed_mass_fraction",
                    "energy_balance_error", "peak_force_N")


def blowup_outputs(err, v0_m_s, sections, col_cfg, meta, code_version, metrics_path,
                   run_path, xdmf_path, wall_s):
    """Outputs of a run stopped by a numerical blow-up (impact_job's record_blowup):
    metrics.json with stop_reason "blowup", the message and every measure null with it;
    run.h5 with the provenance, ``stop_reason`` = "blowup" and no time series; an XDMF
    with no grids. Nothing in them looks like a finished impact."""
    why = f"the run stopped with a numerical blow-up: {err}"
    metrics = {"v0_m_s": float(v0_m_s), "impactor_shape": sections["impact"]["impactor_shape"],
               "stop_reason": "blowup", "blowup_message": str(err)}
    for k in BLOWUP_NULL_KEYS:
        metrics[k] = None
        metrics[f"{k}_note"] = why
    metrics.update(wall_s=wall_s, code_version=code_version, seed=meta.get("seed"))
    attrs = {"stage": "impact", "v0_m_s": float(v0_m_s), "run_config": sections,
             "column_config": col_cfg, "seed": meta.get("seed", -1),
             "code_version": code_version, "stop_reason": "blowup",
             "blowup_message": str(err)}
    with _run_file(run_path, attrs) as f:
        f.attrs["complete"] = 0                   # no time series: not a finished impact
    write_xdmf(os.fspath(run_path), os.fspath(xdmf_path), [])
    write_metrics(metrics_path, _clean(metrics))
    return metrics


def write_metrics(path, metrics):
    with atomic_write(path) as fh:
        json.dump(metrics, fh, indent=1, default=_json_default, allow_nan=False)
        fh.write("\n")


def _clean(x):
    """NaN/inf -> None so the JSON stays strict."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (float, np.floating)) and not math.isfinite(float(x)):
        return None
    return x


def impact_job(column_path, v0_m_s, material, impact, dem, metrics_path, run_path, xdmf_path,
               sample_steps=SAMPLE_STEPS, code_version=None, clearance_m=CLEARANCE_M,
               axis_xy=(0.0, 0.0), checkpoint_path=None, record_blowup=False):
    """One velocity of the study: column file in, run.h5 + run.xdmf + metrics.json out.

    material, impact, dem: those config sections as in config.yaml (mm keys; converted
    here). clearance_m, axis_xy: where the free-flight skip leaves the impactor and where
    its axis is (sensitivity checks only; the study uses the defaults). checkpoint_path:
    the run is saved there every ``dem.checkpoint_interval_steps`` cycles (whole sampling
    intervals), a job started again resumes from a checkpoint of the same configuration
    and velocity (ending bit-identical to an uninterrupted run, wall-clock fields apart:
    ``WALL_CLOCK_KEYS``), and the checkpoint is deleted once the outputs are written.
    record_blowup: a numerical blow-up (BlowUpError) is a result, not a failure: only for
    sensitivity variants, where a reading of the parameters may be one the contact model
    cannot represent. The outputs then say so (``blowup_outputs``) instead of the job failing.
    Returns the metrics.
    """
    t0 = time.perf_counter()
    if code_version is None:
        try:
            from . import code_version as _cv
            code_version = _cv()
        except ImportError:
            code_version = "unknown"
    sections = {"material": material, "impact": impact, "dem": dem}
    cfg_si = si(sections)
    mat, imp_cfg, dem_si = cfg_si["material"], cfg_si["impact"], cfg_si["dem"]
    col_sim, meta, _ = load_state(column_path)
    model = col_sim.model
    col_cfg = meta.get("config") if isinstance(meta.get("config"), dict) else {}
    if col_cfg.get("material") not in (None, material):
        log.warning("the column was packed with other material parameters than this run's: "
                    "%s vs %s", col_cfg.get("material"), material)
    nc = model.n_balls
    top = measure.column_top(model.pos_m, model.radius_m)
    if "column_top_m" in meta and abs(meta["column_top_m"] - top) > 1e-6:
        log.warning("column top %.6f m differs from the file's column_top_m %.6f m", top,
                    meta["column_top_m"])
    imp = add_impactor(model, imp_cfg, top, v0_m_s, fric=mat["fric"], axis_xy=axis_xy)
    ck = resume = None
    if checkpoint_path:
        trajectory = dict(sections, impact={k: v for k, v in impact.items()
                                            if k not in CAP_KEYS})
        ck = ImpactCheckpointer(checkpoint_path, dem_si["checkpoint_interval_steps"],
                                {"sections": trajectory, "v0_m_s": float(v0_m_s),
                                 "sample_steps": int(sample_steps),
                                 "clearance_m": float(clearance_m),
                                 "axis_xy": [float(a) for a in axis_xy],
                                 "column_sha256": file_sha256(column_path)})
        loaded = ck.load()
        if loaded is not None:
            sim, prog, extra = loaded
            resume = (prog, extra)
            t0 -= ck.wall_before
            log.info("resumed from checkpoint %s at step %d (%s)", checkpoint_path,
                     sim.model.step, prog["stage"])
    if resume is None:
        sim = Simulation(model, ContactParams.from_config(mat), gravity_m_s2=(0.0, 0.0, 0.0),
                         local_damping=0.0, timestep_safety=dem_si["timestep_safety"],
                         steps_per_contact=dem_si.get("steps_per_contact", 20),
                         skin_m=dem_si["verlet_skin_m"],
                         max_overlap_fraction=dem_si["max_overlap_fraction"])
        if imp.shape == "clump":
            sim.place_pebbles()
    n_bonds = int(sim.model.pair_bonded.sum())
    log.info("impact v0 = %g m/s: %d column balls (%d bonds), impactor %s (%d pebbles), "
             "dt %.3g s", v0_m_s, nc, n_bonds, imp.shape, imp.n_pebbles, sim.dt_s)
    try:
        run = run_impact(sim, imp, v0_m_s, imp_cfg, sample_steps=sample_steps,
                         progress=dem_si["progress_interval_s"], clearance_m=clearance_m,
                         checkpointer=ck, resume=resume)
    except BlowUpError as err:
        if not record_blowup:
            raise
        log.error("%s (recorded as this run's result)", err)
        metrics = blowup_outputs(err, v0_m_s, sections, col_cfg, meta, code_version,
                                 metrics_path, run_path, xdmf_path, time.perf_counter() - t0)
        if ck is not None:
            ck.remove()
        return metrics
    metrics = impact_metrics(run, imp, v0_m_s,
                             slow_fraction=dict(IMPACT_DEFAULTS, **imp_cfg)["slow_speed_fraction"])
    metrics["d0_packing_mm"] = _mm(meta.get("d0_m"))
    effective = dict(col_cfg)
    effective.update(sections)
    attrs = {"stage": "impact", "v0_m_s": float(v0_m_s), "config": effective,
             "run_config": sections, "column_config": col_cfg, "seed": meta.get("seed", -1),
             "code_version": code_version, "column_file": os.fspath(column_path),
             "column_code_version": meta.get("code_version", ""),
             "impactor": imp.describe(), "sample_steps": int(sample_steps),
             "skip_clearance_m": float(clearance_m), "impactor_axis_xy_m": list(axis_xy)}
    write_run(run_path, run, attrs)
    write_xdmf(os.fspath(run_path), os.fspath(xdmf_path), xdmf_grids(run))
    metrics["wall_s"] = time.perf_counter() - t0
    metrics["code_version"] = code_version
    metrics["seed"] = meta.get("seed")
    metrics = _clean(metrics)
    write_metrics(metrics_path, metrics)
    if ck is not None:
        ck.remove()                       # the outputs are complete: nothing to resume
    log.info("metrics: %s", json.dumps({k: v for k, v in metrics.items()
                                        if not isinstance(v, (dict, list))}))
    return metrics
