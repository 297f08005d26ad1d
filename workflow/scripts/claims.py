# Rule claims: the paper's claims (docs/study.md §6) against the DEM metrics -> tables/claims.*
import pandas as pd

from soilimpact.analysis import claims
from soilimpact.analysis.results import load_metrics
from soilimpact.outputs.tables import check_table1, write_claims
from soilimpact.stages.rulelog import rule_log

with rule_log(snakemake.log[0]) as log:
    check_table1(pd.read_csv(snakemake.input.theory), snakemake.params.paper)
    metrics = load_metrics(snakemake.input.metrics)
    diameter = claims.mean_ball_diameter_mm(metrics, snakemake.params.nominal_diameter_mm)
    table = claims.evaluate(metrics, snakemake.params.paper, snakemake.params.si,
                            snakemake.params.length_mm, diameter)
    write_claims(snakemake.output.csv, snakemake.output.md, snakemake.output.html, table)
    log.info("claims:\n%s", table[["claim_id", "holds", "measured"]].to_string(index=False))
