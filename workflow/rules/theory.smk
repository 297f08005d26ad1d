# Theory half of the study (paper §2, docs/study.md §1): Table 1 and Fig. 2 from the closed forms.

THEORY = config["theory"]
# Parameters of Eqs. 12 and 17 in the two readings of their units (README, unit audit).
PAPER_PARAMS = {"a": THEORY["paper_a"], "b": THEORY["paper_b"], "rho": THEORY["paper_rho"]}
SI_PARAMS = {"a": THEORY["si_a_per_Pa"], "b": THEORY["si_b_per_Pa"], "rho": THEORY["si_rho_kg_m3"]}

THEORY_TARGETS = [
    out("theory/table1.csv"),
    out("theory/table1.md"),
    out("figures/fig2_theory.png"),
    out("figures/fig2_theory.pdf"),
]


rule theory_table:
    output:
        csv=report(
            out("theory/table1.csv"),
            caption="../report/table1.rst",
            category="Tables",
            subcategory="Theory",
            labels={"table": "Table 1", "format": "CSV"},
        ),
        md=out("theory/table1.md"),
    log:
        out("logs/theory_table.log"),
    threads: 1
    resources:
        # measured: 34 MB peak RSS, under a second; closed forms, no particles
        mem_mb=500,
        runtime=5,
    params:
        paper=PAPER_PARAMS,
        si=SI_PARAMS,
        velocities_m_s=config["velocities_m_s"],
    script:
        "../scripts/theory_table.py"


rule fig2:
    output:
        png=report(
            out("figures/fig2_theory.png"),
            caption="../report/fig2.rst",
            category="Figures",
            subcategory="Theory",
            labels={"figure": "Fig. 2", "content": "Eqs. 12 and 17 vs v0"},
        ),
        pdf=out("figures/fig2_theory.pdf"),
    log:
        out("logs/fig2.log"),
    threads: 1
    resources:
        # measured: 0.13 GB peak RSS, seconds; closed forms, no particles
        mem_mb=1000,
        runtime=5,
    params:
        paper=PAPER_PARAMS,
        si=SI_PARAMS,
        velocities_m_s=config["velocities_m_s"],
        v_max_m_s=THEORY["curve_v_max_m_s"],
    script:
        "../scripts/fig2.py"
