"""The documentation is self-contained and in the repository.

- Every `docs/...` path the READMEs cite (quoted, or as a Markdown link or image) is in
  the tree and not hidden by .gitignore.
- No tracked file refers to the team's reference shelf beside the repository (its folder,
  its study notes, its bench folder): the study is defined in docs/study.md, the benchmark
  workloads live in benchmarks/workloads/, and a clone has nothing beside it.
- Every "docs/study.md §N" citation names a section that docs/study.md has.
- README.md stays at most 300 lines, benchmarks/README.md at most 400.
"""
import re
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOCS = ("README.md", "benchmarks/README.md", "benchmarks/RUNS.md", "results/README.md",
        "config/README.md", "docs/study.md", "benchmarks/workloads/README.md")
MAX_LINES = {"README.md": 300, "benchmarks/README.md": 400}
# references to the shelf beside the repository (written with [.] classes so that this
# file, which the search covers too, does not match itself)
SHELF = (r"S[T]UDY\.md|S[T]UDY (§|section|\\u00a7)|shared S[T]UDY|\.\.[/]shared"
         r"|(^|[^A-Za-z0-9_.])shared[/](bench|paper|reference|hooks|S[T]UDY)"
         # os.path.join(.., "shared", ..)
         r"""|["']share[d]["'], *["'](bench|paper|reference)["']""")


def _git(*args):
    if not (REPO / ".git").exists():
        pytest.skip("not a git checkout")
    return subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True)


def cited_doc_paths():
    """Every `docs/...` path quoted or linked in the READMEs, as (readme, path)."""
    out = []
    for name in DOCS:
        text = (REPO / name).read_text()
        for pattern in (r"`(docs/[^`\s]*)`", r"\]\((docs/[^)\s#]*)"):
            for m in re.finditer(pattern, text):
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
    files = sorted(str(p.relative_to(REPO)) for p in (REPO / "docs").rglob("*") if p.is_file())
    assert files
    res = _git("check-ignore", "--no-index", *files)
    assert res.returncode in (0, 1), res.stderr            # 1: none of them ignored
    assert res.stdout.strip() == "", f"ignored by .gitignore: {res.stdout.split()}"


def test_no_tracked_file_refers_to_the_shelf_beside_the_repository():
    res = _git("grep", "-n", "-I", "-E", SHELF)
    assert res.returncode in (0, 1), res.stderr            # 1: no match
    hits = res.stdout.splitlines()
    assert not hits, "cite docs/study.md or benchmarks/workloads/ instead:\n" + "\n".join(
        h[:200] for h in hits[:40])


def test_study_sections_cited_exist():
    """Citations "docs/study.md §N" (or §N.M) map one to one onto its sections."""
    study = (REPO / "docs/study.md").read_text()
    top = [int(n) for n in re.findall(r"^## §(\d+) ", study, re.M)]
    assert top == [1, 2, 3, 4, 5, 6], top
    subs = set(re.findall(r"\*\*§(\d+\.\d+) ", study))
    res = _git("grep", "-h", "-o", "-I", "-E", r"docs/study\.md §[0-9]+(\.[0-9]+)?", "--", ".")
    assert res.returncode in (0, 1), res.stderr
    cited = set(re.findall(r"§(\d+(?:\.\d+)?)", res.stdout))
    assert cited, "nothing cites docs/study.md by section"
    bad = sorted(c for c in cited
                 if ("." in c and c not in subs) or int(c.split(".")[0]) not in top)
    assert not bad, f"docs/study.md has no section {bad}"


@pytest.mark.parametrize("name", sorted(MAX_LINES))
def test_readme_length(name):
    n = len((REPO / name).read_text().splitlines())
    assert n <= MAX_LINES[name], f"{name}: {n} lines, at most {MAX_LINES[name]}"
