# Rule calibrate_evaluate: one proposal's misfit against Table 1 (the penalty where undefined).
from soilimpact import code_version
from soilimpact.analysis.results import load_metrics
from soilimpact.outputs.material_calibration import write_json
from soilimpact.stages.material_calibration import evaluate
from soilimpact.stages.rulelog import rule_log

with rule_log(snakemake.log[0]) as log:
    p = snakemake.params.proposal
    reference = {float(v): (e, d) for v, e, d in snakemake.params.reference}
    metrics = load_metrics(snakemake.input.metrics)
    res = evaluate(metrics, reference, snakemake.params.penalty)
    record = {
        "trial": p["trial"],
        "round": snakemake.params.k,
        "slot": p["slot"],
        "params": p["params"],
        "overlay": p["overlay"],
        "packing_id": p["packing_id"],
        "impact_id": p["impact_id"],
        **res,
        "metrics_files": [m["_path"] for m in metrics],
        "code_version": code_version(),
    }
    write_json(snakemake.output[0], record)
    log.info(
        "trial %d: %s misfit %s (objective %.4f) %s",
        p["trial"],
        res["status"],
        res["misfit"],
        res["objective"],
        res["reason"],
    )
