"""The command line as a new user meets it: help with defaults, random c that is connected
and says what it drew, camera options, the c map, info that explains itself, and framing
that keeps random sets inside the image."""
import argparse
import json

import numpy as np
import pytest

from qjulia.cli import main
from qjulia.cli.main import build_parser
from qjulia.fractal.classify import critical_escape, is_dust, random_c

from conftest import EXAMPLES, decode_png

CLASSIC = str(EXAMPLES / "classic.toml")


def run(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def subparsers():
    p = build_parser()
    sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    return p, sub.choices


def option_actions(parser):
    return [a for a in parser._actions if a.option_strings
            and not isinstance(a, (argparse._HelpAction, argparse._VersionAction))]


def test_every_option_has_help_text():
    _, subs = subparsers()
    missing = [f"{name} {a.option_strings[0]}" for name, sp in subs.items() for a in option_actions(sp)
               if not (a.help or "").strip()]
    assert not missing, missing


def test_every_option_shows_its_default():
    """Each option's formatted help names its default (or says it is required)."""
    _, subs = subparsers()
    bad = []
    for name, sp in subs.items():
        fmt = sp._get_formatter()
        for a in option_actions(sp):
            text = fmt._expand_help(a)
            if "default" not in text and "(required)" not in text:
                bad.append(f"{name} {a.option_strings[0]}: {text}")
    assert not bad, "\n".join(bad)


def test_subcommand_help_shows_real_defaults(capsys):
    rc, out, _ = run(capsys, "render", "--help")
    assert rc == 0
    flat = " ".join(out.split())
    assert "--ssaa N" in out and "render.ssaa, else 1)" in flat
    assert "render.width x render.height, else 512x512)" in flat
    assert "camera.distance, else auto)" in flat and "render.material, else classic)" in flat
    assert "(default: numba)" in flat and "(default: 8.0)" in flat


def test_top_level_help_has_an_example_per_subcommand(capsys):
    rc, out, _ = run(capsys, "--help")
    assert rc == 0 and "Traceback" not in out
    _, subs = subparsers()
    for name in subs:
        assert any(line.strip().startswith(f"qjulia {name} ") for line in out.splitlines()), name
    assert "compiles" in out          # the first-run wait is announced


def test_info_explains_what_it_prints(capsys):
    rc, out, _ = run(capsys, "info", CLASSIC)
    assert rc == 0
    assert "escape radius" in out and "Mandelbrot" in out and "connected" in out
    assert "half a voxel" in out and "camera" in out
    rc, out, _ = run(capsys, "info", str(EXAMPLES / "dust.toml"))
    assert "dust" in out and "separate pieces" in out


@pytest.mark.parametrize("seed", range(1, 21))
def test_random_c_is_connected_and_stays_inside_the_frame(tmp_path, capsys, seed):
    """--c random (default kind: connected) prints the c it drew; the auto-framed render of
    that c has no hit pixel on the image border."""
    js, buf = tmp_path / "s.json", tmp_path / "b.npz"
    rc, out, err = run(capsys, "render", CLASSIC, "-o", str(tmp_path / "r.png"), "--size", "40x40", "--ssaa", "1",
                       "--c", "random", "--seed", str(seed), "--json", str(js), "--buffers", str(buf))
    assert rc == 0, err
    c = json.loads(js.read_text())["scene"]["julia"]["c"]
    assert not is_dust(c)
    assert f"--c {','.join(f'{x:g}' for x in c)}" in out and "connected" in out
    mask = np.load(buf)["mask"]
    assert mask.any()
    assert not (mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any())


def test_random_dust_draws_dust(capsys):
    rc, out, _ = run(capsys, "info", CLASSIC, "--c", "random-dust", "--seed", "2", "--json")
    info = json.loads(out)       # nothing but JSON on stdout
    assert rc == 0 and info["connected"] is False and is_dust(info["c"])
    assert tuple(info["c"]) == random_c(2, dust=True)


def test_random_c_kinds_over_many_seeds():
    assert not any(is_dust(random_c(s)) for s in range(50))
    assert all(is_dust(random_c(s, dust=True)) for s in range(50))
    assert random_c(5) == random_c(5) != random_c(6)


def test_critical_escape_agrees_with_the_dust_test():
    rng = np.random.default_rng(0)
    re, im = rng.uniform(-2, 0.5, 400), rng.uniform(0, 1.2, 400)
    n = critical_escape(re, im, 4096)
    assert n.shape == (400,) and n.dtype == np.int32
    assert np.array_equal(n >= 4096, [not is_dust((a, b, 0, 0)) for a, b in zip(re, im)])
    assert critical_escape(np.array(0.0), np.array(0.0)) == 256 and critical_escape(1.0, 0.0) < 5


def test_camera_options(tmp_path, capsys):
    def cam(*argv):
        js = tmp_path / "c.json"
        rc, out, err = run(capsys, "render", CLASSIC, "-o", str(tmp_path / "c.png"), "--size", "24x24",
                           "--json", str(js), *argv)
        assert rc == 0, err
        return json.loads(js.read_text()), out
    st, out = cam("--orbit", "90,0")
    x, y, z = st["camera"]["position"]
    assert x > 1 and abs(y) < 1e-9 and abs(z) < 1e-9
    assert "distance" in out and "auto" in out
    st, _ = cam("--distance", "6")
    assert st["camera"]["distance"] == pytest.approx(6.0) and "framing" not in st
    st2, _ = cam("--distance", "6", "--zoom", "2")
    import math
    half = math.tan(math.radians(st["camera"]["fov"]) / 2)
    assert math.tan(math.radians(st2["camera"]["fov"]) / 2) == pytest.approx(half / 2)
    st, _ = cam("--look-at", "0.2,0,0", "--orbit", "0,90", "--distance", "5")
    assert np.allclose(st["camera"]["position"], (0.2, 0, 5))
    assert st["scene"]["camera"]["look_at"] == [0.2, 0.0, 0.0]


@pytest.mark.parametrize("argv,msg", [
    (["--orbit", "10"], "--orbit: expected 2"),
    (["--orbit", "0,120"], "--orbit: elevation must be in [-90, 90]"),
    (["--distance", "near"], "--distance: expected a number or 'auto'"),
    (["--distance", "-1"], "camera.distance: must be > 0"),
    (["--zoom", "0"], "camera.zoom: must be > 0"),
    (["--look-at", "1,2"], "--look-at: expected 3"),
    (["--material", "velvet"], "--material"),
    (["--exposure", "max"], "--exposure"),
])
def test_bad_camera_and_look_options_exit_2(tmp_path, capsys, argv, msg):
    out = tmp_path / "o.png"
    rc, _, e = run(capsys, "render", CLASSIC, "-o", str(out), *argv)
    assert rc == 2 and msg in e and "Traceback" not in e and e.count("\n") == 1
    assert not out.exists()


def test_look_options_reach_the_renderer(tmp_path, capsys):
    js = tmp_path / "l.json"
    out = tmp_path / "l.png"
    rc, _, e = run(capsys, "render", CLASSIC, "-o", str(out), "--size", "16x16", "--material", "gold", "--ao", "de",
                   "--fog", "0.5", "--glow", "0.3", "--transparent", "--exposure", "off", "--json", str(js))
    assert rc == 0, e
    r = json.loads(js.read_text())["scene"]["render"]
    assert (r["material"], r["ao"], r["fog"], r["glow"], r["transparent"], r["exposure"]) == \
        ("gold", "de", 0.5, 0.3, True, False)
    assert decode_png(out.read_bytes()).shape == (16, 16, 4)


def test_cmap_draws_the_plane_and_marks(tmp_path, capsys):
    out = tmp_path / "map.png"
    rc, o, e = run(capsys, "cmap", "-o", str(out), "--size", "400x260", str(EXAMPLES / "classic.toml"),
                   "--mark", "0.2,0,0,0")
    assert rc == 0, e
    assert "2 c marked" in o
    img = decode_png(out.read_bytes())
    assert img.shape == (260, 400, 3)
    from qjulia.rendering.cmap import CMAP_IM, CMAP_RE, _MARGIN
    left, top, right, bottom = _MARGIN
    pw, ph = 400 - left - right, 260 - top - bottom

    def at(re, im):
        col = left + int((re - CMAP_RE[0]) / (CMAP_RE[1] - CMAP_RE[0]) * pw)
        row = top + int((CMAP_IM[1] - im) / (CMAP_IM[1] - CMAP_IM[0]) * ph)
        return img[row, col].astype(int)
    gold, blue = at(-0.3, 0.3), at(-1.8, 1.1)      # inside the main cardioid; far outside
    assert gold[0] > 200 and gold[2] < 150 and blue[2] > blue[0]
    red = at(-0.2, 0.8)                             # the classic's ring
    assert red[0] > 150 and red[1] < 90


def test_cmap_bad_input(tmp_path, capsys):
    rc, _, e = run(capsys, "cmap", "-o", str(tmp_path / "m.png"), "--mark", "1,nan,0,0")
    assert rc == 2 and "--mark" in e
    rc, _, e = run(capsys, "cmap", "-o", str(tmp_path / "m.jpg"))
    assert rc == 2 and "unknown output extension" in e
    assert list(tmp_path.iterdir()) == []
