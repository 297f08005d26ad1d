# Rule packing: the settled, bonded column (soilimpact.stages.packing), of the study or a variant.
import os

os.environ.setdefault("SOILIMPACT_THREADS", str(snakemake.threads))  # engine's numba threads

from soilimpact.stages.cores import share_idle_cores  # noqa: E402
from soilimpact.stages.packing import run_packing  # noqa: E402
from soilimpact.stages.rulelog import rule_log  # noqa: E402

with rule_log(snakemake.log[0]) as log, share_idle_cores(snakemake.threads):
    qa = run_packing(dict(snakemake.params.cfg), snakemake.output.h5, snakemake.output.qa,
                     checkpoint_path=snakemake.params.checkpoint)
    log.info("qa: %s", qa)
