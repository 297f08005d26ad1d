"""The idle cores of a local run lent to its running DEM jobs (soilimpact.stages.cores), and
the engine's thread policy: a count changed mid-run changes no bit."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from test_bench import _assert_same, _rich_system

from soilimpact.dem import engine
from soilimpact.stages import cores
from soilimpact.stages.cores import CoreShare, core_share_spec, share_idle_cores


@pytest.fixture
def two_cpus(monkeypatch):
    """Two usable CPUs whatever the machine (the share caps its cores by them)."""
    monkeypatch.setattr(cores, "usable_cpus", lambda: 2)


def test_a_job_alone_borrows_the_idle_core_and_gives_it_back_to_a_new_job(tmp_path, two_cpus):
    a = CoreShare(tmp_path, cores=2, job_id="a")
    assert a.threads() == 2                           # alone: its core and the idle one
    b = CoreShare(tmp_path, cores=2, job_id="b")
    assert b.threads() == 1                           # a still holds the lent core ...
    assert a.threads() == 1                           # ... until its next poll
    assert b.threads() == 1 and a.threads() == 1      # two jobs, two cores: one each
    b.close()
    assert a.threads() == 2                           # b ended: a borrows again
    a.close()
    assert not list(tmp_path.glob("job-*.lock"))


def test_the_lent_threads_never_exceed_the_cores(tmp_path, monkeypatch):
    monkeypatch.setattr(cores, "usable_cpus", lambda: 4)
    a = CoreShare(tmp_path, cores=4, job_id="a")
    b = CoreShare(tmp_path, cores=4, job_id="b")
    c = CoreShare(tmp_path, cores=4, own_threads=2, job_id="c")   # a two-thread rule
    assert a.threads() + b.threads() + c.threads() == 4
    assert [a.threads(), b.threads(), c.threads()] == [1, 1, 2]    # nothing idle
    c.close()
    ta, tb = a.threads(), b.threads()                 # two idle cores for two jobs
    assert ta + tb == 4 and ta >= 1 and tb >= 1
    capped = CoreShare(tmp_path / "other", cores=4, max_threads=2, job_id="x")
    assert capped.threads() == 2                      # max_threads caps a lone job
    for s in (a, b, capped):
        s.close()


def test_a_killed_job_counts_no_core(tmp_path, two_cpus):
    a = CoreShare(tmp_path, cores=2, job_id="a")
    dead = tmp_path / f"job-{a.host}-dead-1.lock"      # its job was killed: nobody holds it
    dead.touch()
    assert a.threads() == 2 and dead.exists()         # a fresh file is left (it may be a
    old = dead.stat().st_mtime - 2 * cores.STALE_S    # job just starting), an old one goes
    os.utime(dead, (old, old))
    assert a.threads() == 2 and not dead.exists()
    a.close()


def test_a_job_that_ends_while_counted_is_not_re_created(tmp_path, two_cpus, monkeypatch):
    a = CoreShare(tmp_path, cores=2, job_id="a")
    gone = tmp_path / f"job-{a.host}-gone-1.lock"    # listed, then removed by its job
    monkeypatch.setattr(type(a.dir), "glob", lambda self, pattern: iter([gone, a._job_path]))
    assert a.threads() == 2 and not gone.exists()
    a.close()


def test_a_job_in_another_process_is_seen(tmp_path, two_cpus):
    """flock between processes: the child's job takes its core, ours gives the lent one back."""
    a = CoreShare(tmp_path, cores=2, job_id="a")
    assert a.threads() == 2
    code = ("import sys, time; from soilimpact.stages.cores import CoreShare; "
            f"s = CoreShare({str(tmp_path)!r}, 2, job_id='child'); print('up', flush=True); "
            "sys.stdin.readline(); s.close()")
    child = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "up"
        assert a.threads() == 1
    finally:
        child.communicate("\n", timeout=60)
    assert a.threads() == 2
    a.close()


def test_a_slurm_job_confined_to_one_cpu_lends_nothing(tmp_path, monkeypatch):
    monkeypatch.setattr(cores, "usable_cpus", lambda: 1)
    a = CoreShare(tmp_path, cores=8, job_id="a")       # the run's 8 cores, 1 of them here
    assert a.threads() == 1
    a.close()


def test_without_a_spec_nothing_is_shared(monkeypatch):
    monkeypatch.delenv(cores.CORE_SHARE_ENV, raising=False)
    with share_idle_cores(1) as share:
        assert share is None and engine._thread_policy[0] is None


@pytest.mark.slow
def test_threads_changed_by_the_policy_mid_run_change_no_bit(tmp_path, two_cpus, monkeypatch):
    """A simulation whose threads follow the policy, switching 1 -> 2 -> 1 -> 3 threads
    between calls of run(), ends bit-identical to one on one thread throughout."""
    monkeypatch.setattr(engine, "THREAD_POLL_S", 0.0)   # ask before every call of cycle()
    fixed = _rich_system(1)
    fixed.run(600, check_every=50)
    counts = iter([1, 2, 2, 1, 3, 2] * 10)
    used = []

    def policy():
        used.append(next(counts))
        return used[-1]

    switching = _rich_system(None)
    assert switching.threads_from_policy
    engine.set_thread_policy(policy)
    try:
        switching.run(600, check_every=50)
    finally:
        engine.set_thread_policy(None)
    assert {1, 2, 3} <= set(used)
    _assert_same(fixed, switching)
    assert np.array_equal(fixed.energy, switching.energy)


def test_the_share_reaches_the_simulations_of_a_job(tmp_path, two_cpus):
    spec = core_share_spec(tmp_path / "share", 2)
    assert json.loads(spec)["dir"] == os.path.abspath(tmp_path / "share")
    sim = _rich_system(None)
    with share_idle_cores(1, spec) as share:
        assert engine._thread_policy[0] == share.threads
        sim.run(20, check_every=10)
        assert sim.threads == 2                     # alone on two cores
    assert engine._thread_policy[0] is None
    assert not list((tmp_path / "share").glob("job-*.lock"))
