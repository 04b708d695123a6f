"""Tiled renders (qjulia.distributed.tiles, qjulia render --tile / --workers): the assembled
PNG is the image rendered in one piece, pixel for pixel, for tiles that do not divide the
image, shading that depends on image-wide numbers, value maps and 16-bit RGBA; the image-wide
numbers come from a subsample on big images and the tiles still agree; the cache resumes."""
import dataclasses

import numpy as np
import pytest

from conftest import EXAMPLES, decode_png, example_scene
from qjulia.cli import main
from qjulia.distributed.tiles import render_tiled, tiled_memory_gb
from qjulia.rendering import pipeline
from qjulia.rendering.image import encode_png
from qjulia.rendering.pipeline import render


def scene_with(w, h, **rs):
    s = example_scene("classic")
    return dataclasses.replace(s, render=dataclasses.replace(s.render, width=w, height=h, **rs))


LOOKS = {
    "shaded": dict(ssaa=2, shadows="soft", ao="de", fog=0.5, glow=0.5),
    "steps": dict(ssaa=1, mode="steps", exposure="auto"),
    "rgba16": dict(ssaa=1, transparent=True, bit_depth=16, ao="steps", normals="central"),
}


@pytest.mark.parametrize("look", LOOKS)
def test_tiles_assemble_to_the_whole_image(tmp_path, look):
    s = scene_with(150, 110, **LOOKS[look])
    st = render_tiled(s, tmp_path / "t.png", tile=64)
    assert st["tiles"] == 3 * 2
    whole = render(s)
    tiled = decode_png((tmp_path / "t.png").read_bytes())
    assert np.array_equal(tiled, decode_png(encode_png(whole.image, s.render.bit_depth)))
    assert st["hits"] == int(whole.hits.hit.sum())


def test_subsampled_image_stats_still_give_identical_tiles(tmp_path, monkeypatch):
    real = pipeline.stats_stride
    monkeypatch.setattr(pipeline, "stats_stride", lambda w, h, n, limit=None: real(w, h, n, limit=2000))
    s = scene_with(120, 90, ssaa=1, shadows="hard", ao="de", glow=0.3)
    assert pipeline.stats_stride(120, 90, 1) > 1
    st = render_tiled(s, tmp_path / "t.png", tile=50)
    assert st["image_stats"]["stride"] > 1
    whole = render(s)
    assert np.array_equal(decode_png((tmp_path / "t.png").read_bytes()), decode_png(encode_png(whole.image)))


def test_cached_tiles_on_two_workers_resume(tmp_path, dask2):
    s = scene_with(96, 96, ssaa=1)
    a = render_tiled(s, tmp_path / "a.png", tile=32, engine=dask2, cache=tmp_path / "c")
    assert a["computed_tiles"] == 9 and a["workers"] == 2
    for p in sorted((tmp_path / "c").glob("*/tile-*"))[:4]:
        p.unlink()
    b = render_tiled(s, tmp_path / "b.png", tile=32, cache=tmp_path / "c")
    assert (b["computed_tiles"], b["cached_tiles"]) == (4, 5)
    assert (tmp_path / "a.png").read_bytes() == (tmp_path / "b.png").read_bytes()


def test_tiled_memory_estimate_is_bounded_by_the_tile_and_the_output():
    one_piece = 16384 * 16384 * 200 / 1e9
    est = tiled_memory_gb(16384, 16384, 1, 512)
    assert est < 2.0 < one_piece
    assert tiled_memory_gb(16384, 16384, 1, 256) <= est


def test_cli_tiles_equal_one_piece_and_refuse_buffers(tmp_path, capsys):
    argv = ["render", str(EXAMPLES / "classic.toml"), "--size", "100x80", "--ssaa", "1", "-q"]
    assert main(argv + ["-o", f"{tmp_path}/one.png"]) == 0
    assert main(argv + ["-o", f"{tmp_path}/t.png", "--tile", "32"]) == 0
    assert "in 12 tiles of 32" in capsys.readouterr().out
    a, b = (decode_png((tmp_path / n).read_bytes()) for n in ("one.png", "t.png"))
    assert np.array_equal(a, b)
    rc = main(argv + ["-o", f"{tmp_path}/x.png", "--tile", "32", "--buffers", f"{tmp_path}/b.npz"])
    err = capsys.readouterr().err
    assert rc == 2 and "--buffers" in err and not (tmp_path / "x.png").exists()


def test_cli_over_the_budget_renders_in_tiles_and_says_so(tmp_path, capsys, monkeypatch):
    import qjulia.distributed.tiles as T
    calls = []

    def fake(scene, out, **kw):   # the decision only: a 16384^2 render is minutes of work
        calls.append((scene.render.width, kw["tile"]))
        return {"width": 16384, "height": 16384, "tiles": 1024, "tile": kw["tile"], "engine": "in-process",
                "elapsed_s": 0.0, "hit_fraction": 0.0, "cached_tiles": 0}
    monkeypatch.setattr(T, "render_tiled", fake)
    argv = ["render", str(EXAMPLES / "classic.toml"), "--size", "16384x16384", "--ssaa", "1", "-o",
            f"{tmp_path}/big.png"]
    assert main(argv + ["--max-memory-gb", "4"]) == 0
    err = capsys.readouterr().err
    assert calls == [(16384, 512)] and "over the 4 GB budget: rendering in tiles" in err
    assert main(argv + ["--max-memory-gb", "1", "-q"]) == 2
    assert "in tiles of 512 needs about" in capsys.readouterr().err and len(calls) == 1
