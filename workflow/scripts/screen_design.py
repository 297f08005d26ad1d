# Checkpoint screen_material_design: the Morris design over the calibration's box (SALib).
from soilimpact import code_version
from soilimpact.outputs.material_calibration import write_json
from soilimpact.stages.material_screening import design
from soilimpact.stages.rulelog import rule_log

with rule_log(snakemake.log[0]) as log:
    x, points = design(snakemake.params.box, snakemake.params.screening)
    write_json(
        snakemake.output[0], {"x": x.tolist(), "points": points, "code_version": code_version()}
    )
    log.info("Morris design: %d points over %d parameters", len(points), x.shape[1])
