# Rule animation: a GIF of one impact (slab of grains through the axis) from run.h5's frames.
from soilimpact.analysis.results import load_metrics, value
from soilimpact.outputs.animation import write_animation
from soilimpact.stages.rulelog import rule_log

with rule_log(snakemake.log[0]) as log:
    metrics = load_metrics([snakemake.input.metrics])[0]
    n = write_animation(snakemake.input.run, snakemake.output.gif, v0_m_s=metrics["v0_m_s"],
                        t0_s=value(metrics, "time_first_contact_s"))
    log.info("v0 = %g m/s: %d frames", metrics["v0_m_s"], n)
