# Rule provenance: code and package versions and the configuration -> provenance.txt
from soilimpact.stages.provenance import write_provenance
from soilimpact.stages.rulelog import rule_log

with rule_log(snakemake.log[0]) as log:
    log.info("\n%s", write_provenance(snakemake.output.txt, snakemake.params.config,
                                      snakemake.input.pins))
