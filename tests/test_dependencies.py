"""Every third-party module the package imports is declared in pyproject.toml, and every
declared requirement carries a tested range (a lower and an upper bound), so CI, which
installs the newest versions the ranges allow, meets a new major version before a user does.
"""
import ast
import re
import sys
import tomllib
from importlib.metadata import packages_distributions
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def _name(req: str) -> str:
    return re.split(r"[<>=!~\[; ]", req, maxsplit=1)[0].strip().lower().replace("_", "-")


def _requirements(extras=("validate", "explore")) -> list[str]:
    proj = PYPROJECT["project"]
    reqs = list(proj["dependencies"])
    for e in extras:
        reqs += proj["optional-dependencies"][e]
    return reqs


def _imported_top_level() -> set[str]:
    mods = set()
    for path in (ROOT / "qjulia").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                mods |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                mods.add(node.module.split(".")[0])
    return mods - set(sys.stdlib_module_names) - {"qjulia", "__future__"}


#: imported only inside try / except ImportError, for an optional extra
OPTIONAL = {"bokeh"}   # distributed's dashboard (qjulia.distributed.engine says when it is missing)


def test_every_imported_module_is_declared():
    declared = {_name(r) for r in _requirements()} | OPTIONAL
    dists = packages_distributions()
    missing = {}
    for mod in sorted(_imported_top_level()):
        names = {d.lower().replace("_", "-") for d in dists.get(mod, [mod])}
        if not names & declared:
            missing[mod] = sorted(names)
    assert not missing, f"imported by qjulia but not declared in pyproject.toml: {missing}"


def test_every_requirement_has_a_tested_range():
    reqs = _requirements(extras=tuple(PYPROJECT["project"]["optional-dependencies"]))
    unbounded = [r for r in reqs if not (">=" in r and "<" in r.replace("<=", ""))]
    assert not unbounded, f"requirements without a lower and an upper bound: {unbounded}"
