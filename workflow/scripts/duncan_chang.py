# Rule duncan_chang: fit a, b to the compression tests -> calibration/duncan_chang.{json,png,pdf}.
import json

from soilimpact.outputs.figures.calibration import plot_calibration
from soilimpact.stages.calibration import calibration_job, read_tests
from soilimpact.stages.rulelog import rule_log

with rule_log(snakemake.log[0]) as log:
    result = calibration_job(snakemake.input.tests, snakemake.input.rate_tests,
                             snakemake.params.calibration, snakemake.params.bulk_density_kg_m3,
                             snakemake.output.json)
    plot_calibration(read_tests(snakemake.input.tests), result, snakemake.output.png,
                     snakemake.output.pdf, rate_tests=read_tests(snakemake.input.rate_tests))
    log.info("theory parameters: %s", json.dumps(result["theory"]))
