import json

import numpy as np
import pytest

from qjulia.cli import main

from conftest import EXAMPLES, decode_png

CLASSIC = str(EXAMPLES / "classic.toml")


def run(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_render_good_scene_with_stats(tmp_path, capsys):
    out = tmp_path / "a.png"
    js = tmp_path / "a.json"
    buf = tmp_path / "a.npz"
    rc, o, e = run(capsys, "render", CLASSIC, "-o", str(out), "--size", "40x30", "--ssaa", "1",
                   "--json", str(js), "--buffers", str(buf))
    assert rc == 0, e
    img = decode_png(out.read_bytes())
    assert img.shape == (30, 40, 3)
    st = json.loads(js.read_text())
    for k in ("elapsed_s", "width", "height", "rays", "de_evals", "julia_iterations", "hit_fraction", "backend"):
        assert k in st
    assert st["width"] == 40 and st["height"] == 30 and st["rays"] == 1200
    assert st["de_evals"] > st["rays"] * st["hit_fraction"]
    assert 0 < st["hit_fraction"] < 1
    z = np.load(buf)
    assert z["mask"].shape == (30, 40) and z["normals"].shape == (30, 40, 3)
    assert np.all(np.isfinite(z["depth"][z["mask"]]))


def test_overrides(tmp_path, capsys):
    js = tmp_path / "s.json"
    rc, _, e = run(capsys, "render", CLASSIC, "-o", str(tmp_path / "o.png"), "--size", "24x16",
                   "--c", "-1,0.2,0,0", "--iterations", "7", "--ssaa", "2", "--mode", "steps",
                   "--json", str(js))
    assert rc == 0, e
    st = json.loads(js.read_text())
    assert st["iterations"] == 7 and st["ssaa"] == 2 and st["rays"] == 24 * 16 * 4
    assert st["scene"]["julia"]["c"] == [-1.0, 0.2, 0.0, 0.0]
    assert st["scene"]["render"]["mode"] == "steps"


def test_random_c_is_reproducible(tmp_path, capsys):
    cs = []
    for i in range(2):
        js = tmp_path / f"r{i}.json"
        rc, _, e = run(capsys, "render", CLASSIC, "-o", str(tmp_path / f"r{i}.png"), "--size", "8x8",
                       "--c", "random", "--seed", "7", "--json", str(js))
        assert rc == 0, e
        cs.append(json.loads(js.read_text())["scene"]["julia"]["c"])
    assert cs[0] == cs[1] and all(-1 <= x <= 1 for x in cs[0])


@pytest.mark.parametrize("mode", ["steps", "depth", "normals", "iterations"])
def test_value_maps(tmp_path, capsys, mode):
    out = tmp_path / f"{mode}.png"
    rc, _, e = run(capsys, "render", CLASSIC, "-o", str(out), "--size", "32x32", "--mode", mode, "--exposure")
    assert rc == 0, e
    img = decode_png(out.read_bytes())
    assert img.max() > img.min()


def test_info(capsys):
    rc, o, _ = run(capsys, "info", CLASSIC)
    assert rc == 0 and "connected" in o and "R(c)" in o
    rc, o, _ = run(capsys, "info", str(EXAMPLES / "dust.toml"), "--json")
    info = json.loads(o)
    assert info["connected"] is False and info["escape_radius"] > 1


def test_16_bit_png(tmp_path, capsys):
    out = tmp_path / "deep.png"
    rc, _, e = run(capsys, "render", CLASSIC, "-o", str(out), "--size", "16x16", "--bit-depth", "16")
    assert rc == 0, e
    img = decode_png(out.read_bytes())
    assert img.dtype == np.uint16 and img.max() > 255


BAD_SCENES = {
    "malformed": ("[julia\n", "malformed TOML"),
    "unknown_key": ("[julia]\niteratons = 3\n", "did you mean 'iterations'"),
    "wrong_type": ("[render]\nwidth = 'wide'\n", "render.width: expected an integer"),
    "nan": ("[julia]\nc = [nan, 0, 0, 0]\n", "must be finite"),
    "inf": ("[camera]\nfov = inf\n", "must be finite"),
    "zero_size": ("[render]\nwidth = 0\n", "render.width: must be >= 1"),
    "negative_res": ("[mesh]\nresolution = -1\n", "mesh.resolution"),
    "fov": ("[camera]\nfov = 180\n", "camera.fov"),
    "zero_vector": ("[camera]\nup = [0, 0, 0]\n", "camera.up"),
    "up_parallel": ("[camera]\nposition = [0, 0, 3]\nup = [0, 0, 1]\n", "parallel"),
}


@pytest.mark.parametrize("name", sorted(BAD_SCENES))
def test_bad_scene_exit_2_no_output(tmp_path, capsys, name):
    text, msg = BAD_SCENES[name]
    scene = tmp_path / "bad.toml"
    scene.write_text(text)
    out = tmp_path / "out.png"
    rc, o, e = run(capsys, "render", str(scene), "-o", str(out))
    assert rc == 2
    assert msg in e and "Traceback" not in e and e.count("\n") == 1
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["bad.toml"]


@pytest.mark.parametrize("argv,msg", [
    (["--size", "12"], "--size: expected WxH"),
    (["--c", "1,2"], "--c: expected 4"),
    (["--iterations", "many"], "--iterations"),
    (["--ssaa", "0"], "render.ssaa"),
    (["--epsilon", "-3"], "render.epsilon"),
    (["--mode", "x"], "--mode"),
])
def test_bad_flags_exit_2(tmp_path, capsys, argv, msg):
    out = tmp_path / "o.png"
    rc, _, e = run(capsys, "render", CLASSIC, "-o", str(out), *argv)
    assert rc == 2 and msg in e and "Traceback" not in e
    assert not out.exists()


def test_bad_output_paths(tmp_path, capsys, monkeypatch):
    rc, _, e = run(capsys, "render", CLASSIC, "-o", str(tmp_path / "x.jpg"))
    assert rc == 2 and "unknown output extension" in e
    rc, _, e = run(capsys, "render", CLASSIC, "-o", str(tmp_path / "missing" / "x.png"))
    assert rc == 2 and "does not exist" in e
    # a directory the user cannot write to (simulated: CI runs as root, who may write anywhere)
    import qjulia.io.files as X
    monkeypatch.setattr(X.os, "access", lambda p, mode: False)
    rc, _, e = run(capsys, "render", CLASSIC, "-o", str(tmp_path / "x.png"))
    assert rc == 2 and "not writable" in e
    assert not (tmp_path / "x.png").exists()


def test_a_scene_that_is_not_utf8(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b"[julia]\nc = [0, 0, 0, 0] # \xff\xfe\n")
    rc, _, e = run(capsys, "info", str(bad))
    assert rc == 2 and "not a UTF-8 text file" in e and e.count("\n") == 1


def test_failed_run_keeps_existing_output(tmp_path, capsys):
    out = tmp_path / "keep.png"
    out.write_bytes(b"precious")
    bad = tmp_path / "bad.toml"
    bad.write_text("[render]\nwidth = -5\n")
    rc, _, _ = run(capsys, "render", str(bad), "-o", str(out))
    assert rc == 2 and out.read_bytes() == b"precious"


def test_interrupt_leaves_previous_file(tmp_path, capsys, monkeypatch):
    out = tmp_path / "keep.png"
    out.write_bytes(b"precious")
    import qjulia.rendering.pipeline as R

    def boom(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(R, "render", boom)
    rc, _, e = run(capsys, "render", CLASSIC, "-o", str(out), "--size", "8x8")
    assert rc == 130 and "interrupted" in e
    assert out.read_bytes() == b"precious"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.png"]


def test_numpy_backend_matches_numba(tmp_path, capsys):
    imgs = []
    for b in ("numba", "numpy"):
        out = tmp_path / f"{b}.png"
        rc, _, e = run(capsys, "render", CLASSIC, "-o", str(out), "--size", "24x24", "--ssaa", "1",
                       "--shadows", "none", "--backend", b)
        assert rc == 0, e
        imgs.append(decode_png(out.read_bytes()).astype(int))
    assert np.abs(imgs[0] - imgs[1]).max() <= 1


def test_render_memory_budget_checked_before_work(tmp_path, capsys):
    out = tmp_path / "huge.png"
    # (over the budget a render is tiled; even its tiles' estimate, 1.9 GB here, is over 1 GB)
    rc, _, e = run(capsys, "render", CLASSIC, "-o", str(out), "--size", "20000x20000", "--ssaa", "4",
                   "--max-memory-gb", "1")
    assert rc == 2 and "GB" in e and "--max-memory-gb" in e
    assert not out.exists()


@pytest.mark.parametrize("gb", ["nan", "0", "-1", "inf"])
def test_render_memory_budget_must_be_a_positive_number(tmp_path, capsys, gb):
    """--max-memory-gb sets the tiling and the budget's supersampling cap: nonsense is refused
    in one line before any work (nan had rendered in one piece, 0 tried tiles)."""
    out = tmp_path / "x.png"
    rc, _, e = run(capsys, "render", CLASSIC, "-o", str(out), "--size", "8x8", "--max-memory-gb", gb)
    assert rc == 2 and "--max-memory-gb: must be a positive number" in e and len(e.strip().splitlines()) == 1
    assert not out.exists()


def test_budget_that_cannot_fit_even_at_ssaa_1_is_refused(tmp_path, capsys, monkeypatch):
    """--target-psnr renders its tries in one piece (never tiled): where even ssaa 1 does not
    fit the memory budget twice over, one line and exit 2 before any work."""
    from qjulia.march import framing
    out = tmp_path / "x.png"
    probes = []
    real = framing.frame_scene
    monkeypatch.setattr(framing, "frame_scene", lambda *a, **k: probes.append(1) or real(*a, **k))
    rc, _, e = run(capsys, "render", CLASSIC, "-o", str(out), "--size", "32x32", "--target-psnr", "30",
                   "--max-memory-gb", "0.01")
    assert rc == 2 and "--target-psnr" in e and "GB" in e and len(e.strip().splitlines()) == 1
    assert not out.exists() and not probes   # refused before the framing probe


def test_auto_iterations_says_what_it_chose(tmp_path, capsys):
    js = tmp_path / "a.json"
    rc, o, e = run(capsys, "render", CLASSIC, "-o", str(tmp_path / "a.png"), "--size", "48x48",
                   "--iterations", "auto", "--json", str(js))
    assert rc == 0, e
    st = json.loads(js.read_text())
    auto = st["iterations_auto"]
    assert f"auto iterations: chose {st['iterations']}" in o
    assert st["iterations"] == auto["chosen"] and auto["probe"][-1]["iterations"] == st["iterations"]
    last = auto["probe"][-1]
    assert last["mask_change"] <= 0.005 and last["depth_change_p95"] <= 0.5
    # every smaller candidate failed the half-pixel test
    assert all(p["mask_change"] > 0.005 or p["depth_change_p95"] > 0.5 for p in auto["probe"][:-1])


def test_target_psnr_caps_the_rules_extra_reference_levels(tmp_path, capsys, monkeypatch):
    """`render --target-psnr` measures at most EXTENDED_TRIES_MAX tries against more reference
    levels: every try here is over the target without a certificate (the measurement faked),
    only the first is measured further, the others are judged by their own measurement; the
    JSON's budget says so (the cap, tries_capped, each try's extension_capped, the levels only
    the extension rendered and their DE evaluations) and so does the NOT-met line."""
    from qjulia.validate import reference as R
    from qjulia.validate.budget import EXTENDED_TRIES_MAX, EXTRA_LEVELS

    def fake(image, hit, t, scene, setting, *, max_level=None, **kw):
        top = 9 if max_level is None else max_level
        db = 40.0 + setting[0]
        return R.Measurement(db, db - 1, db + 1, -0.4, 0.5, None, 1.0, 0.0, False, "figure",
                             levels=[{**R._level_settings(k), "level": k, "de_evals": 1000 * k, "step_psnr_db": 60.0}
                                     for k in range(4, top + 1)],
                             reference_level=top, setting_level=3)
    monkeypatch.setattr(R, "measure", fake)
    out = tmp_path / "x.png"
    rc, o, e = run(capsys, "render", CLASSIC, "-o", str(out), "--size", "16x12", "--target-psnr", "30", "--json",
                   str(tmp_path / "x.json"), "--reference-cache", "none")
    assert rc == 0, e
    b = json.loads((tmp_path / "x.json").read_text())["budget"]
    tries = b["tries"]
    assert len(tries) > EXTENDED_TRIES_MAX and not b["met"]
    assert [t["extra_levels"] for t in tries] == [EXTRA_LEVELS] * EXTENDED_TRIES_MAX + [0] * (len(tries) - EXTENDED_TRIES_MAX)
    assert [t["extension_capped"] for t in tries] == [False] * EXTENDED_TRIES_MAX + [True] * (len(tries) - EXTENDED_TRIES_MAX)
    assert b["tries_capped"] == len(tries) - EXTENDED_TRIES_MAX and b["extended_tries_max"] == EXTENDED_TRIES_MAX
    assert b["extra_reference_levels"] == [10, 11] and b["extra_de_evals"] == 21000
    line = next(x for x in o.splitlines() if x.startswith("budget 30 dB NOT met"))
    assert "2 more reference levels for an uncertified figure (21,000 DE evaluations)" in line
    assert f"the cost cap: {EXTENDED_TRIES_MAX} try per budget" in line
    assert f"{len(tries) - EXTENDED_TRIES_MAX} more at or above the target uncertified" in line
