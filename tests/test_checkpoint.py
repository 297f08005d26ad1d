"""The one checkpointer of the stages (soilimpact.stages.checkpoint): what it writes, what it
accepts back, and the keys the packing and the impact give it. The kill-and-resume runs of
each stage are in tests/test_packing.py and tests/test_reliability.py (slow)."""
import hashlib
import json

import h5py
import numpy as np

from soilimpact import __version__
from soilimpact.stages.checkpoint import WALL_KEY, Checkpointer

from synthetic_column import lattice_column


def test_round_trip_of_state_progress_and_extra(tmp_path):
    sim, _ = lattice_column(n_layers=2)
    ck = Checkpointer(tmp_path / "sub" / "run.ckpt.h5", 250, {"a": 1}, "impact-checkpoint")
    ck.save(sim, {"stage": "loading", "n": 3}, {"ts__time_s": np.arange(4.0)})
    with h5py.File(ck.path, "r") as f:
        assert f.attrs["stage"] == "impact-checkpoint" and f.attrs["config_key"] == ck.key
    again = Checkpointer(ck.path, 250, {"a": 1}, "impact-checkpoint")
    got_sim, prog, extra = again.load()
    assert prog["stage"] == "loading" and prog["n"] == 3 and WALL_KEY in prog
    assert again.wall_before == prog[WALL_KEY] >= 0.0
    assert np.array_equal(extra["ts__time_s"], np.arange(4.0))
    assert np.array_equal(got_sim.model.pos_m, sim.model.pos_m)
    again.remove()
    assert again.load() is None


def test_a_checkpoint_of_another_stage_or_configuration_is_ignored(tmp_path):
    sim, _ = lattice_column(n_layers=2)
    path = tmp_path / "c.h5"
    Checkpointer(path, 100, {"a": 1}, "packing-checkpoint").save(sim, {"stage": "pre"})
    assert Checkpointer(path, 100, {"a": 2}, "packing-checkpoint").load() is None
    assert Checkpointer(path, 100, {"a": 1}, "impact-checkpoint").load() is None
    assert Checkpointer(path, 100, {"a": 1}, "packing-checkpoint").load() is not None
    path.write_bytes(b"not a state file")
    assert Checkpointer(path, 100, {"a": 1}, "packing-checkpoint").load() is None


def test_interval_is_whole_check_intervals():
    ck = Checkpointer("x.h5", 198, {}, "impact-checkpoint")
    assert ck.every(5) == 200 and ck.every(100) == 200 and ck.every(1) == 198
    assert Checkpointer("x.h5", 0, {}, "s").every(7) == 7


def test_key_is_that_of_the_two_former_checkpointers():
    """The packing's and the impact's keys are the hashes they had before the two classes
    became one, so a checkpoint left by the previous code of the same version resumes."""
    parts = {"seed": 1, "column": {"n_balls": 10}}
    packing_key = hashlib.sha256(json.dumps(parts | {"version": __version__}, sort_keys=True,
                                            default=str).encode()).hexdigest()
    assert Checkpointer("p.h5", 1, parts, "packing-checkpoint").key == packing_key
    impact_parts = {"v0_m_s": 2.0, "format": "impact-checkpoint"}
    impact_key = hashlib.sha256(json.dumps(dict({"v0_m_s": 2.0}, version=__version__,
                                                format="impact-checkpoint"),
                                           sort_keys=True, default=str).encode()).hexdigest()
    assert Checkpointer("i.h5", 1, impact_parts, "impact-checkpoint").key == impact_key
