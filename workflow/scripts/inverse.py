# Rule inverse_table: misfit of each (bond strength, friction) point against Table 1.
import pandas as pd

from soilimpact import code_version
from soilimpact.outputs.figures.inverse import plot_inverse
from soilimpact.outputs.sweeps import inverse_frame, metrics_by_variant, write_inverse
from soilimpact.stages.rulelog import rule_log

with rule_log(snakemake.log[0]) as log:
    per = metrics_by_variant(list(snakemake.params.variants), snakemake.input.variants,
                             len(snakemake.params.velocities))
    table1 = pd.read_csv(snakemake.input.theory)
    frame = inverse_frame(snakemake.params.variants, per, table1)
    verdict = write_inverse(snakemake.output.csv, snakemake.output.md, frame, code_version())
    plot_inverse(frame, per, table1, snakemake.output.png, snakemake.output.pdf)
    log.info("inverse sweep: %s\n%s", verdict, frame.to_string(index=False))
