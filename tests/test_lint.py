"""The code's habits hold (issue 28): ruff (lint) over the Python, snakefmt over the
workflow, and Snakemake's own lint, each with the configuration in pyproject.toml."""
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
WORKFLOW_FILES = ["Snakefile", "workflow/rules"]
# Snakemake's lint asks for a conda environment or container per rule; the study pins its
# environment with pip instead (environment.txt, the README's set-up command), so that one
# recommendation is the only lint accepted
ACCEPTED_LINT = "Specify a conda environment or container for each rule."


def _run(*cmd):
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)


def test_ruff_is_clean():
    r = _run(sys.executable, "-m", "ruff", "check", "src", "tests", "tools", "workflow",
             "benchmarks")
    assert r.returncode == 0, r.stdout + r.stderr


def test_snakefmt_leaves_the_workflow_unchanged():
    exe = shutil.which("snakefmt")
    if exe is None:
        pytest.fail("snakefmt is not installed: pip install -r environment.txt")
    r = _run(exe, "--check", *WORKFLOW_FILES)
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.slow
def test_snakemake_lint_has_nothing_but_the_environment_remark():
    r = _run(sys.executable, "-m", "snakemake", "--lint", "--cores", "1")
    lints = [line.strip() for line in (r.stdout + r.stderr).splitlines()
             if line.strip().startswith("* ")]
    assert lints, "snakemake --lint printed no lint at all (has its output format changed?)"
    others = [line for line in lints if ACCEPTED_LINT not in line]
    assert not others, "\n".join(others)
