#!/usr/bin/env python3
"""Copy a finished material calibration's outputs into docs/ with what produced them.

Usage: python tools/snapshot_calibration.py [OUTDIR=results]
           [DEST=docs/results_ci/calibrate_material]
           [COMMAND="snakemake --cores 2 calibrate_material"]

Run it after `snakemake calibrate_material` (and, for their files, `screen_material` and
`confirm_material`). Writes DEST/README.md: the command, the budget, the best point and its
misfit, and the wall time of the evaluations from their rule logs, next to the copies of
best.json, history.csv, the convergence and landscape figures, verdict.md and, where they
exist, the screening and confirmation tables and figures.
"""
import json
import shutil
import sys
from pathlib import Path

import pandas as pd

from soilimpact.stages.rulelog import log_span

out = Path(sys.argv[1] if len(sys.argv) > 1 else "results")
dest = Path(sys.argv[2] if len(sys.argv) > 2 else "docs/results_ci/calibrate_material")
command = sys.argv[3] if len(sys.argv) > 3 else "snakemake --cores 2 calibrate_material"
cal = out / "calibrate_material"
if not (cal / "best.json").is_file():
    sys.exit(f"{cal / 'best.json'} does not exist: run calibrate_material first")
dest.mkdir(parents=True, exist_ok=True)
copied = []
for rel in ("best.json", "history.csv", "convergence.png", "landscape.png", "verdict.md",
            "screening/screening.md", "screening/screening.csv", "screening/screening.png",
            "confirm/confirm.md", "confirm/confirm.csv", "confirm/confirm.png"):
    src = cal / rel
    if src.is_file():
        shutil.copy2(src, dest / src.name)
        copied.append(src.name)
best = json.loads((cal / "best.json").read_text())


# the calibration's own jobs: its rounds, its evaluations and the runs its history names
# (the screening's and the confirmation's runs share the folder)
logs = out / "logs" / "calibrate_material"
mine = sorted(logs.glob("round*.log")) + sorted((logs / "evals").glob("*.log"))
history = pd.read_csv(cal / "history.csv")
for pk, ik in zip(history["packing_id"], history["impact_id"]):
    if isinstance(pk, str):
        mine += [logs / "runs" / pk / "packing.log"]
    if isinstance(pk, str) and isinstance(ik, str):
        mine += sorted((logs / "runs" / pk / ik).glob("v*.log"))
spans = [s for s in map(log_span, dict.fromkeys(p for p in mine if p.is_file())) if s is not None]
jobs_min = sum((b - a).total_seconds() for a, b in spans) / 60
wall_min = ((max(b for _, b in spans) - min(a for a, _ in spans)).total_seconds() / 60
            if spans else float("nan"))
n_eval = len(list((cal / "evals").glob("*.json")))
point = ", ".join(f"{k} = {v:.4g}" for k, v in best["params"].items())
lines = ["# Material calibration (reduced column)", "",
         f"Produced by `{command}` (outdir `{out}`); copied here by "
         "`tools/snapshot_calibration.py`.", "",
         f"- evaluations: {n_eval} of a budget of {best['budget_evaluations']}; the best, "
         f"trial {best['trial']} (round {best['round']}): misfit {best['misfit']:.4f} "
         f"(RMS eps1 {best['rms_eps1']:.4f}, d0/d {best['rms_d0_over_d']:.4f}) at {point}",
         f"- wall time, first job's start to last job's end: {wall_min:.1f} min; the jobs' "
         f"own times add up to {jobs_min:.1f} min ({jobs_min / max(n_eval, 1):.1f} min per "
         "evaluation)",
         f"- code version: {best['code_version']}", "",
         "The verdict, computed from the history, is `verdict.md`.", "",
         "Files: " + ", ".join(copied), ""]
(dest / "README.md").write_text("\n".join(lines) + "\n")
print(f"wrote {dest}/README.md and {len(copied)} files")
