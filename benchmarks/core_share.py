"""Usage: python benchmarks/core_share.py [STEPS_SHORT] [ROUNDS]

What lending a run's idle core gains (share_idle_cores, soilimpact.stages.cores; RUNS.md
run AS). Two jobs, as Snakemake runs them on a 2-core machine: two processes of one thread
each, both on W2 (the 9 x W1 lattice, benchmarks/workloads), the second three times as
long as the first. Without the share the long job finishes its last two thirds on one
core beside an idle one; with it, it takes the idle core once the short job has ended.
Each round runs both settings, the order alternating; the wall time of a pair is from the
start of both to the end of the last. Prints each round and the ratio of the medians
(off / on); the two long jobs' final states are compared bit for bit.
"""
import hashlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def worker(steps, share_dir):
    """One job: W2 for `steps` cycles on one thread of its own, the run's idle cores lent
    when share_dir is given. Prints its wall time and a digest of its final state."""
    os.environ["SOILIMPACT_THREADS"] = "1"
    from soilimpact import bench
    from soilimpact.stages.cores import core_share_spec, share_idle_cores

    pos, rad = bench.load_packing(bench.workload_path("W2"))
    model = bench.workload_model(pos, rad, bench.WORKLOADS["W2"]["box_m"])
    sim = bench.workload_simulation(model, threads=None)     # threads: the policy's
    sim.sort_balls()
    for threads in (2, 1):                          # both kernels loaded before the clock
        sim.set_threads(threads)                    # starts (the same bits either way)
        sim.cycle(10)
    spec = core_share_spec(share_dir, 2) if share_dir else ""
    t0 = time.perf_counter()
    with share_idle_cores(1, spec):
        sim.run(steps, check_every=100)
    wall = time.perf_counter() - t0
    digest = hashlib.sha256(model.pos_m.tobytes() + model.vel_m_s.tobytes()).hexdigest()
    print(json.dumps({"wall_s": wall, "threads_end": sim.threads, "digest": digest}))


def pair(short, share):
    with tempfile.TemporaryDirectory() as d:
        args = [d if share else ""]
        t0 = time.perf_counter()
        procs = [subprocess.Popen([sys.executable, __file__, "--worker", str(n), *args],
                                  stdout=subprocess.PIPE, text=True)
                 for n in (short, 3 * short)]
        res = [json.loads(p.communicate()[0].strip().splitlines()[-1]) for p in procs]
        return time.perf_counter() - t0, res


def main(argv):
    short = int(argv[0]) if argv else 3000
    rounds = int(argv[1]) if len(argv) > 1 else 3
    walls = {False: [], True: []}
    digests = set()
    for r in range(rounds):
        for share in ((False, True) if r % 2 == 0 else (True, False)):
            wall, res = pair(short, share)
            walls[share].append(wall)
            digests.add(res[1]["digest"])
            print(f"round {r} share {'on ' if share else 'off'}: pair {wall:.1f} s, "
                  f"short {res[0]['wall_s']:.1f} s, long {res[1]['wall_s']:.1f} s "
                  f"(ends on {res[1]['threads_end']} threads)", flush=True)
    off, on = statistics.median(walls[False]), statistics.median(walls[True])
    print(f"median pair wall: off {off:.1f} s, on {on:.1f} s, off/on {off / on:.2f}; "
          f"long job's final state {'identical' if len(digests) == 1 else 'DIFFERS'} "
          f"in all {2 * rounds} runs")


if __name__ == "__main__":
    if sys.argv[1:2] == ["--worker"]:
        worker(int(sys.argv[2]), sys.argv[3] if len(sys.argv) > 3 else "")
    else:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))
        main(sys.argv[1:])
