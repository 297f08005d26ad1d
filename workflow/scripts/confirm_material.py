# Rule confirm_material_table: the best point on the running configuration, several packing
# seeds, against Table 1 (a table and a figure like Fig. 5).
import pandas as pd

from soilimpact import code_version
from soilimpact.analysis.results import load_metrics
from soilimpact.outputs.figures.material_calibration import plot_confirmation
from soilimpact.outputs.material_calibration import confirm_frame, confirm_markdown, write_text
from soilimpact.stages.atomic import atomic_write
from soilimpact.stages.material_calibration import read_json
from soilimpact.stages.rulelog import rule_log

with rule_log(snakemake.log[0]) as log:
    reps = snakemake.params.replicates
    files = list(snakemake.input.metrics)
    n = len(files) // reps
    per_seed = [load_metrics(files[r * n : (r + 1) * n]) for r in range(reps)]
    reference = {float(v): (e, d) for v, e, d in snakemake.params.reference}
    frame = confirm_frame([m for ms in per_seed for m in ms], reference)
    best = read_json(snakemake.input.best)
    with atomic_write(snakemake.output.csv) as fh:
        frame.to_csv(fh, index=False, float_format="%.6g", lineterminator="\n")
    write_text(snakemake.output.md, confirm_markdown(frame, best, reps, code_version()))
    table1 = pd.DataFrame(
        [
            {"v0_m_s": v, "eps1": reference[v][0], "d0_over_d": reference[v][1]}
            for v in frame["v0_m_s"]
        ]
    )
    plot_confirmation(frame, per_seed, table1, snakemake.output.png, snakemake.output.pdf)
    log.info(
        "confirmation of trial %d on %d seeds:\n%s",
        best["trial"],
        reps,
        frame.to_string(index=False),
    )
