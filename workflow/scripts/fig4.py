# Rule fig4: deformed columns (side, close-up, top view) at each velocity, from run.h5.
from soilimpact.figures import plot_fig4
from soilimpact.results import load_metrics, read_snapshot
from soilimpact.rulelog import rule_log

with rule_log(snakemake.log[0]) as log:
    # metrics[k] and runs[k] are the same velocity (both expanded over VELS); sort by v0
    pairs = sorted(zip(snakemake.input.metrics, snakemake.input.runs),
                   key=lambda p: load_metrics([p[0]])[0]["v0_m_s"])
    metrics = load_metrics(p for p, _ in pairs)
    snaps = [read_snapshot(run) for _, run in pairs]
    for m, s in zip(metrics, snaps):
        log.info("v0 = %g m/s: snapshot %s", m["v0_m_s"], None if s is None else s["label"])
    plot_fig4(snaps, metrics, snakemake.output.png, snakemake.output.pdf)
