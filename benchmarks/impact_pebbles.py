"""Usage: python benchmarks/impact_pebbles.py COLUMN.h5 V0_M_S WARMUP_CYCLES ROUNDS

A/B in one process (benchmarks/RUNS.md, run AP): the impact's cycle with every pebble of
the impactor placed every cycle (all of them in the kernels' list of pebbles in reach)
against the late placement of the pebbles out of reach (serial.finish_step), on the same
state: the column of COLUMN.h5 (results/packing/column.h5 of the study), the impactor of
config/config.yaml coming down at V0_M_S, WARMUP_CYCLES cycles into the contact, then
ROUNDS interleaved 300-cycle calls of each. Prints the medians, their ratio and whether the
two runs kept the same bits.
"""
import json
import sys
import tempfile
import time

import numpy as np
import yaml

from soilimpact.analysis import measure
from soilimpact.dem import ContactParams, Simulation
from soilimpact.dem import engine as eng
from soilimpact.dem.io import load_state, save_state
from soilimpact.stages.config import si
from soilimpact.stages.impact.impactor import add_impactor

CALL = 300


def all_in_reach(prepare_walls):
    """_prepare_walls with every pebble in the list placed every cycle."""
    def prepare(self):
        prepare_walls(self)
        k = self._k
        k["pact"] = np.flatnonzero(self.model.body >= 0).astype(np.int64)
        k["pinact"] = np.zeros(0, np.int64)
        k["scratch"] = eng.Scratch(**{f: k[f] for f in eng.Scratch._fields})
    return prepare


def main(column, v0, warmup, rounds):
    cfg = yaml.safe_load(open("config/config.yaml"))
    sim0, meta, _ = load_state(column)
    m = sim0.model
    mat = meta["config"]["material"] if isinstance(meta.get("config"), dict) \
        else cfg["material"]
    c = si({"material": mat, "impact": cfg["impact"], "dem": cfg["dem"]})
    top = measure.column_top(m.pos_m, m.radius_m)
    imp = add_impactor(m, c["impact"], top, v0, fric=float(mat["fric"]))
    d = c["dem"]
    sim = Simulation(m, ContactParams.from_config(c["material"]),
                     timestep_safety=d["timestep_safety"], steps_per_contact=d["steps_per_contact"],
                     skin_m=d["verlet_skin_m"], max_overlap_fraction=d["max_overlap_fraction"])
    sim.place_pebbles()
    imp.translate_z(m, (top + 0.2e-3) - imp.bottom_z(m))
    sim.rebuild()
    sim.cycle(warmup)
    path = tempfile.mktemp(suffix=".h5")
    save_state(path, sim)
    late = eng.Simulation._prepare_walls
    variants = {"every cycle": all_in_reach(late), "late": late}
    sims = {}
    for name, prepare in variants.items():
        eng.Simulation._prepare_walls = prepare
        s, _, _ = load_state(path)
        s.cycle(10)
        sims[name] = s
    times = {name: [] for name in sims}
    for r in range(rounds):
        order = list(sims) if r % 2 == 0 else list(reversed(list(sims)))
        for name in order:
            eng.Simulation._prepare_walls = variants[name]
            t = time.perf_counter()
            sims[name].cycle(CALL)
            times[name].append(time.perf_counter() - t)
    eng.Simulation._prepare_walls = late
    a, b = sims["every cycle"].model, sims["late"].model
    same = all(np.array_equal(getattr(a, k), getattr(b, k))
               for k in ("pos_m", "vel_m_s", "force_N", "bpos_m", "bquat"))
    med = {name: float(np.median(v)) for name, v in times.items()}
    print(json.dumps({"median_s_per_call": med, "cycles_per_call": CALL,
                      "ratio_every_over_late": med["every cycle"] / med["late"],
                      "same_bits": same,
                      "pebbles_out_of_reach": int(sims["late"]._k["pinact"].size),
                      "pebbles_in_reach": int(sims["late"]._k["pact"].size)}))


if __name__ == "__main__":
    if len(sys.argv) != 5:
        sys.exit(__doc__)
    main(sys.argv[1], float(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]))
