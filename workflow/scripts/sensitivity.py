# Rule sensitivity_table: how far each overlay of docs/study.md §2 moves eps1 and d0/d.
from soilimpact import code_version
from soilimpact.analysis.results import load_metrics
from soilimpact.outputs.sweeps import metrics_by_variant, sensitivity_frame, write_sensitivity
from soilimpact.stages.rulelog import rule_log

with rule_log(snakemake.log[0]) as log:
    per = metrics_by_variant(list(snakemake.params.variants), snakemake.input.variants,
                             len(snakemake.params.velocities))
    frame = sensitivity_frame(load_metrics(snakemake.input.base), snakemake.params.variants, per)
    write_sensitivity(snakemake.output.csv, snakemake.output.md, frame, code_version())
    log.info("sensitivity:\n%s", frame.to_string(index=False))
