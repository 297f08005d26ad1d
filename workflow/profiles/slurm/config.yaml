# Snakemake workflow profile: the study on a SLURM cluster (snakemake-executor-plugin-slurm,
# pinned in environment.txt). From the repository root, on a login node:
#
#     snakemake --workflow-profile workflow/profiles/slurm \
#         --default-resources slurm_partition=<partition> slurm_account=<account>
#
# (README, "Running on a SLURM cluster"). Every rule declares its own threads, mem_mb and
# runtime (minutes), scaled with column.n_balls (workflow/rules/*.smk), so the
# default-resources below only name where jobs go; a --default-resources on the command
# line replaces this list as a whole, which loses nothing else.
#
# Assumes what the plugin assumes: the repository (working directory, results, .snakemake/)
# is on a file system shared by the login and compute nodes, and the same Python
# environment (`pip install -r environment.txt`) is visible on the compute nodes. Jobs
# inherit the submitting shell's environment (sbatch --export=ALL). numba's cache is per
# node, under the node's temporary directory (src/soilimpact/dem/_numba_cache.py): each
# node compiles the engine once, nothing is shared through the working directory.

executor: slurm
jobs: 50                        # jobs queued or running at once (a study has 2 + n_velocities DEM jobs)
latency-wait: 60                # seconds to wait for outputs to appear on the shared file system
retries: 1                      # a failed or cancelled job is resubmitted once ...
rerun-incomplete: true          # ... and a new run redoes incomplete jobs; both resume
                                # packing / impact from their checkpoints (*.ckpt.h5)
keep-going: true                # the other velocities go on when one impact fails
printshellcmds: true

# Account: give one with `--default-resources slurm_account=<account>` (or a
# slurm_account line below). Without one, plugin 2.8.0 takes the account of your last job
# from sacct, or none (sbatch then uses your default account or $SBATCH_ACCOUNT); it reads
# but does not act on this flag yet, which says "none" for versions that do.
slurm-no-account: true

# Job states are read with `sacct` where the plugin finds it. On a cluster without an
# accounting database (AccountingStorageType=accounting_storage/none) sacct never answers
# and Snakemake waits for ever after the jobs end; there, poll squeue instead:
# slurm-status-command: squeue

default-resources:
  # placeholders, fill in (or pass on the command line, see above):
  # slurm_partition: "<partition>"   # sinfo -s lists them; else sbatch's default / $SBATCH_PARTITION
  # slurm_account: "<account>"       # sacctmgr show assoc user=$USER format=account
  mem_mb: 1000                  # rules that declare nothing (none in this workflow)
  runtime: 10                   # minutes
