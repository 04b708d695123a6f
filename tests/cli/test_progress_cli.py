"""Progress through the command line that tells the truth (issue 24, item 6), in process with
stderr captured (not a terminal: one logged line per phase):

* numba's compilation is said once per command, with the right count and time, and its
  seconds are kept out of the phase lines and of ``phase_s`` (a slow compile step is
  simulated with numba's own compile events around a sleep);
* a run that compiles nothing says nothing of compiling or of a first run;
* ``render --measure-error`` reports its reference render, and a bricked mesh job says which
  brick runs (and beats while one runs long) before the first brick ends.
"""
import json
import re
import sys
import time

import pytest

from qjulia.cli import main

SCENE = "[julia]\nc = [-0.2, 0.8, 0.0, 0.0]\niterations = 8\n"


@pytest.fixture
def scene(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(SCENE)
    return p


def run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def fake_compile(seconds: float) -> None:
    """A compilation as numba announces it (its "numba:compile" events, through numba's event
    API) that takes `seconds`: a slow compile step without compiling anything."""
    from numba.core import event
    with event.trigger_event("numba:compile", data={"dispatcher": None, "args": (), "return_type": None}):
        time.sleep(seconds)


def slowed(monkeypatch, module, name, seconds):
    """module.name, first thing, compiles for `seconds` (fake_compile)."""
    real = getattr(module, name)

    def f(*a, **k):
        fake_compile(seconds)
        return real(*a, **k)
    monkeypatch.setattr(module, name, f)


def seconds_of(err: str, phase: str) -> float:
    m = re.search(rf"^qjulia: mesh: {phase}: .* in ([0-9.]+) s$", err, re.M)
    assert m, err
    return float(m.group(1))


def test_compile_is_said_once_and_kept_out_of_the_phase_times(tmp_path, scene, capsys, monkeypatch):
    """Two compilations of 0.8 s, in the sample and the clean phase: one line says numba
    compiles (when the first starts), one line at the end gives the count and the seconds;
    the phase lines and phase_s leave the compilation out, phase_s["compile"] holds it."""
    import qjulia.meshing.repair as repair
    import qjulia.meshing.stages.sample as sample_stage
    run(capsys, "mesh", scene, "-o", tmp_path / "warm.stl", "--resolution", "48")   # numba's cache loaded
    slowed(monkeypatch, sample_stage, "sample_sparse", 0.8)
    slowed(monkeypatch, repair, "clean", 0.8)
    rc, _, err = run(capsys, "mesh", scene, "-o", tmp_path / "m.stl", "--resolution", "48", "--json",
                     tmp_path / "m.json")
    assert rc == 0, err
    said = [line for line in err.splitlines() if "compil" in line]
    assert said == ["qjulia: mesh: compile: compiling the numba kernels (first run; they are cached for later "
                    "runs) ...", said[-1]], err
    m = re.fullmatch(r"qjulia: mesh: compile: 2 kernels in ([0-9.]+) s \(first run: numba caches them for later "
                     r"runs\)", said[-1])
    assert m and 1.6 <= float(m.group(1)) < 3.0, said
    assert err.splitlines().index(said[-1]) > err.splitlines().index(next(x for x in err.splitlines()
                                                                          if x.startswith("qjulia: mesh: write:")))
    assert seconds_of(err, "sample") < 0.8 and seconds_of(err, "clean") < 0.8
    ph = json.loads((tmp_path / "m.json").read_text())["phase_s"]
    assert ph["sample"] < 0.8 and ph["clean"] < 0.8 and 1.6 <= ph["compile"] < 3.0, ph
    side = json.loads((tmp_path / "m.stl.json").read_text())["stats"]
    assert side["phase_s"]["compile"] == ph["compile"]
    assert side["sample_mesh_s"] < 0.8


def test_a_warm_run_says_nothing_of_compiling(tmp_path, scene, capsys):
    """Once numba has the kernels (loaded from its cache, or compiled by the run before), a run
    says nothing of compiling and no "first run"."""
    for out in ("a.stl", "b.stl"):
        rc, _, err = run(capsys, "mesh", scene, "-o", tmp_path / out, "--resolution", "48")
        assert rc == 0, err
    assert "compil" not in err and "first run" not in err, err
    assert "qjulia: mesh: sample: " in err
    for png in ("a.png", "b.png"):
        rc, _, err = run(capsys, "render", scene, "-o", tmp_path / png, "--size", "16x12")
        assert rc == 0, err
    assert "compil" not in err and "first run" not in err, err


def test_measure_error_reports_its_reference_render(tmp_path, scene, capsys):
    """Each reference level of --measure-error (the slow part) reports its own phases, named
    as that level's; the levels follow the ladder from one beyond the render's own."""
    from qjulia.validate.reference import reference_ssaa
    rc, out, err = run(capsys, "render", scene, "-o", tmp_path / "a.png", "--size", "16x12", "--measure-error",
                       "--reference-cache", "none")
    assert rc == 0, err
    names = [line.split(": ")[2] for line in err.splitlines() if line.startswith("qjulia: render: ")
             and "compil" not in line]
    assert names[:3] == ["frame", "trace", "shade"] and names[-1] == "write", err
    levels = sorted({int(n.split()[1]) for n in names if n.startswith("reference ")})
    assert len(levels) >= 3 and levels == list(range(levels[0], levels[0] + len(levels))), names
    for k in levels:
        assert f"reference {k} trace" in names and f"reference {k} shade" in names
    n = reference_ssaa(levels[0])   # one chain for every render
    assert f"qjulia: render: reference {levels[0]} trace: {16 * 12 * n * n} rays in " in err
    assert "measured against reference level" in out


def test_a_bricked_job_shows_progress_before_its_first_brick_ends(tmp_path, scene, capsys, monkeypatch):
    """In this process each brick says when it starts, and a brick that runs long gets
    heartbeat lines: all before the first brick ends (here a marker on stderr)."""
    import qjulia.distributed.meshjob as meshjob
    from qjulia.io.progress import LogReporter
    monkeypatch.setattr(LogReporter, "heartbeat_s", 0.2)
    real = meshjob.brick_task

    def slow_brick(*a, **k):
        time.sleep(0.7)
        r = real(*a, **k)
        print("BRICK DONE", file=sys.stderr)
        return r
    monkeypatch.setattr(meshjob, "brick_task", slow_brick)
    rc, _, err = run(capsys, "mesh", scene, "-o", tmp_path / "m.stl", "--resolution", "32", "--brick", "16",
                     "--no-simplify")
    assert rc == 0, err
    lines = err.splitlines()
    first_done = lines.index("BRICK DONE")
    before = lines[:first_done]
    assert any(re.fullmatch(r"qjulia: mesh: brick: brick 1 of \d+ running", x) for x in before), err
    assert any(re.fullmatch(r"qjulia: mesh: brick: 0/\d+ bricks \(0%\) so far, \d+ s", x) for x in before), err
