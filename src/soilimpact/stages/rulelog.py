"""Logging for the scripts of Snakemake rules: one log file per job, errors included.

The log is written as the job goes (not atomically like outputs): when a job fails, its
log is where the reason is, so it must survive the failure.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import logging
import re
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


# a line's time stamp as rule_log writes it (logging's asctime: "2026-12-21 23:19:46,123")
_STAMP = re.compile(r"^(\d{4}-\d\d-\d\d \d\d:\d\d:\d\d),(\d{3}) ")


def log_span(path):
    """(first, last) time stamp of a rule log (datetime), None without any: the job's span."""
    stamps = [dt.datetime.strptime(m.group(1), "%Y-%m-%d %H:%M:%S")
              + dt.timedelta(milliseconds=int(m.group(2)))
              for m in map(_STAMP.match, Path(path).read_text(errors="replace").splitlines())
              if m]
    return (min(stamps), max(stamps)) if stamps else None
