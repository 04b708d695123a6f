"""The walk of one mesh job through the meshing code (issue 22), traced with sys.setprofile:
mesh() calls each stage function (a module each, qjulia.meshing.stages; re-exported by
qjulia.meshing.pipeline) once, in order, in one process (sample .. simplify through
stages.brick.one_brick) and in bricks (several bricks replace sample .. simplify by their brick
tasks, which call the stage modules' functions sample .. simplify, and then run the same stage
functions, not copies; one brick runs one_brick itself),
and the modules the stages hand the mesh to are each visited once, in order: the data does not
go back and forth between them."""
import dataclasses
import sys

import pytest

import qjulia
from qjulia import Scene
from qjulia.distributed.meshjob import Bricks
from qjulia.meshing import pipeline
from qjulia.meshing.stages import brick
from conftest import EXAMPLES

STAGES = ["start", "sample", "extract", "weld", "clean", "thicken", "simplify_solid", "flat_base", "scale",
          "hollow", "gate", "report", "result"]
LATER = STAGES[STAGES.index("flat_base"):]
ROOT = qjulia.__path__[0]
#: the code that calls the stages: the driver and one brick
DRIVERS = (pipeline.mesh.__code__, brick.one_brick.__code__)
STAGE_MODULES = "qjulia.meshing.stages."


def trace(fn, brick_module=None):
    """Run fn() under a profiler. Returns (stages: the stage functions that mesh() or one_brick
    called, in order, as code objects; walks: {stage name: the modules (outside qjulia.io,
    qjulia.meshing.arrays and the stage modules) of the module-level qjulia functions that code
    of the stage modules called during the stage, in order, repeats in a row collapsed}); with
    brick_module, walks["brick_task"]: for
    each call of brick_module's brick_task the stage modules whose functions it and its
    meshing (_mesh_brick) called directly, in order, repeats in a row collapsed, and
    walks["brick_direct"]: {module: names} of the module-level functions of the other qjulia
    modules (neither brick_module nor a stage module) that they called directly."""
    stages, walks, bricks, direct = [], {}, [], {}
    stage_codes = {getattr(pipeline, n).__code__: n for n in STAGES}

    def note(key, mod):
        w = walks.setdefault(key, [])
        if not w or w[-1] != mod:
            w.append(mod)

    def prof(frame, event, arg):
        if event != "call" or not frame.f_code.co_filename.startswith(ROOT) or frame.f_back is None:
            return
        co, back = frame.f_code, frame.f_back
        if co in stage_codes and back.f_code in DRIVERS:
            stages.append(co)
            return
        mod, by = frame.f_globals["__name__"], back.f_globals["__name__"]
        if mod == brick_module and co.co_name == "brick_task":
            bricks.append([])
            return
        if by == brick_module and back.f_code.co_name in ("brick_task", "_mesh_brick") and mod != by:
            if mod.startswith(STAGE_MODULES):
                if not bricks[-1] or bricks[-1][-1] != mod:
                    bricks[-1].append(mod)
            elif "." not in co.co_qualname:
                direct.setdefault(mod, set()).add(co.co_name)
            return
        if ("." in co.co_qualname or mod.startswith(("qjulia.io", STAGE_MODULES)) or mod == "qjulia.meshing.arrays"
                or mod == by):
            return
        if by.startswith(STAGE_MODULES) and stages:
            note(stages[-1].co_name, mod)
    sys.setprofile(prof)
    try:
        fn()
    finally:
        sys.setprofile(None)
    if brick_module is not None:
        walks["brick_task"] = bricks
        walks["brick_direct"] = direct
    return stages, walks


def scene(n=64):
    s = Scene.from_toml(EXAMPLES / "classic.toml")
    return dataclasses.replace(s, mesh=dataclasses.replace(s.mesh, resolution=n))


def walk_of(walks, names):
    out = []
    for n in names:
        for m in walks.get(n, []):
            if not out or out[-1] != m:
                out.append(m)
    return out


def test_one_process_visits_each_stage_and_stage_module_once_in_order():
    stages, walks = trace(lambda: pipeline.mesh(scene()))
    assert [c.co_name for c in stages] == STAGES
    walk = walk_of(walks, STAGES)
    assert len(walk) == len(set(walk)), walk
    core = [m for m in walk if m.startswith("qjulia.meshing.")]
    assert core == ["qjulia.meshing.plan", "qjulia.meshing.sampling", "qjulia.meshing.extract",
                    "qjulia.meshing.repair", "qjulia.meshing.printprep"], walk


def test_with_a_flat_base_each_stage_still_visits_its_modules_once():
    """The flat base is a print edit (printprep) that cleans its cut (repair), before the gate
    (repair) and the reports (printprep): across stages the walk returns to repair once there;
    within every stage each module is visited once."""
    s = scene()
    s = dataclasses.replace(s, print=dataclasses.replace(s.print, flat_base=True))
    stages, walks = trace(lambda: pipeline.mesh(s))
    assert [c.co_name for c in stages] == STAGES
    assert walks["flat_base"] == ["qjulia.meshing.printprep", "qjulia.meshing.repair"]
    assert all(len(w) == len(set(w)) for w in walks.values()), walks


def test_the_bricked_job_runs_the_same_later_stages_and_its_bricks_walk_once():
    s = scene()
    stages, walks = trace(lambda: pipeline.mesh(s, bricks=Bricks(brick=32)), "qjulia.distributed.bricks")
    names = [c.co_name for c in stages]
    assert names == ["start", *LATER]
    # the very code objects of the one-process stages: one copy of each
    assert all(c is getattr(pipeline, c.co_name).__code__ for c in stages)
    walk = walk_of(walks, LATER)
    assert len(walk) == len(set(walk)) and walk[:2] == ["qjulia.meshing.repair", "qjulia.meshing.printprep"], walk
    # each brick runs the stage modules: sample (the flood from its seeds), extract, weld, clean
    # (its pieces), then simplify (seams locked; a brick under MIN_SIMPLIFY_FACES faces is not
    # simplified), once each in that order
    surface = [STAGE_MODULES + m for m in ("sample", "extract", "weld", "clean")]
    assert len(walks["brick_task"]) > 1
    for w in walks["brick_task"]:
        assert w[:4] == surface and w[4:] in ([], [STAGE_MODULES + "simplify"]), w
    assert any(w[4:] for w in walks["brick_task"])
    # and nothing else of the library beside them: no march_blocks / face_components of its own,
    # only the rim's grid-edge keys (what the stitch joins)
    assert walks["brick_direct"] == {"qjulia.meshing.extract": {"edge_keys"}}, walks["brick_direct"]


def test_one_brick_in_bricks_runs_the_one_process_stages_themselves():
    """A bricked job whose plan is one brick (the brick at least the grid) walks as the
    in-process job: the same stage code, in the same order, the same modules."""
    one_stages, one_walks = trace(lambda: pipeline.mesh(scene()))
    stages, walks = trace(lambda: pipeline.mesh(scene(), bricks=Bricks(brick=64)))
    assert stages == one_stages and [c.co_name for c in stages] == STAGES
    assert walk_of(walks, STAGES) == walk_of(one_walks, STAGES)
