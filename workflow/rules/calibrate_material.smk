# Issue 30: which DEM material reproduces Table 1? An optimizer over the micro-parameters
# (soilimpact.stages.material_calibration, docs/study.md §6). Include after packing.smk and
# impact.smk. Targets:
#   calibrate_material: rounds of proposals (checkpoint calibrate_round: tell round k-1, ask
#       round k), each proposal the study's packing and impact rules on the base
#       configuration with the proposal merged in; then best.json, history.csv, the
#       convergence and landscape figures and verdict.md under calibrate_material/
#   screen_material: Morris screening of the same box (SALib)
#   confirm_material: the best point on the running configuration, several packing seeds
# Runs live under calibrate_material/runs/<packing id>/[<impact id>/v<v>/], the ids hashes of
# their inputs, so that equal inputs share their runs wherever they come from.
include: "calibrate_material_common.smk"


wildcard_constraints:
    pk=r"p[0-9a-f]{10}",
    ik=r"i[0-9a-f]{10}",
    k=r"\d+",
    trial=r"\d+",


use rule packing as packing_calibration with:
    input:
        [],
    output:
        h5=mat("runs/{pk}/packing/column.h5"),
        qa=mat("runs/{pk}/packing/qa.json"),
    log:
        out("logs/calibrate_material/runs/{pk}/packing.log"),
    # many at a time: one thread each (as the variants' packings)
    threads: 1
    resources:
        mem_mb=lambda wc, attempt: (500 + mat_run(wc.pk)["column"]["n_balls"] // 10) * attempt,
        runtime=lambda wc, attempt: (10 + mat_run(wc.pk)["column"]["n_balls"] // 200) * attempt,
    params:
        cfg=lambda wc: packing_config(mat_run(wc.pk)),
        checkpoint=mat("runs/{pk}/packing/column.ckpt.h5"),


use rule impact as impact_calibration with:
    input:
        column=mat("runs/{pk}/packing/column.h5"),
    output:
        metrics=mat("runs/{pk}/{ik}/v{v}/metrics.json"),
        run=mat("runs/{pk}/{ik}/v{v}/run.h5"),
        xdmf=mat("runs/{pk}/{ik}/v{v}/run.xdmf"),
    log:
        out("logs/calibrate_material/runs/{pk}/{ik}/v{v}.log"),
    resources:
        mem_mb=lambda wc, attempt: (
            500
            + (
                mat_run(wc.ik)["column"]["n_balls"]
                + mat_run(wc.ik)["impact"]["impactor_n_pebbles"]
            )
            // 10
        )
        * attempt,
        runtime=lambda wc, attempt: (10 + mat_run(wc.ik)["column"]["n_balls"] // 100) * attempt,
    params:
        v0_m_s=lambda wildcards: float(wildcards.v),
        material=lambda wc: mat_run(wc.ik)["material"],
        impact=lambda wc: mat_run(wc.ik)["impact"],
        dem=lambda wc: mat_run(wc.ik)["dem"],
        checkpoint=mat("runs/{pk}/{ik}/v{v}/run.ckpt.h5"),
        # a material the contact model cannot represent (a blow-up) is an evaluation's
        # result: it gets the penalty misfit
        record_blowup=True,
        # an impactor still moving at the automatic cap continues to this many times it
        cap_factor=config["calibrate_material"]["cap_factor"],


# ---- the optimizer's rounds


checkpoint calibrate_round:
    input:
        # the previous round's evaluations, told to the optimizer before it is asked again
        evals=lambda wc: mat_round_evals(int(wc.k) - 1) if int(wc.k) > 0 else [],
    output:
        mat("rounds/round{k}.json"),
    log:
        out("logs/calibrate_material/round{k}.log"),
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        k=lambda wc: int(wc.k),
        setup=MAT_SETUP,
        base=MAT_BASE,
        fingerprint=MAT_FINGERPRINT,
        # not an output: the optimizer's state, kept across rounds and reruns
        journal=mat(mcal.JOURNAL),
    script:
        "../scripts/calibrate_round.py"


rule calibrate_evaluate:
    input:
        metrics=mat_trial_metrics,
    output:
        mat("evals/r{k}_t{trial}.json"),
    log:
        out("logs/calibrate_material/evals/r{k}_t{trial}.log"),
    threads: 1
    resources:
        mem_mb=500,
        runtime=5,
    params:
        proposal=mat_trial,
        k=lambda wc: int(wc.k),
        reference=MAT_REFERENCE,
        penalty=MAT["penalty_misfit"],
    script:
        "../scripts/calibrate_evaluate.py"


checkpoint calibrate_material_report:
    input:
        evals=lambda wc: [e for k in range(MAT_ROUNDS) for e in mat_round_evals(k)],
        screening=([mat("screening/screening.csv")] if MAT["landscape_axes"] == "screening" else []),
    output:
        best=mat("best.json"),
        history=mat("history.csv"),
        convergence_png=mat("convergence.png"),
        convergence_pdf=mat("convergence.pdf"),
        landscape_png=mat("landscape.png"),
        landscape_pdf=mat("landscape.pdf"),
        verdict=mat("verdict.md"),
    log:
        out("logs/calibrate_material/report.log"),
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    params:
        section=MAT,
        base=MAT_BASE,
        fingerprint=MAT_FINGERPRINT,
        journal=mat(mcal.JOURNAL),
    script:
        "../scripts/calibrate_report.py"


# ---- the screening


checkpoint screen_material_design:
    output:
        mat("screening/design.json"),
    log:
        out("logs/calibrate_material/screening_design.log"),
    threads: 1
    resources:
        mem_mb=500,
        runtime=5,
    params:
        box=MAT_BOX,
        screening=MAT["screening"],
    script:
        "../scripts/screen_design.py"


rule screen_material_table:
    input:
        design=mat("screening/design.json"),
        metrics=lambda wc: [m for c in screen_points() for m in mat_metrics(c, SCREEN_VELS)],
    output:
        csv=mat("screening/screening.csv"),
        md=mat("screening/screening.md"),
        png=mat("screening/screening.png"),
        pdf=mat("screening/screening.pdf"),
    log:
        out("logs/calibrate_material/screening.log"),
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        box=MAT_BOX,
        screening=MAT["screening"],
    script:
        "../scripts/screen_material.py"


# ---- the confirmation of the best point at the running configuration's scale


rule confirm_material_table:
    input:
        best=mat("best.json"),
        metrics=confirm_inputs,
    output:
        csv=mat("confirm/confirm.csv"),
        md=mat("confirm/confirm.md"),
        png=mat("confirm/confirm.png"),
        pdf=mat("confirm/confirm.pdf"),
    log:
        out("logs/calibrate_material/confirm.log"),
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        replicates=MAT["confirm_replicates"],
        reference=MAT_REFERENCE,
    script:
        "../scripts/confirm_material.py"


rule calibrate_material:
    input:
        rules.calibrate_material_report.output,


rule screen_material:
    input:
        rules.screen_material_table.output,


rule confirm_material:
    input:
        rules.confirm_material_table.output,
