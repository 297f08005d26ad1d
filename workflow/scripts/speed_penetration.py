# Rule speed_penetration: the impactor's speed against its penetration for every velocity,
# with the closed forms of a column without strength, and the fitted decay lengths.
from soilimpact import code_version
from soilimpact.analysis.results import load_metrics
from soilimpact.outputs.figures.speed_penetration import plot_speed_penetration
from soilimpact.stages.rulelog import rule_log

with rule_log(snakemake.log[0]):
    plot_speed_penetration(load_metrics(snakemake.input.metrics),
                           snakemake.params.impactor_mass_kg,
                           snakemake.params.bulk_density_kg_m3,
                           snakemake.params.column_radius_m,
                           snakemake.output.png, snakemake.output.pdf,
                           snakemake.output.csv, snakemake.output.md, code_version())
