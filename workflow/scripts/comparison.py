# Rule comparison: theory (both conventions) against DEM per velocity -> tables/comparison.*
import pandas as pd

from soilimpact.analysis.fits import calibrated_params
from soilimpact.analysis.results import load_metrics
from soilimpact.outputs.tables import write_comparison
from soilimpact.stages.rulelog import rule_log

with rule_log(snakemake.log[0]) as log:
    calibrated, why = calibrated_params(snakemake.input.calibration)
    frame = write_comparison(snakemake.output.csv, snakemake.output.md, snakemake.output.html,
                             load_metrics(snakemake.input.metrics), snakemake.params.paper,
                             snakemake.params.si, snakemake.params.length_mm,
                             table1=pd.read_csv(snakemake.input.theory),
                             calibrated=calibrated, calibrated_note=why)
    log.info("comparison:\n%s", frame.to_string(index=False))
