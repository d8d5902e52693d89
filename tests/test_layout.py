"""The architecture as the source states it: the import graph, built from every import
statement with ``ast`` (the ones inside functions too), has no circle, and no module
imports a layer above its own.

Layers, lowest first: ``mjcoop.errors``, ``mjcoop.channels`` (the one channel table) and
the package's own ``__init__`` (0), ``inputs``
(1), ``plant`` (2), ``sim`` (3), ``outputs`` (4), the commands at the top of ``mjcoop/``
(``compare``, ``table``, ``bench``, ``sweep``, ``procedures``, ...) (5), ``mjcoop.cli`` (6).
``controllers/`` and ``hil/`` sit beside the core: they may import layers 0-4, and the
core (0-4) imports neither of them; the commands and the CLI may import both.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("mjcoop", "controllers", "hil")
LAYER = {"inputs": 1, "plant": 2, "sim": 3, "outputs": 4, "cli": 6}
CORE_TOP = 4


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


def _imports(name: str, path: Path, known: set[str]) -> list[tuple[str, int, bool, str]]:
    """(imported module, line, inside a function, source line) for each project import."""
    src = path.read_text()
    lines = src.splitlines()
    tree = ast.parse(src)
    is_pkg = path.name == "__init__.py"
    inner = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            inner.update(id(n) for n in ast.walk(node) if isinstance(n, (ast.Import, ast.ImportFrom)))
    out = []
    for node in ast.walk(tree):
        targets = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                pkg = name.split(".") if is_pkg else name.split(".")[:-1]
                pkg = pkg[: len(pkg) - (node.level - 1)]
                base = ".".join(pkg + ([base] if base else []))
            for a in node.names:  # `from pkg import module` imports the module
                full = f"{base}.{a.name}"
                targets.append(full if full in known else base)
        for t in targets:
            if t.split(".")[0] in PACKAGES:
                while t not in known and "." in t:
                    t = t.rsplit(".", 1)[0]
                if t in known and t != name:
                    text = "\n".join(lines[node.lineno - 1:node.end_lineno])
                    out.append((t, node.lineno, id(node) in inner, text))
    return out


def layer(module: str) -> int | None:
    """The layer of a module of mjcoop (None: controllers/ or hil/)."""
    parts = module.split(".")
    if parts[0] != "mjcoop":
        return None
    if len(parts) == 1 or parts[1] in ("errors", "channels"):
        return 0
    return LAYER.get(parts[1], 5)


GRAPH = {name: _imports(name, path, set(_modules())) for name, path in _modules().items()}


def test_the_graph_is_built_from_the_source():
    # a check of the check: the modules every run needs are there, with their known edges
    assert "mjcoop.sim.loop" in GRAPH and "controllers.abs" in GRAPH and "hil.runner" in GRAPH
    assert "mjcoop.sim.callback" in {t for t, *_ in GRAPH["mjcoop.sim.loop"]}
    assert "mjcoop.plant.tire" in {t for t, *_ in GRAPH["mjcoop.sim.callback"]}
    assert "mjcoop.sim.controller" in {t for t, *_ in GRAPH["controllers.abs"]}
    assert layer("mjcoop.inputs.scenario") == 1 and layer("mjcoop.cli.common") == 6
    assert layer("mjcoop.table") == 5 and layer("controllers.coop") is None
    assert layer("mjcoop.channels") == 0


def test_no_import_circle():
    graph = {m: sorted({t for t, *_ in edges}) for m, edges in GRAPH.items()}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for t in graph[m]:
            if state.get(t) == 1:
                cycle = stack[stack.index(t):] + [t]
                pytest.fail("import circle: " + " -> ".join(cycle))
            if t not in state:
                visit(t)
        stack.pop()
        state[m] = 2

    for m in graph:
        if m not in state:
            visit(m)


def test_no_upward_import():
    bad = []
    for m, edges in GRAPH.items():
        lm = layer(m)
        for t, line, _inner, _src in edges:
            lt = layer(t)
            if lm is None:  # controllers/, hil/: the core up to the outputs, and each other
                if lt is not None and lt > CORE_TOP:
                    bad.append(f"{m}:{line} imports {t} (layer {lt}, above the core)")
            elif lt is None:
                if lm <= CORE_TOP:
                    bad.append(f"{m}:{line} (core layer {lm}) imports {t}")
            elif lt > lm and not (m == "mjcoop" and lt == 0):
                bad.append(f"{m}:{line} (layer {lm}) imports {t} (layer {lt})")
    assert not bad, "upward imports:\n" + "\n".join(bad)


def _block_says_lazy(lines: list[str], line: int) -> bool:
    """A ``lazy`` comment on the block of imports this one belongs to, or just above it
    (one comment may cover a group of imports kept together)."""
    i = line - 2
    while i >= 0:
        text = lines[i].strip()
        if "lazy" in text:
            return True
        if not (text.startswith(("from ", "import ", ")")) or text.endswith(",")):
            return False
        i -= 1
    return False


def test_every_import_inside_a_function_says_why():
    # an import in a function can hide a circle; one kept for start-up time says so
    bad = []
    for m, edges in GRAPH.items():
        path = _modules()[m]
        lines = path.read_text().splitlines()
        for _t, line, inner, src in edges:
            if inner and "lazy" not in src and not _block_says_lazy(lines, line):
                bad.append(f"{path.relative_to(ROOT)}:{line}: {src.strip()}")
    assert not bad, "imports inside functions without a '# lazy: why' comment:\n" + "\n".join(bad)


def test_the_checks_catch_what_they_should(tmp_path):
    # the rules fire on a made-up upward and circular import
    assert layer("mjcoop.plant.tire") < layer("mjcoop.sim.loop")
    fake = {"a": [("b", 1, False, "")], "b": [("a", 1, False, "")]}
    with pytest.raises(pytest.fail.Exception):
        saved = dict(GRAPH)
        GRAPH.clear()
        GRAPH.update({k: v for k, v in fake.items()})
        try:
            test_no_import_circle()
        finally:
            GRAPH.clear()
            GRAPH.update(saved)
