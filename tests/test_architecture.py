"""The package's layers: data flows one way (config -> mesh -> solver -> line problems -> run ->
studies and pictures -> command line), and no module imports one of a later layer or sits in an
import cycle. Every import counts, those inside functions too. A module holds one concept: its
docstring says which, and docs/architecture.md lists it with what it holds."""
import ast
import os

import pytest

PACKAGE = os.path.join(os.path.dirname(__file__), "..", "fem_avalanche")

# A module may import the modules of earlier layers and those of its own subpackage.
LAYERS = {
    "ranks": 0,
    "errors": 0.5, "parallel": 0.5, "constants": 0.5, "progress": 0.5, "arguments": 0.6,
    "extras": 1,
    "files": 1,
    "config": 2,
    "meshing": 3,
    "solver": 4,
    "onedim": 5,
    "runner": 6,
    "viz": 7,
    "study": 8,
    "cli": 9,
    "": 10,  # fem_avalanche/__init__.py: the public API
}
ARCHITECTURE = os.path.join(os.path.dirname(__file__), "..", "docs", "architecture.md")


def _modules():
    """{dotted name: path} of every module of the package."""
    out = {}
    for dirpath, _, files in os.walk(PACKAGE):
        for f in files:
            if f.endswith(".py"):
                rel = os.path.relpath(os.path.join(dirpath, f), PACKAGE)[:-3].replace(os.sep, ".")
                out[rel.removesuffix("__init__").rstrip(".")] = os.path.join(dirpath, f)
    return out


def _imports(name: str, path: str, modules) -> set[str]:
    """The package's modules that ``name`` imports (as dotted names relative to the package)."""
    is_pkg = path.endswith("__init__.py")
    here = name.split(".") if name else []
    package = here if is_pkg else here[:-1]
    found = set()
    for node in ast.walk(ast.parse(open(path).read())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)]
            elif node.module and node.module.split(".")[0] == "fem_avalanche":
                base = []
            else:
                continue
            mod = ".".join(base + (node.module.split(".") if node.module else []))
            if not node.level:
                mod = mod.removeprefix("fem_avalanche").lstrip(".")
            for alias in node.names:  # `from pkg import module` imports the module
                sub = f"{mod}.{alias.name}" if mod else alias.name
                found.add(sub if sub in modules else mod)
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "fem_avalanche":
                    found.add(alias.name.removeprefix("fem_avalanche").lstrip("."))
    return {m for m in found if m in modules and m != name}


def _layer(name: str) -> tuple[int, str]:
    top = name.split(".")[0] if name else ""
    return LAYERS[top], top


GRAPH = {n: _imports(n, p, _modules()) for n, p in _modules().items()}


def test_every_module_has_a_layer():
    assert all(n.split(".")[0] in LAYERS for n in GRAPH if n), sorted(GRAPH)


@pytest.mark.parametrize("name", sorted(GRAPH))
def test_no_module_imports_a_later_layer(name):
    layer, top = _layer(name)
    upward = []
    for dep in GRAPH[name]:
        dep_layer, dep_top = _layer(dep)
        if dep_top != top and dep_layer >= layer:
            upward.append(dep)
    assert not upward, f"{name} (layer {layer}) imports {sorted(upward)}"


def test_no_import_cycle():
    """Tarjan's strongly connected components of the module graph: all of size one."""
    index, low, stack, on, cycles, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in GRAPH[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in GRAPH:
        if v not in index:
            visit(v)
    assert not cycles, cycles


def test_the_graph_is_read_correctly():
    """The checks above would pass on an empty graph: these edges exist."""
    assert "solver.model" in GRAPH["solver.assembly"]
    assert "meshing.domain" in GRAPH["meshing.adapt"]
    assert "runner.simulation" in GRAPH[""]
    assert "errors" in GRAPH["cli"]


def test_every_module_says_what_it_holds_and_the_architecture_page_lists_it():
    with open(ARCHITECTURE) as f:
        page = f.read()
    missing, silent = [], []
    for name, path in _modules().items():
        if ast.get_docstring(ast.parse(open(path).read())) is None:
            silent.append(name)
        parts = name.split(".")
        listed = f"`{parts[-1]}.py`" if len(parts) > 1 else f"`{parts[0] or '__init__'}.py`"
        if name and not path.endswith("__init__.py") and listed not in page:
            missing.append(name)
    assert not silent, f"modules without a docstring: {silent}"
    assert not missing, f"modules docs/architecture.md does not list: {missing}"
