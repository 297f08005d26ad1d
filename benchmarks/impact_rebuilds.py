"""Usage: python benchmarks/impact_rebuilds.py COLUMN.h5 BASELINE_SRC V0_M_S WARMUP CYCLES ROUNDS

A/B of two versions of the engine on the impact's cycle (benchmarks/RUNS.md, run AQ): this
tree's `src` against BASELINE_SRC (the `src` folder of another checkout, e.g. a
`git worktree add` of the baseline commit), each in its own process, ROUNDS rounds, the
order alternating, so both see the same stretch of machine noise. Each process puts the
impactor of config/config.yaml (its own tree's) 0.2 mm above the column of COLUMN.h5
(results/packing/column.h5 of the study) coming down at V0_M_S, runs WARMUP cycles into
the contact (the splash starts), then times CYCLES cycles. This tree runs with
impact.rebuild_clearance_mm of its config; a baseline without that key runs without it.
Prints each run (wall time, time per cycle, simulated time covered, neighbour rebuilds)
and the medians' ratio, baseline over this tree, of the time per simulated millisecond
(the automatic step follows the pair list, so the two cover slightly different times).
"""
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]


def worker(column, v0, warmup, cycles):
    import numpy as np
    import yaml

    from soilimpact.analysis import measure
    from soilimpact.dem import ContactParams, Simulation
    from soilimpact.dem.io import load_state
    from soilimpact.stages.config import si
    from soilimpact.stages.impact.impactor import add_impactor

    cfg = yaml.safe_load(open("config/config.yaml"))
    sim0, _, _ = load_state(column)
    m = sim0.model
    c = si({"material": cfg["material"], "impact": cfg["impact"], "dem": cfg["dem"]})
    top = measure.column_top(m.pos_m, m.radius_m)
    imp = add_impactor(m, c["impact"], top, v0, fric=float(cfg["material"]["fric"]))
    d = c["dem"]
    kw = {}
    if "rebuild_clearance_m" in c["impact"]:
        kw["rebuild_clearance_m"] = c["impact"]["rebuild_clearance_m"]
    sim = Simulation(m, ContactParams.from_config(c["material"]), gravity_m_s2=(0, 0, -9.81),
                     timestep_safety=d["timestep_safety"],
                     steps_per_contact=d["steps_per_contact"], skin_m=d["verlet_skin_m"],
                     max_overlap_fraction=d["max_overlap_fraction"], **kw)
    sim.place_pebbles()
    imp.translate_z(m, (top + 0.2e-3) - imp.bottom_z(m))
    sim.rebuild()
    sim.cycle(warmup)
    r0, t0 = sim.n_rebuilds, m.time_s
    start = time.perf_counter()
    sim.cycle(cycles)
    wall = time.perf_counter() - start
    print(json.dumps({"wall_s": wall, "us_per_cycle": wall / cycles * 1e6,
                      "sim_ms": (m.time_s - t0) * 1e3, "rebuilds": sim.n_rebuilds - r0,
                      "isolated_grains": int(np.count_nonzero(
                          ~np.isin(np.arange(m.n_balls), np.concatenate([m.pair_i, m.pair_j]))
                          & (m.body < 0)))}))


def main(column, baseline_src, v0, warmup, cycles, rounds):
    trees = {"baseline": Path(baseline_src).resolve(), "this tree": HERE / "src"}
    runs = {name: [] for name in trees}
    for r in range(rounds):
        order = list(trees) if r % 2 == 0 else list(reversed(list(trees)))
        for name in order:
            src = trees[name]
            env = dict(os.environ, PYTHONPATH=str(src))
            out = subprocess.run([sys.executable, __file__, "--worker", str(Path(column).resolve()),
                                  str(v0), str(warmup), str(cycles)], cwd=src.parent, env=env,
                                 capture_output=True, text=True, check=True)
            res = json.loads(out.stdout.strip().splitlines()[-1])
            res["s_per_sim_ms"] = res["wall_s"] / res["sim_ms"]
            runs[name].append(res)
            print(json.dumps({"round": r, "tree": name, **res}), flush=True)
    med = {name: statistics.median(x["s_per_sim_ms"] for x in v) for name, v in runs.items()}
    print(json.dumps({"median_s_per_sim_ms": med,
                      "median_rebuilds": {n: statistics.median(x["rebuilds"] for x in v)
                                          for n, v in runs.items()},
                      "ratio_baseline_over_this": med["baseline"] / med["this tree"],
                      "load_avg": os.getloadavg()}))


if __name__ == "__main__":
    if len(sys.argv) == 6 and sys.argv[1] == "--worker":
        worker(sys.argv[2], float(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5]))
    elif len(sys.argv) == 7:
        main(sys.argv[1], sys.argv[2], float(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5]),
             int(sys.argv[6]))
    else:
        sys.exit(__doc__)
