#!/usr/bin/env python3
"""Benchmark workloads W1 and W2: our engine against LAMMPS, in the same run.

    python benchmarks/run_w.py [--reps 3] [--w1-steps 20000] [--w2-steps 5000]
                               [--threads 1,2] [--only W1] [--json out.json]

``--reps`` times, each repetition running every workload (benchmarks/workloads/, defined
in its README.md; ``SOILIMPACT_BENCH_DIR`` names another folder with the same files) in
turn, so that all codes and both workloads see the same machine noise: our engine
(``python -m soilimpact.bench``, one thread, then each further thread count), two
one-thread runs of ours at the same time (the most two threads could gain on the machine
at that moment; ``--no-pair`` skips them, ``--pair W1`` limits them to W1), and LAMMPS
(``lmp`` with ``lammps_w.in``, one process). It prints the medians in particle-steps per
second and the ratios: ours/LAMMPS per workload, ours T threads / ours 1 thread, and the
change of the time per particle-step from W1 to W2 (ours and LAMMPS's), as ratios of the
medians and as medians of the ratios within each repetition. Without ``lmp`` on the PATH
the LAMMPS runs are skipped with a message, and our numbers are still reported.
"""
import argparse
import json
import os
import re
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
if os.path.join(ROOT, "src") not in sys.path:
    sys.path.insert(0, os.path.join(ROOT, "src"))
from soilimpact.bench import WORKLOADS, workload_dir  # noqa: E402  (no numba at import)

BENCH = workload_dir()      # benchmarks/workloads/, or $SOILIMPACT_BENCH_DIR


def _ours_cmd(packing, box_m, steps, threads):
    env = dict(os.environ)
    src = os.path.join(ROOT, "src")
    env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    cmd = [sys.executable, "-m", "soilimpact.bench", "--packing", packing, "--steps",
           str(steps), "--threads", str(threads), "--box-m", str(box_m)]
    return cmd, env


TIMING = [("serial_over_parallel_cycle", "cycle gain"),
          ("ranges_over_serial_cycle", "ranges' time / serial cycle"),
          ("slowest_over_mean_range", "wait"),
          ("cycle_over_slowest_range", "hand-over")]


def _timing_text(tt):
    """The in-process split of a threaded run (``Simulation.thread_timing``), for its line."""
    if not tt or tt.get("serial_over_parallel_cycle") is None:
        return ""
    return "; in process: " + ", ".join(f"{label} {tt[key]:.3f}" for key, label in TIMING)


def _timing_medians(runs):
    """Medians over the repetitions of each ``thread_timing`` ratio (None if not measured)."""
    out = {}
    for key, _ in TIMING:
        vals = [r["thread_timing"][key] for r in runs
                if r.get("thread_timing") and r["thread_timing"].get(key) is not None]
        out[key] = median(vals) if vals else None
    return out


def _rep_median(num, den):
    """Median over the repetitions of num's speed / den's speed in the same repetition."""
    return median([a["particle_steps_per_s"] / b["particle_steps_per_s"]
                   for a, b in zip(num, den)])


def run_ours(packing, box_m, steps, threads):
    cmd, env = _ours_cmd(packing, box_m, steps, threads)
    out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def run_pair(packing, box_m, steps):
    """Two one-thread runs at the same time: their summed speed over one lone run's is
    what two threads could gain at best on the machine at that moment (2.0 on two idle
    cores; less when other processes or the host take a share of them)."""
    cmd, env = _ours_cmd(packing, box_m, steps, 1)
    procs = [subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, text=True)
             for _ in range(2)]
    outs = [p.communicate()[0] for p in procs]
    if any(p.returncode for p in procs):
        raise RuntimeError("a concurrent run failed")
    return [json.loads(o.strip().splitlines()[-1]) for o in outs]


def lammps_data(packing, box_m, workdir):
    dst = os.path.join(workdir, os.path.basename(packing) + ".data")
    if not os.path.exists(dst):
        subprocess.run([sys.executable, os.path.join(BENCH, "packing_to_lammps.py"), packing,
                        dst, str(box_m)], check=True, capture_output=True)
    return dst


def run_lammps(lmp, data, box_m, steps, workdir, n_balls):
    log = os.path.join(workdir, "lammps.log")
    subprocess.run([lmp, "-var", "data", data, "-var", "L", str(box_m), "-var", "steps",
                    str(steps), "-in", os.path.join(BENCH, "lammps_w.in"), "-log", log],
                   check=True, capture_output=True, cwd=workdir)
    text = open(log).read()
    m = re.search(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms",
                  text)
    if not m:
        raise RuntimeError(f"no 'Loop time' line in {log}")
    wall, n = float(m.group(1)), int(m.group(4))
    cn = re.findall(r"^\s*\d+\s+\d+\s+\S+\s+([0-9.eE+-]+)\s*$", text, re.M)
    return {"particle_steps_per_s": n * steps / wall, "wall_s": wall, "n_balls": n,
            "steps": steps, "mean_coordination": float(cn[-1]) if cn else None}


def median(xs):
    return statistics.median(xs) if xs else None


def _terminate(signum, frame):
    raise KeyboardInterrupt(f"signal {signum}")     # subprocess.run then kills its child


def main(argv=None):
    signal.signal(signal.SIGTERM, _terminate)
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--w1-steps", type=int, default=WORKLOADS["W1"]["steps"])
    ap.add_argument("--w2-steps", type=int, default=WORKLOADS["W2"]["steps"])
    ap.add_argument("--threads", default="1,2", help="our thread counts, 1 first")
    ap.add_argument("--only", choices=sorted(WORKLOADS), action="append")
    ap.add_argument("--no-lammps", action="store_true")
    ap.add_argument("--no-pair", action="store_true",
                    help="skip the two concurrent one-thread runs (the machine's 2-core ceiling)")
    ap.add_argument("--pair", choices=sorted(WORKLOADS), action="append",
                    help="the workloads that get the concurrent pair (default: all)")
    ap.add_argument("--json", help="write all runs and medians here")
    a = ap.parse_args(argv)
    threads = [int(t) for t in a.threads.split(",")]
    if threads[0] != 1:
        threads = [1] + [t for t in threads if t != 1]
    lmp = None if a.no_lammps else shutil.which("lmp")
    if lmp is None and not a.no_lammps:
        print("LAMMPS: 'lmp' not found on PATH (Debian: apt-get install lammps); "
              "skipping the LAMMPS runs and ratios.", flush=True)
    steps = {"W1": a.w1_steps, "W2": a.w2_steps}
    names = a.only or sorted(WORKLOADS)
    res = {}
    load0 = os.getloadavg() if hasattr(os, "getloadavg") else None
    with tempfile.TemporaryDirectory(prefix="run_w_") as work:
        runs, data = {}, {}
        for name in names:
            runs[name] = {f"ours_{t}t": [] for t in threads}
            if lmp:
                runs[name]["lammps"] = []
                data[name] = lammps_data(os.path.join(BENCH, WORKLOADS[name]["packing"]),
                                         WORKLOADS[name]["box_m"], work)
            if not a.no_pair and (a.pair is None or name in a.pair):
                runs[name]["pair"] = []
        # repetitions outermost, so that every ratio, W1 -> W2 included, compares runs
        # that saw the same stretch of machine noise
        for rep in range(a.reps):
            for name in names:
                w = WORKLOADS[name]
                packing = os.path.join(BENCH, w["packing"])
                for t in threads:
                    r = run_ours(packing, w["box_m"], steps[name], t)
                    runs[name][f"ours_{t}t"].append(r)
                    extra = (f", {r.get('n_serial_cycles', 0)} serial cycles"
                             + _timing_text(r.get("thread_timing")) if t > 1 else "")
                    print(f"{name} rep {rep + 1}: ours {t} thread(s) "
                          f"{r['particle_steps_per_s']:.3e} particle-steps/s "
                          f"(wall {r['wall_s']:.2f} s, compile {r['compile_s']:.1f} s, "
                          f"coordination {r['mean_coordination']:.2f}{extra})", flush=True)
                if "pair" in runs[name]:
                    two = run_pair(packing, w["box_m"], steps[name])
                    tot = sum(r["particle_steps_per_s"] for r in two)
                    runs[name]["pair"].append({"particle_steps_per_s": tot, "runs": two})
                    print(f"{name} rep {rep + 1}: two concurrent one-thread runs, summed "
                          f"{tot:.3e} particle-steps/s", flush=True)
                if lmp:
                    r = run_lammps(lmp, data[name], w["box_m"], steps[name], work, None)
                    runs[name]["lammps"].append(r)
                    print(f"{name} rep {rep + 1}: LAMMPS {r['particle_steps_per_s']:.3e} "
                          f"particle-steps/s (wall {r['wall_s']:.2f} s, coordination "
                          f"{r['mean_coordination']})", flush=True)
        for name in names:
            med = {k: median([r["particle_steps_per_s"] for r in v])
                   for k, v in runs[name].items()}
            res[name] = {"runs": runs[name], "median_particle_steps_per_s": med,
                         "n_balls": runs[name]["ours_1t"][0]["n_balls"],
                         "steps": steps[name]}
    # ---- summary
    print()
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    print(f"medians of {a.reps} runs, particle-steps/s (machine: {os.cpu_count()} CPUs"
          + (f", load average at the start {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f},"
             f" at the end {load[0]:.2f} {load[1]:.2f} {load[2]:.2f})" if load else ")"))
    summary = {}
    for name in names:
        med = res[name]["median_particle_steps_per_s"]
        line = [f"{name} ({res[name]['n_balls']} balls, {res[name]['steps']} steps):"]
        for t in threads:
            line.append(f"ours {t}t {med[f'ours_{t}t']:.3e}")
        if "lammps" in med:
            line.append(f"LAMMPS {med['lammps']:.3e}")
            summary[f"{name}_ours_over_lammps"] = med["ours_1t"] / med["lammps"]
            line.append(f"ours/LAMMPS {summary[f'{name}_ours_over_lammps']:.2f}")
        for t in threads[1:]:
            summary[f"{name}_{t}t_over_1t"] = med[f"ours_{t}t"] / med["ours_1t"]
            line.append(f"{t}t/1t {summary[f'{name}_{t}t_over_1t']:.2f}")
        if "pair" in med:
            summary[f"{name}_pair_over_1t"] = med["pair"] / med["ours_1t"]
            line.append(f"two concurrent 1t runs/1t {summary[f'{name}_pair_over_1t']:.2f}")
        print("  " + line[0] + " " + ", ".join(line[1:]))
        # the same ratios within each repetition (runs seconds apart), then their median:
        # less exposed to a slow stretch that hits only one side of a ratio of medians
        rr = res[name]["runs"]
        rep = []
        if "lammps" in rr:
            summary[f"{name}_ours_over_lammps_rep_median"] = _rep_median(rr["ours_1t"],
                                                                         rr["lammps"])
            rep.append(f"ours/LAMMPS {summary[f'{name}_ours_over_lammps_rep_median']:.2f}")
        for t in threads[1:]:
            summary[f"{name}_{t}t_over_1t_rep_median"] = _rep_median(rr[f"ours_{t}t"],
                                                                     rr["ours_1t"])
            rep.append(f"{t}t/1t {summary[f'{name}_{t}t_over_1t_rep_median']:.2f}")
        if "pair" in rr:
            pr = _rep_median(rr["pair"], rr["ours_1t"])
            summary[f"{name}_pair_over_1t_rep_median"] = pr
            rep.append(f"two concurrent 1t runs/1t {pr:.2f}")
        print("    median of the ratios within each repetition: " + ", ".join(rep))
        for t in threads[1:]:
            tm = _timing_medians(rr[f"ours_{t}t"])
            summary[f"{name}_{t}t_thread_timing"] = tm
            if tm["serial_over_parallel_cycle"] is not None:
                print(f"    {t} threads in process (medians; cycle gain = {t} / (ranges' "
                      f"time / serial cycle x wait x hand-over)): " + ", ".join(
                          f"{label} {tm[key]:.3f}" for key, label in TIMING))
    if "W1" in res and "W2" in res:
        for who in ["ours_1t"] + (["lammps"] if lmp else []):
            m1 = res["W1"]["median_particle_steps_per_s"][who]
            m2 = res["W2"]["median_particle_steps_per_s"][who]
            summary[f"W1_to_W2_time_per_particle_step_{who}"] = m1 / m2
            rep = _rep_median(res["W1"]["runs"][who], res["W2"]["runs"][who])
            summary[f"W1_to_W2_time_per_particle_step_{who}_rep_median"] = rep
            print(f"  W1 -> W2 time per particle-step, {who}: x{m1 / m2:.3f} "
                  f"({100 * (m1 / m2 - 1):+.1f} %; median within each repetition "
                  f"{100 * (rep - 1):+.1f} %)")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"workloads": res, "summary": summary, "reps": a.reps,
                       "threads": threads, "cpus": os.cpu_count(), "loadavg_start": load0,
                       "loadavg_end": load},
                      f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
