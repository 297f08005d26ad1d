"""Logging for the scripts of Snakemake rules: one log file per job, errors included.

The log is written as the job goes (not atomically like outputs): when a job fails, its
log is where the reason is, so it must survive the failure.
"""

from __future__ import annotations

import contextlib
import logging
from pathlib import Path

from soilimpact import code_version


@contextlib.contextmanager
def rule_log(path, name: str = "soilimpact"):
    """Log to `path` for the duration of the block; an exception is logged, then re-raised."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    logger = logging.getLogger(name)
    logger.setLevel(logging.INFO)
    handler = logging.FileHandler(path, mode="w", encoding="utf-8")
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
    logger.addHandler(handler)
    try:
        logger.info("soilimpact %s", code_version())
        yield logger
        logger.info("done")
    except BaseException:
        logger.exception("failed")
        raise
    finally:
        logger.removeHandler(handler)
        handler.close()
