# Rule compression_test: one virtual compression test of the column (soilimpact.stages.calibration).
import os

os.environ.setdefault("SOILIMPACT_THREADS", str(snakemake.threads))  # engine's numba threads

from soilimpact.stages.calibration import compression_job  # noqa: E402
from soilimpact.stages.cores import share_idle_cores  # noqa: E402
from soilimpact.stages.rulelog import rule_log  # noqa: E402

with rule_log(snakemake.log[0]), share_idle_cores(snakemake.threads):
    compression_job(snakemake.input.column, snakemake.params.sigma3_Pa,
                    snakemake.params.calibration, snakemake.params.dem, snakemake.output.json,
                    speed_m_s=snakemake.params.speed_m_s)
