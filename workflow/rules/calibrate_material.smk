# Issue 30: which DEM material reproduces Table 1? An optimizer over the micro-parameters
# (soilimpact.stages.material_calibration, docs/study.md §6). Include after packing.smk and
# impact.smk. Targets:
#   calibrate_material: rounds of proposals (checkpoint calibrate_round: tell round k-1, ask
#       round k), each proposal the study's packing and impact rules on the base
#       configuration with the proposal merged in; then best.json, history.csv, the
#       convergence and landscape figures and verdict.md under calibrate_material/
#   screen_material: Morris screening of the same box (SALib)
#   confirm_material: the best point on the running configuration, several packing seeds
# Runs live under calibrate_material/runs/<packing id>/[<impact id>/v<v>/], the ids hashes of
# their inputs, so that equal inputs share their runs wherever they come from.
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
    return out("calibrate_material/" + path)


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


wildcard_constraints:
    pk=r"p[0-9a-f]{10}",
    ik=r"i[0-9a-f]{10}",
    k=r"\d+",
    trial=r"\d+",


use rule packing as packing_calibration with:
    input:
        [],
    output:
        h5=mat("runs/{pk}/packing/column.h5"),
        qa=mat("runs/{pk}/packing/qa.json"),
    log:
        out("logs/calibrate_material/runs/{pk}/packing.log"),
    # many at a time: one thread each (as the variants' packings)
    threads: 1
    resources:
        mem_mb=lambda wc, attempt: (500 + mat_run(wc.pk)["column"]["n_balls"] // 10) * attempt,
        runtime=lambda wc, attempt: (10 + mat_run(wc.pk)["column"]["n_balls"] // 200) * attempt,
    params:
        cfg=lambda wc: packing_config(mat_run(wc.pk)),
        checkpoint=mat("runs/{pk}/packing/column.ckpt.h5"),


use rule impact as impact_calibration with:
    input:
        column=mat("runs/{pk}/packing/column.h5"),
    output:
        metrics=mat("runs/{pk}/{ik}/v{v}/metrics.json"),
        run=mat("runs/{pk}/{ik}/v{v}/run.h5"),
        xdmf=mat("runs/{pk}/{ik}/v{v}/run.xdmf"),
    log:
        out("logs/calibrate_material/runs/{pk}/{ik}/v{v}.log"),
    resources:
        mem_mb=lambda wc, attempt: (
            500
            + (
                mat_run(wc.ik)["column"]["n_balls"]
                + mat_run(wc.ik)["impact"]["impactor_n_pebbles"]
            )
            // 10
        )
        * attempt,
        runtime=lambda wc, attempt: (10 + mat_run(wc.ik)["column"]["n_balls"] // 100) * attempt,
    params:
        v0_m_s=lambda wildcards: float(wildcards.v),
        material=lambda wc: mat_run(wc.ik)["material"],
        impact=lambda wc: mat_run(wc.ik)["impact"],
        dem=lambda wc: mat_run(wc.ik)["dem"],
        checkpoint=mat("runs/{pk}/{ik}/v{v}/run.ckpt.h5"),
        # a material the contact model cannot represent (a blow-up) is an evaluation's
        # result: it gets the penalty misfit
        record_blowup=True,


# ---- the optimizer's rounds


checkpoint calibrate_round:
    input:
        # the previous round's evaluations, told to the optimizer before it is asked again
        evals=lambda wc: mat_round_evals(int(wc.k) - 1) if int(wc.k) > 0 else [],
    output:
        mat("rounds/round{k}.json"),
    log:
        out("logs/calibrate_material/round{k}.log"),
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        k=lambda wc: int(wc.k),
        setup=MAT_SETUP,
        base=MAT_BASE,
        fingerprint=MAT_FINGERPRINT,
        # not an output: the optimizer's state, kept across rounds and reruns
        journal=mat(mcal.JOURNAL),
    script:
        "../scripts/calibrate_round.py"


rule calibrate_evaluate:
    input:
        metrics=mat_trial_metrics,
    output:
        mat("evals/r{k}_t{trial}.json"),
    log:
        out("logs/calibrate_material/evals/r{k}_t{trial}.log"),
    threads: 1
    resources:
        mem_mb=500,
        runtime=5,
    params:
        proposal=mat_trial,
        k=lambda wc: int(wc.k),
        reference=MAT_REFERENCE,
        penalty=MAT["penalty_misfit"],
    script:
        "../scripts/calibrate_evaluate.py"


checkpoint calibrate_material_report:
    input:
        evals=lambda wc: [e for k in range(MAT_ROUNDS) for e in mat_round_evals(k)],
        screening=([mat("screening/screening.csv")] if MAT["landscape_axes"] == "screening" else []),
    output:
        best=mat("best.json"),
        history=mat("history.csv"),
        convergence_png=mat("convergence.png"),
        convergence_pdf=mat("convergence.pdf"),
        landscape_png=mat("landscape.png"),
        landscape_pdf=mat("landscape.pdf"),
        verdict=mat("verdict.md"),
    log:
        out("logs/calibrate_material/report.log"),
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    params:
        section=MAT,
        base=MAT_BASE,
        fingerprint=MAT_FINGERPRINT,
        journal=mat(mcal.JOURNAL),
    script:
        "../scripts/calibrate_report.py"


# ---- the screening


checkpoint screen_material_design:
    output:
        mat("screening/design.json"),
    log:
        out("logs/calibrate_material/screening_design.log"),
    threads: 1
    resources:
        mem_mb=500,
        runtime=5,
    params:
        box=MAT_BOX,
        screening=MAT["screening"],
    script:
        "../scripts/screen_design.py"


rule screen_material_table:
    input:
        design=mat("screening/design.json"),
        metrics=lambda wc: [m for c in screen_points() for m in mat_metrics(c, SCREEN_VELS)],
    output:
        csv=mat("screening/screening.csv"),
        md=mat("screening/screening.md"),
        png=mat("screening/screening.png"),
        pdf=mat("screening/screening.pdf"),
    log:
        out("logs/calibrate_material/screening.log"),
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        box=MAT_BOX,
        screening=MAT["screening"],
    script:
        "../scripts/screen_material.py"


# ---- the confirmation of the best point at the running configuration's scale


rule confirm_material_table:
    input:
        best=mat("best.json"),
        metrics=confirm_inputs,
    output:
        csv=mat("confirm/confirm.csv"),
        md=mat("confirm/confirm.md"),
        png=mat("confirm/confirm.png"),
        pdf=mat("confirm/confirm.pdf"),
    log:
        out("logs/calibrate_material/confirm.log"),
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        replicates=MAT["confirm_replicates"],
        reference=MAT_REFERENCE,
    script:
        "../scripts/confirm_material.py"


rule calibrate_material:
    input:
        rules.calibrate_material_report.output,


rule screen_material:
    input:
        rules.screen_material_table.output,


rule confirm_material:
    input:
        rules.confirm_material_table.output,
