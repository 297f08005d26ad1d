# Rule sensitivity_table: how far each overlay of STUDY §2 moves eps1 and d0/d.
from soilimpact import code_version
from soilimpact.results import load_metrics
from soilimpact.rulelog import rule_log
from soilimpact.sweeps import sensitivity_frame, write_sensitivity

with rule_log(snakemake.log[0]) as log:
    names, n_v = list(snakemake.params.variants), len(snakemake.params.velocities)
    files = list(snakemake.input.variants)
    per = {n: load_metrics(files[i * n_v:(i + 1) * n_v]) for i, n in enumerate(names)}
    frame = sensitivity_frame(load_metrics(snakemake.input.base), snakemake.params.variants, per)
    write_sensitivity(snakemake.output.csv, snakemake.output.md, frame, code_version())
    log.info("sensitivity:\n%s", frame.to_string(index=False))
