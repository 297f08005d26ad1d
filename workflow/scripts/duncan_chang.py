# Rule duncan_chang: fit a, b to the compression tests -> calibration/duncan_chang.{json,png,pdf}.
import json

from soilimpact.calibration import calibration_job
from soilimpact.rulelog import rule_log

with rule_log(snakemake.log[0]) as log:
    result = calibration_job(snakemake.input.tests, snakemake.input.rate_tests,
                             snakemake.params.calibration, snakemake.params.bulk_density_kg_m3,
                             snakemake.output.json, snakemake.output.png, snakemake.output.pdf)
    log.info("theory parameters: %s", json.dumps(result["theory"]))
