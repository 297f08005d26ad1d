# Soil column under impact: Duncan-Chang theory (Jianqiu et al. 2024) against DEM.
# Study description: README.md and docs/study.md. Run: snakemake --cores all
# Targets are listed in `rule all`; each stage lives in workflow/rules/<stage>.smk.

import os

from snakemake.exceptions import WorkflowError
from snakemake.utils import validate


configfile: "config/config.yaml"


report: "workflow/report/workflow.rst"


try:
    from soilimpact.stages.config import (
        ConfigError,
        check_consistency,
        numbers_from_command_line,
        validate_schema,
    )
except ImportError as err:
    raise WorkflowError(
        f"the soilimpact package is not importable ({err}); install it with "
        "`pip install -r environment.txt` from the repository root"
    )

# Validate before any job is planned. Our own schema pass comes first because its
# messages are one line per problem, starting with the dotted key (column.length_mm: ...);
# Snakemake's `validate` then checks the same schema (and would fill defaults), and
# check_consistency covers what the schema cannot (balls vs mould, unique velocities, ...).
CONFIG_SCHEMA = "workflow/schemas/config.schema.yaml"
try:
    # `--config` gives list and mapping elements as text ("velocities_m_s=[1,2,6]" -> '1'):
    # numbers again where the schema wants one, for what the command line gave only
    numbers_from_command_line(
        config, workflow.config_settings.config, os.path.join(workflow.basedir, CONFIG_SCHEMA)
    )
    validate_schema(config, os.path.join(workflow.basedir, CONFIG_SCHEMA))
    validate(config, CONFIG_SCHEMA)
    check_consistency(config)
except ConfigError as err:
    raise WorkflowError(f"configuration error, nothing was run:\n{err}")


wildcard_constraints:
    v=r"\d+(\.\d+)?",


include: "workflow/rules/common.smk"
include: "workflow/rules/theory.smk"
include: "workflow/rules/packing.smk"
include: "workflow/rules/impact.smk"
include: "workflow/rules/variants.smk"
include: "workflow/rules/calibration.smk"
include: "workflow/rules/calibrate_material.smk"
include: "workflow/rules/figures.smk"


rule all:
    default_target: True
    input:
        THEORY_TARGETS,
        PACKING_TARGETS,
        IMPACT_TARGETS,
        CALIBRATION_TARGETS,
        FIGURES_TARGETS,
