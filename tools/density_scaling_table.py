"""Side-by-side tables of packings and compression tests run with and without density
scaling (docs/density_scaling.md), from the runs' own outputs:

    python tools/density_scaling_table.py \
        --packing "seed 1, none=out_s0/packing/qa.json" --packing "seed 1, rotational=..." \
        --tests "seed 1, none=out_s0/calibration/tests" --tests ...

--packing LABEL=qa.json (the packing stage's QA file), --tests LABEL=FOLDER (the
compression tests' JSON files, s{sigma3}Pa_main.json, as the workflow names them). The
first label of each kind is the reference the others are compared with. The tests are
fitted as the workflow fits them (analysis.fits, the tests' own calibration config).
Prints Markdown.
"""
import argparse
import json
from pathlib import Path

import numpy as np

from soilimpact.analysis.fits import fit_test


def _pairs(items):
    out = []
    for it in items:
        label, _, path = it.partition("=")
        if not path:
            raise SystemExit(f"expected LABEL=PATH, not {it!r}")
        out.append((label, Path(path)))
    return out


def _layer_difference(q, ref):
    return float(np.max(np.abs(np.subtract(q["porosity_per_layer"],
                                           ref["porosity_per_layer"]))))


def packing_table(runs):
    qa = [(label, json.loads(p.read_text())) for label, p in runs]
    ref = qa[0][1]
    cols = [label for label, _ in qa]
    rows = [
        ("porosity", lambda q: f"{q['porosity']:.5f}"),
        ("porosity per layer, largest difference to the first column", lambda q: (
            "-" if q is ref else f"{_layer_difference(q, ref):.2e}")),
        ("height (mm)", lambda q: f"{q['height_mm']:.3f}"),
        ("coordination number", lambda q: f"{q['coordination_number']:.3f}"),
        ("mean overlap / mean radius", lambda q: f"{q['mean_overlap_over_mean_radius']:.3e}"),
        ("settling cycles (study's law)", lambda q: f"{q['settling_steps']:,}"),
        ("whole packing, cycles", lambda q: f"{q['steps']:,}"),
        ("settling: inertia factor, step at its start (s)", lambda q: (
            f"{q['density_scaling']['settling']['inertia_factor']:.2f}, "
            f"{q['density_scaling']['settling']['dt_start_s']:.3g}")),
    ]
    lines = ["| | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for name, f in rows:
        lines.append(f"| {name} | " + " | ".join(f(q) for _, q in qa) + " |")
    return "\n".join(lines)


def _fmt(x, spec):
    return "no fit" if x is None else format(x, spec)


def tests_table(runs):
    by_run = []
    for label, folder in runs:
        tests = {}
        for p in sorted(folder.glob("s*Pa_main.json")):
            t = json.loads(p.read_text())
            row = fit_test(t, t["calibration_config"])
            tests[t["sigma3_target_Pa"]] = (t, row)
        by_run.append((label, tests))
    sigmas = sorted(set().union(*(set(t) for _, t in by_run)))
    lines = ["| sigma3 (kPa) | run | q_peak (kPa) | a (1/Pa) | b (1/Pa) | q_ult (kPa) | dt (s) "
             "| loading cycles | wall (s) | inertial number |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for s3 in sigmas:
        for label, tests in by_run:
            if s3 not in tests:
                continue
            t, row = tests[s3]
            a = row["a_per_Pa"]
            raw = f" (raw {row['a_fit_raw']:.2e})" if a is None and row.get("a_fit_raw") else ""
            q_ult = row["q_ult_Pa"]
            q_ult = "-" if q_ult is None else f"{q_ult / 1e3:.2f}"
            lines.append(
                f"| {s3 / 1e3:g} | {label} | {row['q_peak_Pa'] / 1e3:.2f} | {_fmt(a, '.2e')}{raw} "
                f"| {_fmt(row['b_per_Pa'], '.3e')} | {q_ult} | {t['dt_s']:.3g} "
                f"| {t['load_steps']:,} | {t['wall_s']:.0f} | {t['inertial_number']:.2e} |")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--packing", action="append", default=[], metavar="LABEL=QA_JSON")
    ap.add_argument("--tests", action="append", default=[], metavar="LABEL=FOLDER")
    a = ap.parse_args(argv)
    if a.packing:
        print(packing_table(_pairs(a.packing)))
        print()
    if a.tests:
        print(tests_table(_pairs(a.tests)))


if __name__ == "__main__":
    main()
