# Rule packing: the settled, bonded column (soilimpact.packing), of the study or a variant.
from soilimpact.packing import run_packing
from soilimpact.rulelog import rule_log

with rule_log(snakemake.log[0]) as log:
    qa = run_packing(dict(snakemake.params.cfg), snakemake.output.h5, snakemake.output.qa,
                     checkpoint_path=snakemake.params.checkpoint)
    log.info("qa: %s", qa)
