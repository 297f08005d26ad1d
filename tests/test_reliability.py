"""Reliability of the impact stage (issue 7): a run killed with SIGKILL and started again
resumes from its checkpoint and ends bit-identical to an uninterrupted run; two runs are
identical; unusable column files are refused up front, naming the file; a killed run leaves
no outputs that look complete.

The impact runs use the tiny lattice column of tests/synthetic_column.py (~14000 cycles
through approach, loading and rebound, a second or two once numba's cache is warm).
"""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from soilimpact.dem.io import StateFileError
from soilimpact.stages import impact as imp_mod

from synthetic_column import DEM, MATERIAL, lattice_column

TESTS = Path(__file__).resolve().parent
TINY_IMPACT = {  # as tests/test_impact.py: v0 = 1 m/s ends at rest after a rebound
    "impactor_shape": "clump", "impactor_radius_mm": 8.0, "impactor_thickness_mm": 4.0,
    "impactor_mass_kg": 0.003, "impactor_n_pebbles": 100, "drop_gap_mm": 50.0,
    "free_flight_skip": True, "rebuild_clearance_mm": 1.0, "max_time_s": 0.004,
    "rest_velocity_m_s": 0.005,
}
CK_DEM = dict(DEM, checkpoint_interval_steps=198)     # rounded up to 200 (5-cycle checks)
SAMPLE = 5
V0 = 1.0

# A job in a subprocess. argv: column, out dir, checkpoint path or "", and the stage of the
# run ("bulk", "fine", "loading", "rebound") whose n-th checkpoint (counting from the first
# of that stage) makes the job SIGKILL itself right after the file is in place, or "".
RUNNER = """
import json, logging, os, signal, sys
logging.basicConfig(level=logging.INFO, stream=sys.stdout)
from soilimpact.stages import impact as I
from soilimpact.stages.checkpoint import Checkpointer
column, out, ckpt, kill_stage, kill_nth = sys.argv[1:6]
cfg = json.loads(sys.argv[6])
if kill_stage:
    seen = [0]
    save = Checkpointer.save
    def save_then_die(self, sim, prog, extra=None):
        save(self, sim, prog, extra)
        if prog["stage"] == kill_stage:
            seen[0] += 1
            if seen[0] >= int(kill_nth):
                os.kill(os.getpid(), signal.SIGKILL)
    Checkpointer.save = save_then_die
I.impact_job(column, cfg["v0"], cfg["material"], cfg["impact"], cfg["dem"],
             os.path.join(out, "metrics.json"), os.path.join(out, "run.h5"),
             os.path.join(out, "run.xdmf"), sample_steps=cfg["sample_steps"],
             code_version="test", checkpoint_path=ckpt or None)
"""


@pytest.fixture(scope="module")
def column_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("column") / "column.h5"
    lattice_column(path)
    return path


def _job(column, out, ckpt="", kill_stage="", kill_nth=1, impact=TINY_IMPACT, dem=CK_DEM):
    out.mkdir(parents=True, exist_ok=True)
    cfg = {"v0": V0, "material": MATERIAL, "impact": impact, "dem": dem,
           "sample_steps": SAMPLE}
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(TESTS.parent / "src"), os.environ.get("PYTHONPATH", "")]))
    p = subprocess.run([sys.executable, "-c", RUNNER, str(column), str(out), str(ckpt),
                        kill_stage, str(kill_nth), json.dumps(cfg)],
                       stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, timeout=300)
    return p.returncode, p.stdout.decode()


def _progress(ckpt):
    with h5py.File(ckpt, "r") as f:
        return json.loads(f.attrs["progress"]), int(f["model"].attrs["step"])


def _datasets(path):
    out = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: out.__setitem__(name, obj[()])
                     if isinstance(obj, h5py.Dataset) else None)
    return out


def _metrics(path):
    m = json.loads(Path(path).read_text())
    for k in imp_mod.WALL_CLOCK_KEYS:
        assert k in m
        del m[k]
    return m


def _assert_same_run(a_dir, b_dir):
    a, b = _datasets(a_dir / "run.h5"), _datasets(b_dir / "run.h5")
    assert sorted(a) == sorted(b)
    assert "timeseries/time_s" in a and "snapshots/final/pos_m" in a
    for k in a:
        assert a[k].dtype == b[k].dtype and np.array_equal(a[k], b[k]), k
    assert _metrics(a_dir / "metrics.json") == _metrics(b_dir / "metrics.json")


@pytest.fixture(scope="module")
def reference(column_file, tmp_path_factory):
    """An uninterrupted run without checkpoints (in a subprocess, like the others)."""
    out = tmp_path_factory.mktemp("ref")
    rc, log = _job(column_file, out)
    assert rc == 0, log[-3000:]
    return out


@pytest.mark.parametrize("stage, nth", [("loading", 2), ("rebound", 3)])
@pytest.mark.slow
def test_killed_impact_resumes_bit_identical(column_file, reference, tmp_path, stage, nth):
    """SIGKILL right after a checkpoint inside loading (time series, first-contact
    snapshot, accumulators) or rebound (zero-velocity snapshot as well), start again: the
    run ends bit-identical to the uninterrupted one, and the checkpoint is gone."""
    out, ckpt = tmp_path / "out", tmp_path / "out" / "run.ckpt.h5"
    rc, log = _job(column_file, out, ckpt, kill_stage=stage, kill_nth=nth)
    assert rc == -signal.SIGKILL, log[-3000:]
    prog, step = _progress(ckpt)
    assert prog["stage"] == stage and step > prog["call_start"]     # mid Simulation.run
    # (d) no partial outputs: nothing that looks complete is left by the killed job
    assert not (out / "metrics.json").exists() and not (out / "run.h5").exists()
    assert not (out / "run.xdmf").exists()
    rc, log = _job(column_file, out, ckpt)
    assert rc == 0, log[-3000:]
    assert "resumed from checkpoint" in log
    assert not ckpt.exists()
    _assert_same_run(reference, out)


@pytest.mark.slow
def test_checkpoint_of_another_velocity_is_ignored(column_file, reference, tmp_path):
    """A checkpoint left by another configuration (here: a heavier impactor) is not
    resumed: the run starts afresh and equals the reference."""
    out, ckpt = tmp_path / "out", tmp_path / "out" / "run.ckpt.h5"
    rc, log = _job(column_file, out, ckpt, kill_stage="loading",
                   impact=dict(TINY_IMPACT, impactor_mass_kg=0.004))
    assert rc == -signal.SIGKILL and ckpt.exists(), log[-3000:]
    rc, log = _job(column_file, out, ckpt)
    assert rc == 0, log[-3000:]
    assert "resumed from checkpoint" not in log and "ignoring checkpoint" in log
    _assert_same_run(reference, out)


@pytest.mark.slow
def test_impact_is_deterministic(column_file, reference, tmp_path):
    """(b) The same run twice (here in process, with checkpoints on): identical."""
    out = tmp_path / "again"
    imp_mod.impact_job(column_file, V0, MATERIAL, TINY_IMPACT, CK_DEM, out / "metrics.json",
                       out / "run.h5", out / "run.xdmf", sample_steps=SAMPLE,
                       code_version="test", checkpoint_path=out / "run.ckpt.h5")
    assert not (out / "run.ckpt.h5").exists()
    _assert_same_run(reference, out)


def test_unusable_column_files_are_refused_naming_them(column_file, tmp_path):
    """(c) A truncated column file and an HDF5 file of another format: a StateFileError
    naming the file, at once (before any cycling), and no outputs."""
    truncated = tmp_path / "truncated.h5"
    data = column_file.read_bytes()
    truncated.write_bytes(data[: len(data) // 2])
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f.create_dataset("pos", data=np.zeros((4, 3)))
        f.attrs["format"] = "someone-else"
    for bad in (truncated, foreign):
        out = tmp_path / f"out_{bad.stem}"
        t = time.perf_counter()
        with pytest.raises(StateFileError, match=str(bad)):
            imp_mod.impact_job(bad, V0, MATERIAL, TINY_IMPACT, CK_DEM, out / "metrics.json",
                               out / "run.h5", out / "run.xdmf", sample_steps=SAMPLE,
                               checkpoint_path=out / "run.ckpt.h5")
        assert time.perf_counter() - t < 2.0
        assert not out.exists() or not any(out.iterdir())
