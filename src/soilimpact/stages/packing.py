"""Sample preparation (docs/study.md §2-3, protocol steps 1-3) on the DEM engine.

1. Layered packing in a rigid cylindrical mould on a rigid floor, five layers of equal ball
   count, following the multi-layer under-compaction idea (Ladd 1978; Jiang, Konrad &
   Leroueil 2003): layer i is generated in the slab that the under-compaction targets give
   it, h_i = (H / n) [(i - 1) + (1 + U_i)], U_i falling linearly from U_1 to U_n, as a PFC
   ``ball distribute`` cloud at the generation porosity (0.30, overlaps allowed) at the
   bottom of that slab, under a lid at h_i. Released at full size such a cloud explodes
   (its overlap energy launches balls at tens of m/s), so its radii start at
   ``GROW_FROM`` of their size and grow back slowly while cycling with local damping: the
   cloud spreads up into the slab and is compacted by the lid to the layer's target
   height. The lid is then removed and the layer relaxes under gravity before the next
   layer is added on top.
2. Gravity settling of the whole column, with the study's contact model, until the mean
   unbalanced-force ratio (PFC ``aratio``) is below the target. The height and porosity
   reached are reported, not forced: r_min (from ``relaxed_porosity_guess``) is how "the
   radius scale is chosen so that the relaxed balls fill the mould" (docs/study.md §2).
3. Bonds at touching contacts, mould removed, balls on the floor fixed, gravity off, rest.

Radii are uniform in [r_min, ratio r_min], r_min sized from ``relaxed_porosity_guess``; the
grain density is column mass / grain volume, so the column weighs rho_bulk pi R^2 H whatever
porosity is reached. ``column.source: file`` starts instead from a packing table ``x y z r``
(metres) made by another code; steps 2-3 follow unchanged.
"""
import dataclasses
import json
import logging
import math
import os
import time

import numpy as np

from soilimpact import code_version
from soilimpact.dem import ContactParams, Model, Simulation
from soilimpact.dem.integrate import rotational_scaling
from soilimpact.dem.io import save_state
from soilimpact.stages.atomic import atomic_write
from soilimpact.stages.checkpoint import Checkpointer
from soilimpact.stages.config import si

log = logging.getLogger("soilimpact.packing")

CLOUD_POROSITY = 0.70   # porosity of the loose cloud a layer starts from (RSA jams near 0.62)
PLATEN_LIFT_M_S = 0.01   # the platen lifts off slowly so the layer is not thrown up
GEN_EMOD_FACTOR = 0.1    # generation stage contact: E*/10 and ks = kn (see module doc)
GEN_KS_OVER_KN = 1.0
# ... and no contact-duration bound on its step (1 step per t_c leaves the stability bound):
# it shapes the path to the packing, not the material, and t_c / 20 would make it 1.5-3x smaller
GEN_STEPS_PER_CONTACT = 1.0
PLATEN_APPROACH = 10.0   # the platen sweeps the cloud down this many times faster ...
APPROACH_POROSITY = 0.5  # ... to the height of a loose pile of the layer
PLATEN_HOLD_CHECKS = 10  # the pressure limit must hold this many checks (100 cycles apart)
LAYER_ARATIO = 1e-2      # under the platen each layer relaxes to this ratio (or LAYER_MAX_STEPS)
LAYER_MAX_STEPS = 100000
# An imported ball (column.source: file) may reach past the mould or below the floor by
# this fraction of its radius: a few % is the overlap of a packing made under load
# elsewhere (LAMMPS: 0.2 um at the floor, 0.4 % of a 10 mm mould = 0.04 of a 1 mm ball),
# which the walls undo softly as the column pre-settles (generation contact, local damping)
IMPORT_TOLERANCE_OF_RADIUS = 0.05
IMPORT_ROUNDING_OF_RADIUS = 1e-9   # below this, the text's rounding: not even a warning
CHECKPOINT_FORMAT = "packing-checkpoint"   # the stage name in the packing's checkpoints
#: the config sections the packing's trajectory depends on (its checkpoint's key)
CHECKPOINT_KEYS = ("seed", "replicate", "column", "material", "dem", "settling")
#: the packing's stages that settling.density_scaling chooses a scaling for
SCALED_STAGES = ("layers", "pre_settling", "settling", "rest")


def radius_range(n_balls, radius_m, length_m, porosity, ratio):
    """r_min such that n balls with radii uniform in [r_min, ratio r_min] fill the
    cylinder at ``porosity``: n (4/3) pi <r^3> = (1 - porosity) pi R^2 H."""
    mean_r3_over_rmin3 = (ratio ** 4 - 1.0) / (4.0 * (ratio - 1.0))
    v_grains = (1.0 - porosity) * math.pi * radius_m ** 2 * length_m
    rmin = (v_grains / (n_balls * 4.0 / 3.0 * math.pi * mean_r3_over_rmin3)) ** (1.0 / 3.0)
    return rmin, ratio * rmin


def undercompaction_heights(length_m, n_layers, u_first, u_last):
    """Top of layer i (1-based) per Ladd (1978): h_i = (H/n)[(i-1) + (1 + U_i)]."""
    i = np.arange(1, n_layers + 1)
    u = u_first - (u_first - u_last) * (i - 1) / max(n_layers - 1, 1)
    return length_m / n_layers * ((i - 1) + (1.0 + u)), u


def distribute_in_cylinder(rng, radii, mould_r_m, z_lo, z_hi, max_tries=None, work=None):
    """Ball centres at random in the slab, each ball inside the mould and clear of the
    others at the given radii (random sequential addition); raises if the slab is too full.

    O(N): a trial is checked only against the balls of the grid cells (as wide as the
    largest diameter) within reach of it, not against every ball placed. The draws, the
    arithmetic of the overlap test and so every decision are those of the all-pairs test
    (tests/test_packing.py compares the two bit for bit): a seed gives the same packing.
    ``max_tries``: trials before giving up, by default 200 per ball (at least 200000; a
    loose cloud of porosity 0.7 takes about 13 per ball). ``work``: a dict, if given,
    receives the counts ``tries`` and ``pair_checks``.
    """
    n = radii.shape[0]
    if max_tries is None:
        max_tries = max(200000, 200 * n)
    pos = np.empty((n, 3))
    radius = radii.tolist()            # Python floats: the same values, faster to index
    r_max = max(radius, default=0.0)
    cell_m = 2.0 * r_max               # a ball overlaps only balls of the cells within reach
    # cell (i, j, k) -> key k W^2 + i W + j, with |i|, |j| < W / 2 inside the mould
    width = 2 * math.ceil(mould_r_m / cell_m) + 5 if n else 1
    cells = {}                         # key -> the cell's balls, as (index, x, y, z)
    random, uniform, two_pi = rng.random, rng.uniform, 2.0 * math.pi
    checks = 0

    def overlaps(x, y, z, r):
        """Whether a ball placed already overlaps the trial ball (x, y, z, r)."""
        nonlocal checks
        # the cells that a ball within r + r_max of the centre can be in (1e-9: rounding
        # must not drop one)
        reach = (r + r_max) * (1.0 + 1e-9)
        j0, j1 = math.floor((y - reach) / cell_m), math.floor((y + reach) / cell_m) + 1
        for k in range(math.floor((z - reach) / cell_m), math.floor((z + reach) / cell_m) + 1):
            for i in range(math.floor((x - reach) / cell_m), math.floor((x + reach) / cell_m) + 1):
                row = (k * width + i) * width
                for j in range(j0, j1):
                    for q, qx, qy, qz in cells.get(row + j, ()):
                        checks += 1
                        # as numpy's ((pos - p) ** 2).sum(axis=1) < (r_q + r) ** 2 of the
                        # all-pairs test, summed left to right: the same rounding, so the
                        # same decision at a touching pair
                        dx, dy, dz = qx - x, qy - y, qz - z
                        sum_r = radius[q] + r
                        if dx * dx + dy * dy + dz * dz < sum_r * sum_r:
                            return True
        return False

    placed = 0
    tries = 0
    while placed < n:
        tries += 1
        if tries > max_tries:
            raise RuntimeError(f"packing: could not place {n} balls in the slab "
                               f"[{z_lo:.4g}, {z_hi:.4g}] m (too dense to generate)")
        r = radius[placed]
        # the draws of the former version, in its order, so a seed gives the same packing:
        # rng.uniform() and uniform(0, 2 pi) are 0 + 1 d and 0 + 2 pi d of one random(),
        # exact with or without a fused multiply-add (random() is 4x quicker); z's is not
        rho = (mould_r_m - r) * math.sqrt(random())
        phi = two_pi * random()
        x, y = rho * math.cos(phi), rho * math.sin(phi)
        z = uniform(z_lo + r, max(z_hi - r, z_lo + r))
        if overlaps(x, y, z, r):
            continue
        pos[placed] = (x, y, z)
        key = (math.floor(z / cell_m) * width + math.floor(x / cell_m)) * width \
            + math.floor(y / cell_m)
        cells.setdefault(key, []).append((placed, x, y, z))
        placed += 1
    if work is not None:
        work.update(tries=tries, pair_checks=checks)
    return pos


def column_top(model, free=None):
    sel = model.body < 0 if free is None else free
    return float((model.pos_m[sel, 2] + model.radius_m[sel]).max())


def porosity_profile(model, mould_r_m, z_edges):
    """Porosity of horizontal slabs [z_k, z_k+1] of the mould, grains cut exactly by slab
    planes (spherical caps)."""
    z = model.pos_m[:, 2]
    r = model.radius_m
    out = []
    for lo, hi in zip(z_edges[:-1], z_edges[1:]):
        a = np.clip(lo - z, -r, r)
        b = np.clip(hi - z, -r, r)
        # volume of a sphere between heights a and b from its centre: pi (r^2 t - t^3 / 3)
        vol = np.pi * ((r ** 2 * b - b ** 3 / 3) - (r ** 2 * a - a ** 3 / 3))
        out.append(1.0 - vol.sum() / (np.pi * mould_r_m ** 2 * (hi - lo)))
    return np.array(out)


def density_scaling_modes(settling):
    """settling.density_scaling, stage by stage (SCALED_STAGES): "none" or "rotational";
    a stage the config does not name is not scaled."""
    given = settling.get("density_scaling") or {}
    return {stage: given.get(stage, "none") for stage in SCALED_STAGES}


def scale_rotation(sim, mode, record=None, stage=None):
    """The moments of inertia of the next stage: the spheres' own ("none") or raised by
    rotational density scaling ("rotational", ``dem.integrate.rotational_scaling``: the
    masses, so the weights, stay physical). The automatic step is recomputed only when
    the inertia changed: a stage resumed from its checkpoint keeps its saved step, and its
    bits. ``record``: a dict that gets ``stage``'s mode, factor and step."""
    m = sim.model
    before = m.inertia_kg_m2
    factor = rotational_scaling(m, sim.params, on=(mode == "rotational"))
    if not np.array_equal(before, m.inertia_kg_m2):
        sim.update_timestep()
    if record is not None:
        # the stage's first record stands (a resumed stage does not overwrite it)
        free = (m.body < 0) & (m.fixed == 0)
        record.setdefault(stage, {"mode": mode,
                                  "inertia_factor": float(factor[free].max())
                                  if free.any() else 1.0,
                                  "dt_start_s": float(sim.dt_s)})
    return factor


def _settle(sim, target, max_steps, progress_s, label, check_every=500, must_reach=True,
            start_step=None, checkpoint=None):
    """Cycle until aratio < target; returns (aratio, max unbalanced force, steps).

    start_step: where this stage began (a resumed stage began before the checkpoint).
    Logs step, simulated time, aratio, rate and ETA every ``progress_s`` seconds.
    """
    start = sim.model.step if start_step is None else start_step
    t0 = time.perf_counter()
    step0 = sim.model.step
    last = [t0]

    def done(s):
        ratio = s.unbalanced()[0]
        now = time.perf_counter()
        if progress_s is not None and now - last[0] >= progress_s:
            last[0] = now
            rate = (s.model.step - step0) / max(now - t0, 1e-9)
            left = max_steps - (s.model.step - start)
            log.info("%s: step %d, t = %.6g s, aratio %.3g (target %.3g), %.0f steps/s, "
                     "ETA at most %.0f s", label, s.model.step, s.model.time_s, ratio, target,
                     rate, left / max(rate, 1e-9))
        return s.model.step > start and ratio < target

    ok = sim.run(max_steps - (sim.model.step - start), stop=done, check_every=check_every,
                 label=label, checkpoint=checkpoint)
    ratio, fmax, _ = sim.unbalanced()
    if not ok and must_reach:
        raise RuntimeError(f"{label}: aratio {ratio:.3g} did not reach {target:g} within "
                           f"{max_steps} steps (settling.max_steps)")
    return ratio, fmax, sim.model.step - start


def compact_layer(sim, platen, target_m, approach_m, speed_m_s, max_force_N, st, progress_s,
                  label):
    """Under-compaction of one layer: the platen comes down at ``speed_m_s`` to the
    layer's target height (or stops earlier when the layer pushes back with more than
    ``max_force_N``), holds while the layer relaxes under gravity with local damping, then
    lifts off slowly and is removed. Returns what happened (for qa.json and the log)."""
    m = sim.model
    m.wvel_m_s[platen] = (0.0, 0.0, -speed_m_s * PLATEN_APPROACH)
    sim.local_damping = 0.0            # local damping would slow the balls' fall
    stopped_by = []
    over = [0]

    def arrived(s):
        # single ball impacts on the platen give brief force spikes: the pressure limit
        # counts only when it holds at PLATEN_HOLD_CHECKS consecutive checks
        f_up = s.model.wforce_N[platen, 2]
        over[0] = over[0] + 1 if f_up > max_force_N else 0
        # sweep the cloud down at PLATEN_APPROACH x speed to the height of a loose pile
        # (porosity APPROACH_POROSITY), then compact at the compaction speed
        if s.model.wpoint_m[platen, 2] <= approach_m:
            s.model.wvel_m_s[platen, 2] = -speed_m_s
        if s.model.wpoint_m[platen, 2] <= target_m:
            stopped_by.append("target height")
        elif over[0] >= PLATEN_HOLD_CHECKS:
            stopped_by.append("pressure limit")
        return bool(stopped_by)
    sim.run(st["max_steps"], stop=arrived, check_every=100, progress=progress_s,
            label=f"{label} compaction")
    m.wvel_m_s[platen] = 0.0
    sim.local_damping = st["local_damping"]
    ratio, _, _ = _settle(sim, LAYER_ARATIO, LAYER_MAX_STEPS, progress_s, label,
                          must_reach=False)
    force = float(m.wforce_N[platen, 2])
    m.wvel_m_s[platen] = (0.0, 0.0, PLATEN_LIFT_M_S)
    sim.run(st["max_steps"], stop=lambda s: s.model.wforce_N[platen, 2] <= 0.0,
            check_every=100, label=f"{label} lift-off")
    m.remove_wall(platen)
    return {"platen_stopped_by": stopped_by[0] if stopped_by else "max_steps",
            "platen_height_mm": float(m.wpoint_m[platen, 2] * 1e3),
            "platen_force_N": force, "aratio": ratio}


def make_column(cfg_si, checkpoint_path=None):
    """Protocol steps 1-3. ``cfg_si`` is the study config after config.si().

    Returns (sim, qa dict). With ``checkpoint_path`` the state is saved after each layer
    and every ``dem.checkpoint_interval_steps`` cycles of the settling stages, and a run
    started again resumes from the last checkpoint of the same configuration, ending
    bit-identical to an uninterrupted run.
    """
    t_wall = time.perf_counter()
    col, mat, dem, st = cfg_si["column"], cfg_si["material"], cfg_si["dem"], cfg_si["settling"]
    scaling = density_scaling_modes(st)
    H, R, N = col["length_m"], col["radius_m"], int(col["n_balls"])
    mass_target = col["bulk_density_kg_m3"] * math.pi * R ** 2 * H
    params = ContactParams.from_config(mat)
    # generation stage: a softer, isotropic contact (same friction and damping ratios)
    gen_params = dataclasses.replace(params, emod_Pa=params.emod_Pa * GEN_EMOD_FACTOR,
                                     ks_over_kn=GEN_KS_OVER_KN)
    progress = dem["progress_interval_s"]
    rng = np.random.default_rng(int(cfg_si["seed"]) + int(cfg_si.get("replicate", 0)))
    ck = Checkpointer(checkpoint_path, dem["checkpoint_interval_steps"],
                      {k: cfg_si.get(k) for k in CHECKPOINT_KEYS}, CHECKPOINT_FORMAT) \
        if checkpoint_path else None
    settle_every = 1000                # settling checks aratio every this many cycles
    common = dict(gravity_m_s2=(0, 0, -st["gravity_m_s2"]), local_damping=st["local_damping"],
                  timestep_safety=dem["timestep_safety"], skin_m=dem["verlet_skin_m"],
                  steps_per_contact=GEN_STEPS_PER_CONTACT,
                  max_overlap_fraction=3.0)            # generation clouds overlap by design
    mould = 1                          # wall 0 is the floor, wall 1 the mould

    if col["source"] == "file":
        radii = None
    else:
        rmin, rmax = radius_range(N, R, H, col["relaxed_porosity_guess"], col["radius_ratio"])
        radii = rng.uniform(rmin, rmax, N)
        grain_density = mass_target / np.sum(4.0 / 3.0 * np.pi * radii ** 3)
        tops, u = undercompaction_heights(H, col["n_layers"], col["undercompaction_first"],
                                          col["undercompaction_last"])
        counts = np.full(col["n_layers"], N // col["n_layers"])
        counts[: N % col["n_layers"]] += 1

    resumed = ck.load() if ck else None
    if resumed is not None:
        sim, prog, _ = resumed
        model = sim.model
        rng.bit_generator.state = prog["rng_state"]
        prog.setdefault("density_scaling", {})    # a checkpoint of an older version
        log.info("resumed from checkpoint %s at step %d (stage %s)", checkpoint_path,
                 model.step, prog["stage"])
    else:
        model = Model()
        model.add_plane((0, 0, 0), (0, 0, 1), fric=mat["wall_fric"])                # floor
        model.add_cylinder((0, 0, 0), (0, 0, 1), R, (-1.0, 10.0 * H), fric=mat["wall_fric"])
        prog = {"stage": "layers", "layers_done": 0, "layer_tops": [], "layer_log": [],
                "z_base": 0.0, "density_scaling": {}}
        if col["source"] == "file":
            table = read_packing_table(col["source_file"], R)
            radii_f = table[:, 3]
            grain_density = mass_target / np.sum(4.0 / 3.0 * np.pi * radii_f ** 3)
            model.add_balls(table[:, :3], radii_f, density_kg_m3=grain_density)
            sim = Simulation(model, gen_params, **common)
            sim.sort_balls()               # spatial order in memory: faster cycles
            prog["stage"] = "pre"
            prog["stage_start"] = model.step
        else:
            sim = None
            log.info("packing: N=%d, r in [%.4g, %.4g] mm, grain density %.1f kg/m3, layer "
                     "targets %s mm (U=%s)", N, rmin * 1e3, rmax * 1e3, grain_density,
                     np.round(tops * 1e3, 2).tolist(), np.round(u, 3).tolist())

    def save(stage_sim=None):
        if ck:
            prog["rng_state"] = rng.bit_generator.state
            ck.save(stage_sim or sim, prog)

    if prog["stage"] == "layers":
        for k in range(prog["layers_done"], len(counts)):
            first = int(counts[:k].sum())
            n_k = int(counts[k])
            r_k = radii[first:first + n_k]
            z_base = prog["z_base"]
            # a loose cloud above the packing, clear of overlaps (random sequential addition)
            v_slab = np.sum(4.0 / 3.0 * np.pi * r_k ** 3) / (1.0 - CLOUD_POROSITY)
            h_slab = v_slab / (math.pi * (R - r_k.max()) ** 2)
            z_top = max(z_base + h_slab, tops[k] + 2.0 * r_k.max())
            pos = distribute_in_cylinder(rng, r_k, R, z_base, z_top)
            model.add_balls(pos, r_k, density_kg_m3=grain_density)
            platen = model.add_plane((0, 0, z_top), (0, 0, -1), fric=mat["wall_fric"])
            if sim is None:
                sim = Simulation(model, gen_params, **common)
            else:
                sim.rebuild()
            # the new layer's balls were generated at random: put the whole column in
            # spatial order in memory (faster cycles; the same physics, see dem/ordering.py)
            sim.sort_balls()
            scale_rotation(sim, scaling["layers"], prog["density_scaling"], "layers")
            v_grains = float(np.sum(4.0 / 3.0 * np.pi * r_k ** 3))
            approach = z_base + v_grains / ((1.0 - APPROACH_POROSITY) * math.pi * R ** 2)
            info = compact_layer(sim, platen, tops[k], max(approach, tops[k]),
                                 col["platen_speed_m_s"],
                                 col["platen_max_pressure_Pa"] * math.pi * R ** 2, st,
                                 progress, f"layer {k + 1}")
            prog["z_base"] = column_top(model)
            prog["layer_tops"].append(prog["z_base"])
            info.update(layer=k + 1, n_balls=n_k, target_top_mm=tops[k] * 1e3,
                        relaxed_top_mm=prog["z_base"] * 1e3)
            prog["layer_log"].append(info)
            prog["layers_done"] = k + 1
            log.info("layer %d: %s", k + 1, json.dumps(info))
            if k + 1 < len(counts):
                save()
        prog["stage"] = "pre"
        prog["stage_start"] = model.step
        save()

    ckpt = (ck.every(settle_every), lambda s: save(s)) if ck else None
    # step 2: settle the column: first with the generation contact (30 times larger step),
    # which lets surface balls roll into stable pockets quickly, then with the study's
    # contact law until the target is met with it
    if prog["stage"] == "pre":
        scale_rotation(sim, scaling["pre_settling"], prog["density_scaling"], "pre_settling")
        pre_ratio, _, pre_steps = _settle(sim, st["aratio_target"], st["max_steps"], progress,
                                          "pre-settling (generation contact)",
                                          check_every=settle_every, must_reach=False,
                                          start_step=prog["stage_start"], checkpoint=ckpt)
        prog.update(pre_ratio=pre_ratio, pre_steps=pre_steps, stage="settle",
                    stage_start=model.step)
        sim.params = params
        sim.steps_per_contact = float(dem["steps_per_contact"])
        sim.update_timestep()
        # the factor depends on the law (ks / kn): set for the study's
        scale_rotation(sim, scaling["settling"], prog["density_scaling"], "settling")
        sim.max_overlap_fraction = dem["max_overlap_fraction"]
        save()
    ratio, fmax, settle_steps = _settle(sim, st["aratio_target"], st["max_steps"], progress,
                                        "settling", check_every=settle_every,
                                        must_reach=False, start_step=prog["stage_start"],
                                        checkpoint=ckpt)
    if ratio >= st["aratio_target"]:
        # reported, not hidden: qa.json says the target was not reached
        log.warning("settling: aratio %.3g above the target %.3g after %d steps "
                    "(settling.max_steps)", ratio, st["aratio_target"], settle_steps)
    layer_tops, layer_log = prog["layer_tops"], prog["layer_log"]
    pre_ratio, pre_steps = prog["pre_ratio"], prog["pre_steps"]
    height = column_top(model)
    per_ball, n_contacts = sim.contact_count()
    overlaps = _contact_overlaps(model)
    qa = {
        "n_balls": int(model.n_balls),
        "radius_min_mm": float(model.radius_m.min() * 1e3),
        "radius_max_mm": float(model.radius_m.max() * 1e3),
        "grain_density_kg_m3": float(model.mass_kg[0]
                                     / (4.0 / 3.0 * np.pi * model.radius_m[0] ** 3)),
        "height_mm": height * 1e3,
        "mass_kg": float(model.mass_kg.sum()),
        "porosity": float(porosity_profile(model, R, np.array([0.0, height]))[0]),
        # per layer: equal slabs below the free surface's roughness zone (one mean
        # diameter under the top), where the porosity is that of the free surface, not of
        # a layer; "porosity" is the whole column [0, height]
        "porosity_per_layer": [float(p) for p in porosity_profile(
            model, R, np.linspace(0.0, height - 2.0 * model.radius_m.mean(),
                                  col["n_layers"] + 1))],
        "porosity_per_layer_zone_mm": [0.0, (height - 2.0 * model.radius_m.mean()) * 1e3],
        "coordination_number": float(2.0 * n_contacts / model.n_balls),
        "mean_overlap_over_mean_radius": float(overlaps.mean() / model.radius_m.mean())
        if overlaps.size else 0.0,
        "aratio": ratio,
        "aratio_target": st["aratio_target"],
        "aratio_reached": bool(ratio < st["aratio_target"]),
        "max_unbalanced_force_N": fmax,
        "layer_tops_mm": [t * 1e3 for t in layer_tops],
        "layers": layer_log,
        "settling_steps": int(settle_steps),
        "pre_settling_steps": int(pre_steps),
        "pre_settling_aratio": pre_ratio,
    }

    # step 3: bonds, mould off, bottom fixed, gravity off, rest
    qa["n_bonds"] = sim.install_bonds(mat["bond_gap_m"])
    model.remove_wall(mould)
    on_floor = model.pos_m[:, 2] - model.radius_m <= 1e-3 * model.radius_m.mean()
    model.fixed[on_floor] = 1
    model.vel_m_s[on_floor] = 0.0
    model.angvel_rad_s[on_floor] = 0.0
    # pairs of two fixed balls leave the contact list (they exert nothing): their bonds go
    both_fixed = (model.fixed[model.pair_i] > 0) & (model.fixed[model.pair_j] > 0)
    model.pair_bonded[both_fixed] = 0
    qa["n_bonds_fixed_pairs_dropped"] = int(both_fixed.sum())
    sim.rebuild()
    sim.gravity[:] = 0.0
    scale_rotation(sim, scaling["rest"], prog["density_scaling"], "rest")
    # rest: with gravity gone the column gives back the strain energy of its own weight;
    # local damping (quasi-static stage) until no ball moves faster than the rest speed
    v_rest = st["rest_velocity_m_s"]
    step_before_rest = model.step
    at_rest = sim.run(st["rest_steps"], check_every=200, label="rest",
                      stop=lambda s: s.model.step > 0 and
                      float(np.abs(s.model.vel_m_s).max()) < v_rest)
    qa["rest_steps"] = int(model.step - step_before_rest)
    qa["at_rest"] = bool(at_rest)
    qa["max_speed_after_rest_m_s"] = float(np.abs(model.vel_m_s).max())
    if not at_rest:
        log.warning("rest: fastest ball still at %.3g m/s after %d steps (settling.rest_steps)",
                    qa["max_speed_after_rest_m_s"], st["rest_steps"])
    model.vel_m_s[:] = 0.0             # the column is handed over at rest
    model.angvel_rad_s[:] = 0.0
    # ... with the spheres' own moments of inertia (and the step that goes with them)
    scale_rotation(sim, "none")
    qa["density_scaling"] = {stage: prog["density_scaling"].get(stage, {"mode": "none"})
                             for stage in SCALED_STAGES}
    qa["n_fixed"] = int(on_floor.sum())
    qa["n_bonds_after_rest"] = int(model.pair_bonded.sum())
    qa["steps"] = int(model.step)
    # this run's time plus, when it resumed, the killed run's up to its checkpoint (not the
    # checkpoints' own job_wall_s: this run's checkpoints rewrite it)
    qa["wall_s"] = time.perf_counter() - t_wall + (ck.wall_before if ck else 0.0)
    qa["column_top_m"] = column_top(model)
    log.info("column ready: %s", json.dumps(qa))
    return sim, qa


def read_packing_table(path, mould_r_m):
    """An imported packing ``x y z r`` (metres, whitespace, '#' comments), checked to fit
    the mould (axis x = y = 0, floor z = 0); errors name the file.

    A ball may reach past the mould radius or below the floor by up to
    IMPORT_TOLERANCE_OF_RADIUS of its own radius (a warning names the largest); beyond
    that the table is refused, naming the ball and by how much.
    """
    try:
        table = np.loadtxt(path, comments="#", ndmin=2)
    except (OSError, ValueError) as exc:
        raise ValueError(f"column.source_file {path}: not a readable table x y z r: {exc}") \
            from exc
    if table.shape[1] != 4 or table.shape[0] == 0:
        raise ValueError(f"column.source_file {path}: expected rows of 4 numbers x y z r "
                         f"(metres), found shape {table.shape}")
    x, y, z, r = table.T
    if np.any(r <= 0) or not np.all(np.isfinite(table)):
        raise ValueError(f"column.source_file {path}: radii must be > 0 and values finite")
    lines = _data_line_numbers(path, table.shape[0])
    refused, accepted = [], []
    for where, excess_m in ((f"past the mould radius {mould_r_m:g} m (axis x = y = 0)",
                             np.hypot(x, y) + r - mould_r_m),
                            ("below the floor z = 0", r - z)):
        fraction = excess_m / r
        worst = int(np.argmax(fraction))
        if fraction[worst] <= IMPORT_ROUNDING_OF_RADIUS:
            continue
        beyond = int(np.sum(fraction > IMPORT_TOLERANCE_OF_RADIUS))
        largest = (f"farthest: the {_ball_name(table, worst, lines)}, by "
                   f"{excess_m[worst] * 1e6:.3g} um = {fraction[worst]:.3g} of its radius")
        if beyond:
            refused.append(f"{_balls(beyond)} {where} by more than "
                           f"{IMPORT_TOLERANCE_OF_RADIUS:g} of its radius, {largest}")
        else:
            accepted.append(f"{_balls(int(np.sum(fraction > IMPORT_ROUNDING_OF_RADIUS)))} "
                            f"{where}, {largest}")
    if refused:
        raise ValueError(f"column.source_file {path}: " + "; ".join(refused)
                         + f" (the limit is soilimpact.stages.packing.IMPORT_TOLERANCE_OF_RADIUS = "
                         f"{IMPORT_TOLERANCE_OF_RADIUS:g}; move or shrink those balls, or "
                         "scale the packing to the mould)")
    if accepted:
        log.warning("column.source_file %s: accepted, as within IMPORT_TOLERANCE_OF_RADIUS = "
                    "%g of a radius (the walls push the balls in as the column settles): %s",
                    path, IMPORT_TOLERANCE_OF_RADIUS, "; ".join(accepted))
    return table


def _data_line_numbers(path, n_rows):
    """Line number (1-based) in the file of each table row, or None if it cannot tell."""
    try:
        with open(path, encoding="utf-8", errors="replace") as fh:
            numbers = [k for k, line in enumerate(fh, 1) if line.split("#", 1)[0].strip()]
    except OSError:
        return None
    return numbers if len(numbers) == n_rows else None


def _balls(count):
    return "1 ball reaches" if count == 1 else f"{count} balls reach"


def _ball_name(table, row, lines):
    where = f"line {lines[row]}" if lines else f"row {row + 1}"
    return f"ball on {where} (x y z r = {' '.join(f'{v:.6g}' for v in table[row])} m)"


def _contact_overlaps(model):
    d = np.linalg.norm(model.pos_m[model.pair_j] - model.pos_m[model.pair_i], axis=1)
    ov = model.radius_m[model.pair_i] + model.radius_m[model.pair_j] - d
    return ov[ov > 0]


def save_column(path, sim, qa, cfg, code_version):
    """Write the settled sample with its provenance (config, seed, code version, units)."""
    meta = {"stage": "packing", "config": cfg, "seed": int(cfg["seed"]),
            "code_version": code_version, "column_top_m": qa["column_top_m"], "qa": qa}
    save_state(path, sim, meta=meta)


def run_packing(cfg, column_h5, qa_json, checkpoint_path=None):
    """Rule entry point: make the column from a validated config, write both outputs
    (each atomically), then drop the checkpoint."""
    sim, qa = make_column(si(cfg), checkpoint_path=checkpoint_path)
    save_column(column_h5, sim, qa, cfg, code_version())
    with atomic_write(qa_json) as fh:
        json.dump(qa, fh, indent=2)
    if checkpoint_path:
        if os.path.exists(checkpoint_path):
            os.remove(checkpoint_path)
    return qa
