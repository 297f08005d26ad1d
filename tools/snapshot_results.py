#!/usr/bin/env python3
"""Copy a finished study's figures and tables into docs/results/ with what produced them.

Usage: python tools/snapshot_results.py [OUTDIR=results] [DEST=docs/results]
                                        [CONFIG=config/config.yaml] [CORES=2]

Run it after `snakemake` (rule all) and, for their tables, `snakemake sensitivity inverse`.

Writes DEST/README.md listing the command, the code version recorded by every job, the
packing's and each impact's wall time and steps (the configuration and package versions
are in DEST/provenance.txt), so a reader sees the outcome of a run without running anything.
"""
import json
import shutil
import sys
from pathlib import Path

from soilimpact.stages.rulelog import log_span

out = Path(sys.argv[1] if len(sys.argv) > 1 else "results")
dest = Path(sys.argv[2] if len(sys.argv) > 2 else "docs/results")
config_name = sys.argv[3] if len(sys.argv) > 3 else "config/config.yaml"
cores = int(sys.argv[4]) if len(sys.argv) > 4 else 2     # the run's `snakemake --cores`
dest.mkdir(parents=True, exist_ok=True)
copied = []
for rel in ("figures/fig2_theory.png", "figures/fig4_shapes.png", "figures/fig5_axial.png",
            "figures/fig6_lateral.png", "tables/comparison.md", "tables/comparison.csv",
            "tables/claims.md", "tables/claims.csv", "theory/table1.md", "packing/qa.json",
            "provenance.txt", "calibration/duncan_chang.json", "calibration/duncan_chang.png",
            "tables/sensitivity.md", "tables/sensitivity.csv", "tables/inverse_sweep.md",
            "tables/inverse_sweep.csv", "figures/inverse_sweep.png",
            "figures/fig5_axial.md", "figures/fig6_lateral.md",
            "figures/speed_penetration.png", "tables/strengthless_fit.md",
            "tables/strengthless_fit.csv", "figures/animation_v1.gif",
            "figures/animation_v5.gif"):
    src = out / rel
    if src.is_file():
        shutil.copy2(src, dest / src.name)
        copied.append(src.name)
qa = json.loads((out / "packing/qa.json").read_text())
rows = []
versions = set()
for m in sorted(out.glob("impact/v*/metrics.json"), key=lambda p: float(p.parent.name[1:])):
    d = json.loads(m.read_text())
    shutil.copy2(m, dest / f"metrics_{m.parent.name}.json")
    versions.add(d.get("code_version"))
    tz = d.get("time_to_zero_velocity_s")
    end = d["time_end_s"] - d["time_first_contact_s"]
    rows.append(f"| {d['v0_m_s']:g} | {d['wall_s']:.0f} | {d['steps']} | "
                f"{'n/a' if tz is None else f'{tz * 1e3:.1f}'} | {end * 1e3:.1f} | "
                f"{d.get('stop_reason')} |")
# per-stage wall times from the rule logs' time stamps (rulelog: first and last line)


spans = {str(p.relative_to(out / "logs").with_suffix("")): log_span(p)
         for p in sorted((out / "logs").rglob("*.log"))}
spans = {k: v for k, v in spans.items() if v is not None and not k.startswith("variants")}
stage_rows = [f"| {k} | {(b - a).total_seconds() / 60:.1f} |"
              for k, (a, b) in sorted(spans.items(), key=lambda kv: kv[1][0])
              if (b - a).total_seconds() >= 5]
total_min = ((max(b for _, b in spans.values()) - min(a for a, _ in spans.values()))
             .total_seconds() / 60) if spans else float("nan")
title = "full-scale" if config_name == "config/config.yaml" else f"`{config_name}`"
# the sensitivity and inverse-sweep tables come from targets of their own, not `rule all`
extra = [t for t, rel in (("sensitivity", "tables/sensitivity.md"),
                          ("inverse", "tables/inverse_sweep.md")) if (out / rel).is_file()]
opts = f"--cores {cores}" + ("" if config_name == "config/config.yaml"
                              else f" --configfile {config_name}")
made_by = f"`snakemake {opts}`" + (f" and `snakemake {' '.join(extra)} {opts}`" if extra else "")
lines = [f"# Results of a {title} run", "",
         f"Produced by {made_by} (outdir `{out}`); "
         f"copied here by `tools/snapshot_results.py`.", "",
         f"- code versions recorded by the jobs: {', '.join(sorted(v for v in versions if v))}",
         f"- packing: {qa['n_balls']} balls, height {qa['height_mm']:.2f} mm, mass "
         f"{qa['mass_kg']:.4f} kg, porosity {qa['porosity']:.3f}, aratio {qa['aratio']:.2e}, "
         f"{qa['steps']} steps, wall {qa['wall_s']:.0f} s", "",
         "| v0 (m/s) | impact wall s | steps | first contact to zero velocity, ms | to the end, ms "
         "| stop |", "|---|---|---|---|---|---|", *rows, "",
         f"Wall time of the whole run (first job's start to last job's end, {cores} cores): "
         f"**{total_min:.1f} min**. Each job (rule log, minutes; jobs of 5 s or more, in the "
         "order they started; jobs ran side by side):", "",
         "| job | wall min |", "|---|---|", *stage_rows, "",
         "Files: " + ", ".join(copied), "",
         "The full configuration and package versions are in `provenance.txt`."]
(dest / "README.md").write_text("\n".join(lines) + "\n")
print(f"wrote {dest}/README.md and {len(copied)} files")
