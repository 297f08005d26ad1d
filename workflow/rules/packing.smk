# Protocol steps 1-3 (docs/study.md §3): layered packing, gravity settling, bonding and release.

PACKING_TARGETS = [out("packing/column.h5"), out("packing/qa.json")]

from soilimpact.stages.variants import packing_config

# Only what the sample depends on (variants.PACKING_KEYS): changing e.g. an impact key
# does not redo the packing.
PACKING_CONFIG = packing_config(config)


rule packing:
    input:
        # an imported packing (column.source: file) is a declared input
        [config["column"]["source_file"]] if config["column"]["source"] == "file" else [],
    output:
        h5=out("packing/column.h5"),
        qa=out("packing/qa.json"),
    log:
        out("logs/packing.log"),
    # The study's packing runs alone and gates every impact and compression test, so it
    # takes two cores where it has them (the engine's threads give the same bits for any
    # count; measured here: 2 threads 1.6-1.8x one on an idle 2-core machine, more threads
    # not measured). Variant packings, many at a time, run one thread each (variants.smk).
    threads: 2  # (Snakemake gives fewer when --cores is smaller)
    resources:
        # measured: ~0.3 GB and 5.3 min for the full 5225-ball column on 2 idle cores
        # (README "Performance"; ~10 min on one shared core); ci (464 balls): 0.19 GB
        # peak RSS. A retried job gets `attempt` times as much and resumes its checkpoint.
        mem_mb=lambda wc, attempt: (500 + config["column"]["n_balls"] // 10) * attempt,
        runtime=lambda wc, attempt: (10 + config["column"]["n_balls"] // 200) * attempt,
    params:
        cfg=PACKING_CONFIG,
        # not an output: survives a killed job so a rerun resumes (--rerun-incomplete)
        checkpoint=out("packing/column.ckpt.h5"),
    script:
        "../scripts/packing.py"
