"""soilimpact: a soil column under impact, Duncan-Chang theory against DEM.

The study is defined in docs/study.md and described in README.md. Everything internal is SI;
config keys carry their unit in their name and are converted once (`config.si`).
"""

import subprocess
from pathlib import Path

__version__ = "0.1.0"


def code_version() -> str:
    """Package version plus `git describe --always --dirty` of the source tree, if any.

    Written into every output's provenance, so a result can be traced to the code that
    made it. Never fails: without git, or outside a repository, it is just the version.
    """
    src_dir = Path(__file__).resolve().parent
    try:
        described = subprocess.run(
            ["git", "describe", "--always", "--dirty"],
            cwd=src_dir,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        # no git binary, not a repository, no commits yet, or git hung: version alone
        described = ""
    return f"{__version__} (git {described})" if described else __version__
