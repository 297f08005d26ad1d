# Rule screen_material_table: Morris mu*, sigma per parameter per output; table and bars.
import numpy as np

from soilimpact import code_version
from soilimpact.analysis.results import load_metrics
from soilimpact.outputs.figures.material_calibration import plot_screening
from soilimpact.outputs.material_calibration import screening_markdown, write_text
from soilimpact.stages.atomic import atomic_write
from soilimpact.stages.material_calibration import read_json
from soilimpact.stages.material_screening import analyze, outputs_of, ranking
from soilimpact.stages.rulelog import rule_log

with rule_log(snakemake.log[0]) as log:
    box, sc = snakemake.params.box, snakemake.params.screening
    x = np.asarray(read_json(snakemake.input.design)["x"], float)
    vels = sc["velocities_m_s"]
    files = list(snakemake.input.metrics)
    n = len(vels)
    per_point = [load_metrics(files[i * n : (i + 1) * n]) for i in range(len(files) // n)]
    frame = analyze(box, sc, x, outputs_of(per_point, vels), vels)
    order = ranking(frame)
    with atomic_write(snakemake.output.csv) as fh:
        frame.to_csv(fh, index=False, float_format="%.6g", lineterminator="\n")
    write_text(snakemake.output.md, screening_markdown(frame, order, sc, code_version()))
    plot_screening(frame, order, snakemake.output.png, snakemake.output.pdf)
    log.info("screening, parameters by influence: %s\n%s", order, frame.to_string(index=False))
