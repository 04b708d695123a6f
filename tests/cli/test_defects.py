"""What a new user found (issue 24), one test per finding, each on the smallest input that
shows it: a crash, a value no user could mean taken without a word, a message that names
the wrong problem or comes after the work.

Every refusal is one line on stderr, exit 2, before any work, and leaves the files that were
there as they were; every warning is one line that names the cause.
"""
import json
import os
import socket
import time

import numpy as np
import pytest

from qjulia.cli import main

from conftest import EXAMPLES

CLASSIC = str(EXAMPLES / "classic.toml")
DUST = str(EXAMPLES / "dust.toml")


def run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def one_line_error(rc, err, *words):
    lines = [x for x in err.splitlines() if x.strip()]
    assert rc == 2, err
    assert len(lines) == 1 and lines[0].startswith("qjulia: error: "), err
    assert "Traceback" not in err and "Warning:" not in err
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def warnings_of(err):
    return [x for x in err.splitlines() if x.startswith("qjulia: warning: ")]


# ----------------------------------------------------------------------------
# 2. a slice that misses the set: a clean "no surface", at every resolution

@pytest.mark.parametrize("n", [32, 64, 128])
def test_slice_that_misses_the_set_is_a_clean_error(tmp_path, capsys, n):
    out = tmp_path / "x.stl"
    rc, _, e = run(capsys, "mesh", CLASSIC, "-o", out, "--resolution", n, "--slice", 1.45, "--quiet")
    one_line_error(rc, e, "no surface in bounds")
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_flood_of_no_seeds_is_empty():
    """The flood fill from no seed visits nothing (it crashed reshaping an empty array)."""
    from qjulia.fractal.params import pack_julia
    from qjulia.meshing.sampling import Grid, flood_subblocks
    from qjulia.scene import Julia
    j = Julia(c=(-0.2, 0.8, 0.0, 0.0), iterations=8, bailout=16.0)
    sf, out = flood_subblocks(Grid.cube(1.5, 32), pack_julia(j, 8), 0.01, np.zeros(0, np.int64))
    assert sf.origins.shape == (0, 3) and sf.values.shape[0] == 0 and out.size == 0
    assert sf.stats["active_blocks"] == 0 and sf.stats["de_evals"] == 0


# ----------------------------------------------------------------------------
# 3. huge finite values refused up front

@pytest.mark.parametrize("flag,value,words", [
    ("--size-mm", "1e308", ["print.size_mm", "10000"]),
    ("--size-mm", "0.01", ["print.size_mm", "0.1"]),
    ("--bounds", "1e308", ["mesh.bounds", "1000"]),
    ("--bounds", "5000", ["mesh.bounds", "1000"]),
    ("--min-thickness-mm", "1000", ["print.min_thickness_mm", "0.25", "80"]),
    ("--hollow", "50", ["print.hollow_mm", "0.5"]),
    ("--drain-mm", "41", ["print.drain_mm", "0.5"]),
])
def test_huge_values_are_refused_before_any_work(tmp_path, capsys, flag, value, words):
    out = tmp_path / "m.stl"
    out.write_bytes(b"the user's own mesh")
    t0 = time.perf_counter()
    rc, _, e = run(capsys, "mesh", CLASSIC, "-o", out, flag, value, "--quiet")
    one_line_error(rc, e, *words)
    assert time.perf_counter() - t0 < 5.0, "refused only after some work"
    assert out.read_bytes() == b"the user's own mesh" and sorted(os.listdir(tmp_path)) == ["m.stl"]


def test_limits_scale_with_the_print_size(tmp_path, capsys):
    """The thickness limit is a share of the print size, not a constant: 6 mm walls are
    refused at 20 mm and taken at 200 mm (where the scene check passes and meshing starts)."""
    from qjulia.scene import PrintSettings, SceneError
    with pytest.raises(SceneError, match="min_thickness_mm"):
        PrintSettings(size_mm=20.0, min_thickness_mm=6.0)
    assert PrintSettings(size_mm=200.0, min_thickness_mm=6.0).min_thickness_mm == 6.0
    with pytest.raises(SceneError, match="tolerance_mm"):
        PrintSettings(size_mm=20.0, tolerance_mm=2.5)
    assert PrintSettings(size_mm=200.0, tolerance_mm=2.5).tolerance_mm == 2.5


# ----------------------------------------------------------------------------
# 4. silent nonsense: refused, or said

def test_level_larger_than_the_set_is_refused(tmp_path, capsys):
    out = tmp_path / "m.stl"
    rc, _, e = run(capsys, "mesh", CLASSIC, "-o", out, "--level", 100, "--resolution", 32, "--quiet")
    one_line_error(rc, e, "mesh.level", "blob")
    assert not out.exists()


def test_large_level_is_warned_about(tmp_path, capsys):
    from qjulia import Scene
    from qjulia.meshing.pipeline import check_grid, mesh_grid
    s = Scene.from_toml(CLASSIC)
    R = s.julia.slice_radius
    grid = mesh_grid(s, 64)
    assert not any("level" in w for w in check_grid(s, grid, 0.5 * grid.h))
    w = check_grid(s, grid, 0.3 * R)
    assert any("mesh.level" in x and "rounds off" in x for x in w), w


def inside_scene(tmp_path):
    p = tmp_path / "inside.toml"
    p.write_text('[julia]\nc = [-0.2, 0.8, 0.0, 0.0]\n[camera]\nposition = [0.0, 0.0, 0.05]\n'
                 'look_at = [0.0, 1.0, 0.0]\n')
    return p


def test_camera_inside_the_set_is_warned_about(tmp_path, capsys):
    """For a connected c the origin lies in the filled set (the critical orbit is bounded):
    an eye there sees the set at distance 0 in every pixel."""
    rc, _, e = run(capsys, "render", inside_scene(tmp_path), "-o", tmp_path / "a.png", "--size", "24x24", "--quiet")
    assert rc == 0, e
    w = warnings_of(e)
    assert len(w) == 1 and "inside the set" in w[0], e


def test_full_view_and_sparse_dust_are_warned_about(tmp_path, capsys):
    from qjulia import Scene, render
    from qjulia.march.framing import frame_scene
    import dataclasses
    s = Scene.from_toml(CLASSIC)
    s = dataclasses.replace(s, render=dataclasses.replace(s.render, width=40, height=32))
    framed, _ = frame_scene(s)
    assert render(framed).warnings == []               # a framed connected set: nothing to say
    near = dataclasses.replace(framed, camera=dataclasses.replace(framed.camera, zoom=40.0))
    w = render(near).warnings
    assert len(w) == 1 and "fills the whole view" in w[0], w
    far = dataclasses.replace(s, julia=dataclasses.replace(s.julia, c=(5.0, 5.0, 0.0, 0.0), bailout=16.0))
    far = dataclasses.replace(far, render=dataclasses.replace(far.render, width=64, height=64, ssaa=1))
    res = render(frame_scene(far)[0])
    frac = res.stats["hit_fraction"]
    assert 0 < frac < 0.05
    assert len(res.warnings) == 1 and "dust" in res.warnings[0] and f"{100 * frac:.2g} %" in res.warnings[0]


def test_cmap_says_which_marks_are_off_the_map(tmp_path, capsys):
    out = tmp_path / "map.png"
    rc, o, e = run(capsys, "cmap", "-o", out, "--size", "240x200", "--max-iter", 16, "--mark", "100,100,0,0",
                   "--mark", "-0.2,0.8,0,0", os.devnull if False else CLASSIC)
    assert rc == 0, e
    w = warnings_of(e)
    assert len(w) == 1 and "100,100,0,0" in w[0] and "-0.2,0.8" not in w[0] and "outside the map" in w[0]
    assert "3 c marked, 1 of them off the map" in o


def test_cmap_on_map_edges():
    from qjulia.rendering.cmap import CMAP_IM, CMAP_RE, on_map
    assert on_map((CMAP_RE[0], 0, 0, 0)) and on_map((CMAP_RE[1], CMAP_IM[1], 0, 0))
    assert not on_map((CMAP_RE[1] + 1e-9, 0, 0, 0)) and not on_map((0, CMAP_IM[1] + 1e-3, 0, 0))
    assert on_map((0, 0.6, 0.8, 0)) and not on_map((0, 1.0, 1.0, 0))   # |Im c| = 1, then sqrt(2)


@pytest.mark.parametrize("value", ["2", "nan", "-0.1", "inf"])
def test_validate_min_iou_range(tmp_path, capsys, value):
    rc, _, e = run(capsys, "validate", CLASSIC, tmp_path / "none.stl", "--min-iou", value)
    one_line_error(rc, e, "--min-iou", "[0, 1]")


@pytest.mark.parametrize("value", ["0", "nan", "-1", "inf"])
def test_validate_max_depth_err_range(tmp_path, capsys, value):
    rc, _, e = run(capsys, "validate", CLASSIC, tmp_path / "none.stl", "--max-depth-err", value)
    one_line_error(rc, e, "--max-depth-err")


def test_sidecar_scene_differences():
    from qjulia import Scene
    from qjulia.cli.validate import _other_scene
    s = Scene.from_toml(CLASSIC)
    assert _other_scene(s.to_dict(), s) == ""
    assert _other_scene(None, s) == "" and _other_scene({"julia": "junk"}, s) == ""
    other = Scene.from_toml(EXAMPLES / "crane.toml")
    d = _other_scene(other.to_dict(), s)
    assert "julia.c" in d and ",".join(f"{x:g}" for x in other.julia.c) in d
    import dataclasses
    sliced = dataclasses.replace(s, julia=dataclasses.replace(s.julia, slice=0.25))
    d = _other_scene(sliced.to_dict(), s)
    assert d == "julia.slice 0.25 there, 0 here"


# ----------------------------------------------------------------------------
# 5. messages that name the real problem, before the work

def test_output_that_is_a_directory(tmp_path, capsys):
    d = tmp_path / "out"
    d.mkdir()
    for cmd in (["render", CLASSIC], ["mesh", CLASSIC]):
        rc, _, e = run(capsys, *cmd, "-o", d)
        line = one_line_error(rc, e, "is a directory")
        assert "extension" not in line
    assert list(d.iterdir()) == []


def test_validate_images_that_is_a_file(tmp_path, capsys):
    f = tmp_path / "diffs"
    f.write_text("mine")
    mesh = tmp_path / "m.stl"
    rc, _, e = run(capsys, "mesh", CLASSIC, "-o", mesh, "--resolution", 32, "--quiet")
    assert rc == 0, e
    rc, _, e = run(capsys, "validate", CLASSIC, mesh, "--images", f, "--size", "16x16", "--views", 1)
    one_line_error(rc, e, "--images", "is a file, not a directory")
    assert f.read_text() == "mine"


@pytest.mark.parametrize("cmd", ["render", "validate", "cmap"])
@pytest.mark.parametrize("size", ["0x0", "1x0", "99999x10"])
def test_size_errors_are_worded_alike(tmp_path, capsys, cmd, size):
    args = {"render": ["render", CLASSIC, "-o", tmp_path / "a.png"],
            "validate": ["validate", CLASSIC, tmp_path / "m.stl"],
            "cmap": ["cmap", "-o", tmp_path / "a.png"]}[cmd]
    rc, _, e = run(capsys, *args, "--size", size)
    one_line_error(rc, e, "--size: width and height must be in [", f"got {size}")


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs a /proc file system (Linux)")
def test_output_under_proc_is_refused_before_the_work(capsys):
    t0 = time.perf_counter()
    rc, _, e = run(capsys, "mesh", CLASSIC, "-o", "/proc/qjulia-test.stl", "--resolution", 64, "--quiet")
    one_line_error(rc, e, "/proc", "does not take new files")
    assert time.perf_counter() - t0 < 5.0
    assert not os.path.exists("/proc/qjulia-test.stl")


def test_unreachable_scheduler_fails_at_once(tmp_path, capsys):
    with socket.socket() as s:   # a port nothing listens on: bound, never listening
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        t0 = time.perf_counter()
        rc, _, e = run(capsys, "render", CLASSIC, "-o", tmp_path / "a.png", "--size", "8x8",
                       "--scheduler", f"tcp://127.0.0.1:{port}")
        took = time.perf_counter() - t0
    one_line_error(rc, e, "--scheduler", f"127.0.0.1:{port}", "refused")
    assert took < 10.0, took


def test_animate_over_the_memory_budget_is_refused(tmp_path, capsys):
    out = tmp_path / "a.mp4"
    t0 = time.perf_counter()
    rc, _, e = run(capsys, "animate", CLASSIC, "-o", out, "--frames", 100000, "--size", "4000x4000")
    one_line_error(rc, e, "100000 frames of 4000x4000", "GB", "--max-memory-gb")
    assert time.perf_counter() - t0 < 5.0 and not out.exists()
    from qjulia.distributed.frames import animate_memory_gb
    one = animate_memory_gb(1, 100, 50, 1)
    assert animate_memory_gb(11, 100, 50, 1) - one == pytest.approx(10 * 100 * 50 * 3 / 1e9)
    assert animate_memory_gb(1, 100, 50, 1, 4, 16) - one == pytest.approx(100 * 50 * 5 / 1e9)


# ----------------------------------------------------------------------------
# 12. a dust set that prints as one body says so

def test_dust_bridged_into_bodies_is_said():
    from qjulia.meshing.pipeline import dust_warning
    w = dust_warning(1, 0, 1, [8], 0.01, 0.02)
    assert "1 of the bodies have 8 handles" in w and "0.5 voxel" in w and "--resolution" in w
    assert "handles" not in dust_warning(40, 0, 40, [0] * 40, 0.01, 0.02)
    w = dust_warning(3, 1, 3, [0, 2, 5], 0.004, 0.008)
    assert "2 of the bodies have 7 handles" in w and "closer than 0.008" in w


def test_dust_mesh_reports_its_handles(tmp_path, capsys):
    out = tmp_path / "d.stl"
    rc, _, e = run(capsys, "mesh", DUST, "-o", out, "--resolution", 96, "--no-simplify")
    assert rc == 0, e
    side = json.loads((tmp_path / "d.stl.json").read_text())
    genus = side["stats"]["genus"]
    w = [x for x in side["warnings"] if x.startswith("c is dust")]
    assert len(w) == 1
    assert ("handles" in w[0]) == (genus > 0), (genus, w)


def test_in_bricks_follows_the_resolution_a_tolerance_retry_reaches(capsys):
    """A --tolerance retry meshes a finer grid than the first choice: whether it runs in bricks
    is decided again at that resolution (one process over --max-memory-gb would not be), and a
    job that cannot be bricked is refused in one line."""
    import argparse
    import dataclasses

    from qjulia.cli.common import UsageError
    from qjulia.cli.mesh import _in_bricks, estimate_memory_gb
    from qjulia.scene import Scene

    s = Scene.from_toml(EXAMPLES / "classic.toml")
    args = argparse.Namespace(dense=False, quiet=False, max_memory_gb=estimate_memory_gb(512, False))
    coarse = dataclasses.replace(s, mesh=dataclasses.replace(s.mesh, resolution=256))
    fine = dataclasses.replace(s, mesh=dataclasses.replace(s.mesh, resolution=1024))
    assert _in_bricks(args, coarse, False) is False
    assert _in_bricks(args, coarse, True) is True                  # asked for
    assert capsys.readouterr().err == ""
    assert _in_bricks(args, fine, False) is True
    assert "resolution 1024 needs about" in capsys.readouterr().err
    with pytest.raises(UsageError, match="cannot be bricked"):
        _in_bricks(argparse.Namespace(**{**vars(args), "dense": True}), fine, False)


@pytest.mark.parametrize("code,rc", [(2, 2), ("a message", 1), (0, 1), (None, 1), (256, 1)])
def test_a_library_sys_exit_inside_a_job_is_one_line_never_silent(monkeypatch, capsys, code, rc):
    """A SystemExit from inside a command (not argparse's --help or usage error) was returned as
    its code with nothing printed (exit 2 and not a word), or a str code became a traceback."""
    import qjulia.cli.info as info

    def exits(args):
        raise SystemExit(code)
    monkeypatch.setattr(info, "run_info", exits)
    got, out, err = run(capsys, "info", CLASSIC)
    lines = [x for x in err.splitlines() if x.strip()]
    assert got == rc and len(lines) == 1 and lines[0].startswith("qjulia: error: ") and "SystemExit" in lines[0], err
    assert run(capsys, "--help")[0] == 0 and run(capsys, "render", "--no-such-flag")[0] == 2


def test_a_closed_stdout_pipe_is_no_traceback(tmp_path):
    """``qjulia render ... | head -0``: the reader of stdout is gone before the 'wrote' line.
    The image is written whole (it is committed before the line), stderr holds no traceback,
    and the status is 141 (128 + SIGPIPE), not 1 with a BrokenPipeError."""
    import subprocess
    import sys
    from PIL import Image
    out = tmp_path / "x.png"
    p = subprocess.Popen([sys.executable, "-m", "qjulia", "render", str(EXAMPLES / "classic.toml"),
                          "--size", "24x16", "-o", str(out), "-q"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=tmp_path)
    p.stdout.close()   # before the child has printed anything
    err = p.stderr.read().decode()
    assert p.wait(timeout=300) == 141, err
    assert "Traceback" not in err and "BrokenPipe" not in err, err
    assert Image.open(out).size == (24, 16)
