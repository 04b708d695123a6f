"""The mesh job's shape (issue 22), read from the source: the driver (qjulia.meshing.pipeline.mesh)
and one brick (qjulia.meshing.stages.brick.one_brick) call the stages in the data flow's order,
one stage module each, and no stage calls back into the driver or sideways into another stage
(a stage module imports, among the stages, only the typed data, the plan and the result type)."""
import ast

import pytest

from conftest import ROOT

STAGES = ROOT / "qjulia" / "meshing" / "stages"
#: what any stage may import among the stages: the typed inputs and outputs, the job, the result type
SHARED = {"types", "job", "export"}
#: the modules that run other stages: one brick runs the surface stages; the report its colours
RUNS = {"brick": {"sample", "extract", "weld", "clean", "thicken", "simplify"}, "report": {"colors"}}


def _calls(path, fn):
    """The names of the functions fn in path calls, in source order (statement by statement)."""
    tree = ast.parse(path.read_text())
    f = next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == fn)
    out = []
    for stmt in f.body:
        for n in ast.walk(stmt):
            if isinstance(n, ast.Call) and isinstance(n.func, ast.Name):
                out.append(n.func.id)
    return out


def test_the_driver_calls_the_stages_in_the_data_flows_order():
    calls = [c for c in _calls(ROOT / "qjulia" / "meshing" / "pipeline.py", "mesh") if c != "Goal"]
    assert calls == ["start", "one_brick", "flat_base", "scale", "hollow", "gate", "report", "result"]
    assert _calls(STAGES / "brick.py", "one_brick") == ["sample", "extract", "weld", "clean", "thicken",
                                                        "simplify_solid"]


def _imported(source: str) -> tuple[bool, set]:
    """(whether the module imports the driver, the stage modules it imports), from its
    source: relative imports from its package (``from .x import`` and ``from . import x``),
    from qjulia.meshing (``from .. import pipeline``, ``from ..pipeline import``) and the
    absolute spellings (``import qjulia.meshing.pipeline``, ``from qjulia.meshing.stages
    import x``, ``from qjulia.meshing import pipeline``)."""
    driver, stages = False, set()
    for n in ast.walk(ast.parse(source)):
        if isinstance(n, ast.ImportFrom):
            mod = n.module or ""
            names = [a.name for a in n.names]
            if n.level == 1:
                stages |= {mod.split(".")[0]} if mod else set(names)
            elif n.level == 2:
                driver |= mod.split(".")[0] == "pipeline" or (not mod and "pipeline" in names)
                if mod.split(".")[0] == "stages":
                    stages |= {mod.split(".")[1]} if "." in mod else set(names)
            elif n.level == 0 and mod.startswith("qjulia.meshing"):
                rest = mod.split(".")[2:]
                driver |= rest[:1] == ["pipeline"] or (not rest and "pipeline" in names)
                if rest[:1] == ["stages"]:
                    stages |= {rest[1]} if len(rest) > 1 else set(names)
        elif isinstance(n, ast.Import):
            for a in n.names:
                parts = a.name.split(".")
                driver |= parts[:3] == ["qjulia", "meshing", "pipeline"]
                if parts[:3] == ["qjulia", "meshing", "stages"] and len(parts) > 3:
                    stages.add(parts[3])
    return driver, stages


@pytest.mark.parametrize("line, driver, stages", [
    ("from ..pipeline import mesh", True, set()),
    ("from .. import pipeline", True, set()),
    ("import qjulia.meshing.pipeline", True, set()),
    ("from qjulia.meshing import pipeline", True, set()),
    ("from qjulia.meshing.pipeline import mesh", True, set()),
    ("from .sample import sample", False, {"sample"}),
    ("from . import sample, weld", False, {"sample", "weld"}),
    ("from ..stages.weld import weld", False, {"weld"}),
    ("from qjulia.meshing.stages import clean", False, {"clean"}),
    ("import qjulia.meshing.stages.thicken", False, {"thicken"}),
    ("from .. import repair", False, set()),
])
def test_the_import_check_sees_every_spelling(line, driver, stages):
    assert _imported(line) == (driver, stages)


@pytest.mark.parametrize("path", sorted(STAGES.glob("*.py")), ids=lambda p: p.stem)
def test_a_stage_never_imports_the_driver_or_another_stage(path):
    driver, stages = _imported(path.read_text())
    assert not driver, f"{path.name} imports the driver"
    stages.discard(path.stem)
    allowed = SHARED | RUNS.get(path.stem, set())
    assert stages <= allowed, f"{path.name} imports the stages {sorted(stages - allowed)}"
