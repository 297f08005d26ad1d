# Shared helpers of all rule files. No rules here.
import os

OUTDIR = config["outdir"]


def out(path):
    """Path of an output under the study's outdir (STUDY §5)."""
    return os.path.join(OUTDIR, path)


# Output names of the impact velocities, as in impact/v{v}/ (`{:g}`: 1 -> "1", 2.5 -> "2.5").
VELS = [f"{v:g}" for v in config["velocities_m_s"]]
