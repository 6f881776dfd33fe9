"""The house rules of the package, read from the code: layers without upward imports, no import cycle,
a docstring on every package, modules and functions of a readable size (docs/design/architecture.md).

Oracle: the imports as Python's own parser (``ast``) sees them, function-level imports included.
"""

import ast
import subprocess
import sys

from helpers import ROOT

SYMCAL = ROOT / "symcal"

#: The layers of docs/design/architecture.md, bottom up: a module imports only from its own layer or below.
LAYER = {"errors": 0, "figures": 0, "version": 0, "runtime": 0, "resources": 0, "exact": 1, "model": 2, "derive": 3,
         "numeric": 4, "rank": 5, "serial": 6, "calibration": 7, "emit": 8, "targets": 8.5, "cli": 9,
         "__init__": 10, "__main__": 10}
#: Longest module (lines) and function (lines, docstring included) without a stated reason.
MAX_MODULE, MAX_FUNCTION = 650, 80


def _modules():
    for path in sorted(SYMCAL.rglob("*.py")):
        name = ".".join(("symcal",) + path.relative_to(SYMCAL).with_suffix("").parts).removesuffix(".__init__")
        yield name, path, ast.parse(path.read_text(encoding="utf-8"))


def _imports(name, tree):
    """(line, imported symcal module) of every import in the module, at any depth."""
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module == "symcal":  # from symcal import calibration
            yield from ((node.lineno, f"symcal.{a.name}") for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("symcal") and not node.level:
            yield node.lineno, node.module
        elif isinstance(node, ast.Import):
            yield from ((node.lineno, a.name) for a in node.names if a.name.startswith("symcal"))


def _layer(module: str) -> float:
    parts = module.split(".")
    return LAYER["__init__"] if len(parts) == 1 else LAYER.get(parts[1], LAYER["__init__"])


def test_every_package_is_a_known_layer():
    packages = {p.name for p in SYMCAL.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    modules = {p.stem for p in SYMCAL.glob("*.py")}
    assert packages | modules == set(LAYER)


def test_no_import_runs_upwards():
    upward = [f"{path.relative_to(ROOT)}:{line} imports {target}"
              for name, path, tree in _modules() for line, target in _imports(name, tree)
              if _layer(target) > _layer(name)]
    assert upward == []


def test_no_import_cycle():
    graph = {name: {t for _, t in _imports(name, tree) if t != name} for name, _, tree in _modules()}
    state, stack, cycles = {}, [], []

    def visit(m):  # depth-first search; a grey node met again closes a cycle
        state[m] = "grey"
        stack.append(m)
        for n in sorted(graph.get(m, ())):
            if n not in graph:
                continue
            if state.get(n) == "grey":
                cycles.append(stack[stack.index(n):] + [n])
            elif n not in state:
                visit(n)
        stack.pop()
        state[m] = "black"

    for m in sorted(graph):
        if m not in state:
            visit(m)
    # a package's __init__ that loads its own modules on first use is not a cycle of the code
    real = [c for c in cycles if not any(a.count(".") < b.count(".") and b.startswith(a + ".") for a, b in zip(c, c[1:]))]
    assert real == []


def test_every_package_says_what_it_is_for():
    for init in sorted(SYMCAL.rglob("__init__.py")):
        doc = ast.get_docstring(ast.parse(init.read_text(encoding="utf-8")))
        assert doc and len(doc.split()) >= 5, init


def _reason(lines, node) -> bool:
    """A comment right above the function (or its decorators) that says why it is longer."""
    k = min([node.lineno] + [d.lineno for d in node.decorator_list]) - 2
    comment = []
    while k >= 0 and lines[k].strip().startswith("#"):
        comment.append(lines[k].strip())
        k -= 1
    text = " ".join(comment).lower()
    return "80 lines" in text or "longer" in text


def test_modules_and_functions_are_short():
    long_modules, long_functions = [], []
    for name, path, tree in _modules():
        lines = path.read_text(encoding="utf-8").splitlines()
        if len(lines) > MAX_MODULE:
            long_modules.append((name, len(lines)))
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                size = node.end_lineno - node.lineno + 1
                if size > MAX_FUNCTION and not _reason(lines, node):
                    long_functions.append((f"{name}.{node.name}", size))
    assert long_modules == [] and long_functions == []


def test_the_code_passes_ruff():
    """pyproject's [tool.ruff] rules over the package, the tests, the tools and the benchmarks."""
    proc = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", "symcal", "tests", "tools", "benchmarks"],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-3000:]
