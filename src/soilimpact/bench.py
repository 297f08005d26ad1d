"""Benchmark workloads W1/W2 (``benchmarks/workloads/README.md``) on our DEM engine.

    python -m soilimpact.bench --workload W1 [--threads 1] [--steps 20000]
    python -m soilimpact.bench --packing PACKING.txt --steps 20000 --threads 1 [--box-m 0.02]

``--workload W1`` (or ``W2``) reads the workload's packing from the repository's
``benchmarks/workloads/`` and takes its box and step count (``WORKLOADS``); ``--steps`` and
``--box-m`` still override them. The folder is found from this file's place in the source
tree (``src/soilimpact/`` -> ``../../benchmarks/workloads``), which is where the editable
install of ``environment.txt`` leaves it; ``SOILIMPACT_BENCH_DIR`` names another folder
holding the same files, and ``--packing`` any ``x y z r`` table (an installed copy of the
package without the repository has no workloads of its own: name the file).

Prints ONE JSON line: ``particle_steps_per_s`` (= n_balls * steps / wall_s), ``n_balls``,
``steps``, ``threads``, ``wall_s`` (the timed loop only), ``compile_s`` (numba compilation and
set-up: a short warm-up run on a copy of the model, excluded from ``wall_s``),
``mean_coordination`` (ball-ball contacts per ball at the end, as LAMMPS's
``contact/atom`` averaged), plus ``n_pairs`` (Verlet pairs), ``n_rebuilds``, ``setup_s``,
``numba_threads``, ``threading_layer``, and for threaded runs ``n_rebalances`` (re-cuts of
the threads' ranges) and ``n_serial_cycles`` (cycles the threaded kernels ran on one thread
because the threads measured slower, see ``dem/parallel.py``) and ``thread_timing``
(``Simulation.thread_timing``: the threads' gain on a cycle and where the rest went, from
the time-stamp counter of the parallel cycles and of the serial ones the schedule probes,
in the same process). ``--threads T`` runs the engine's
deterministic T-range decomposition (``Simulation(threads=T)``, numba threads), whose
results are bit-identical to one thread's.

The workload's law, as set here: constant kn = ks = 1.8e5 N/m for ball-ball and ball-wall
contacts, normal dashpot c_n = m_c * gamma_n with gamma_n = 5.93e4 1/s (``dp_nratio`` =
``dp_sratio`` = 0, so the engine's ``2 beta sqrt(m_c k)`` part is zero and c_n is LAMMPS's
``meff * gamma_n``), no tangential dashpot, Coulomb friction 0.5 with tangential spring
history for ball-ball contacts and for the floor (z = 0) and the four side walls (x = 0,
x = L, y = 0, y = L), no lid; gravity 9.81 m/s^2 down; density 2571 kg/m^3; dt = 1e-6 s
fixed; Verlet skin 0.2 mm. Shear histories are carried across neighbour rebuilds.

Set-up (not timed) puts the balls in spatial order in memory (``Simulation.sort_balls``),
as LAMMPS does: it sorts its atoms into bins at set-up and every 1000 steps by default
(``atom_modify sort``; ``lammps_w.in`` keeps the default). W1's file comes in spatial
order already; W2's is W1 tiled 3 x 3, tile after tile, so 6 % of its pairs join balls
~5,000 - 20,000 rows apart in memory, and sorted it runs ~1.1 - 1.2x faster (one and
two threads, A/B in one process). The packings hardly move in the timed runs, so one sort
at set-up keeps them in order.

Remaining differences from LAMMPS ``gran/hooke/history`` + ``wall/gran hooke/history``
(``lammps_w.in``), all of them in the engine's PFC-style law (``dem/contact.py``), which
the benchmark does not change:

- Friction cap: ours is |Fs| <= mu * kn * overlap (the linear normal force, PFC);
  LAMMPS caps with the total normal force including the dashpot,
  |Fs| <= mu * |kn * overlap - m_eff * gamma_n * v_n|.
- Shear history: ours stores the shear force, first rotated into the current tangent plane
  with its magnitude kept, then incremented by -ks * v_t * dt; LAMMPS stores the shear
  displacement, increments it by v_t * dt, then projects it onto the tangent plane (no
  rescaling). With constant ks the two differ only at second order in the rotation.
- Lever arm: ours is R - overlap/2 (centre to contact point) for the contact velocity and
  the torque; LAMMPS uses the full radius R.
- Time integration: ours is PFC's leapfrog (velocities at half steps); LAMMPS ``nve/sphere``
  is velocity Verlet. Same dt, both second order.

Neither difference changes the amount of work per contact, which is what is compared.
"""
import argparse
import json
import os
import sys
import time

import numpy as np

# The engine (and so numba) is imported inside the functions that run it, not here:
# benchmarks/run_w.py and corun.py import this module for WORKLOADS and workload_dir in a
# driver process that must not load numba.

KN_N_M = 1.8e5
GAMMA_N_PER_S = 5.93e4
FRIC = 0.5
DENSITY_KG_M3 = 2571.0
DT_S = 1e-6
SKIN_M = 2e-4

# The workloads of benchmarks/workloads/README.md: packing file, box side, timed steps.
WORKLOADS = {
    "W1": {"packing": "w1_packing.txt", "box_m": 0.02, "steps": 20000},
    "W2": {"packing": "w2_packing.txt", "box_m": 0.06, "steps": 5000},
}
WORKLOAD_DIR_ENV = "SOILIMPACT_BENCH_DIR"


def workload_dir():
    """The folder of the workload files: ``$SOILIMPACT_BENCH_DIR`` if set, else the
    repository's ``benchmarks/workloads/`` (two levels above this package's folder)."""
    env = os.environ.get(WORKLOAD_DIR_ENV)
    if env:
        return os.path.abspath(env)
    here = os.path.dirname(os.path.abspath(__file__))
    return os.path.normpath(os.path.join(here, "..", "..", "benchmarks", "workloads"))


def workload_path(name):
    """Path of workload ``name``'s packing (``W1`` or ``W2``); FileNotFoundError, naming the
    folder looked in, when it is not there."""
    if name not in WORKLOADS:
        raise KeyError(f"unknown workload {name!r} (known: {', '.join(sorted(WORKLOADS))})")
    path = os.path.join(workload_dir(), WORKLOADS[name]["packing"])
    if not os.path.isfile(path):
        raise FileNotFoundError(
            f"workload {name}: no file {path} (the repository's benchmarks/workloads/, or "
            f"${WORKLOAD_DIR_ENV}); pass the packing with --packing instead")
    return path


def load_packing(path, n_max=None):
    p = np.loadtxt(path, comments="#", ndmin=2)
    if n_max is not None:
        p = p[:n_max]
    return p[:, :3].copy(), p[:, 3].copy()


def workload_params():
    from soilimpact.dem import ContactParams  # deferred: no numba at import
    return ContactParams(emod_Pa=0.0, ks_over_kn=1.0, fric=FRIC, dp_nratio=0.0, dp_sratio=0.0,
                         dp_mode=0, kn_const_N_m=KN_N_M, ks_const_N_m=KN_N_M,
                         gamma_n_per_s=GAMMA_N_PER_S)


def workload_model(pos_m, radius_m, box_m):
    from soilimpact.dem import Model  # deferred: no numba at import
    m = Model()
    m.add_balls(pos_m, radius_m, density_kg_m3=DENSITY_KG_M3)
    L = float(box_m)
    m.add_plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), fric=FRIC)      # floor
    m.add_plane((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), fric=FRIC)      # x = 0
    m.add_plane((L, 0.0, 0.0), (-1.0, 0.0, 0.0), fric=FRIC)       # x = L
    m.add_plane((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), fric=FRIC)      # y = 0
    m.add_plane((0.0, L, 0.0), (0.0, -1.0, 0.0), fric=FRIC)       # y = L
    return m


def workload_simulation(model, threads=1):
    from soilimpact.dem import Simulation  # deferred: no numba at import
    return Simulation(model, workload_params(), gravity_m_s2=(0.0, 0.0, -9.81), dt_s=DT_S,
                      skin_m=SKIN_M, threads=threads)


def run_benchmark(packing, steps, threads=1, box_m=0.02, n_max=None, warmup_steps=20):
    """Run the workload; returns the result dict (see the module docstring)."""
    import numba  # deferred: no numba at import
    threads = int(threads)
    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    t0 = time.perf_counter()
    pos, rad = load_packing(packing, n_max)
    # warm-up (compilation) on a copy, so the timed run starts from the packing itself
    warm = workload_simulation(workload_model(pos, rad, box_m), threads)
    warm.sort_balls()
    warm.cycle(warmup_steps)
    t1 = time.perf_counter()
    sim = workload_simulation(workload_model(pos, rad, box_m), threads)
    sim.sort_balls()
    t2 = time.perf_counter()
    sim.cycle(int(steps))
    t3 = time.perf_counter()
    wall = t3 - t2
    per_ball, _ = sim.contact_count()
    n = sim.model.n_balls
    return {
        "particle_steps_per_s": n * int(steps) / wall,
        "n_balls": int(n),
        "steps": int(steps),
        "threads": threads,
        "wall_s": wall,
        "compile_s": t1 - t0,
        "setup_s": t2 - t1,
        "mean_coordination": float(per_ball.mean()) if n else 0.0,
        "n_pairs": int(sim.model.pair_i.shape[0]),
        "n_rebuilds": int(sim.n_rebuilds),
        "n_rebalances": int(sim.n_rebalances),
        "n_serial_cycles": int(sim.n_serial_cycles),
        "packing": os.path.basename(str(packing)),
        "numba_threads": int(numba.get_num_threads()),
        "threading_layer": _threading_layer(threads),
        "thread_timing": sim.thread_timing() if threads > 1 else None,
    }


def _threading_layer(threads):
    if threads <= 1:
        return "none"
    try:
        import numba  # deferred: no numba at import
        return numba.threading_layer()
    except ValueError:
        return "unknown"


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m soilimpact.bench",
                                 description=__doc__.split("\n")[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--workload", choices=sorted(WORKLOADS),
                     help="a workload of benchmarks/workloads/ (its packing, box and steps)")
    src.add_argument("--packing", help="x y z r table (metres)")
    ap.add_argument("--steps", type=int, default=None,
                    help="timed steps (default: the workload's, else 20000)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--box-m", type=float, default=None,
                    help="side of the square box in m (default: the workload's, else 0.02)")
    ap.add_argument("--n-max", type=int, default=None, help="use only the first N balls")
    ap.add_argument("--warmup-steps", type=int, default=20)
    a = ap.parse_args(argv)
    w = WORKLOADS[a.workload] if a.workload else {"steps": 20000, "box_m": 0.02}
    if a.workload:
        try:
            packing = workload_path(a.workload)
        except FileNotFoundError as err:
            ap.error(str(err))
    else:
        packing = a.packing
    steps = w["steps"] if a.steps is None else a.steps
    box_m = w["box_m"] if a.box_m is None else a.box_m
    res = run_benchmark(packing, steps, a.threads, box_m, a.n_max, a.warmup_steps)
    sys.stdout.write(json.dumps(res) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
