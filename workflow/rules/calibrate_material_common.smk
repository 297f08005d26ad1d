# Helpers of calibrate_material.smk (issue 30), no rules: the calibration's base
# configuration, its runs' ids and the input functions that read the checkpoints' files.
import glob

from soilimpact.stages import material_calibration as mcal

MAT = config["calibrate_material"]
try:
    MAT_BASE = mcal.calibration_base(config, workflow.basedir)
except ConfigError as err:
    raise WorkflowError(f"configuration error, nothing was run:\n{err}")
MAT_BOX = MAT["box"]
MAT_ROUNDS = MAT["budget_evaluations"] // MAT["batch_size"]
MAT_VELS = [f"{v:g}" for v in MAT_BASE["velocities_m_s"]]
SCREEN_VELS = [f"{v:g}" for v in MAT["screening"]["velocities_m_s"]]
# Table 1 at the velocities of the calibration, the screening and the confirmation
MAT_REFERENCE = [
    [v, *r]
    for v, r in mcal.table1_reference(
        MAT_BASE,
        sorted(
            {*MAT_BASE["velocities_m_s"], *config["velocities_m_s"]}
            | set(MAT["screening"]["velocities_m_s"])
        ),
    ).items()
]
# what the optimizer's trials depend on (soilimpact.stages.material_optimizer.open_study)
MAT_SETUP = {k: MAT[k] for k in ("box", "batch_size", "seed", "n_startup_trials", "penalty_misfit")}
MAT_FINGERPRINT = mcal.fingerprint(MAT_BASE, MAT)


def mat(path):
    return out(f"calibrate_material/{path}")


# ---- the runs: packing or impact id -> the configuration it stands for
MAT_RUNS = {}


def mat_register(cfg):
    pk, ik = mcal.run_ids(cfg)
    MAT_RUNS.setdefault(pk, cfg)
    MAT_RUNS.setdefault(ik, cfg)
    return pk, ik


def mat_metrics(cfg, vels):
    pk, ik = mat_register(cfg)
    return [mat(f"runs/{pk}/{ik}/v{v}/metrics.json") for v in vels]


def mat_proposal_config(p, where):
    cfg = mcal.evaluation_config(MAT_BASE, p["overlay"], where)
    if mcal.run_ids(cfg) != (p["packing_id"], p["impact_id"]):
        raise WorkflowError(
            f"{where}: its runs' ids no longer match the configuration; the calibration "
            "setup changed since it was asked (delete the calibrate_material folder)"
        )
    return cfg


def mat_round(k):
    """Round k's proposals (after its checkpoint), each registered as a run."""
    record = mcal.read_json(checkpoints.calibrate_round.get(k=str(k)).output[0])
    for p in record["proposals"]:
        mat_register(mat_proposal_config(p, f"round {k}, trial {p['trial']}"))
    return record["proposals"]


def mat_round_evals(k):
    return [mat(f"evals/r{k}_t{p['trial']}.json") for p in mat_round(k)]


def mat_trial(wc):
    return next(p for p in mat_round(int(wc.k)) if p["trial"] == int(wc.trial))


def mat_trial_metrics(wc):
    p = mat_trial(wc)
    return mat_metrics(MAT_RUNS[p["packing_id"]], MAT_VELS)


def screen_points():
    """The Morris design's points (after its checkpoint), each registered as a run."""
    design = mcal.read_json(checkpoints.screen_material_design.get().output[0])
    cfgs = [
        mcal.evaluation_config(
            MAT_BASE, mcal.overlay_of(p, MAT_BOX, MAT_BASE), f"screening point {i}"
        )
        for i, p in enumerate(design["points"])
    ]
    for c in cfgs:
        mat_register(c)
    return cfgs


def confirm_configs(best_path):
    """The best point on the running configuration, one packing seed each replicate."""
    best = mcal.read_json(best_path)
    cfgs = []
    for r in range(MAT["confirm_replicates"]):
        ov = mcal.deep_merge(best["config_keys"], {"seed": int(config["seed"]) + r})
        cfgs.append(mcal.evaluation_config(config, ov, f"confirmation, packing seed + {r}"))
    for c in cfgs:
        mat_register(c)
    return cfgs


def confirm_inputs(wc):
    best = checkpoints.calibrate_material_report.get().output.best
    return [m for c in confirm_configs(best) for m in mat_metrics(c, VELS)]


def mat_run(run_id):
    """The configuration of a run id: registered by an input function, or (a job run on
    its own, e.g. on a cluster node) found in the rounds, the design and best.json."""
    if run_id not in MAT_RUNS:
        for path in sorted(glob.glob(mat("rounds/round*.json"))):
            for p in mcal.read_json(path)["proposals"]:
                mat_register(mat_proposal_config(p, path))
        design = mat("screening/design.json")
        if os.path.isfile(design):
            for i, p in enumerate(mcal.read_json(design)["points"]):
                ov = mcal.overlay_of(p, MAT_BOX, MAT_BASE)
                mat_register(mcal.evaluation_config(MAT_BASE, ov, f"screening point {i}"))
        if os.path.isfile(mat("best.json")):
            confirm_configs(mat("best.json"))
    if run_id not in MAT_RUNS:
        raise WorkflowError(f"calibrate_material: no proposal has the run id {run_id}")
    return MAT_RUNS[run_id]
