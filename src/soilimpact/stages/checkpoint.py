"""The one checkpointer of the study's stages (packing, impact): a killed job resumes.

A checkpoint is a DEM state file (``dem.io.save_state``: the whole model, contact
histories, bonds, energies, dt) whose root attributes say which stage wrote it
(``stage``), for which configuration (``config_key``) and where the run stood
(``progress``, JSON); its /extra holds what the run had accumulated (time series,
snapshots; none for the packing). The key is a hash of the stage's ``key_parts`` (the
config sections, and whatever else fixes the trajectory) and the package version: a
checkpoint of another stage, configuration or code version is ignored, never resumed.

A stage saves every ``every(check_every)`` cycles, the interval rounded up to whole check
intervals of its ``Simulation.run``: the checks of a resumed run then fall where they fall
in an uninterrupted one, and the resumed run ends bit-identical to it.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import time

from soilimpact import __version__
from soilimpact.dem.io import StateFileError, load_state, save_state

log = logging.getLogger("soilimpact.checkpoint")

#: the progress entry holding the wall-clock seconds of the job's earlier (killed) attempts
WALL_KEY = "job_wall_s"


class Checkpointer:
    """Checkpoints of one run of a stage (``dem.checkpoint_interval_steps``).

    path: the checkpoint file; every_steps: the interval in cycles; key_parts: a JSON-able
    mapping of what the trajectory depends on; stage: the name written into the file
    (``packing-checkpoint``, ``impact-checkpoint``), checked on load.
    """

    def __init__(self, path, every_steps, key_parts, stage):
        self.path = os.fspath(path)
        self.every_steps = int(every_steps)
        self.stage = str(stage)
        text = json.dumps(dict(key_parts, version=__version__), sort_keys=True, default=str)
        self.key = hashlib.sha256(text.encode()).hexdigest()
        self.t0 = time.perf_counter()
        self.wall_before = 0.0

    def every(self, check_every):
        """Checkpoint interval rounded up to whole check intervals (keeps resumed runs in
        step with uninterrupted ones)."""
        return max(1, -(-self.every_steps // int(check_every))) * int(check_every)

    def wall_s(self):
        """Wall-clock seconds of this job, earlier (killed) attempts included."""
        return self.wall_before + time.perf_counter() - self.t0

    def save(self, sim, prog, extra=None):
        """Write ``sim`` with the progress ``prog`` (a JSON-able dict) and the arrays of
        ``extra`` ({name: array}), atomically."""
        prog = dict(prog, **{WALL_KEY: self.wall_s()})
        os.makedirs(os.path.dirname(os.path.abspath(self.path)), exist_ok=True)
        save_state(self.path, sim, meta={"stage": self.stage, "config_key": self.key,
                                         "progress": json.dumps(prog)}, extra=extra)

    def load(self):
        """(sim, progress, extra) from a checkpoint of this stage and configuration, or
        None (no file, an unusable one, or one of another stage or configuration)."""
        if not os.path.exists(self.path):
            return None
        try:
            sim, meta, extra = load_state(self.path)
        except StateFileError as exc:
            log.warning("ignoring unusable checkpoint: %s", exc)
            return None
        if meta.get("stage") != self.stage or meta.get("config_key") != self.key:
            log.warning("ignoring checkpoint %s of another stage, configuration or velocity",
                        self.path)
            return None
        prog = meta["progress"]
        prog = json.loads(prog) if isinstance(prog, str) else prog
        self.wall_before = float(prog.get(WALL_KEY, 0.0))
        return sim, prog, extra

    def remove(self):
        """Delete the checkpoint (once the stage's outputs are in place)."""
        if os.path.exists(self.path):
            os.remove(self.path)
