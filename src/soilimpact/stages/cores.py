"""The cores a local Snakemake run leaves idle, lent to its running DEM jobs.

Snakemake gives each job the threads its rule declares, fixed for the job's life: when the
study's last long job runs alone, the other core idles. A ``CoreShare`` lets the jobs of
one run on one machine see each other through lock files in one folder:

- ``job-<host>-<pid>-<t>.lock``: held (``flock``) by a running job for its whole life, ``t``
  its own threads (the rule's). A file nobody holds (its job was killed) does not count.
- ``extra-<host>-<k>.lock``, k = 0 .. cores - 1: a core lent to the job holding it.

Every few seconds (``dem.engine.THREAD_POLL_S``) a job counts the cores the running jobs
own, keeps the lent cores k below ``cores`` minus that count, gives back the others and
takes free ones up to ``max_threads``. Two jobs can never hold the same lent core, so
the threads never add up to more than ``cores``, except for the few seconds in which a job
that has just started waits for a borrower's next poll. The engine's results do not
depend on the thread count (``dem.engine``), so a run with lent cores ends bit-identical
to one without.

The count is capped by the CPUs the process may run on (``os.sched_getaffinity``): a
SLURM job confined to its allocation lends nothing to its neighbours on the node.
"""
import fcntl
import json
import logging
import os
import socket
import time
from contextlib import contextmanager
from pathlib import Path

from soilimpact.dem.engine import set_thread_policy

log = logging.getLogger("soilimpact.cores")

STALE_S = 60.0     # a job file nobody holds, older than this, is removed (its job is gone)


def usable_cpus():
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:              # not Linux
        return os.cpu_count() or 1


class CoreShare:
    """One job's share of the ``cores`` of its run (see the module docstring).

    directory: the run's folder of lock files (created); cores: the run's core budget
    (Snakemake's ``--cores``); own_threads: the job's own (its rule's threads); max_threads:
    at most this many in all (None: cores). job_id: a name unique among the running jobs
    (default: the process id)."""

    def __init__(self, directory, cores, own_threads=1, max_threads=None, job_id=None):
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.host = socket.gethostname().replace("-", "_")
        self.cores = max(1, min(int(cores), usable_cpus()))
        self.own = max(1, int(own_threads))
        self.max_threads = self.cores if max_threads is None else max(1, int(max_threads))
        job_id = os.getpid() if job_id is None else job_id
        self._job_path = self.dir / f"job-{self.host}-{job_id}-{self.own}.lock"
        self._job = open(self._job_path, "a")
        fcntl.flock(self._job, fcntl.LOCK_EX)
        self._lent = {}                 # k -> open file holding extra-<host>-<k>.lock

    def owned_cores(self):
        """Cores the running jobs of this host own (their files that someone holds)."""
        total = 0
        for path in self.dir.glob(f"job-{self.host}-*.lock"):
            if path == self._job_path:
                total += self.own
                continue
            try:
                with open(path) as f:               # read only: never re-creates one
                    try:
                        fcntl.flock(f, fcntl.LOCK_SH | fcntl.LOCK_NB)
                    except BlockingIOError:       # held: a running job
                        total += int(path.stem.rsplit("-", 1)[1])
                        continue
                    fcntl.flock(f, fcntl.LOCK_UN)
                if time.time() - path.stat().st_mtime > STALE_S:
                    path.unlink(missing_ok=True)
            except (OSError, ValueError):
                continue                          # gone meanwhile, or not one of ours
        return total

    def threads(self):
        """The threads for this job's next cycles: its own plus the cores it may borrow."""
        free = max(self.cores - self.owned_cores(), 0)
        for k in [k for k in self._lent if k >= free]:
            self._give_back(k)
        want = max(min(self.max_threads - self.own, free), 0)
        for k in range(free):
            if len(self._lent) >= want:
                break
            if k not in self._lent:
                self._borrow(k)
        return self.own + len(self._lent)

    def _borrow(self, k):
        f = open(self.dir / f"extra-{self.host}-{k}.lock", "a")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:                   # another job holds it
            f.close()
            return
        self._lent[k] = f

    def _give_back(self, k):
        f = self._lent.pop(k)
        fcntl.flock(f, fcntl.LOCK_UN)
        f.close()

    def close(self):
        for k in list(self._lent):
            self._give_back(k)
        if self._job is not None:
            self._job_path.unlink(missing_ok=True)
            fcntl.flock(self._job, fcntl.LOCK_UN)
            self._job.close()
            self._job = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


#: the environment variable through which a run tells its jobs where to share (JSON:
#: {"dir", "cores"}); unset: nothing is shared
CORE_SHARE_ENV = "SOILIMPACT_CORE_SHARE"


def core_share_spec(directory, cores):
    """The value of CORE_SHARE_ENV for a run of ``cores`` cores sharing in ``directory``."""
    return json.dumps({"dir": os.path.abspath(directory), "cores": int(cores)})


@contextmanager
def share_idle_cores(own_threads, spec=None):
    """For a workflow script: while the block runs, this job's simulations take the idle
    cores of its run (``dem.engine.set_thread_policy``). spec: ``core_share_spec``'s JSON
    (default: the environment's CORE_SHARE_ENV); none: nothing is shared."""
    spec = os.environ.get(CORE_SHARE_ENV) if spec is None else spec
    if not spec:
        yield None
        return
    spec = json.loads(spec)
    with CoreShare(spec["dir"], spec["cores"], own_threads) as share:
        log.info("idle cores shared: %d of this run's %d cores are this job's, the idle ones "
                 "lent to it as threads (%s)", share.own, share.cores, share.dir)
        set_thread_policy(share.threads)
        try:
            yield share
        finally:
            set_thread_policy(None)
