"""The package's architecture, checked from its source: imports only point down the layers,
render and mesh stages never import each other, CLI subcommands never import each other,
no import cycles, and no module that nothing reaches.

The layer order is written once, here (lowest first). A unit is a subpackage of
qjulia (or a top-level module); units in one layer are siblings and may not
import each other.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

from conftest import ROOT

LAYERS = [
    ["_version", "io"],
    ["scene"],
    ["fractal"],
    ["march"],
    ["rendering", "meshing"],
    ["validate", "distributed"],
    ["explore"],                  # the browser explorer: calls the render, mesh and validate stages
    ["cli"],
    ["__init__", "__main__"],     # the public API (qjulia.render, qjulia.mesh) and python -m qjulia
]
#: modules a user or the interpreter starts from; everything else must be reachable from them
ENTRY_POINTS = ["qjulia", "qjulia.__main__", "qjulia.cli.main", "qjulia.cli.__main__"]
#: inside the CLI, the modules that may import other CLI modules (dispatch); the rest import only common
CLI_DISPATCH = {"qjulia.cli", "qjulia.cli.main", "qjulia.cli.__main__"}


def package_modules(pkg_dir: Path, name: str) -> dict[str, Path]:
    """{dotted module name: path} of every .py file under pkg_dir."""
    out = {}
    for p in sorted(pkg_dir.rglob("*.py")):
        rel = p.relative_to(pkg_dir).with_suffix("")
        parts = [name, *rel.parts]
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


def imports_of(mod: str, path: Path, modules: dict[str, Path], root: str) -> set[str]:
    """Package modules that `mod` imports anywhere in its source (function-level imports too)."""
    is_pkg = path.name == "__init__.py"
    base = mod.split(".") if is_pkg else mod.split(".")[:-1]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name == root or a.name.startswith(root + "."):
                    found.add(a.name)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                target = ".".join(base[:len(base) - node.level + 1] + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if not (target == root or target.startswith(root + ".")):
                continue
            for a in node.names:
                sub = f"{target}.{a.name}"
                found.add(sub if sub in modules else target)
    # an import of a.b.c also runs a and a.b: only the named module is the dependency here
    return {m for m in found if m in modules and m != mod}


def unit_of(mod: str, root: str) -> str:
    parts = mod.split(".")
    if len(parts) == 1:
        return "__init__"
    return parts[1]


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle as a list of modules (first == last), or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(u):
        state[u] = 1
        stack.append(u)
        for v in sorted(graph.get(u, ())):
            if state.get(v) == 1:
                return stack[stack.index(v):] + [v]
            if v not in state:
                c = visit(v)
                if c:
                    return c
        stack.pop()
        state[u] = 2
        return None

    for u in sorted(graph):
        if u not in state:
            c = visit(u)
            if c:
                return c
    return None


def check_layering(pkg_dir: Path, root: str = "qjulia", layers=LAYERS, entry_points=ENTRY_POINTS,
                   cli_dispatch=CLI_DISPATCH) -> list[str]:
    """Every violation of the architecture as one line each (empty list: the package is clean)."""
    modules = package_modules(pkg_dir, root)
    graph = {m: imports_of(m, p, modules, root) for m, p in modules.items()}
    rank = {u: i for i, layer in enumerate(layers) for u in layer}
    problems = []
    for m in modules:
        if unit_of(m, root) not in rank:
            problems.append(f"{m}: unit '{unit_of(m, root)}' is in no layer of LAYERS")
    for a, deps in graph.items():
        ua = unit_of(a, root)
        for b in deps:
            ub = unit_of(b, root)
            if ua == ub or ua not in rank or ub not in rank:
                continue
            if rank[ub] == rank[ua]:
                problems.append(f"{a} imports {b}: sibling units '{ua}' and '{ub}' must not import each other")
            elif rank[ub] > rank[ua]:
                problems.append(f"{a} imports {b}: upward import from layer '{ua}' to higher layer '{ub}'")
        if ua == "cli" and a not in cli_dispatch:
            for b in deps:
                if unit_of(b, root) == "cli" and b != f"{root}.cli.common":
                    problems.append(f"{a} imports {b}: a subcommand imports only {root}.cli.common")
    cyc = find_cycle(graph)
    if cyc:
        problems.append("import cycle: " + " -> ".join(cyc))
    seen, todo = set(), [e for e in entry_points if e in modules]
    while todo:
        u = todo.pop()
        if u in seen:
            continue
        seen.add(u)
        # importing a.b.c runs the packages a and a.b first
        parents = [".".join(u.split(".")[:k]) for k in range(1, len(u.split(".")))]
        todo.extend(graph[u] | {p for p in parents if p in modules})
    for m in sorted(set(modules) - seen):
        problems.append(f"{m}: dead module (no entry point reaches it)")
    return problems


def test_package_layering_is_clean():
    problems = check_layering(ROOT / "qjulia")
    assert not problems, "\n".join(problems)


def _write(root: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return root


BASE = {
    "__init__.py": "from ._version import v\nfrom .scene import Scene\n\ndef render(s):\n    from .rendering.pipeline import render\n",
    "_version.py": "",
    "scene.py": "",
    "io/__init__.py": "",
    "io/files.py": "",
    "fractal/__init__.py": "",
    "fractal/kernels.py": "from ..scene import x\n",
    "march/__init__.py": "",
    "march/tracer.py": "from ..fractal import kernels\n",
    "rendering/__init__.py": "",
    "rendering/pipeline.py": "from ..march.tracer import trace\nfrom ..io.files import write\n",
    "meshing/__init__.py": "",
    "meshing/pipeline.py": "from ..march import tracer\n",
    "cli/__init__.py": "from .main import main\n",
    "cli/__main__.py": "from .main import main\n",
    "cli/main.py": "from . import mesh, render\nfrom .common import x\n",
    "cli/common.py": "",
    "cli/render.py": "from .common import x\nfrom ..rendering.pipeline import render\n",
    "cli/mesh.py": "from .common import x\nfrom ..meshing.pipeline import mesh\n",
}


def test_checker_passes_a_clean_package(tmp_path):
    assert check_layering(_write(tmp_path / "qjulia", BASE)) == []


@pytest.mark.parametrize("name,change,expect", [
    ("cycle", {"scene.py": "from .fractal import kernels\n"}, "import cycle"),
    ("upward", {"fractal/kernels.py": "def f():\n    from ..march.tracer import trace\n"}, "upward import"),
    ("sideways", {"meshing/pipeline.py": "from ..rendering import pipeline\n"}, "sibling units"),
    ("cli-sibling", {"cli/mesh.py": "from .render import x\n"}, "imports only qjulia.cli.common"),
    ("absolute-upward", {"march/tracer.py": "import qjulia.cli.main\n"}, "upward import"),
    ("dead", {"meshing/unused.py": "import numpy\n"}, "dead module"),
    ("unlisted", {"extra/__init__.py": "", "extra/x.py": "", "cli/main.py": "from ..extra import x\n"},
     "in no layer"),
])
def test_checker_catches_violations(tmp_path, name, change, expect):
    """Negative controls: each planted violation is reported (so the clean result above means something)."""
    problems = check_layering(_write(tmp_path / "qjulia", {**BASE, **change}))
    assert any(expect in p for p in problems), problems
