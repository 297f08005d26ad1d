"""The impact job: one velocity of the study, column file in, run.h5 + run.xdmf +
metrics.json out, with checkpoints (``soilimpact.stages.checkpoint.Checkpointer``).

The job loads the settled column, adds the impactor (impactor.py), runs the impact
(run.py), measures it (metrics.py) and writes the files (files.py), each atomically. With a
checkpoint path the run is saved every ``dem.checkpoint_interval_steps`` cycles, a job
started again resumes from it bit-identically, and the checkpoint is deleted once the
outputs are in place.
"""
import json
import logging
import os
import time

from soilimpact import code_version as package_code_version
from soilimpact.analysis import measure
from soilimpact.dem import BlowUpError, ContactParams, Simulation
from soilimpact.dem.io import load_state, write_xdmf
from soilimpact.stages.checkpoint import Checkpointer
from soilimpact.stages.config import si
from soilimpact.stages.provenance import file_sha256

from .files import _clean, blowup_outputs, write_metrics, write_run, xdmf_grids
from .impactor import add_impactor
from .metrics import _mm, impact_metrics
from .run import CLEARANCE_M, IMPACT_DEFAULTS, SAMPLE_STEPS, ImpactCapError, run_impact

log = logging.getLogger("soilimpact.impact")

CHECKPOINT_FORMAT = "impact-checkpoint"
#: the impact keys that do not change a trajectory (left out of the checkpoint's key, so
#: that a run stopped at its cap resumes when the cap is raised)
CAP_KEYS = ("max_time_s",)


def impact_job(column_path, v0_m_s, material, impact, dem, metrics_path, run_path, xdmf_path,
               sample_steps=SAMPLE_STEPS, code_version=None, clearance_m=CLEARANCE_M,
               axis_xy=(0.0, 0.0), checkpoint_path=None, record_blowup=False, cap_factor=1.0):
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
    cap_factor > 1 (with a checkpoint): an impactor still moving at the automatic cap
    (ImpactCapError) is continued from the checkpoint to cap_factor times that cap, as an
    explicit one; a run still moving then ends truncated (no zero-velocity measures). For
    the calibration's evaluations, whose materials span strong and weak columns; the study
    keeps 1 (the error, which says what to raise).
    Returns the metrics.
    """
    t0 = time.perf_counter()
    if code_version is None:
        code_version = package_code_version()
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
        ck = Checkpointer(checkpoint_path, dem_si["checkpoint_interval_steps"],
                          {"sections": trajectory, "v0_m_s": float(v0_m_s),
                           "sample_steps": int(sample_steps), "clearance_m": float(clearance_m),
                           "axis_xy": [float(a) for a in axis_xy],
                           "column_sha256": file_sha256(column_path),
                           "format": CHECKPOINT_FORMAT}, CHECKPOINT_FORMAT)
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
                         steps_per_contact=dem_si["steps_per_contact"],
                         skin_m=dem_si["verlet_skin_m"],
                         max_overlap_fraction=dem_si["max_overlap_fraction"],
                         rebuild_clearance_m=imp_cfg["rebuild_clearance_m"])
        if imp.shape == "clump":
            sim.place_pebbles()
    n_bonds = int(sim.model.pair_bonded.sum())
    log.info("impact v0 = %g m/s: %d column balls (%d bonds), impactor %s (%d pebbles), "
             "dt %.3g s", v0_m_s, nc, n_bonds, imp.shape, imp.n_pebbles, sim.dt_s)
    extended_s = None
    try:
        try:
            run = run_impact(sim, imp, v0_m_s, imp_cfg, sample_steps=sample_steps,
                             progress=dem_si["progress_interval_s"], clearance_m=clearance_m,
                             checkpointer=ck, resume=resume)
        except ImpactCapError as err:
            if cap_factor <= 1.0 or ck is None:
                raise
            extended_s = cap_factor * err.max_time_s
            log.warning("%s -- continued to %g times the automatic cap: %.4g s (cap_factor)",
                        err, cap_factor, extended_s)
            sim, prog, extra = ck.load()           # saved at the cap (run_impact)
            run = run_impact(sim, imp, v0_m_s, dict(imp_cfg, max_time_s=extended_s),
                             sample_steps=sample_steps, progress=dem_si["progress_interval_s"],
                             clearance_m=clearance_m, checkpointer=ck, resume=(prog, extra))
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
    if extended_s is not None:        # the automatic cap reached, the run continued to this
        metrics["max_time_extended_to_s"] = extended_s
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
