"""The impact run (docs/study.md §3 step 4): approach, loading to zero velocity, rebound.

Run. (1) approach until first contact (contact force on the impactor > 0); (2) loading
until the impactor's downward velocity first reaches zero (vz >= 0: the "zero-velocity
instant", the paper's end of the impact); (3) on until the impactor has separated (no
impactor-ball contact force) and the column is at rest (its fastest ball that touches
another is below ``rest_velocity``; lone grains fly on for ever without gravity), or until
``max_time`` after first contact. A time series is sampled every ``sample_steps`` cycles
(the stop conditions are checked at the same instants); snapshots of every ball are kept
at the start, first contact, zero velocity and the end, and frames (ParaView, animation)
in between. With ``free_flight_skip`` the force-free flight is advanced analytically
(uniform motion: no gravity, nothing in the way, the column at rest) to ``clearance_m``
above the column top and the skipped time is added to the clock and recorded.

``run_impact`` returns an ``ImpactRun``; metrics.py measures it, files.py writes it.
"""
import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from soilimpact.analysis import measure
from soilimpact.dem import energy as en
from soilimpact.dem.contact import ball_ball_stiffness

log = logging.getLogger("soilimpact.impact")

CLEARANCE_M = 1e-3        # the free-flight skip stops the impactor this far above the top
SAMPLE_STEPS = 100        # time-series interval = stop-condition check interval, cycles
REST_ARATIO = 1e-3        # a column handed over with a larger unbalanced-force ratio is
                          # reported as not at rest (what the free-flight skip assumes)...
REST_FORCE_FRACTION = 1e-2  # ... if its largest unbalanced force also exceeds this
                          # fraction of a mean grain's weight (forces ~0: ratio meaningless)
# The automatic safety cap on simulated time after first contact (impact.max_time_s: auto):
# a column without strength is swept at a decaying speed (theory.speed_thrown_aside: the
# crossing takes (e - 1) L0/v0 when the impactor weighs as much as the column), then the
# impactor coasts through the last grain layer at a few mm/s, a time that does not shrink
# with v0 (the study's column: zero velocity 0.58 s after contact at 1 m/s, 3.9 L0/v0; 0.70 s
# at 3 m/s, 13.8 L0/v0); a strong one bounces within a few elastic transit times. Generous
# on all of these, so that only a run that has gone wrong reaches it.
CAP_LENGTH_TIMES = 20.0       # ... this many L0 / v0
CAP_TRANSIT_TIMES = 50.0      # ... plus this many elastic transit times of the column
#: defaults of the impact keys a library caller may leave out (config.yaml names them all)
IMPACT_DEFAULTS = {"max_time_s": "auto", "post_zero_transit_times": 20.0,
                   "post_zero_loading_fraction": 0.1, "slow_speed_fraction": 0.05,
                   "frame_interval_s": "auto", "min_frames": 50}


class ImpactCapError(RuntimeError):
    """The impactor had not come to zero velocity within the automatic max_time_s: the run
    went wrong or the cap is too short for this material; the message says what to raise.
    ``max_time_s``: the cap that was reached (s after first contact)."""

    def __init__(self, message, max_time_s=float("nan")):
        super().__init__(message)
        self.max_time_s = float(max_time_s)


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
        bonds or contacts within the contact tolerance of analysis/measure.py), m/s. Grains flying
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

    checkpointer: a stages.checkpoint.Checkpointer (or None): the run is saved every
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
                f"({-vz / v0_m_s:.1%} of v0), "
                f"{(length0 - (imp.bottom_z(m) - floor_z)) * 1e3:.1f} mm "
                f"into the {length0 * 1e3:.1f} mm column, when the automatic cap "
                f"impact.max_time_s = auto ({max_time:.4g} s after first contact: "
                f"{CAP_LENGTH_TIMES:g} L0/v0 + {CAP_TRANSIT_TIMES:g} elastic transit times) "
                f"was reached. Set impact.max_time_s to a larger number of seconds (e.g. "
                f"{2 * max_time:.3g}) and run the job again"
                + ("; it resumes from its checkpoint." if checkpointer is not None else "."),
                max_time_s=max_time)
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

