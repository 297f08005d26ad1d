# Rule fig2: Eqs. 12 and 17 against v0, paper convention and consistent SI.
from soilimpact.outputs.figures.fig2_theory import plot_fig2
from soilimpact.stages.rulelog import rule_log

with rule_log(snakemake.log[0]):
    plot_fig2(snakemake.params.paper, snakemake.params.si, snakemake.params.velocities_m_s,
              snakemake.params.v_max_m_s, snakemake.output.png, snakemake.output.pdf)
