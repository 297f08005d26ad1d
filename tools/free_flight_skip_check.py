"""Does the free-flight skip change the impact metrics? (issue 5, shown once)

    PYTHONPATH=src python tools/free_flight_skip_check.py --column COLUMN.h5 \
        --config config/ci.yaml --v 2 --out free_flight_skip_v2.json [--jobs 2]

Runs one velocity on a column several times:

* ``skip``: the study's run (flight advanced analytically to 1 mm above the top);
* ``no_skip``: the whole 50 mm flight simulated cycle by cycle;
* noise runs: the skip run with physically irrelevant changes, the skip ending 1.5 to 4 mm
  above the top instead of 1 mm, or the impactor axis moved sideways by 2.5 to 20 um
  (0.2 to 2 % of a grain radius). The engine is deterministic, so "run-to-run noise" is
  measured as what such perturbations do to a chaotic granular impact.

For each metric it reports the skip-like runs (skip + noise) as mean +- standard deviation,
the no-skip value and its z-score, and the no-skip deviation |no_skip - skip| against the
largest deviation of a noise run from the skip run. Verdict "within noise": |z| <= 3. The
contact law is the column file's own (its config's material section) unless
--config-material is given, so that a column packed with other bond semantics is impacted
with the law it was made with.
"""
import argparse
import json
import os
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

METRICS = ["eps1", "axial_deformation_mm", "d_mm", "d0_over_d", "eps1_residual",
           "d0_over_d_residual", "n_splashed", "splashed_mass_fraction", "peak_force_N",
           "peak_force_mean_N", "impact_duration_s", "time_to_zero_velocity_s",
           "coefficient_of_restitution", "energy_balance_error"]

RUNS = {  # name: (free_flight_skip, clearance_m, axis_xy_m)
    "skip": (True, 1e-3, (0.0, 0.0)),
    "no_skip": (False, 1e-3, (0.0, 0.0)),
    "noise_clearance_1.5mm": (True, 1.5e-3, (0.0, 0.0)),
    "noise_clearance_2mm": (True, 2e-3, (0.0, 0.0)),
    "noise_clearance_3mm": (True, 3e-3, (0.0, 0.0)),
    "noise_clearance_4mm": (True, 4e-3, (0.0, 0.0)),
    "noise_offset_2.5um": (True, 1e-3, (2.5e-6, 0.0)),
    "noise_offset_5um": (True, 1e-3, (5e-6, 0.0)),
    "noise_offset_10um": (True, 1e-3, (1e-5, 0.0)),
    "noise_offset_20um": (True, 1e-3, (0.0, 2e-5)),
}


def _one(args):
    name, column, v0, material, impact, dem, skip, clearance, axis, workdir = args
    from soilimpact.stages.impact import impact_job
    imp = dict(impact, free_flight_skip=skip)
    t = time.perf_counter()
    m = impact_job(column, v0, material, imp, dem, os.path.join(workdir, f"{name}.json"),
                   os.path.join(workdir, f"{name}.h5"), os.path.join(workdir, f"{name}.xdmf"),
                   clearance_m=clearance, axis_xy=axis)
    return name, m, time.perf_counter() - t


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--column", required=True)
    ap.add_argument("--config", default="config/ci.yaml")
    ap.add_argument("--v", type=float, default=2.0)
    ap.add_argument("--out", required=True)
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--config-material", action="store_true",
                    help="impact with the config's material, not the column file's")
    ap.add_argument("--keep", default=None, help="folder to keep the runs' files in")
    a = ap.parse_args(argv)

    from soilimpact.dem.io import load_state
    from soilimpact.stages.config import load_config
    cfg = load_config(a.config)
    _, meta, _ = load_state(a.column)
    material = cfg["material"]
    col_cfg = meta.get("config") if isinstance(meta.get("config"), dict) else {}
    if not a.config_material and isinstance(col_cfg.get("material"), dict):
        material = col_cfg["material"]
    workdir = a.keep or tempfile.mkdtemp(prefix="ffcheck_")
    os.makedirs(workdir, exist_ok=True)
    jobs = [(n, a.column, a.v, material, cfg["impact"], cfg["dem"], *spec, workdir)
            for n, spec in RUNS.items()]
    with ProcessPoolExecutor(max_workers=a.jobs) as ex:
        done = {n: (m, w) for n, m, w in ex.map(_one, jobs)}

    ref = done["skip"][0]
    report = {"column": os.path.abspath(a.column), "config": a.config, "v0_m_s": a.v,
              "material": material, "runs": {}, "metrics": {}}
    for n, (m, w) in done.items():
        report["runs"][n] = {"wall_s": w, "steps": m["steps"],
                             "free_flight_skipped_s": m["free_flight_skipped_s"],
                             "stop_reason": m["stop_reason"],
                             **{k: m.get(k) for k in METRICS}}
    within_all = True
    for k in METRICS:
        x0 = ref.get(k)
        xs = done["no_skip"][0].get(k)
        noise = [done[n][0].get(k) for n in RUNS if n.startswith("noise")]
        if x0 is None or xs is None or any(v is None for v in noise):
            report["metrics"][k] = {"skip": x0, "no_skip": xs, "noise_values": noise,
                                    "within_noise": None, "note": "undefined in some run"}
            continue
        like = np.array([x0] + noise, float)
        mu, sd = float(like.mean()), float(like.std(ddof=1))
        z = (xs - mu) / sd if sd > 0 else (0.0 if xs == mu else float("inf"))
        dev = abs(xs - x0)
        noise_dev = max(abs(v - x0) for v in noise)
        within = abs(z) <= 3.0
        within_all &= within
        report["metrics"][k] = {"skip": x0, "no_skip": xs, "skip_like_mean": mu,
                                "skip_like_sd": sd, "z": z, "no_skip_deviation": dev,
                                "noise_max_deviation": noise_dev, "noise_values": noise,
                                "within_noise": within}
    report["all_within_noise"] = within_all
    with open(a.out, "w") as fh:
        json.dump(report, fh, indent=1)
    print(f"{'metric':28s} {'skip':>11s} {'mean':>11s} {'sd':>9s} {'no_skip':>11s} {'z':>6s}"
          f" {'|dev|':>9s} {'max noise':>9s}  within")
    for k, r in report["metrics"].items():
        if r.get("within_noise") is None:
            print(f"{k:28s} undefined in some run (skip {r['skip']}, no_skip {r['no_skip']})")
            continue
        print(f"{k:28s} {r['skip']:11.5g} {r['skip_like_mean']:11.5g} {r['skip_like_sd']:9.3g} "
              f"{r['no_skip']:11.5g} {r['z']:6.2f} {r['no_skip_deviation']:9.3g} "
              f"{r['noise_max_deviation']:9.3g}  {'yes' if r['within_noise'] else 'NO'}")
    for n, r in report["runs"].items():
        print(f"{n:22s} wall {r['wall_s']:6.1f} s, {r['steps']} steps, stop {r['stop_reason']}")
    return 0 if within_all else 1


if __name__ == "__main__":
    sys.exit(main())
