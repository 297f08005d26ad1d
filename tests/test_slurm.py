"""The reduced study on a real SLURM cluster, through Snakemake's SLURM executor.

A single-node cluster (Debian's slurm-wlm + munge) is started for this module only, with
its own ports, munge key and socket, state and logs in a fresh temporary directory, and
stopped by a finalizer even when a test fails. Its slurm.conf has to be the default
/etc/slurm/slurm.conf: the jobstep plugin drops ``SLURM_CONF`` (with every SLURM_*
variable) from the environment of the ``srun`` it starts inside each job, which then reads
only the default path. The test writes it and removes it afterwards, and is skipped when
a slurm.conf that is not its own is there already. On it:

- the tiny study of tests/test_workflow.py runs with ``--workflow-profile
  workflow/profiles/slurm`` and gives the same numbers as a local run (every HDF5 dataset
  and attribute, every JSON value and table, apart from wall-clock fields and the outdir);
- an impact job cancelled with ``scancel`` mid-run (the packing and the impacts asked
  for) makes that Snakemake run fail; the rerun (``--rerun-incomplete``) resumes it from
  its checkpoint and again gives the local run's numbers.

Skipped, with the reason, where the cluster cannot be had: not root, Linux only, slurm-wlm
or munge not installed (``.ci/run`` tries ``apt-get install slurm-wlm munge`` when it
can), the executor plugin missing, or the daemons not coming up.
"""
import json
import math
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml
from test_workflow import tiny_study

REPO = Path(__file__).resolve().parents[1]
PROFILE = REPO / "workflow" / "profiles" / "slurm"
PARTITION = "soilimpact"
DAEMONS = ("munged", "slurmctld", "slurmd")
CLIENTS = ("sbatch", "squeue", "scancel", "sinfo")
# /usr/sbin is not on every PATH
SEARCH_PATH = os.pathsep.join([os.environ.get("PATH", ""), "/usr/sbin", "/sbin"])
# the default location, the only one srun inside a job finds (see the module docstring)
SLURM_CONF = Path("/etc/slurm/slurm.conf")
CONF_MARK = "# written by soilimpact's tests/test_slurm.py, removed when it ends\n"


def which(name):
    return shutil.which(name, path=SEARCH_PATH)


def slurm_study(outdir):
    """The tiny study, with impacts long enough to be cancelled while they run: the free
    flight from 450 mm above the column is integrated (not skipped), ~5-9 s of wall time
    per impact, with a checkpoint every ~0.1 s. (From 150 mm an impact took ~2 s once the
    neighbour build got faster, and the cancel could arrive after the job had finished.)"""
    cfg = tiny_study(outdir)
    cfg["impact"].update(drop_gap_mm=450.0, free_flight_skip=False)
    cfg["dem"].update(checkpoint_interval_steps=10000, progress_interval_s=1.0)
    return cfg


# ------------------------------------------------------------------------ the cluster
def _skip_reason():
    if not sys.platform.startswith("linux"):
        return "a SLURM cluster needs Linux"
    if os.geteuid() != 0:
        return "starting slurmctld/slurmd/munged needs root"
    missing = [b for b in DAEMONS + CLIENTS if which(b) is None]
    if missing:
        return (f"SLURM is not installed ({', '.join(missing)} not found): "
                "`apt-get install -y slurm-wlm munge` (.ci/run tries it as root)")
    try:
        import snakemake_executor_plugin_slurm  # noqa: F401
    except ImportError:
        return "snakemake-executor-plugin-slurm is not installed (pip install -r environment.txt)"
    if SLURM_CONF.exists() and not SLURM_CONF.read_text(errors="replace").startswith(CONF_MARK):
        return f"{SLURM_CONF} exists and is not this test's: not overwriting a real cluster's"
    return None


def _free_ports(n):
    socks = [socket.socket() for _ in range(n)]
    try:
        for s in socks:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def _mem_mb():
    with open("/proc/meminfo") as fh:
        kb = int(next(line for line in fh if line.startswith("MemTotal")).split()[1])
    return max(1000, int(kb / 1024 * 0.8))


def _comm(pid):
    try:
        return Path(f"/proc/{pid}/comm").read_text().strip()
    except OSError:
        return None


class Cluster:
    """slurmctld + slurmd + munged on this machine, all state under ``root``."""

    def __init__(self, root):
        self.root = Path(root)
        self.conf = SLURM_CONF
        # the mark tells this cluster's processes (a job step left behind) from others
        self.env = dict(os.environ, SLURM_CONF=str(self.conf), PATH=SEARCH_PATH,
                        SOILIMPACT_TEST_CLUSTER=str(self.root))
        self.procs = {}             # daemon name -> Popen
        self.pidfiles = {"munged": self.root / "munged.pid",
                         "slurmctld": self.root / "slurmctld.pid",
                         "slurmd": self.root / "slurmd.pid"}

    def log(self, name):
        p = self.root / f"{name}.log"
        return p.read_text(errors="replace")[-3000:] if p.exists() else "(no log)"

    def start(self):
        r = self.root
        (r / "spool").mkdir()
        (r / "state").mkdir()
        key = r / "munge.key"                     # our own key: /etc/munge is not needed
        key.write_bytes(os.urandom(1024))
        key.chmod(0o600)
        sock = r / "munge.socket"
        self._spawn("munged", [which("munged"), "--foreground", "--force",
                               f"--socket={sock}", f"--key-file={key}",
                               f"--pid-file={self.pidfiles['munged']}",
                               f"--log-file={r / 'munged.log'}",
                               f"--seed-file={r / 'munged.seed'}"])
        self._wait(lambda: sock.exists(), 20, "munged did not create its socket")

        host = socket.gethostname().split(".")[0]
        ctld_port, slurmd_port = _free_ports(2)
        self.conf.parent.mkdir(parents=True, exist_ok=True)
        self.conf.write_text(CONF_MARK + f"""\
ClusterName=soilimpact-test
SlurmctldHost={host}
SlurmctldPort={ctld_port}
SlurmdPort={slurmd_port}
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket={sock}
StateSaveLocation={r / 'state'}
SlurmdSpoolDir={r / 'spool'}
SlurmctldLogFile={r / 'slurmctld.log'}
SlurmdLogFile={r / 'slurmd.log'}
SlurmctldPidFile={self.pidfiles['slurmctld']}
SlurmdPidFile={self.pidfiles['slurmd']}
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
ReturnToService=2
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MpiDefault=none
MailProg=/bin/true
KillWait=2
NodeName={host} CPUs={os.cpu_count()} RealMemory={_mem_mb()} State=UNKNOWN
PartitionName={PARTITION} Nodes=ALL Default=YES MaxTime=INFINITE State=UP
""")
        self._spawn("slurmctld", [which("slurmctld"), "-D", "-f", str(self.conf)])
        self._spawn("slurmd", [which("slurmd"), "-D", "-f", str(self.conf)])

        def idle():
            res = self.run(["sinfo", "-h", "-o", "%t"], check=False)
            return res.returncode == 0 and res.stdout.strip() == "idle"
        self._wait(idle, 60, "the node did not come up idle")

    def _spawn(self, name, cmd):
        out = open(self.root / f"{name}.stdout", "w")
        self.procs[name] = subprocess.Popen(cmd, env=self.env, stdout=out,
                                            stderr=subprocess.STDOUT, cwd=self.root,
                                            start_new_session=True)
        out.close()

    def _wait(self, ok, timeout, what):
        t = time.monotonic()
        while time.monotonic() - t < timeout:
            if ok():
                return
            for name, p in self.procs.items():
                if p.poll() is not None:
                    raise RuntimeError(f"{name} exited ({p.returncode}) while waiting: {what}\n"
                                       f"{self.log(name)}")
            time.sleep(0.5)
        raise RuntimeError(f"{what} within {timeout} s\n" +
                           "\n".join(f"--- {n}\n{self.log(n)}" for n in self.procs))

    def run(self, cmd, check=True):
        res = subprocess.run([which(cmd[0]) or cmd[0], *cmd[1:]], env=self.env,
                             capture_output=True, text=True, timeout=60)
        if check and res.returncode:
            raise AssertionError(f"{cmd} failed: {res.stderr}")
        return res

    def jobs(self):
        """[(job id, state, comment)] of the queue (the plugin's comment names the rule)."""
        res = self.run(["squeue", "-h", "-o", "%i|%T|%k"], check=False)
        return [tuple(line.split("|", 2)) for line in res.stdout.splitlines() if "|" in line]

    def stop(self):
        """Cancel every job, stop the daemons (slurmd, slurmctld, munged) by their pids (our
        Popen objects and their pid files), then any job step left behind."""
        if "slurmctld" in self.procs and self.procs["slurmctld"].poll() is None:
            try:
                self.run(["scancel", "--partition", PARTITION], check=False)
                t = time.monotonic()
                while self.jobs() and time.monotonic() - t < 15:
                    time.sleep(0.5)
            except Exception:                     # noqa: BLE001 -- stop the daemons anyway
                pass
        for name in ("slurmd", "slurmctld", "munged"):
            pids = set()
            if name in self.procs:
                pids.add(self.procs[name].pid)
            try:
                pids.add(int(self.pidfiles[name].read_text().split()[0]))
            except (OSError, ValueError, IndexError):
                pass
            for pid in pids:
                self._kill(pid, name)
        # slurmstepd of a job the daemons left running: only ours (they carry our mark)
        mark = f"SOILIMPACT_TEST_CLUSTER={self.root}".encode()
        for d in Path("/proc").iterdir():
            if d.name.isdigit() and _comm(d.name) == "slurmstepd":
                try:
                    if mark in (d / "environ").read_bytes().split(b"\0"):
                        self._kill(int(d.name), "slurmstepd")
                except OSError:
                    pass
        if self.conf.exists() and self.conf.read_text(errors="replace").startswith(CONF_MARK):
            self.conf.unlink()

    def _kill(self, pid, name):
        if _comm(pid) != name[:15]:
            return                                # gone, or a pid reused by something else
        try:
            os.kill(pid, signal.SIGTERM)
        except ProcessLookupError:
            return
        t = time.monotonic()
        while time.monotonic() - t < 10:
            p = self.procs.get(name)
            if p is not None and p.pid == pid:
                if p.poll() is not None:
                    return
            elif _comm(pid) is None:
                return
            time.sleep(0.2)
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        p = self.procs.get(name)
        if p is not None and p.pid == pid:
            p.wait(timeout=10)


@pytest.fixture(scope="module")
def cluster(request):
    reason = _skip_reason()
    if reason:
        pytest.skip(reason)
    # a short path: munge's unix socket lives there (sun_path is 108 bytes)
    c = Cluster(tempfile.mkdtemp(prefix="soilimpact-slurm-"))
    request.addfinalizer(lambda: shutil.rmtree(c.root, ignore_errors=True))
    request.addfinalizer(c.stop)
    try:
        c.start()
    except (RuntimeError, OSError) as err:
        pytest.skip(f"the single-node SLURM cluster did not start: {err}")
    return c


# ---------------------------------------------------------------------- the studies
def snakemake_cmd(cfgfile, *args):
    # --nolock: tests run side by side in one directory, and Snakemake's unlock removes
    # the whole lock folder under the other run's feet
    return [sys.executable, "-m", "snakemake", "-s", str(REPO / "Snakefile"), "-d", str(REPO),
            "--nolock", "--configfile", str(cfgfile), *args]


def slurm_args(c, logdir):
    """The profile, plus what this test cluster needs: its partition, squeue for job states
    (no accounting database) and quick polling."""
    return ["--workflow-profile", str(PROFILE), "--jobs", "4",
            "--default-resources", f"slurm_partition={PARTITION}",
            "--slurm-status-command", "squeue", "--slurm-logdir", str(logdir),
            "--slurm-init-seconds-before-status-checks", "1",
            "--seconds-between-status-checks", "1", "--latency-wait", "5"]


def run(cmd, env=None, check=True):
    t = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, env=env, timeout=900)
    wall = time.perf_counter() - t
    if check and res.returncode:
        raise AssertionError(f"{' '.join(cmd)} failed:\n{res.stdout[-4000:]}\n{res.stderr[-6000:]}")
    return res, wall


def write_config(root, name):
    cfg = slurm_study(root / name)
    f = root / f"{name}.yaml"
    f.write_text(yaml.safe_dump(cfg))
    return cfg, f


@pytest.fixture(scope="module")
def local_run(cluster, tmp_path_factory):
    """The reference: the same study with the local executor."""
    root = tmp_path_factory.mktemp("local")
    cfg, f = write_config(root, "out")
    _, wall = run(snakemake_cmd(f, "--cores", "2"))
    return Path(cfg["outdir"]), wall


# ------------------------------------------------------------- comparing the outputs
# also the byte hash of the column a calibration test read: the column file records its
# packing's wall time (attribute qa, wall_s), so its bytes differ from run to run while its
# contents, compared without wall-clock fields, do not
WALL_CLOCK = re.compile(r"(^|_)wall(_s)?$|time_utc|timestamp|hostname|^host$|^date$"
                        r"|^column_sha256$")


def _norm(x, outdir):
    """x with wall-clock fields dropped and the outdir replaced (JSON text parsed)."""
    if isinstance(x, bytes):
        x = x.decode()
    if isinstance(x, str):
        s = x.replace(str(outdir), "<outdir>")
        if s[:1] in "{[":
            try:
                return _norm(json.loads(s), outdir)
            except ValueError:
                pass
        return s
    if isinstance(x, dict):
        return {k: _norm(v, outdir) for k, v in x.items() if not WALL_CLOCK.search(k)}
    if isinstance(x, (list, tuple)):
        return [_norm(v, outdir) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    return x


def _h5(path, outdir):
    items = {}
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            attrs = {k: _norm(v, outdir) for k, v in obj.attrs.items() if not WALL_CLOCK.search(k)}
            data = obj[()] if isinstance(obj, h5py.Dataset) else None
            items[name] = (attrs, data)
        visit("/", f)
        f.visititems(visit)
    return items


def _same(a, b):
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b


def differences(out_a, out_b):
    """Files of the study that differ between two outdirs, with the first difference."""
    diffs = []
    files = sorted(p.relative_to(out_a) for p in out_a.rglob("*")
                   if p.is_file() and p.suffix in (".h5", ".json", ".csv", ".md", ".xdmf", ".txt")
                   and "logs" not in p.parts)
    assert files, f"no outputs under {out_a}"
    for rel in files:
        a, b = out_a / rel, out_b / rel
        if not b.is_file():
            diffs.append(f"{rel}: missing")
        elif rel.suffix == ".h5":
            ha, hb = _h5(a, out_a), _h5(b, out_b)
            if ha.keys() != hb.keys():
                diffs.append(f"{rel}: objects {sorted(ha.keys() ^ hb.keys())}")
                continue
            for name in ha:
                (aa, da), (ab, db) = ha[name], hb[name]
                if not _same(aa, ab):
                    keys = [k for k in aa.keys() | ab.keys() if not _same(aa.get(k), ab.get(k))]
                    diffs.append(f"{rel}:{name} attributes {keys}")
                if da is not None and not np.array_equal(
                        np.asarray(da), np.asarray(db), equal_nan=np.asarray(da).dtype.kind == "f"):
                    diffs.append(f"{rel}:{name} data")
        elif rel.suffix == ".json":
            ja = _norm(json.loads(a.read_text()), out_a)
            jb = _norm(json.loads(b.read_text()), out_b)
            if not _same(ja, jb):
                diffs.append(f"{rel}: {[k for k in ja if not _same(ja.get(k), jb.get(k))]}")
        else:
            if _norm(a.read_text(), out_a) != _norm(b.read_text(), out_b):
                diffs.append(f"{rel}: text")
    return diffs


def test_comparison_sees_a_changed_number(tmp_path):
    """The comparison itself: equal files pass, a changed dataset value does not."""
    a, b = tmp_path / "a", tmp_path / "b"
    for d, x in ((a, 1.0), (b, 1.0 + 1e-15)):
        d.mkdir()
        with h5py.File(d / "r.h5", "w") as f:
            f.attrs["column_file"] = str(d / "column.h5")
            f.create_dataset("x", data=[0.5, x])
        (d / "m.json").write_text(json.dumps({"v": 1.5, "wall_s": float(x), "out": str(d)}))
    assert differences(a, b) == ["r.h5:x data"]
    assert differences(a, a) == []


# ------------------------------------------------------------------------ the tests
@pytest.mark.slurm
@pytest.mark.workflow
@pytest.mark.slow
def test_study_on_slurm_equals_the_local_run(cluster, local_run, tmp_path_factory):
    local_out, local_wall = local_run
    root = tmp_path_factory.mktemp("slurm")
    cfg, f = write_config(root, "out")
    res, wall = run(snakemake_cmd(f, *slurm_args(cluster, root / "slurm_logs")),
                    env=cluster.env)
    # the jobs really went through SLURM (one sbatch per job), not a local fallback
    submitted = re.findall(r"has been submitted with SLURM jobid", res.stdout + res.stderr)
    assert len(submitted) >= 5, (res.stdout + res.stderr)[-3000:]
    assert differences(local_out, Path(cfg["outdir"])) == []
    print(f"\ntiny study wall time: local {local_wall:.1f} s, SLURM {wall:.1f} s")


def _impact_job(cluster, outdir, velocities):
    """(job id, v) of a job of the study's rule impact RUNNING with a checkpoint on disk,
    else None. The comment is matched whole: the plugin writes rule_<rule>_wildcards_<values>,
    and a replicate's impact_variant of the same velocity (rule_impact_variant_wildcards_
    rep1_<v>) runs beside it; matching it by its ending cancelled that job while the
    study's impact, whose checkpoint was looked at, went on to finish."""
    for jobid, state, comment in cluster.jobs():
        if state != "RUNNING":
            continue
        for v in velocities:
            if comment == f"rule_impact_wildcards_{v}" and \
                    (outdir / "impact" / f"v{v}" / "run.ckpt.h5").is_file():
                return jobid, v
    return None


@pytest.mark.slurm
@pytest.mark.workflow
@pytest.mark.slow
def test_a_cancelled_impact_resumes_on_rerun(cluster, local_run, tmp_path_factory):
    """Only the packing and the impacts are asked for (their metrics as targets): the rest
    of the study (compression tests, replicate, figures) adds nothing to what a cancel and
    a resume can break, and ran for minutes on every CI. Their outputs are compared with
    the local run of the whole study."""
    local_out, _ = local_run
    root = tmp_path_factory.mktemp("cancel")
    cfg, f = write_config(root, "out")
    out = Path(cfg["outdir"])
    vels = [f"{v:g}" for v in cfg["velocities_m_s"]]
    targets = [str(out / "impact" / f"v{v}" / "metrics.json") for v in vels]
    cmd = snakemake_cmd(f, *slurm_args(cluster, root / "slurm_logs"), *targets)
    log = open(root / "first.log", "w")
    # no retry: the cancelled job fails this run, as when a run is interrupted for good
    first = subprocess.Popen(cmd + ["--retries", "0"], cwd=REPO, env=cluster.env,
                             stdout=log, stderr=subprocess.STDOUT)
    try:
        found, t = None, time.monotonic()
        while found is None and first.poll() is None and time.monotonic() - t < 300:
            found = _impact_job(cluster, out, vels)
            time.sleep(0.2)
        assert found, f"no impact job seen running with a checkpoint:\n{cluster.jobs()}"
        jobid, v = found
        cluster.run(["scancel", jobid])
        rc = first.wait(timeout=300)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
        log.close()
    text = (root / "first.log").read_text()
    assert rc != 0, text[-3000:]
    assert not (out / "impact" / f"v{v}" / "metrics.json").exists()
    assert (out / "impact" / f"v{v}" / "run.ckpt.h5").is_file()     # survives the kill

    run(cmd + ["--rerun-incomplete"], env=cluster.env)
    impact_log = (out / "logs" / "impact" / f"v{v}.log").read_text()
    assert "resumed from checkpoint" in impact_log
    assert not (out / "impact" / f"v{v}" / "run.ckpt.h5").exists()  # removed when done
    produced = {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}
    for u in vels:
        assert {f"impact/v{u}/metrics.json", f"impact/v{u}/run.h5"} <= produced, sorted(produced)
    assert "packing/column.h5" in produced, sorted(produced)
    # every file this run made equals the local run's (which made them and the rest)
    assert differences(out, local_out) == []
