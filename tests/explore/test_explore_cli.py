"""qjulia explore on the command line (bad input is one line and exit 2; the other commands do
not import the server), the page's files as package data, and the request helpers."""
import dataclasses
import fnmatch
import math
import socket
import subprocess
import sys
import tomllib
from importlib import resources

import pytest

from conftest import EXAMPLES, ROOT
from qjulia.cli import main
from qjulia.explore.server import STATIC_FILES
from qjulia.explore.state import (Limits, RequestError, coarse_scene, inside, orbit_of, print_scene, safe_name,
                                  view_scene)
from qjulia.march.camera import orbit_spec
from qjulia.scene import Camera, RenderSettings, Scene


@pytest.mark.parametrize("argv,word", [
    (["--port", "70000"], "--port"),
    (["--max-size", "99999"], "--max-size"),
    (["--coarse-size", "4"], "--coarse-size"),
    (["--threads", "0"], "--threads"),
    ([str(EXAMPLES / "nope.toml")], "no such scene file"),
    (["--cache", "somewhere"], "--cache"),
    (["--workers", "0"], "--workers"),
])
def test_bad_input_is_one_line_and_exit_2(capsys, argv, word, tmp_path):
    rc = main(["explore", *argv, "--out", str(tmp_path / "o")])
    _, err = capsys.readouterr()
    assert rc == 2 and word in err and err.count("\n") == 1 and "Traceback" not in err


def test_a_taken_port_is_one_line(capsys, tmp_path):
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen(1)
    try:
        rc = main(["explore", "--port", str(s.getsockname()[1]), "--out", str(tmp_path / "o")])
    finally:
        s.close()
    _, err = capsys.readouterr()
    assert rc == 2 and "cannot listen" in err and err.count("\n") == 1


def test_out_must_be_a_folder(capsys, tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["explore", "--out", str(f)]) == 2
    assert "not a folder" in capsys.readouterr().err


def test_other_commands_do_not_import_the_server():
    code = ("import sys; from qjulia.cli.main import build_parser; build_parser().parse_args(['info', 'x.toml']);"
            "print(sorted(m for m in ('starlette', 'uvicorn', 'tomli_w', 'qjulia.explore.server') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True,
                         env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert out.stdout.strip() == "[]"


def test_the_page_files_are_package_data():
    """Every file of static/ is served (STATIC_FILES) and matched by pyproject's package-data
    globs, so a wheel ships it; nothing is served that is not there."""
    files = {p.name for p in (resources.files("qjulia.explore") / "static").iterdir() if p.is_file()}
    assert files == set(STATIC_FILES)
    globs = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]["qjulia.explore"]
    assert all(any(fnmatch.fnmatch(f"static/{f}", g) for g in globs) for f in files)


@pytest.mark.parametrize("az,el", [(0.0, 0.0), (90.0, 10.0), (-135.0, -45.0), (30.0, 89.0)])
def test_orbit_of_inverts_orbit_spec(az, el):
    cam = orbit_spec(Camera(distance=3.0), az, el)
    a, e = orbit_of(cam)
    assert e == pytest.approx(el, abs=1e-9)
    assert math.cos(math.radians(a - az)) == pytest.approx(1.0, abs=1e-12)


def test_view_scene_applies_the_orbit_and_bounds_it():
    s = Scene()
    v = view_scene({"scene": s.to_dict(), "orbit": [45.0, 30.0]}, Limits())
    assert orbit_of(v.camera) == pytest.approx((45.0, 30.0))
    assert dataclasses.replace(v, camera=s.camera) == s
    for orbit in ([0, 91], [float("nan"), 0], "x", [1, 2, 3], [True, 0]):
        with pytest.raises(RequestError):
            view_scene({"scene": s.to_dict(), "orbit": orbit}, Limits())


def test_coarse_scene_keeps_the_aspect_and_one_sample():
    s = Scene(render=RenderSettings(width=800, height=400, ssaa=3))
    c = coarse_scene(s, 160)
    assert (c.render.width, c.render.height, c.render.ssaa) == (160, 80, 1)
    assert coarse_scene(Scene(render=RenderSettings(width=64, height=64)), 160).render.width == 64
    assert dataclasses.replace(c, render=s.render) == s


def test_names_and_paths(tmp_path):
    root = tmp_path.resolve()
    assert safe_name("my-scene_1", ".toml") == "my-scene_1.toml"
    assert safe_name("a.toml", ".toml") == "a.toml"
    for bad in ("../a", "a/b", ".a", "a..b", "", "é", "a" * 65, None):
        with pytest.raises(RequestError):
            safe_name(bad)
    assert inside(root, "a/b.txt") == root / "a" / "b.txt"
    for bad in ("../x", "a/../../x", "/etc/passwd", "a\\..\\x", "x\x00"):
        with pytest.raises(RequestError):
            inside(root, bad)


def test_print_scene_applies_and_validates():
    s = print_scene(Scene(), {"print": {"size_mm": 30.0, "flat_base": True}, "resolution": 40}, Limits())
    assert (s.print.size_mm, s.print.flat_base, s.mesh.resolution) == (30.0, True, 40)
    for bad in ({"print": {"size_mm": -1}}, {"print": {"nope": 1}}, {"resolution": 10 ** 6}, {"resolution": 1.5},
                {"print": {"min_thickness_mm": 50.0}}):
        with pytest.raises(RequestError):
            print_scene(Scene(), bad, Limits())


def test_fast_png_is_the_same_pixels():
    import numpy as np

    from conftest import decode_png
    from qjulia.explore.frames import fast_png
    from qjulia.rendering.image import encode_png, quantize
    img = np.random.default_rng(1).random((17, 23, 3))
    assert np.array_equal(decode_png(fast_png(img)), quantize(img))
    assert np.array_equal(decode_png(fast_png(img)), decode_png(encode_png(img)))


def test_auto_iterations_are_probed_once_per_view_and_reused_while_moving(monkeypatch):
    import qjulia.march.detail as detail
    from qjulia.explore.frames import FrameCache
    calls = []
    monkeypatch.setattr(detail, "resolve_iterations", lambda scene, purpose: (calls.append(scene.camera) or 9, {}))
    s = Scene(julia=dataclasses.replace(Scene().julia, iterations="auto"))
    cache = FrameCache()
    moved = dataclasses.replace(s, camera=orbit_spec(s.camera, 30.0, 10.0))
    assert cache.iterations(s) == 9 and cache.iterations(s) == 9 and len(calls) == 1
    assert cache.iterations(moved, exact=False) == 9 and len(calls) == 1   # a coarse frame: no probe
    assert cache.iterations(moved) == 9 and len(calls) == 2                # the view at rest: its own
    assert cache.iterations(Scene()) == 12 and len(calls) == 2


def test_the_hosts_a_server_answers_to(tmp_path):
    import socket

    from qjulia.explore.server import Config, allowed_hosts, host_ok, origin_ok
    local = Config(scene=Scene(), out=tmp_path, host="127.0.0.1", port=9000)
    assert allowed_hosts(local) == {"127.0.0.1", "localhost", "[::1]"}
    lan = Config(scene=Scene(), out=tmp_path, host="192.168.7.7", port=9000)
    assert allowed_hosts(lan) == {"192.168.7.7"}
    assert host_ok(lan, "192.168.7.7:9000") and not host_ok(lan, "localhost:9000")
    assert origin_ok(lan, "http://192.168.7.7:9000") and not origin_ok(lan, "http://192.168.7.7:9001")
    every = Config(scene=Scene(), out=tmp_path, host="0.0.0.0", port=9000)
    assert {"localhost", socket.gethostname().lower()} <= allowed_hosts(every)
    assert "0.0.0.0" not in allowed_hosts(every) and not host_ok(every, "evil.example:9000")


def test_ctrl_c_stops_the_server_cleanly(tmp_path):
    """Ctrl-C is how a server stops: exit 0, a line saying so, no traceback, no 'interrupted'."""
    import os
    import signal
    import urllib.request
    p = subprocess.Popen([sys.executable, "-m", "qjulia", "explore", "--port", "0", "--out", str(tmp_path / "o")],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        url = p.stdout.readline().split()[-1]
        assert urllib.request.urlopen(url + "api/state", timeout=30).status == 200
        p.send_signal(signal.SIGINT)
        rc = p.wait(30)
    finally:
        if p.poll() is None:
            p.kill()
    err = p.stderr.read()
    assert rc == 0 and "stopped" in err and "Traceback" not in err and "interrupted" not in err, err
