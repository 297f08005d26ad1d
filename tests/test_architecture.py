"""The package's architecture (docs/architecture.md), checked on the source with ast.

- Layers: every module of ``src/soilimpact`` imports only its own layer and the layers
  below, dem < analysis < stages < outputs. The package root (``soilimpact/__init__.py``:
  the version) is below them all and imports nothing of the package; ``soilimpact.bench``
  is an entry point above them all, which nothing in the package imports.
- No import cycle among the package's modules (imports inside functions included: a
  deferred import that closes a cycle is still a cycle in the design).
- Imports sit at module top; one inside a function says why on its line (``# deferred``).
- No module is longer than MAX_LINES lines.
- No function takes more than MAX_ARGS positional parameters (the kernels take the
  typed bundles of dem/bundles.py), but those of WIDE_ARGS; the law's parameters are
  read by name (``law.emod``), not by position.
- Every ``soilimpact`` module that the workflow, the tools, the benchmarks and the tests
  import exists (they may import any layer).

Nothing is imported: the files are parsed, so the test needs neither numba nor matplotlib.
"""
import ast
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / "src"
PACKAGE = "soilimpact"
#: layer -> rank; a module may import modules of its rank or below
RANK = {"root": 0, "dem": 1, "analysis": 2, "stages": 3, "outputs": 4, "entry": 5}
ENTRY_POINTS = ("soilimpact.bench",)
MAX_LINES = 800
#: the most positional parameters of a function, and the functions allowed more
MAX_ARGS = 20
WIDE_ARGS: dict[str, str] = {}    # "module path:function": why it may take more
#: the clients of the package: they may import any layer
CLIENTS = ("workflow/scripts/*.py", "workflow/rules/*.smk", "Snakefile", "tools/*.py",
           "benchmarks/*.py", "tests/*.py", "tests/dem/*.py")


def module_files() -> dict[str, Path]:
    """Dotted module name -> file, for every module of the package."""
    out = {}
    for path in sorted((SRC / PACKAGE).rglob("*.py")):
        parts = list(path.relative_to(SRC).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = module_files()


def is_package(name: str) -> bool:
    return MODULES.get(name, Path()).name == "__init__.py"


def layer(name: str) -> str:
    if name == PACKAGE:
        return "root"
    if name in ENTRY_POINTS:
        return "entry"
    sub = name.split(".")[1]
    if sub not in RANK:
        raise AssertionError(f"{name}: not in a layer ({', '.join(RANK)}): put it in one of "
                             "the layer folders or list it in ENTRY_POINTS")
    return sub


def _resolve(name: str) -> str | None:
    """The package module an imported dotted name stands for (the longest existing prefix:
    ``soilimpact.stages.config.si`` -> ``soilimpact.stages.config``), or None outside it."""
    parts = name.split(".")
    if parts[0] != PACKAGE:
        return None
    while parts:
        candidate = ".".join(parts)
        if candidate in MODULES:
            return candidate
        parts.pop()
    return None


def imports_of(tree: ast.AST, module: str | None) -> list[tuple[str, ast.stmt]]:
    """(imported package module, statement) of every import in ``tree``; ``module``: the
    importing module's dotted name (for relative imports), None for a client file."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                if module is None:
                    continue
                base = module.split(".") if is_package(module) else module.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                prefix = ".".join(base + ([node.module] if node.module else []))
            else:
                prefix = node.module or ""
            # `from pkg import name`: name is a submodule, or an attribute of pkg
            names = [f"{prefix}.{alias.name}" if f"{prefix}.{alias.name}" in MODULES
                     else prefix for alias in node.names]
        else:
            continue
        for name in names:
            target = _resolve(name)
            if target is not None:
                out.append((target, node))
    return out


def graph() -> dict[str, set[str]]:
    edges = {}
    for name, path in MODULES.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        edges[name] = {t for t, _ in imports_of(tree, name) if t != name}
    return edges


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on_stack, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def test_every_module_is_in_a_layer():
    assert MODULES, f"no modules found under {SRC / PACKAGE}"
    for name in MODULES:
        layer(name)
    assert {layer(n) for n in MODULES} >= {"root", "dem", "analysis", "stages", "outputs"}


def test_imports_point_down_only():
    upward = []
    for name, targets in graph().items():
        for target in sorted(targets):
            if target in ENTRY_POINTS:
                upward.append(f"{name} imports the entry point {target}")
            elif RANK[layer(target)] > RANK[layer(name)]:
                upward.append(f"{name} ({layer(name)}) imports {target} ({layer(target)})")
    assert not upward, ("imports must point down (dem < analysis < stages < outputs; see "
                        "docs/architecture.md):\n  " + "\n  ".join(upward))


def test_no_import_cycle():
    found = cycles(graph())
    assert not found, "import cycles:\n  " + "\n  ".join(" <-> ".join(c) for c in found)


def test_the_checks_see_a_cycle_and_an_upward_import():
    """The checks themselves: a made-up cycle and a made-up upward import are caught."""
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    tree = ast.parse("from soilimpact.outputs.tables import write_table1\n"
                     "from ..analysis import theory\nfrom .impact import impact_job\n")
    got = [t for t, _ in imports_of(tree, "soilimpact.stages.calibration")]
    assert got == ["soilimpact.outputs.tables", "soilimpact.analysis.theory",
                   "soilimpact.stages.impact"]
    assert RANK[layer(got[0])] > RANK[layer("soilimpact.stages.calibration")]


def _in_function(tree):
    """Import statements inside a function or class body."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            out += [n for n in ast.walk(node) if isinstance(n, (ast.Import, ast.ImportFrom))]
    return out


def test_imports_are_at_module_top_or_say_why():
    """dem/ is the engine's own business (its imports are checked by the layering only)."""
    bad = []
    for name, path in MODULES.items():
        if layer(name) == "dem":
            continue
        text = path.read_text(encoding="utf-8")
        lines = text.splitlines()
        for node in _in_function(ast.parse(text)):
            if "# deferred" not in lines[node.lineno - 1]:
                where = f"{path.relative_to(REPO)}:{node.lineno}"
                bad.append(f"{where}: {lines[node.lineno - 1].strip()}")
    assert not bad, ("imports inside functions (move them to the top, or say why with a "
                     "'# deferred: ...' comment):\n  " + "\n  ".join(sorted(set(bad))))


def test_no_module_is_too_long():
    long = {f"{p.relative_to(REPO)}": n for name, p in MODULES.items()
            for n in [len(p.read_text(encoding="utf-8").splitlines())] if n > MAX_LINES}
    assert not long, f"modules over {MAX_LINES} lines: {long}"


def test_no_function_takes_more_than_20_positional_arguments():
    """The kernels take their state as the typed bundles of dem/bundles.py, not as exploded
    arrays: no function of the package has more than MAX_ARGS positional parameters, but
    those of WIDE_ARGS (each with its reason)."""
    wide = {f"{p.relative_to(SRC)}:{n.name}": len(n.args.args)
            for p in MODULES.values() for n in ast.walk(ast.parse(p.read_text(encoding="utf-8")))
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))
            and len(n.args.args) > MAX_ARGS}
    extra = {k: v for k, v in wide.items() if k not in WIDE_ARGS}
    assert not extra, (f"functions with more than {MAX_ARGS} positional parameters (pass a "
                       f"bundle of dem/bundles.py): {extra}")
    gone = sorted(set(WIDE_ARGS) - set(wide))
    assert not gone, f"WIDE_ARGS lists functions no longer over {MAX_ARGS}: {gone}"


def test_kernels_read_the_law_parameters_by_name():
    """The contact law's parameters travel as bundles.LawParams and are read by field
    (``law.emod``), never by position (an ``lp[0]`` of a parameter array)."""
    bad = [f"{p.relative_to(SRC)}:{n.lineno}" for p in MODULES.values()
           for n in ast.walk(ast.parse(p.read_text(encoding="utf-8")))
           if isinstance(n, ast.Subscript) and isinstance(n.value, ast.Name)
           and n.value.id in ("lp", "law")]
    assert not bad, f"law parameters read by position: {bad}"


def _client_files():
    return sorted({p for pattern in CLIENTS for p in REPO.glob(pattern)})


def top_names(module: str) -> set[str]:
    """The names a module binds at its top level (also under a top-level if or try)."""
    names, body = set(), list(ast.parse(MODULES[module].read_text(encoding="utf-8")).body)
    while body:
        node = body.pop()
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names |= {n.id for t in targets for n in ast.walk(t) if isinstance(n, ast.Name)}
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names |= {(a.asname or a.name).split(".")[0] for a in node.names}
        elif isinstance(node, (ast.If, ast.Try)):
            body += node.body + node.orelse + getattr(node, "finalbody", [])
            body += [s for h in getattr(node, "handlers", []) for s in h.body]
    return names


#: the import statements of Snakemake files (not Python as a whole), parentheses included
SMK_IMPORT = re.compile(r"^[ \t]*((?:from[ \t]+soilimpact[\w.]*[ \t]+import[ \t]+"
                        r"(?:\([^)]*\)|[^\n]*))|(?:import[ \t]+soilimpact[^\n]*))", re.M)


def client_imports(path: Path) -> list[ast.stmt]:
    """Every import statement of a client file: its code, and for Python files also the
    scripts it holds in strings (the subprocess runners of the tests)."""
    text = path.read_text(encoding="utf-8")
    if path.suffix == ".smk" or path.name == "Snakefile":
        trees = [ast.parse(m.group(1)) for m in SMK_IMPORT.finditer(text)]
    else:
        trees = [ast.parse(text)]
        for node in ast.walk(trees[0]):
            if (isinstance(node, ast.Constant) and isinstance(node.value, str)
                    and "soilimpact" in node.value and "import" in node.value):
                try:
                    trees.append(ast.parse(node.value))
                except SyntaxError:
                    pass                           # prose that mentions an import
    return [n for t in trees for n in ast.walk(t) if isinstance(n, (ast.Import, ast.ImportFrom))]


@pytest.mark.parametrize("path", _client_files(), ids=lambda p: str(p.relative_to(REPO)))
def test_clients_import_what_exists(path):
    """workflow/, tools/, benchmarks/, tests/: every ``soilimpact`` module they import
    exists, and every name they import from one is a submodule or a top-level name of it."""
    missing = []
    for node in client_imports(path):
        if isinstance(node, ast.Import):
            missing += [a.name for a in node.names
                        if a.name.split(".")[0] == PACKAGE and a.name not in MODULES]
            continue
        module = node.module or ""
        if node.level or module.split(".")[0] != PACKAGE:
            continue
        if module not in MODULES:
            missing.append(module)
            continue
        names = top_names(module)
        missing += [f"{module}.{a.name}" for a in node.names
                    if f"{module}.{a.name}" not in MODULES and a.name not in names]
    assert not missing, f"{path.relative_to(REPO)} imports what does not exist: {missing}"
