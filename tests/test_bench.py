"""The benchmark entry point and the engine's determinism across thread counts.

- ``python -m soilimpact.bench`` runs a reduced workload (500 balls, 200 steps) and prints
  one JSON line with the documented keys (no speed is asserted); ``benchmarks/run_w.py``
  runs at reduced size and reports the two-thread ratio and its in-process split
  (``Simulation.thread_timing``, whose bookkeeping is checked on its own).
- Trajectories are bit-identical (np.array_equal) for 1, 2 and 3 threads, and equal to
  the plain reference loop (``engine.advance``) the fast kernels replace: on the workload
  law, and on a system with every branch of the law (bonds, dashpots, a moving disc and a
  cylinder wall, a clump, a fixed ball, local damping, the deformability stiffness); and
  with the balls in shuffled order, where about half the pairs cross the threads' ranges.
- The vectorized form of the law (``batches.law_batch``) gives the bits of
  ``contact.linear_cbond``.
"""
import json
import math
import os
import subprocess
import sys

import numba
import numpy as np
import pytest
from numba import njit

from soilimpact import bench
from soilimpact.dem import ContactParams, Model, Simulation, intrinsics, parallel, serial
from soilimpact.dem.batches import (
    F_CN,
    F_CS,
    F_FR,
    F_KN,
    F_KS,
    F_NX,
    F_NY,
    F_NZ,
    F_OV,
    F_SX,
    F_SY,
    F_SZ,
    F_VX,
    F_VY,
    F_VZ,
    KB,
    KS,
    NF,
    O_BOND,
    O_FLAG,
    O_FN,
    O_FX,
    O_FY,
    O_FZ,
    O_SLIP,
    O_SX,
    O_SY,
    O_SZ,
    law_batch,
)
from soilimpact.dem.clump import mass_properties_voxel
from soilimpact.dem.contact import linear_cbond
from soilimpact.dem.contact_lists import BALL_BLOCK, PF_CAP, PF_MARGIN

W1 = os.path.join(bench.workload_dir(), bench.WORKLOADS["W1"]["packing"])   # in the repository
SRC = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "src")
pytestmark = pytest.mark.bench
KEYS = {"particle_steps_per_s", "n_balls", "steps", "threads", "wall_s", "compile_s",
        "mean_coordination"}


def _packing(tmp_path, n=500):
    """The first n balls of W1 (benchmarks/workloads/w1_packing.txt, in the repository)."""
    assert os.path.isfile(W1), f"the W1 workload is missing: {W1}"
    return W1, n


def _workload_sim(path, n, threads):
    pos, rad = bench.load_packing(path, n)
    return bench.workload_simulation(bench.workload_model(pos, rad, 0.02), threads)


def _state(sim):
    m = sim.model
    return [m.pos_m, m.vel_m_s, m.angvel_rad_s, m.force_N, m.torque_N_m, m.pair_shear_N,
            m.pair_fn_N, m.pair_bonded, m.wshear_N, m.wforce_N, m.wpoint_m, m.bpos_m,
            m.bquat, m.bangmom_kg_m2_s, sim.fmag]


def _assert_same(a, b):
    for x, y in zip(_state(a), _state(b)):
        assert x.shape == y.shape and np.array_equal(x, y)


def test_bench_cli_prints_one_json_line(tmp_path):
    path, n = _packing(tmp_path)
    env = dict(os.environ)
    env["PYTHONPATH"] = SRC + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    out = subprocess.run([sys.executable, "-m", "soilimpact.bench", "--packing", path,
                          "--steps", "200", "--threads", "1", "--n-max", str(n)],
                         env=env, capture_output=True, text=True, check=True).stdout
    lines = [ln for ln in out.splitlines() if ln.strip()]
    assert len(lines) == 1
    res = json.loads(lines[0])
    assert KEYS <= set(res)
    assert res["n_balls"] == n and res["steps"] == 200 and res["threads"] == 1
    assert res["wall_s"] > 0 and res["compile_s"] >= 0 and res["particle_steps_per_s"] > 0
    assert 0.0 <= res["mean_coordination"] < 13.0


def test_bench_cli_finds_the_workloads_in_the_repository():
    """The workloads travel with the repository (benchmarks/workloads/: both packings, the
    LAMMPS input and its converter), and ``--workload W1`` runs W1 from there."""
    for name, n_balls in (("W1", 5225), ("W2", 47025)):
        path = bench.workload_path(name)
        with open(path) as f:
            assert sum(1 for ln in f if ln.strip() and not ln.startswith("#")) == n_balls
    for extra in ("lammps_w.in", "packing_to_lammps.py", "README.md"):
        assert os.path.isfile(os.path.join(bench.workload_dir(), extra)), extra
    env = dict(os.environ)
    env.pop(bench.WORKLOAD_DIR_ENV, None)
    env["PYTHONPATH"] = SRC + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    out = subprocess.run([sys.executable, "-m", "soilimpact.bench", "--workload", "W1",
                          "--steps", "20", "--n-max", "200"],
                         env=env, capture_output=True, text=True, check=True).stdout
    res = json.loads(out.strip().splitlines()[-1])
    assert res["packing"] == "w1_packing.txt" and res["n_balls"] == 200 and res["steps"] == 20


@pytest.mark.slow
def test_run_w_reports_two_thread_ratio_and_its_split(tmp_path):
    """benchmarks/run_w.py at reduced size (W1, 300 steps, no LAMMPS, no pair): the
    2-thread ratio and the in-process split of the 2-thread runs, printed and in the JSON."""
    root = os.path.dirname(SRC)
    js = tmp_path / "w.json"
    out = subprocess.run([sys.executable, os.path.join(root, "benchmarks", "run_w.py"),
                          "--only", "W1", "--reps", "1", "--w1-steps", "300", "--no-lammps",
                          "--no-pair", "--json", str(js)],
                         capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "2t/1t" in out.stdout
    summary = json.loads(js.read_text())["summary"]
    assert summary["W1_2t_over_1t"] > 0
    split = summary["W1_2t_thread_timing"]
    assert set(split) == {"serial_over_parallel_cycle", "ranges_over_serial_cycle",
                          "slowest_over_mean_range", "cycle_over_slowest_range"}
    if intrinsics._X86:                              # (a time-stamp counter to read)
        assert all(v is not None and v > 0 for v in split.values())
        assert "in process:" in out.stdout


@pytest.mark.slow
def test_corun_splits_the_two_thread_gain(tmp_path):
    """benchmarks/corun.py at reduced size (500 balls, 20 cycles per stretch, 2 repetitions):
    every ratio measured in each repetition, D / C and D / B from their parts, and the
    second process gone afterwards."""
    if not sys.platform.startswith("linux") or len(os.sched_getaffinity(0)) < 2:
        pytest.skip("corun.py needs Linux and two CPUs")
    path, n = _packing(tmp_path)
    root = os.path.dirname(SRC)
    js = tmp_path / "c.json"
    out = subprocess.run([sys.executable, os.path.join(root, "benchmarks", "corun.py"),
                          "--packing", path, "--n-max", str(n), "--cycles", "20", "--reps",
                          "2", "--json", str(js)], capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-2000:]
    res = json.loads(js.read_text())
    runs = res["runs"]
    assert set(runs) == {"second_cpu_alone", "two_processes", "two_simulations_two_threads",
                         "one_simulation_two_threads", "one_simulation_two_pinned_threads",
                         "d_over_c", "d_over_b"}
    assert all(len(v) == 2 and all(math.isfinite(x) and x > 0 for x in v) for v in runs.values())
    for d, c, r in zip(runs["one_simulation_two_threads"], runs["two_simulations_two_threads"],
                       runs["d_over_c"]):
        assert r == pytest.approx(d / c)
    for d, b, r in zip(runs["one_simulation_two_threads"], runs["two_processes"],
                       runs["d_over_b"]):
        assert r == pytest.approx(d / b)
    assert "D / C" in out.stdout and "two processes" in out.stdout and "second CPU" in out.stdout
    left = subprocess.run(["pgrep", "-f", "corun.py --second-process --packing " + path],
                          capture_output=True, text=True).stdout.split()
    assert not left, "corun.py left its second process running"


def test_kernels_release_the_gil_for_separate_simulations(tmp_path, monkeypatch):
    """The cycle kernels release the GIL, so separate simulations can run on separate
    Python threads (benchmarks/corun.py does); no clock is read and nothing depends on how
    long a call takes.

    - Both cycle kernels are compiled with numba's ``nogil`` flag.
    - Another Python thread counts its loop iterations while the kernels run, and a wrapper
      around ``serial.advance_serial`` reads that count just before and just after each
      call. The switch interval is set far beyond the test's length, so CPython never takes
      the GIL from a thread that holds it: with a kernel that held the GIL the count could
      not change between the two reads of any call. With the GIL released the other thread
      runs during the call. The calls grow four-fold until one of them shows the other
      thread's progress; a kernel that held the GIL fails after the last.
    - Two simulations stepped on two threads at once end as each does alone (bits)."""
    import sys
    import threading
    for kernel in (serial.advance_serial, parallel.advance_parallel):
        assert kernel.targetoptions.get("nogil") is True, kernel
    path, n = _packing(tmp_path, 300)
    sim = _workload_sim(path, n, 1)
    sim.sort_balls()
    sim.cycle(20)                                 # compiled (and loaded from the cache)
    count = [0]
    stop = threading.Event()

    def counter():                                # the other thread: counts, and sleeps
        while not stop.is_set():                  # (which lets the GIL go) between counts
            count[0] += 1
            stop.wait(1e-4)
    progress = []                                 # the other thread's count over each call
    real = serial.advance_serial

    def wrapped(*args):
        before = count[0]
        res = real(*args)
        progress.append(count[0] - before)
        return res
    monkeypatch.setattr(serial, "advance_serial", wrapped)
    interval = sys.getswitchinterval()
    th = threading.Thread(target=counter, daemon=True)
    try:
        sys.setswitchinterval(1000.0)             # no forced hand-over of the GIL
        th.start()
        for cycles in (2000, 8000, 32000, 128000):
            sim.cycle(cycles)
            if max(progress, default=0) > 0:
                break
    finally:
        stop.set()
        sys.setswitchinterval(interval)
        th.join()
    assert progress, "the cycles did not go through serial.advance_serial"
    assert max(progress) > 0, ("no other Python thread ran during any kernel call: the "
                               f"kernels hold the GIL ({len(progress)} calls)")
    monkeypatch.undo()

    alone = [_workload_sim(path, n, 1) for _ in range(2)]
    together = [_workload_sim(path, n, 1) for _ in range(2)]
    for s in alone + together:
        s.sort_balls()
    alone[0].cycle(200)
    alone[1].cycle(150)
    th = [threading.Thread(target=s.cycle, args=(k,)) for s, k in zip(together, (200, 150))]
    for t in th:
        t.start()
    for t in th:
        t.join()
    _assert_same(alone[0], together[0])
    _assert_same(alone[1], together[1])
    assert not np.array_equal(together[0].model.pos_m, together[1].model.pos_m)


@pytest.mark.slow
def test_workload_trajectory_is_bit_identical_for_1_2_3_threads_and_the_reference(tmp_path):
    path, n = _packing(tmp_path)
    runs = []
    for threads, reference in ((1, True), (1, False), (2, False), (3, False)):
        sim = _workload_sim(path, n, threads)
        sim.cycle(150, reference=reference)
        sim.cycle(50, reference=reference)            # histories carried across calls
        runs.append(sim)
    for other in runs[1:]:
        _assert_same(runs[0], other)
    # the energy sums are associated per block in the kernels, identically for any count
    for other in runs[2:]:
        assert np.array_equal(runs[1].energy, other.energy)
    np.testing.assert_allclose(runs[1].energy, runs[0].energy, rtol=1e-9, atol=1e-18)


@pytest.mark.slow
def test_many_cross_pairs_keep_the_bits(tmp_path):
    """Balls in shuffled order: about half the pairs straddle the threads' ranges (their
    law is computed by the thread of their second ball, ``sweep.cross_group``, before
    its range); the bits stay those of one thread and of the reference loop."""
    path, n = _packing(tmp_path)
    pos, rad = bench.load_packing(path, n)
    perm = np.random.default_rng(11).permutation(n)
    shuffled = tmp_path / "shuffled.txt"
    np.savetxt(shuffled, np.column_stack([pos[perm], rad[perm]]), header="x y z r")
    runs = []
    for threads, reference in ((1, True), (1, False), (2, False), (3, False)):
        sim = _workload_sim(str(shuffled), n, threads)
        sim.cycle(60, reference=reference)
        sim.cycle(40, reference=reference)
        runs.append(sim)
        if threads == 2:
            k = sim._k
            bounds = parallel.thread_bounds(k["iptr"], k["bw_ptr"], n, 2)
            assert parallel.cross_pairs(k["pi"], k["pj"], bounds).shape[0] > 0.3 * k["pi"].shape[0]
    for other in runs[1:]:
        _assert_same(runs[0], other)
    for other in runs[2:]:
        assert np.array_equal(runs[1].energy, other.energy)


@pytest.mark.slow
def test_windows_finish_with_every_range_on_one_numba_thread(tmp_path, monkeypatch):
    """Two ranges, one numba thread: both prange iterations of a window run one after the
    other on the same thread. The first then takes every range and cross group itself
    (nothing waits for a thread that never comes), and the bits are those of one thread."""
    path, n = _packing(tmp_path)
    ref = _workload_sim(path, n, 1)
    ref.cycle(150)
    monkeypatch.setattr(numba.config, "NUMBA_NUM_THREADS", 1)
    sim = _workload_sim(path, n, 2)
    sim.rebalance_every = 8
    sim.cycle(100)
    sim.cycle(50)
    assert numba.get_num_threads() == 1
    assert sim.n_serial_cycles < 150                    # windows ran "in parallel"
    _assert_same(ref, sim)
    assert np.array_equal(ref.energy, sim.energy)


def test_atomic_intrinsics_of_the_threads_hand_over():
    """The four shared-memory operations of parallel.window_parallel: a compare-and-swap
    stores only over the expected value, an add returns the value before it."""
    @njit
    def use(a):
        first = intrinsics.atomic_cas(a, 0, 0, 5)
        second = intrinsics.atomic_cas(a, 0, 0, 7)       # a[0] is 5, not 0: no store
        old = intrinsics.atomic_add(a, 8, 3)
        intrinsics.atomic_store(a, 16, 9)
        intrinsics.cpu_relax()
        return (first, second, old, intrinsics.atomic_load(a, 16), parallel.claim(a, 24, 2),
                parallel.claim(a, 24, 2))

    a = np.zeros(parallel.ctl_size(2), np.int64)
    assert use(a) == (True, False, 0, 9, True, False)
    assert a[0] == 5 and a[8] == 3 and a[16] == 9 and a[24] == 2


def _rich_system(threads):
    """Bonds, dashpots (dp_mode 3), deformability stiffness, a clump, a fixed ball, local
    damping, a plane, a cylinder and a moving disc impactor (wall rebuilds)."""
    rng = np.random.default_rng(3)
    m = Model()
    nx, ny, nz = 7, 7, 9
    r0 = 1e-3
    g = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"),
                 -1).reshape(-1, 3)
    pos = (g - (nx - 1) / 2) * 1.98 * r0 * np.array([1, 1, 0]) + np.array([0, 0, 1.0])
    pos[:, 2] = r0 + g[:, 2] * 1.98 * r0
    pos += rng.normal(0, 2e-5, pos.shape)
    rad = r0 * rng.uniform(0.97, 1.03, len(pos))
    m.add_balls(pos, rad, density_kg_m3=2600.0)
    m.fixed[0] = 1
    top = pos[:, 2].max() + 2 * r0
    peb = np.array([[0, 0, top], [1.6e-3, 0, top], [0.8e-3, 1.4e-3, top]])
    mass, centre, tensor, _ = mass_properties_voxel(peb, 1e-3, 2e-4, density_kg_m3=2600.0)
    m.add_clump(peb, 1e-3, mass, centre, tensor)
    m.add_plane((0, 0, 0), (0, 0, 1), fric=0.4)
    m.add_cylinder((0, 0, 0), (0, 0, 1), 9.45e-3, (0.0, 0.05), fric=0.3)
    m.add_disc((0, 0, top + 1.3e-3), (0, 0, -1), 4e-3, velocity_m_s=(0, 0, -3.0), fric=0.2)
    p = ContactParams(emod_Pa=1e8, ks_over_kn=0.7, fric=0.35, dp_nratio=0.3, dp_sratio=0.2,
                      dp_mode=3, cb_tenf_N=0.5, cb_shearf_N=0.4, shear_limited=True)
    sim = Simulation(m, p, gravity_m_s2=(0, 0, -9.81), local_damping=0.1, dt_s=2e-7,
                     skin_m=1e-4, threads=threads)
    sim.install_bonds(gap_m=2e-5)
    return sim


@pytest.mark.slow
def test_rich_system_is_bit_identical_for_1_2_3_threads_and_the_reference():
    runs = []
    for threads, reference in ((1, True), (1, False), (2, False), (3, False)):
        sim = _rich_system(threads)
        for _ in range(4):
            sim.cycle(150, reference=reference)
        runs.append(sim)
    assert runs[0].model.pair_bonded.sum() > 0           # bonds survived to the end ...
    assert runs[1].n_wall_rebuilds > 1                   # ... the disc moved past its reach
    for other in runs[1:]:
        _assert_same(runs[0], other)
        assert other.n_rebuilds == runs[0].n_rebuilds
    for other in runs[2:]:
        assert np.array_equal(runs[1].energy, other.energy)


@njit
def _cbond_lanes(buf, n, dp_mode, dt):
    out = np.empty((n, 9))
    for k in range(n):
        r = linear_cbond(buf[F_NX * KS + k], buf[F_NY * KS + k],
                         buf[F_NZ * KS + k], buf[F_OV * KS + k],
                         buf[F_VX * KS + k], buf[F_VY * KS + k],
                         buf[F_VZ * KS + k], buf[F_SX * KS + k],
                         buf[F_SY * KS + k], buf[F_SZ * KS + k], 0,
                         buf[F_KN * KS + k], buf[F_KS * KS + k],
                         buf[F_CN * KS + k], buf[F_CS * KS + k],
                         buf[F_FR * KS + k], dp_mode, (0.0, 0.0, True), dt)
        fn, fsx, fsy, fsz, fdn, fdx, fdy, fdz = r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7]
        nx, ny, nz = buf[F_NX * KS + k], buf[F_NY * KS + k], buf[F_NZ * KS + k]
        out[k, 0] = (fn + fdn) * nx + fsx + fdx
        out[k, 1] = (fn + fdn) * ny + fsy + fdy
        out[k, 2] = (fn + fdn) * nz + fsz + fdz
        out[k, 3] = fsx
        out[k, 4] = fsy
        out[k, 5] = fsz
        out[k, 6] = fn
        out[k, 7] = r[9]
        out[k, 8] = r[10]
    return out


@pytest.mark.parametrize("dp_mode", [0, 1, 2, 3])
def test_vectorized_law_gives_the_bits_of_linear_cbond(dp_mode):
    """batches.law_batch (compiled, vectorized) against contact.linear_cbond, lane by lane:
    sliding and sticking, zero and turned shear histories, every dashpot mode."""
    rng = np.random.default_rng(11 + dp_mode)
    n = KB
    for _ in range(50):
        buf = np.zeros(NF * KS)
        def f(field, buf=buf):
            return buf[field * KS:field * KS + n]
        nrm = rng.normal(size=(3, n))
        nrm /= np.linalg.norm(nrm, axis=0)
        f(F_NX)[:], f(F_NY)[:], f(F_NZ)[:] = nrm
        f(F_OV)[:] = rng.uniform(1e-8, 1e-5, n)
        for fld in (F_VX, F_VY, F_VZ):
            f(fld)[:] = rng.normal(size=n) * rng.choice([0.0, 1e-4, 1e-1], n)
        scale = rng.choice([0.0, 1e-3, 1.0], n)
        for fld in (F_SX, F_SY, F_SZ):
            f(fld)[:] = rng.normal(size=n) * scale
        f(F_KN)[:] = rng.uniform(1e4, 1e6, n)
        f(F_KS)[:] = rng.uniform(1e4, 1e6, n)
        f(F_CN)[:] = rng.uniform(0, 5, n)
        f(F_CS)[:] = rng.choice([0.0, 1.0], n) * rng.uniform(0, 5, n)
        f(F_FR)[:] = rng.choice([0.0, 0.3, 0.5], n)
        want = _cbond_lanes(buf, n, dp_mode, 1e-6)
        law_batch(n, buf, dp_mode, 1e-6)
        got = np.stack([f(O_FX), f(O_FY), f(O_FZ), f(O_SX), f(O_SY),
                        f(O_SZ), f(O_FN), f(O_SLIP), f(O_BOND)], axis=1)
        assert np.array_equal(got.view(np.int64), want.view(np.int64))
        assert not f(O_FLAG).any()
        assert (want[:, 7] > 0).any() and (want[:, 7] == 0).any()   # slips and sticks


@pytest.mark.slow
def test_threads_schedule_serial_windows_and_recuts_keep_the_bits(tmp_path):
    """advance_parallel's schedule (ranges re-cut from their measured times, serial windows
    when the threads are slow) changes who computes what, never the bits."""
    path, n = _packing(tmp_path)
    ref = _workload_sim(path, n, 1)
    ref.cycle(200)
    for threads, every in ((2, 4), (3, 5), (2, 0)):
        sim = _workload_sim(path, n, threads)
        sim.rebalance_every = every
        sim.cycle(120)
        sim.cycle(80)
        _assert_same(ref, sim)
        assert np.array_equal(ref.energy, sim.energy)
        if every:
            assert sim.n_serial_cycles > 0          # the first serial window, at least
        else:
            assert sim.n_serial_cycles == 0 and sim.n_rebalances == 0


@pytest.mark.slow
def test_thread_timing_accounts_for_every_threaded_cycle(tmp_path):
    """Simulation.thread_timing: every cycle of the threaded calls is counted once, as
    parallel or serial (the serial ones are n_serial_cycles), over several calls; its
    ratios split the threads' gain on a cycle exactly (gain = T / (ranges' time x wait x
    hand-over), T ranges in every parallel cycle). A one-thread run has none."""
    path, n = _packing(tmp_path)
    one = _workload_sim(path, n, 1)
    one.cycle(50)
    assert one.thread_timing()["parallel_cycles"] == 0
    assert one.thread_timing()["serial_over_parallel_cycle"] is None
    for threads in (2, 3):
        sim = _workload_sim(path, n, threads)
        sim.rebalance_every = 4
        sim.cycle(70)
        sim.cycle(60)
        tt = sim.thread_timing()
        assert tt["parallel_cycles"] + tt["serial_cycles"] == 130
        assert tt["serial_cycles"] == sim.n_serial_cycles > 0
        assert tt["parallel_cycles"] > 0
        if intrinsics._X86:                         # (a time-stamp counter to read)
            assert tt["slowest_over_mean_range"] >= 1.0
            assert tt["cycle_over_slowest_range"] >= 1.0
            assert tt["ranges_over_serial_cycle"] > 0.0
            split = threads / (tt["ranges_over_serial_cycle"] * tt["slowest_over_mean_range"]
                               * tt["cycle_over_slowest_range"])
            assert split == pytest.approx(tt["serial_over_parallel_cycle"], rel=1e-9)


def test_progress_lines_of_a_threaded_run_say_what_the_threads_gain(tmp_path, caplog):
    """Simulation.run's progress lines: step, rate and ETA always; with threads, also the
    cycle gain and its split (thread_timing), once serial cycles have been probed."""
    path, n = _packing(tmp_path)
    for threads in (1, 2):
        sim = _workload_sim(path, n, threads)
        sim.rebalance_every = 4
        caplog.clear()
        with caplog.at_level("INFO", logger="soilimpact.dem"):
            sim.run(120, check_every=40, progress=0.0, label="probe")
        lines = [r.getMessage() for r in caplog.records if r.getMessage().startswith("probe:")]
        assert len(lines) == 3 and all("ETA" in ln for ln in lines)
        if threads == 1:
            assert not any("cycle gain" in ln for ln in lines)
        elif intrinsics._X86:
            assert "2 threads: cycle gain" in lines[-1] and "hand-over" in lines[-1]


def test_rebalance_moves_work_off_the_slow_range():
    rng = np.random.default_rng(0)
    nb = 40 * BALL_BLOCK + 17
    iptr = np.concatenate([[0], np.cumsum(rng.integers(2, 5, nb))]).astype(np.int64)
    bw_ptr = np.concatenate([[0], np.cumsum(rng.integers(0, 2, nb))]).astype(np.int64)
    for nt in (2, 3):
        bounds = parallel.thread_bounds(iptr, bw_ptr, nb, nt)
        for _ in range(10):
            tcyc = np.zeros((8, nt), np.int64)
            for t in range(nt):
                lo, hi = bounds[t], bounds[t + 1]
                work = 2 * (iptr[hi] - iptr[lo]) + (hi - lo) + 3 * (bw_ptr[hi] - bw_ptr[lo])
                tcyc[:, t] = work * (3 if t == 1 else 1)     # range 1's thread is 3x slower
            changed, new = parallel.rebalance(bounds, tcyc, iptr, bw_ptr, nb)
            assert new[0] == 0 and new[-1] == nb and np.all(np.diff(new) > 0)
            assert np.all(new[1:-1] % BALL_BLOCK == 0)
            bounds = new
        share = np.diff(bounds) / nb
        assert share[1] < 0.8 / nt                          # range 1 got less than others
    zero = np.zeros((8, 2), np.int64)                       # no counter: keep the cut
    b2 = parallel.thread_bounds(iptr, bw_ptr, nb, 2)
    changed, new = parallel.rebalance(b2, zero, iptr, bw_ptr, nb)
    assert not changed and np.array_equal(new, b2)


def test_prefetch_reach_of_each_block_follows_its_pairs():
    """nseg[:, 2] (how far ahead of its balls the sweep prefetches, ``classify``): per block
    of BALL_BLOCK balls, the largest j - i of its pairs up to PF_CAP, the larger of that
    and the next block's, plus PF_MARGIN. Checked on a lattice of 3,000 balls in shuffled
    order, whose pairs reach across the whole array (some beyond PF_CAP)."""
    n = 3000
    side = 15
    idx = np.arange(n)
    pos = np.stack([idx % side, (idx // side) % side, idx // side ** 2], axis=1) * 2.3e-3
    pos = pos + 1.3e-3 + np.random.default_rng(3).uniform(-5e-5, 5e-5, (n, 3))
    rad = np.full(n, 1.2e-3)
    perm = np.random.default_rng(4).permutation(n)
    sim = bench.workload_simulation(bench.workload_model(pos[perm], rad, 0.04), 1)
    sim.cycle(1)
    m = sim.model
    d = m.pair_j.astype(np.int64) - m.pair_i.astype(np.int64)
    assert d.max() > PF_CAP                       # the cap is exercised
    nblk = (n + BALL_BLOCK - 1) // BALL_BLOCK
    reach = np.zeros(nblk, np.int64)
    keep = d <= PF_CAP
    np.maximum.at(reach, m.pair_i[keep] // BALL_BLOCK, d[keep])
    expect = np.maximum(reach, np.append(reach[1:], 0)) + PF_MARGIN
    assert np.array_equal(sim._k["nseg"][:, 2], expect)
    # sorted in space, the reach shrinks to a few layers of balls
    sim.sort_balls()
    sim.cycle(1)
    assert sim._k["nseg"][:, 2].max() < expect.max()
