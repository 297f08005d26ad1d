# Shared helpers of all rule files. No rules here.
import os
import re

from soilimpact.stages.cores import CORE_SHARE_ENV, core_share_spec
from soilimpact.stages.variants import STUDY, canonical, packing_owner, study_variants

OUTDIR = config["outdir"]


def out(path):
    """Path of an output under the study's outdir (docs/study.md §5)."""
    return os.path.join(OUTDIR, path)


# A local run's idle cores go to its running DEM jobs (share_idle_cores; soilimpact.stages.cores).
# Through the environment, not a parameter: the core count is no reason to rerun a job.
try:
    RUN_CORES = workflow.cores
except WorkflowError:  # no --cores (a dry run, the linter): nothing runs
    RUN_CORES = None
os.environ.pop(CORE_SHARE_ENV, None)
if config["share_idle_cores"] and RUN_CORES:
    os.environ[CORE_SHARE_ENV] = core_share_spec(out(".core_share"), RUN_CORES)


# Output names of the impact velocities, as in impact/v{v}/ (`{:g}`: 1 -> "1", 2.5 -> "2.5").
VELS = [f"{v:g}" for v in config["velocities_m_s"]]


# ---- study variants (issue 8; soilimpact.stages.variants), used by variants.smk and
# figures.smk: replicate packings, sensitivity overlays and the inverse sweep
VARIANTS = study_variants(config, os.path.join(workflow.basedir, "config", "overlays"))
# a variant with the same packing and impact inputs as another (or the study) uses its runs
CANONICAL = canonical(VARIANTS, config)
RUN_VARIANTS = sorted({c for c in CANONICAL.values() if c != STUDY})


def variant_dir(name):
    return "" if name == STUDY else f"variants/{name}/"


def variant_column(name):
    return out(variant_dir(packing_owner(VARIANTS, config, name)) + "packing/column.h5")


def variant_metrics(name, v):
    """metrics.json of velocity v (`{:g}` name) of a variant (or STUDY), after aliasing."""
    return out(
        variant_dir(STUDY if name == STUDY else CANONICAL[name]) + f"impact/v{v}/metrics.json"
    )


REPLICATES = [STUDY] + [f"rep{r}" for r in range(1, config["replicates"])]
# every replicate's metrics, replicate 0 (the study) first: the figures' and tables' DEM
ENSEMBLE_METRICS = [variant_metrics(r, v) for r in REPLICATES for v in VELS]
SENSITIVITY = [n for n, v in VARIANTS.items() if v["kind"] == "sensitivity"]
INVERSE = [n for n, v in VARIANTS.items() if v["kind"] == "inverse"]


def _variant_table_params(names):
    return {
        n: {k: VARIANTS[n][k] for k in VARIANTS[n] if k != "config"} | {"runs": CANONICAL[n]}
        for n in names
    }


# ---- scheduling: the longest jobs first (Snakemake's priority), so that after the packing
# the last core is not left waiting on one long job. Estimated minutes on one core at
# paper scale (docs/results/README.md, the run of d4188b8): the sweep of a column
# without strength lasts ~ L0 / v0 (8.4 min at 1 m/s, 3.7 at 2 m/s), but the impactor's
# coast through the last grain layer, which no estimate foresees, can add minutes at any
# v0 (10.3 min at 3 m/s); a confined compression test 10 - 12 min (5 and 20 kPa), the
# unconfined one ~3 min (it fails early), its rate check at rate_check_speed_factor
# times the platen speed less again.
IMPACT_MINUTES_AT_1_M_S = 8.0
CONFINED_TEST_MINUTES = 13.0
UNCONFINED_TEST_FRACTION = 0.3


def impact_priority(wildcards):
    return int(round(IMPACT_MINUTES_AT_1_M_S / float(wildcards.v)))


def compression_priority(wildcards):
    minutes = CONFINED_TEST_MINUTES * (1.0 if float(wildcards.s3) > 0 else UNCONFINED_TEST_FRACTION)
    if wildcards.rate == "ratecheck":
        minutes /= CAL["rate_check_speed_factor"]
    return int(round(minutes))
