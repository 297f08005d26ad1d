# Study variants (issue 8; soilimpact.stages.variants): replicate packings, the sensitivity
# overlays of docs/study.md §2 and the inverse sweep, each the study's own packing and impact rules
# on a merged config, under variants/<name>/. Include after packing.smk and impact.smk.
# Targets: the replicates feed the figures and the comparison table (rule all);
# `snakemake sensitivity` and `snakemake inverse` run the others. The variants and their
# helpers (VARIANTS, CANONICAL, variant_metrics, ...) are defined in common.smk.


wildcard_constraints:
    # only the names of this config's variants (never matches when there are none)
    variant="|".join(re.escape(n) for n in RUN_VARIANTS) or r"(?!x)x",


use rule packing as packing_variant with:
    input:
        [],
    output:
        h5=out("variants/{variant}/packing/column.h5"),
        qa=out("variants/{variant}/packing/qa.json"),
    log:
        out("logs/variants/{variant}/packing.log"),
    threads: 1
    params:
        cfg=lambda wc: packing_config(VARIANTS[wc.variant]["config"]),
        checkpoint=out("variants/{variant}/packing/column.ckpt.h5"),


use rule impact as impact_variant with:
    input:
        column=lambda wc: variant_column(wc.variant),
    output:
        metrics=out("variants/{variant}/impact/v{v}/metrics.json"),
        run=out("variants/{variant}/impact/v{v}/run.h5"),
        xdmf=out("variants/{variant}/impact/v{v}/run.xdmf"),
    log:
        out("logs/variants/{variant}/impact/v{v}.log"),
    params:
        v0_m_s=lambda wildcards: float(wildcards.v),
        material=lambda wc: VARIANTS[wc.variant]["config"]["material"],
        impact=lambda wc: VARIANTS[wc.variant]["config"]["impact"],
        dem=lambda wc: VARIANTS[wc.variant]["config"]["dem"],
        checkpoint=out("variants/{variant}/impact/v{v}/run.ckpt.h5"),
        # a sensitivity or sweep reading the contact model cannot represent (a blow-up)
        # is a result of that variant; a replicate's blow-up fails like the study's
        record_blowup=lambda wc: VARIANTS[wc.variant]["kind"] != "replicate",


rule sensitivity_table:
    input:
        base=expand(out("impact/v{v}/metrics.json"), v=VELS),
        variants=[variant_metrics(n, v) for n in SENSITIVITY for v in VELS],
    output:
        csv=out("tables/sensitivity.csv"),
        md=out("tables/sensitivity.md"),
    log:
        out("logs/sensitivity.log"),
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        variants=_variant_table_params(SENSITIVITY),
        velocities=VELS,
    script:
        "../scripts/sensitivity.py"


rule inverse_table:
    input:
        variants=[variant_metrics(n, v) for n in INVERSE for v in VELS],
        theory=out("theory/table1.csv"),
    output:
        csv=out("tables/inverse_sweep.csv"),
        md=out("tables/inverse_sweep.md"),
        png=out("figures/inverse_sweep.png"),
        pdf=out("figures/inverse_sweep.pdf"),
    log:
        out("logs/inverse.log"),
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        variants=_variant_table_params(INVERSE),
        velocities=VELS,
    script:
        "../scripts/inverse.py"


rule sensitivity:
    input:
        rules.sensitivity_table.output,


rule inverse:
    input:
        rules.inverse_table.output,
