# Checkpoint calibrate_material_report: the last round told; best.json, history.csv, the
# convergence and landscape figures and verdict.md.
import pandas as pd

from soilimpact import code_version
from soilimpact.outputs.figures.material_calibration import plot_convergence, plot_landscape
from soilimpact.outputs.material_calibration import (
    best_evaluation,
    best_record,
    history_frame,
    verdict_text,
    write_history,
    write_json,
    write_text,
)
from soilimpact.stages.config import param_name
from soilimpact.stages.material_calibration import evaluation_config, read_json
from soilimpact.stages.material_optimizer import importance_order, open_study, tell_evaluations
from soilimpact.stages.material_screening import ranking
from soilimpact.stages.rulelog import rule_log

with rule_log(snakemake.log[0]) as log:
    section, base = snakemake.params.section, snakemake.params.base
    box = section["box"]
    evals = [read_json(p) for p in snakemake.input.evals]
    n_rounds = max(e["round"] for e in evals) + 1
    study = open_study(snakemake.params.journal, section, n_rounds, snakemake.params.fingerprint)
    told = tell_evaluations(study, evals)
    history = history_frame(evals, box)
    write_history(snakemake.output.history, history)
    best_ev = best_evaluation(evals)
    best_cfg = evaluation_config(base, best_ev["overlay"], f"best trial {best_ev['trial']}")
    best = best_record(evals, box, section, base, best_cfg, code_version())
    write_json(snakemake.output.best, best)
    write_text(snakemake.output.verdict, verdict_text(history, best, box))
    plot_convergence(
        history,
        section["penalty_misfit"],
        snakemake.output.convergence_png,
        snakemake.output.convergence_pdf,
    )
    if snakemake.input.screening:
        order = ranking(pd.read_csv(snakemake.input.screening[0]))
        source = "axes: Morris screening mu*"
    else:
        order, why = importance_order(study, box)
        source = f"axes: {why}"
    order = order + [param_name(e) for e in box if param_name(e) not in order]
    plot_landscape(
        history,
        box,
        order[:2],
        source,
        best,
        snakemake.output.landscape_png,
        snakemake.output.landscape_pdf,
    )
    log.info(
        "told %d; %d evaluations; best trial %d misfit %s; landscape %s (%s)",
        told,
        len(evals),
        best["trial"],
        best["misfit"],
        order[:2],
        source,
    )
