"""The impact stage (docs/study.md §3 step 4 and §4): a rigid tamper dropped on the bonded column.

Scenario. The settled, bonded column of the packing stage (``packing/column.h5``: axis
along z through x = y = 0, floor plane at z = 0, bottom balls fixed, at rest) receives an
impactor whose bottom face is ``drop_gap`` (50 mm) above the column top, moving down at v0.
Gravity is zero and local damping off (paper §3.2, docs/study.md §3). The impactor is

* ``clump`` (paper §3.1): a rigid clump of overlapping pebbles on a regular lattice that
  fills a cylinder of the impactor's radius and thickness, the lattice being the one whose
  pebble count is nearest to ``impactor_n_pebbles`` (``pebble_lattice``); its mass
  properties come from ``clump.mass_properties_voxel`` with the prescribed mass; or
* ``flat``: an exact rigid disc face of the impactor's radius (``Model.add_disc`` with the
  impactor's mass: a free translating wall).

With ``free_flight_skip`` the force-free flight is advanced analytically (uniform motion:
no gravity, nothing in the way, the column at rest) to 1 mm above the column top and the
skipped time is added to the clock and recorded.

Run. (1) approach until first contact (contact force on the impactor > 0); (2) loading
until the impactor's downward velocity first reaches zero (vz >= 0: the "zero-velocity
instant", the paper's end of the impact); (3) on until the impactor has separated (no
impactor-ball contact force) and the column is at rest (its fastest ball that touches
another is below ``rest_velocity``; lone grains fly on for ever without gravity), or until
``max_time`` after first contact. A time series is
sampled every ``sample_steps`` cycles (the stop conditions are checked at the same
instants); snapshots of every ball are kept at the start, first contact, zero velocity and
the end. ``soilimpact.analysis.measure`` turns them into the metrics (definitions there).

Outputs (``impact_job``): ``run.h5`` (time series, snapshots, provenance), ``run.xdmf``
beside it (ParaView opens the snapshots) and ``metrics.json``, each written atomically.
With a checkpoint path the run is saved every ``dem.checkpoint_interval_steps`` cycles
(``soilimpact.stages.checkpoint.Checkpointer``), a job started again resumes from it
bit-identically, and the checkpoint is deleted once the outputs are in place.

Modules: ``impactor`` (the clump or disc and its handle), ``run`` (``run_impact``: the
three phases, the time series, snapshots and frames), ``metrics`` (``impact_metrics``),
``files`` (run.h5, run.xdmf, metrics.json, a blow-up's outputs) and ``job``
(``impact_job``, the rule's entry point). This package re-exports the names callers use;
a constant read at run time (``run.CAP_LENGTH_TIMES``) is changed in its own module.
"""

from .files import (
                    BLOWUP_NULL_KEYS,
                    RUN_FORMAT,
                    WALL_CLOCK_KEYS,
                    blowup_outputs,
                    write_metrics,
                    write_run,
                    xdmf_grids,
)
from .impactor import Impactor, add_impactor, pebble_lattice
from .job import CAP_KEYS, CHECKPOINT_FORMAT, impact_job
from .metrics import STOP_REASONS, impact_metrics
from .run import (
                    CLEARANCE_M,
                    IMPACT_DEFAULTS,
                    SAMPLE_STEPS,
                    SERIES_UNITS,
                    ImpactCapError,
                    ImpactRun,
                    auto_max_time_s,
                    elastic_transit_time_s,
                    run_impact,
                    snapshot,
)

__all__ = [
    "BLOWUP_NULL_KEYS", "CAP_KEYS", "CHECKPOINT_FORMAT",
    "CLEARANCE_M", "IMPACT_DEFAULTS", "RUN_FORMAT", "SAMPLE_STEPS", "SERIES_UNITS",
    "STOP_REASONS", "WALL_CLOCK_KEYS", "ImpactCapError", "ImpactRun", "Impactor",
    "add_impactor", "auto_max_time_s", "blowup_outputs", "elastic_transit_time_s",
    "impact_job", "impact_metrics", "pebble_lattice", "run_impact", "snapshot",
    "write_metrics", "write_run", "xdmf_grids",
]
