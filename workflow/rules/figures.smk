# Figures 4-6, the impactor's speed against penetration, an animation per impact, the
# theory-DEM comparison, the claims table and the provenance of the report
# (paper §4; docs/study.md §4-§6). Include from the Snakefile after theory.smk and impact.smk:
#     include: "workflow/rules/figures.smk"
# and add FIGURES_TARGETS to `rule all`. Needs out()/VELS (common.smk) and PAPER_PARAMS,
# SI_PARAMS, THEORY (theory.smk). Outputs marked report(...) make up
# `snakemake --report results/report.html`, with captions in workflow/report/.

from soilimpact.stages.config import nominal_radii_mm

FIG_METRICS = expand(out("impact/v{v}/metrics.json"), v=VELS)
# every replicate (variants.smk), replicate 0 first: Figs. 5-6 and the comparison table
FIG_ENSEMBLE = ENSEMBLE_METRICS
FIG_RUNS = expand(out("impact/v{v}/run.h5"), v=VELS)
FIG_THEORY = out("theory/table1.csv")
# nominal mean ball diameter (mm): the mushroom rule's D when metrics carry no slab_mm
NOMINAL_DIAMETER_MM = sum(nominal_radii_mm(config["column"]))

FIGURES_TARGETS = [
    out("figures/fig4_shapes.png"),
    out("figures/fig4_shapes.pdf"),
    out("figures/fig5_axial.png"),
    out("figures/fig5_axial.pdf"),
    out("figures/fig5_axial.md"),
    out("figures/fig6_lateral.png"),
    out("figures/fig6_lateral.pdf"),
    out("figures/fig6_lateral.md"),
    out("figures/speed_penetration.png"),
    out("figures/speed_penetration.pdf"),
    out("tables/strengthless_fit.csv"),
    out("tables/strengthless_fit.md"),
    *expand(out("figures/animation_v{v}.gif"), v=VELS),
    out("tables/comparison.csv"),
    out("tables/comparison.md"),
    out("tables/comparison.html"),
    out("tables/claims.csv"),
    out("tables/claims.md"),
    out("tables/claims.html"),
    out("provenance.txt"),
]


rule fig4:
    input:
        metrics=FIG_METRICS,
        runs=FIG_RUNS,
    output:
        png=report(
            out("figures/fig4_shapes.png"),
            caption="../report/fig4.rst",
            category="Figures",
            subcategory="DEM against theory",
            labels={"figure": "Fig. 4", "content": "deformed columns (DEM)"},
        ),
        pdf=out("figures/fig4_shapes.pdf"),
    log:
        out("logs/fig4.log"),
    threads: 1
    resources:
        # measured (ci, 5 velocities): 0.32 GB peak RSS, seconds; the two snapshots per
        # velocity it reads (zero velocity, final) grow with the bodies (~15 MB each at
        # full scale), far below matplotlib's own footprint
        mem_mb=2000,
        runtime=10,
    script:
        "../scripts/fig4.py"


rule fig5:
    input:
        metrics=FIG_ENSEMBLE,
        calibration=CAL_JSON,
        theory=FIG_THEORY,
    output:
        png=report(
            out("figures/fig5_axial.png"),
            caption="../report/fig5.rst",
            category="Figures",
            subcategory="DEM against theory",
            labels={"figure": "Fig. 5", "content": "axial strain vs v0"},
        ),
        pdf=out("figures/fig5_axial.pdf"),
        # the caption's table: every DEM value drawn, and why an undefined one is not
        md=report(
            out("figures/fig5_axial.md"),
            caption="../report/fig5.rst",
            category="Figures",
            subcategory="DEM against theory",
            labels={"figure": "Fig. 5", "content": "values and missing ones"},
        ),
    log:
        out("logs/fig5.log"),
    threads: 1
    resources:
        # measured (ci): <= 0.13 GB peak RSS, seconds; reads metrics only (no particles)
        mem_mb=1000,
        runtime=5,
    params:
        paper=PAPER_PARAMS,
        si=SI_PARAMS,
        v_max_m_s=THEORY["curve_v_max_m_s"],
        length_mm=config["column"]["length_mm"],
    script:
        "../scripts/fig5.py"


rule fig6:
    input:
        metrics=FIG_ENSEMBLE,
        calibration=CAL_JSON,
        theory=FIG_THEORY,
    output:
        png=report(
            out("figures/fig6_lateral.png"),
            caption="../report/fig6.rst",
            category="Figures",
            subcategory="DEM against theory",
            labels={"figure": "Fig. 6", "content": "end diameter ratio vs v0"},
        ),
        pdf=out("figures/fig6_lateral.pdf"),
        md=report(
            out("figures/fig6_lateral.md"),
            caption="../report/fig6.rst",
            category="Figures",
            subcategory="DEM against theory",
            labels={"figure": "Fig. 6", "content": "values and missing ones"},
        ),
    log:
        out("logs/fig6.log"),
    threads: 1
    resources:
        # measured (ci): <= 0.13 GB peak RSS, seconds; reads metrics only (no particles)
        mem_mb=1000,
        runtime=5,
    params:
        paper=PAPER_PARAMS,
        si=SI_PARAMS,
        v_max_m_s=THEORY["curve_v_max_m_s"],
    script:
        "../scripts/fig6.py"


rule speed_penetration:
    input:
        metrics=FIG_METRICS,
    output:
        png=report(
            out("figures/speed_penetration.png"),
            caption="../report/speed_penetration.rst",
            category="Figures",
            subcategory="DEM against theory",
            labels={"figure": "speed against penetration", "content": "v/v0 vs x/L0"},
        ),
        pdf=out("figures/speed_penetration.pdf"),
        csv=report(
            out("tables/strengthless_fit.csv"),
            caption="../report/speed_penetration.rst",
            category="Tables",
            subcategory="DEM against theory",
            labels={"table": "strengthless fit", "format": "CSV"},
        ),
        md=out("tables/strengthless_fit.md"),
    log:
        out("logs/speed_penetration.log"),
    threads: 1
    resources:
        # reads metrics only (no particles): like fig5, well under 0.2 GB, seconds
        mem_mb=1000,
        runtime=5,
    params:
        impactor_mass_kg=config["impact"]["impactor_mass_kg"],
        bulk_density_kg_m3=config["column"]["bulk_density_kg_m3"],
        column_radius_m=config["column"]["radius_mm"] * 1e-3,
    script:
        "../scripts/speed_penetration.py"


rule animation:
    input:
        run=out("impact/v{v}/run.h5"),
        metrics=out("impact/v{v}/metrics.json"),
    output:
        gif=report(
            out("figures/animation_v{v}.gif"),
            caption="../report/animation.rst",
            category="Figures",
            subcategory="Animations",
            labels={"figure": "animation", "v0 (m/s)": "{v}"},
        ),
    log:
        out("logs/animation/v{v}.log"),
    wildcard_constraints:
        v=r"\d+(\.\d+)?",
    threads: 1
    resources:
        # the column balls' frames in memory (F <= 100 frames x n balls x 2 arrays of 3
        # doubles: ~25 MB at full scale) and matplotlib; ~20 s for 60 frames of a slab of
        # ~700 grains on a loaded core
        mem_mb=lambda wc: 1000 + config["column"]["n_balls"] // 10,
        runtime=lambda wc: 10 + config["column"]["n_balls"] // 1000,
    script:
        "../scripts/animation.py"


rule comparison:
    input:
        metrics=FIG_ENSEMBLE,
        calibration=CAL_JSON,
        theory=FIG_THEORY,
    output:
        csv=report(
            out("tables/comparison.csv"),
            caption="../report/comparison_csv.rst",
            category="Tables",
            subcategory="DEM against theory",
            labels={"table": "comparison", "format": "CSV"},
        ),
        md=out("tables/comparison.md"),
        html=report(
            out("tables/comparison.html"),
            caption="../report/comparison.rst",
            category="Tables",
            subcategory="DEM against theory",
            labels={"table": "comparison", "format": "HTML"},
        ),
    log:
        out("logs/comparison.log"),
    threads: 1
    resources:
        # measured (ci): <= 0.13 GB peak RSS, seconds; reads metrics only (no particles)
        mem_mb=1000,
        runtime=5,
    params:
        paper=PAPER_PARAMS,
        si=SI_PARAMS,
        length_mm=config["column"]["length_mm"],
    script:
        "../scripts/comparison.py"


rule claims:
    input:
        metrics=FIG_METRICS,
        theory=FIG_THEORY,
    output:
        csv=report(
            out("tables/claims.csv"),
            caption="../report/claims_csv.rst",
            category="Tables",
            subcategory="DEM against theory",
            labels={"table": "claims", "format": "CSV"},
        ),
        md=out("tables/claims.md"),
        html=report(
            out("tables/claims.html"),
            caption="../report/claims.rst",
            category="Tables",
            subcategory="DEM against theory",
            labels={"table": "claims", "format": "HTML"},
        ),
    log:
        out("logs/claims.log"),
    threads: 1
    resources:
        # measured (ci): <= 0.13 GB peak RSS, seconds; reads metrics only (no particles)
        mem_mb=1000,
        runtime=5,
    params:
        paper=PAPER_PARAMS,
        si=SI_PARAMS,
        length_mm=config["column"]["length_mm"],
        nominal_diameter_mm=NOMINAL_DIAMETER_MM,
    script:
        "../scripts/claims.py"


rule provenance:
    input:
        # beside the Snakefile, whatever the working directory (-d)
        pins=os.path.join(workflow.basedir, "environment.txt"),
    output:
        txt=report(
            out("provenance.txt"),
            caption="../report/provenance.rst",
            category="Provenance",
            labels={"content": "versions and configuration"},
        ),
    log:
        out("logs/provenance.log"),
    threads: 1
    resources:
        # measured (ci): 15 MB peak RSS, under a second; no particles
        mem_mb=500,
        runtime=5,
    params:
        # the whole validated config: any change rewrites the provenance
        config=config,
    script:
        "../scripts/provenance.py"
