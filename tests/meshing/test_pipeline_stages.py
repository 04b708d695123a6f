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


@pytest.mark.parametrize("path", sorted(STAGES.glob("*.py")), ids=lambda p: p.stem)
def test_a_stage_never_imports_the_driver_or_another_stage(path):
    tree = ast.parse(path.read_text())
    stages = set()
    for n in ast.walk(tree):
        if isinstance(n, ast.ImportFrom) and n.level:
            mod = n.module or ""
            assert not (n.level == 2 and mod.startswith("pipeline")), f"{path.name} imports the driver"
            if n.level == 1:
                stages.add(mod.split(".")[0])
    allowed = SHARED | RUNS.get(path.stem, set())
    assert stages <= allowed, f"{path.name} imports the stages {sorted(stages - allowed)}"
