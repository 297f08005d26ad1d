# Rule fig4: the deformed column at each velocity (a side projection), at the
# impactor's zero-velocity instant and in the residual state, from run.h5.
from soilimpact.analysis.results import load_metrics
from soilimpact.outputs.figures.fig4_shapes import plot_fig4, read_state
from soilimpact.stages.rulelog import rule_log

with rule_log(snakemake.log[0]) as log:
    # metrics[k] and runs[k] are the same velocity (both expanded over VELS); sort by v0
    pairs = sorted(zip(snakemake.input.metrics, snakemake.input.runs),
                   key=lambda p: load_metrics([p[0]])[0]["v0_m_s"])
    metrics = load_metrics(p for p, _ in pairs)
    zero = [read_state(run, "zero_velocity") for _, run in pairs]
    final = [read_state(run, "final") for _, run in pairs]
    for m, z, f in zip(metrics, zero, final):
        log.info("v0 = %g m/s: zero-velocity snapshot %s, final snapshot %s", m["v0_m_s"],
                 "yes" if z else "no", "yes" if f else "no")
    plot_fig4(zero, final, metrics, snakemake.output.png, snakemake.output.pdf)
