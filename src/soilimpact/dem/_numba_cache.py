"""Key numba's on-disk cache on the engine's source text.

numba's ``cache=True`` checks only the decorated function's own file: after an edit of
contact.py or forces.py, ``engine.advance`` (which inlines them) would keep running the old
machine code from the cache (numba#1833). Pointing the cache at a directory named after a
hash of every ``dem/*.py`` makes any change of the engine a fresh compile and an unchanged
engine a warm start. A ``NUMBA_CACHE_DIR`` set by the user is left alone.

On a cluster (README, "Running on a SLURM cluster") the directory is under each node's
temporary directory, so each node compiles the engine once per engine version and nothing
goes through the shared file system. That is safe:

- jobs on one node share the directory; numba writes each index and data file to a
  temporary name and renames it into place, so two jobs compiling at once at worst both
  compile, and a reader never sees half a file;
- numba's index keys every entry on the signature and the target CPU (name and features)
  as well, so a directory reused on another kind of node recompiles instead of loading
  foreign machine code;
- the name carries the user id: a directory made by another user on the same node (not
  writable for us) would make numba fall back to ``__pycache__`` beside the sources, keyed
  on one file's time stamp only (the stale case above, and on a shared file system);
- where a job gets a private temporary directory (SLURM's job_container/tmpfs, a per-job
  ``TMPDIR``) the cache just lives as long as the job: each job compiles, nothing goes
  wrong. Setting ``NUMBA_CACHE_DIR`` to a shared or persistent directory instead gives up
  the keying on the engine's sources; don't, unless it is per engine version.
"""
import hashlib
import os
import sys
import tempfile
from pathlib import Path


def key_numba_cache():
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    h = hashlib.sha256()
    for f in sorted(Path(__file__).parent.glob("*.py")):
        h.update(f.name.encode() + b"\0" + f.read_bytes())
    os.environ["NUMBA_CACHE_DIR"] = os.path.join(
        tempfile.gettempdir(), f"soilimpact-numba-{os.getuid()}-{h.hexdigest()[:16]}")
    if "numba" in sys.modules:          # numba read its environment when it was imported
        from numba.core import config
        config.reload_config()
