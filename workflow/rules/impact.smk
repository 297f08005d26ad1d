# Impact stage (paper §3.2, docs/study.md §3 step 4 and §4): one job per impact velocity.
# Include from the top-level Snakefile with:  include: "workflow/rules/impact.smk"
# Needs OUTDIR / out() / VELS from common.smk.

# Only the config sections the impact depends on (variants.IMPACT_KEYS): a change there (a
# DEM or contact parameter, the impactor) reruns every velocity (Snakemake's params
# trigger); the packing sections act through the input file; adding a velocity adds one
# job, nothing else.
from soilimpact.stages.variants import impact_config

IMPACT_PARAMS = impact_config(config)

# Targets for later stages (figures, tables): all velocities of the config.
IMPACT_METRICS = expand(out("impact/v{v}/metrics.json"), v=VELS)
IMPACT_RUNS = expand(out("impact/v{v}/run.h5"), v=VELS)
IMPACT_TARGETS = IMPACT_METRICS + IMPACT_RUNS + expand(out("impact/v{v}/run.xdmf"), v=VELS)


rule impact:
    input:
        column=out("packing/column.h5"),
    output:
        metrics=out("impact/v{v}/metrics.json"),
        run=out("impact/v{v}/run.h5"),
        xdmf=out("impact/v{v}/run.xdmf"),
    log:
        out("logs/impact/v{v}.log"),
    wildcard_constraints:
        v=r"\d+(\.\d+)?",
    priority: impact_priority
    threads: 1
    resources:
        # measured: ~0.2 GB; 2.6 - 10.3 min per velocity on one core for the 5225-ball
        # column and the 4326-pebble impactor run to zero velocity and the residual state
        # (docs/results/README.md; not ~ 1 / v0: the impactor's coast through the last grain
        # layer takes up to 0.6 s at any v0); ci (464 balls, 600 pebbles): 0.26 GB, ~1-2 min.
        # Scaled with the bodies (balls + pebbles); a retried job (SLURM: cancelled,
        # preempted, out of time) gets `attempt` times as much and resumes its checkpoint.
        mem_mb=lambda wc, attempt: (
            500 + (config["column"]["n_balls"] + config["impact"]["impactor_n_pebbles"]) // 10
        )
        * attempt,
        runtime=lambda wc, attempt: (10 + config["column"]["n_balls"] // 100) * attempt,
    params:
        v0_m_s=lambda wildcards: float(wildcards.v),
        material=IMPACT_PARAMS["material"],
        impact=IMPACT_PARAMS["impact"],
        dem=IMPACT_PARAMS["dem"],
        # not an output: it survives a killed job, and a job started again
        # (--rerun-incomplete) resumes from it; deleted once the outputs are written
        checkpoint=out("impact/v{v}/run.ckpt.h5"),
    script:
        "../scripts/impact.py"
