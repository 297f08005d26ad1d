# Duncan-Chang a, b measured on the study's DEM material (issue 8; soilimpact.stages.calibration):
# virtual compression tests of the settled column, one job per confining stress, then the
# fit eps/(sigma1 - sigma3) = a + b eps and its figure. Needs out() from common.smk.

CAL = config["calibration"]
CAL_S3 = [f"{s:g}" for s in CAL["sigma3_Pa"]]
CAL_TESTS = expand(out("calibration/tests/s{s3}Pa_main.json"), s3=CAL_S3)
CAL_RATE_TESTS = [out(f"calibration/tests/s{CAL['theory_sigma3_Pa']:g}Pa_ratecheck.json")]
CAL_JSON = out("calibration/duncan_chang.json")
CALIBRATION_TARGETS = [
    CAL_JSON,
    out("calibration/duncan_chang.png"),
    out("calibration/duncan_chang.pdf"),
]


rule compression_test:
    input:
        column=out("packing/column.h5"),
    output:
        json=out("calibration/tests/s{s3}Pa_{rate}.json"),
    log:
        out("logs/calibration/s{s3}Pa_{rate}.log"),
    wildcard_constraints:
        s3=r"\d+(\.\d+)?",
        rate="main|ratecheck",
    priority: compression_priority
    threads: 1
    resources:
        # measured: ~0.2 GB; confined, ~1M cycles of the 5225-ball column at 0.05 m/s to
        # 5 % strain, 13-14 min on one core (README "Performance"; unconfined 1.5-3.4
        # min); ~1 min for the reduced column
        mem_mb=lambda wc: 800 + config["column"]["n_balls"] // 10,
        runtime=lambda wc: 10 + config["column"]["n_balls"] // 200,
    params:
        sigma3_Pa=lambda wc: float(wc.s3),
        speed_m_s=lambda wc: CAL["platen_speed_m_s"]
        * (CAL["rate_check_speed_factor"] if wc.rate == "ratecheck" else 1.0),
        calibration=CAL,
        dem=config["dem"],
    script:
        "../scripts/compression_test.py"


rule duncan_chang:
    input:
        tests=CAL_TESTS,
        rate_tests=CAL_RATE_TESTS,
    output:
        json=report(
            CAL_JSON,
            caption="../report/duncan_chang.rst",
            category="Calibration",
            labels={"content": "Duncan-Chang a, b fitted", "format": "JSON"},
        ),
        png=report(
            out("calibration/duncan_chang.png"),
            caption="../report/duncan_chang.rst",
            category="Calibration",
            labels={"content": "fit", "format": "PNG"},
        ),
        pdf=out("calibration/duncan_chang.pdf"),
    log:
        out("logs/calibration/duncan_chang.log"),
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        calibration=CAL,
        bulk_density_kg_m3=config["column"]["bulk_density_kg_m3"],
    script:
        "../scripts/duncan_chang.py"
