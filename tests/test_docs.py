"""The snapshots the README cites are in the repository (and not hidden by .gitignore)."""
import re
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOCS = ("README.md", "benchmarks/README.md", "results/README.md")


def cited_doc_paths():
    """Every `docs/...` path quoted in the READMEs, as (readme, path)."""
    out = []
    for name in DOCS:
        for m in re.finditer(r"`(docs/[^`\s]*)`", (REPO / name).read_text()):
            out.append((name, m.group(1).rstrip("/")))
    return out


def test_cited_snapshots_exist():
    cited = cited_doc_paths()
    assert cited, "the README cites no docs/ snapshot"
    missing = [f"{readme}: {path}" for readme, path in cited if not (REPO / path).exists()]
    assert not missing, f"cited but not in the tree: {missing}"


def test_snapshots_are_not_ignored():
    """A `results_ci/` pattern in .gitignore once matched docs/results_ci/ too, so the
    reduced run's snapshot the README cites was never committed."""
    if not (REPO / ".git").exists():
        pytest.skip("not a git checkout")
    files = sorted(str(p.relative_to(REPO)) for p in (REPO / "docs").rglob("*") if p.is_file())
    assert files
    res = subprocess.run(["git", "check-ignore", "--no-index", *files], cwd=REPO,
                         capture_output=True, text=True)
    assert res.returncode in (0, 1), res.stderr            # 1: none of them ignored
    assert res.stdout.strip() == "", f"ignored by .gitignore: {res.stdout.split()}"
