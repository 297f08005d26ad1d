# Rule fig5: axial plastic strain against v0, Eq. 12 (both conventions) and DEM; its
# caption file says why an undefined DEM value is not drawn.
import pandas as pd

from soilimpact.analysis.fits import calibrated_params
from soilimpact.analysis.results import load_metrics
from soilimpact.outputs.figures.fig5_fig6 import plot_fig5
from soilimpact.outputs.tables import check_table1
from soilimpact.stages.rulelog import rule_log

with rule_log(snakemake.log[0]):
    check_table1(pd.read_csv(snakemake.input.theory), snakemake.params.paper)
    calibrated, why = calibrated_params(snakemake.input.calibration)
    plot_fig5(load_metrics(snakemake.input.metrics), snakemake.params.paper, snakemake.params.si,
              snakemake.params.v_max_m_s, snakemake.params.length_mm,
              snakemake.output.png, snakemake.output.pdf,
              calibrated=calibrated, calibrated_note=why, md_path=snakemake.output.md)
