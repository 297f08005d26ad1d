# Rule impact: one impact velocity on the packed column -> run.h5, run.xdmf, metrics.json.
import os

os.environ.setdefault("SOILIMPACT_THREADS", str(snakemake.threads))  # engine's numba threads

from soilimpact.stages.cores import share_idle_cores  # noqa: E402
from soilimpact.stages.impact import impact_job  # noqa: E402
from soilimpact.stages.rulelog import rule_log  # noqa: E402

with rule_log(snakemake.log[0]), share_idle_cores(snakemake.threads):
    impact_job(snakemake.input.column, snakemake.params.v0_m_s, snakemake.params.material,
               snakemake.params.impact, snakemake.params.dem, snakemake.output.metrics,
               snakemake.output.run, snakemake.output.xdmf,
               checkpoint_path=snakemake.params.checkpoint,
               record_blowup=bool(getattr(snakemake.params, "record_blowup", False)),
               cap_factor=float(getattr(snakemake.params, "cap_factor", 1.0)))
