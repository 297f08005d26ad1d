"""Atomic file output: a killed job never leaves a half-written result behind.

Snakemake decides what to rebuild from the files that exist; a truncated table or
figure left by a crash would look complete. Everything is therefore written to a
temporary file in the target's own directory (same file system, so the final
`os.replace` is an atomic rename) and moved into place only once fully written.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path


@contextlib.contextmanager
def atomic_write(path, mode: str = "w", **open_kwargs):
    """Open a temporary file for writing; on success it replaces `path` atomically.

    Usage:  with atomic_write("out/table.csv") as fh: fh.write(...)

    `mode` is "w" (text, UTF-8 unless `encoding=` is given) or "wb". If the block
    raises, the temporary file is removed and `path` is left untouched. Missing parent
    directories are created. The yielded object also has a `.name` for APIs that want a
    path (e.g. matplotlib's savefig with an explicit `format=`).
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"mode must be 'w' or 'wb', got {mode!r}")
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    if mode == "w":
        open_kwargs.setdefault("encoding", "utf-8")
    fd, tmp_name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode, **open_kwargs) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        # mkstemp makes the file 0600; give it the permissions a plain open() would
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp_name, 0o666 & ~umask)
        os.replace(tmp_name, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp_name)
        raise
