"""Key numba's on-disk cache on the engine's source text.

numba's ``cache=True`` checks only the decorated function's own file: after an edit of
contact.py or forces.py, ``engine.advance`` (which inlines them) would keep running the old
machine code from the cache (numba#1833). Pointing the cache at a directory named after a
hash of every ``dem/*.py`` makes any change of the engine a fresh compile and an unchanged
engine a warm start. A ``NUMBA_CACHE_DIR`` set by the user is left alone.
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
        tempfile.gettempdir(), f"soilimpact-numba-{h.hexdigest()[:16]}")
    if "numba" in sys.modules:          # numba read its environment when it was imported
        from numba.core import config
        config.reload_config()
