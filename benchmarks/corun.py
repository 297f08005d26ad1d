#!/usr/bin/env python3
"""What two threads gain on a workload, against what two copies of it gain, in one process.

    python benchmarks/corun.py [--packing W1] [--box-m 0.02] [--n-max N]
                               [--cycles 600] [--reps 50] [--json out.json]

Our two-thread gain on W1 moves between runs with the machine, and the ratio of a two-
thread run to a one-thread run seconds later carries that drift. This script interleaves,
in each repetition and within a few seconds, seven stretches of ``--cycles`` cycles of
the workload (the linear spring-dashpot law of ``python -m soilimpact.bench``):

  A  one simulation on one thread, pinned to the first CPU of this process's set;
  A' the same, pinned to the second CPU (the two vCPUs of a guest need not run at the
     same speed, and a two-thread cycle lasts as long as its slower range);
  B  the same simulation on the first CPU beside a second process running the workload on
     one thread on the second CPU (this script with ``--second-process``; resumed with
     SIGCONT for the stretch, stopped with SIGSTOP outside it), then B' the mirror image
     (our simulation on the second CPU, the second process moved to the first): two
     copies that share nothing, each CPU's speed measured by the same simulation;
  C  two separate simulations of the workload on two Python threads of this process
     (the kernels release the GIL): two copies in one process, sharing no array;
  D  one simulation on the engine's two threads (its ball ranges, one meeting per cycle);
  E  as D, the main thread pinned to the first CPU and the other threads to the second.

and prints the medians and quartiles over the repetitions of A/A' (the second CPU's speed
alone, per the first's), B = A/B + A/B' (two processes' summed speed, per one process
alone on the first CPU), C = 2A/C, D = A/D and E = A/E (each from stretches run seconds
apart), D/C (what the ranges and their meeting cost beyond running two copies in one
process at once) and D/B (what our two threads get of two processes' speed). Linux only
(CPU affinity, /proc); needs two CPUs in the process's affinity set.
"""
import argparse
import ctypes
import json
import os
import select
import signal
import statistics
import subprocess
import sys
import threading
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")    # (as run_w.py's processes)

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
SRC = os.path.join(ROOT, "src")
if SRC not in sys.path:
    sys.path.insert(0, SRC)
from soilimpact.bench import workload_dir  # noqa: E402  (no numba at import)

BENCH = workload_dir()      # benchmarks/workloads/, or $SOILIMPACT_BENCH_DIR

MEASURES = [("second_cpu_alone", "A' one thread on the second CPU / first"),
            ("two_processes", "B two processes, summed / one"),
            ("two_simulations_two_threads", "C two simulations on two threads / one"),
            ("one_simulation_two_threads", "D one simulation on two threads / one"),
            ("one_simulation_two_pinned_threads", "E as D, threads pinned / one"),
            ("d_over_c", "D / C"),
            ("d_over_b", "D / B")]


def _step_forever(packing, box_m, n_max):
    """The second process's work (``--second-process``): the workload on one thread, after
    its warm-up (compilation) says so on stdout, then cycles until killed."""
    from soilimpact import bench
    pos, rad = bench.load_packing(packing, n_max)
    sim = bench.workload_simulation(bench.workload_model(pos, rad, box_m), 1)
    sim.sort_balls()
    sim.cycle(20)
    print("stepping", flush=True)
    while True:
        sim.cycle(1000)


def _second_process(packing, box_m, n_max, cpu):
    """The workload on one thread in a process of its own pinned to cpu (corun moves it to
    the other CPU for B'), started and stepping (past its compilation), then stopped; it
    dies with this process."""
    env = dict(os.environ)
    env["PYTHONPATH"] = SRC + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    cmd = [sys.executable, os.path.abspath(__file__), "--second-process", "--packing", packing,
           "--box-m", str(box_m)]
    if n_max:
        cmd += ["--n-max", str(n_max)]
    libc = ctypes.CDLL(None, use_errno=True)

    def pre():
        os.sched_setaffinity(0, {cpu})
        libc.prctl(1, signal.SIGKILL)                  # PR_SET_PDEATHSIG: no orphan left
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            preexec_fn=pre, text=True)
    ready, _, _ = select.select([proc.stdout], [], [], 600.0)
    line = proc.stdout.readline() if ready else ""
    if line.strip() != "stepping":
        proc.kill()
        err = proc.communicate()[1]
        raise SystemExit("corun.py: the second process did not start stepping "
                         f"(in 600 s): {err[-2000:]}")
    proc.send_signal(signal.SIGSTOP)
    return proc


def _quartiles(v):
    if len(v) < 2:
        return v[0], v[0], v[0]
    q = statistics.quantiles(v, n=4)
    return q[0], statistics.median(v), q[2]


def corun(packing, box_m=0.02, n_max=None, cycles=600, reps=50, out=print):
    """The seven stretches, reps times; returns {measure: [value per repetition]}."""
    import numba

    from soilimpact import bench
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        raise SystemExit(f"corun.py: needs two CPUs in this process's affinity set, has {cpus}")
    if numba.config.NUMBA_NUM_THREADS < 2:
        raise SystemExit("corun.py: numba has fewer than two threads (NUMBA_NUM_THREADS)")
    cpu_a, cpu_b = cpus[0], cpus[1]
    pos, rad = bench.load_packing(packing, n_max)
    sims = []
    for _ in range(2):
        sim = bench.workload_simulation(bench.workload_model(pos, rad, box_m), 1)
        sim.sort_balls()
        sim.cycle(20)                                  # (compiled, lists built)
        sims.append(sim)
    numba.set_num_threads(2)
    sims[0].threads = 2
    sims[0].cycle(20)                                  # (the threads' kernels, their pool)
    sims[0].threads = 1
    main_tid = threading.get_native_id()
    all_cpus = set(cpus)
    hog = _second_process(packing, box_m, n_max, cpu_b)

    def timed(f):
        t0 = time.perf_counter()
        f()
        return time.perf_counter() - t0

    def two_simulations():
        th = [threading.Thread(target=s.cycle, args=(cycles,)) for s in sims]
        for t in th:
            t.start()
        for t in th:
            t.join()

    def pin(tid, cpuset):
        try:
            os.sched_setaffinity(tid, cpuset)
        except ProcessLookupError:                     # (a thread that just ended)
            pass

    def two_threads(pinned):
        sims[0].threads = 2
        try:
            if pinned:
                os.sched_setaffinity(main_tid, {cpu_a})
                for tid in os.listdir("/proc/self/task"):
                    if int(tid) != main_tid:
                        pin(int(tid), {cpu_b})
            return timed(lambda: sims[0].cycle(cycles))
        finally:
            sims[0].threads = 1
            for tid in os.listdir("/proc/self/task"):
                pin(int(tid), all_cpus)

    res = {k: [] for k, _ in MEASURES}
    try:
        for r in range(reps):
            os.sched_setaffinity(main_tid, {cpu_a})
            a = timed(lambda: sims[0].cycle(cycles))
            os.sched_setaffinity(main_tid, {cpu_b})
            a2 = timed(lambda: sims[0].cycle(cycles))
            beside = []
            for mine, other in ((cpu_a, cpu_b), (cpu_b, cpu_a)):
                os.sched_setaffinity(main_tid, {mine})
                os.sched_setaffinity(hog.pid, {other})
                hog.send_signal(signal.SIGCONT)
                time.sleep(0.03)
                beside.append(timed(lambda: sims[0].cycle(cycles)))
                hog.send_signal(signal.SIGSTOP)
            os.sched_setaffinity(main_tid, all_cpus)
            c = timed(two_simulations)
            d = two_threads(False)
            e = two_threads(True)
            ratio = {"second_cpu_alone": a / a2,
                     "two_processes": a / beside[0] + a / beside[1],
                     "two_simulations_two_threads": 2 * a / c,
                     "one_simulation_two_threads": a / d,
                     "one_simulation_two_pinned_threads": a / e}
            ours = ratio["one_simulation_two_threads"]
            ratio["d_over_c"] = ours / ratio["two_simulations_two_threads"]
            ratio["d_over_b"] = ours / ratio["two_processes"]
            for k in res:
                res[k].append(ratio[k])
            if out and (r + 1) % 10 == 0:
                med = statistics.median
                out(f"  {r + 1} repetitions: D {med(res['one_simulation_two_threads']):.3f}, "
                    f"C {statistics.median(res['two_simulations_two_threads']):.3f}, "
                    f"B {statistics.median(res['two_processes']):.3f}, "
                    f"A' {statistics.median(res['second_cpu_alone']):.3f}")
    finally:
        hog.kill()
        hog.wait()
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--packing", default=os.path.join(BENCH, "w1_packing.txt"),
                    help="x y z r table (metres); default W1 of benchmarks/workloads/")
    ap.add_argument("--box-m", type=float, default=0.02, help="side of the square box (m)")
    ap.add_argument("--n-max", type=int, default=None, help="use only the first N balls")
    ap.add_argument("--cycles", type=int, default=600, help="cycles per stretch")
    ap.add_argument("--reps", type=int, default=50)
    ap.add_argument("--json", default=None, help="write the ratios and their medians here")
    ap.add_argument("--second-process", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if not os.path.isfile(a.packing):
        raise SystemExit(f"corun.py: --packing: no file {a.packing}")
    if a.second_process:
        _step_forever(a.packing, a.box_m, a.n_max)
    if a.cycles < 1 or a.reps < 1:
        raise SystemExit("corun.py: --cycles and --reps must be at least 1")
    res = corun(a.packing, a.box_m, a.n_max, a.cycles, a.reps)
    summary = {}
    print(f"{os.path.basename(a.packing)}, {a.reps} repetitions of {a.cycles} cycles per stretch:")
    for key, label in MEASURES:
        q1, med, q3 = _quartiles(res[key])
        summary[key] = {"median": med, "q1": q1, "q3": q3}
        print(f"{label:42s} median {med:.3f} (quartiles {q1:.3f} - {q3:.3f})")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"packing": os.path.basename(a.packing), "n_max": a.n_max,
                       "cycles": a.cycles, "reps": a.reps, "runs": res,
                       "summary": summary}, f, indent=1)


if __name__ == "__main__":
    main()
