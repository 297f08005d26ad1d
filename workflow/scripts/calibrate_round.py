# Checkpoint calibrate_round: tell the optimizer round k-1's misfits, ask round k's proposals.
from soilimpact import code_version
from soilimpact.outputs.material_calibration import write_json
from soilimpact.stages.material_calibration import proposals_record, read_json
from soilimpact.stages.material_optimizer import ask_round, open_study, tell_evaluations
from soilimpact.stages.rulelog import rule_log

with rule_log(snakemake.log[0]) as log:
    setup, k = snakemake.params.setup, snakemake.params.k
    study = open_study(snakemake.params.journal, setup, k, snakemake.params.fingerprint)
    told = tell_evaluations(study, [read_json(p) for p in snakemake.input.evals])
    proposals = ask_round(study, setup["box"], k, int(setup["batch_size"]))
    record = proposals_record(proposals, setup["box"], snakemake.params.base, k)
    record["code_version"] = code_version()
    write_json(snakemake.output[0], record)
    log.info(
        "round %d: told %d results of round %d; proposals (trials %s):\n%s",
        k,
        told,
        k - 1,
        [p["trial"] for p in proposals],
        "\n".join(str(p["params"]) for p in proposals),
    )
