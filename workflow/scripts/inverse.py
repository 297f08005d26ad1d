# Rule inverse_table: misfit of each (bond strength, friction) point against Table 1.
import pandas as pd

from soilimpact import code_version
from soilimpact.rulelog import rule_log
from soilimpact.sweeps import inverse_frame, metrics_by_variant, plot_inverse, write_inverse

with rule_log(snakemake.log[0]) as log:
    per = metrics_by_variant(list(snakemake.params.variants), snakemake.input.variants,
                             len(snakemake.params.velocities))
    table1 = pd.read_csv(snakemake.input.theory)
    frame = inverse_frame(snakemake.params.variants, per, table1)
    verdict = write_inverse(snakemake.output.csv, snakemake.output.md, frame, code_version())
    plot_inverse(frame, per, table1, snakemake.output.png, snakemake.output.pdf)
    log.info("inverse sweep: %s\n%s", verdict, frame.to_string(index=False))
