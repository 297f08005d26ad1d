# Rule theory_table: paper Table 1 (Eqs. 12, 17) as CSV + Markdown.
from soilimpact.outputs.tables import write_table1
from soilimpact.stages.rulelog import rule_log

with rule_log(snakemake.log[0]) as log:
    table = write_table1(snakemake.output.csv, snakemake.output.md, snakemake.params.paper,
                         snakemake.params.si, snakemake.params.velocities_m_s)
    log.info("Table 1 (paper convention):\n%s", table.to_string(index=False))
