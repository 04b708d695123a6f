import dataclasses
import json

import numpy as np
import pytest
import trimesh

from qjulia import Scene
from qjulia.cli import main
from qjulia.meshing.pipeline import mesh
from qjulia.meshing.repair import manifold_gate
from conftest import EXAMPLES, example_scenes
from oracles.gltf import display_colors, primitive
from oracles.solid import assert_closed_solid, edge_defects


def small(path, n=64):
    s = Scene.from_toml(path)
    return dataclasses.replace(s, mesh=dataclasses.replace(s.mesh, resolution=n))


@pytest.fixture(scope="module")
def example_meshes():
    return {p.stem: mesh(small(p), simplify=False) for p in example_scenes()}


@pytest.mark.parametrize("path", example_scenes(), ids=lambda p: p.stem)
@pytest.mark.parametrize("ext", [".stl", ".glb", ".3mf"])
def test_examples_round_trip_watertight(example_meshes, tmp_path, path, ext):
    from qjulia.meshing.export import write_mesh
    res = example_meshes[path.stem]
    out = tmp_path / f"m{ext}"
    write_mesh(out, res.vertices, res.faces)
    m = trimesh.load(out, force="mesh")
    assert m.is_watertight and m.is_winding_consistent
    assert m.volume > 0
    assert len(m.faces) == len(res.faces)
    assert edge_defects(np.asarray(m.faces)) == {"boundary": 0, "repeated": 0, "self_loops": 0}
    gate = manifold_gate(np.asarray(m.vertices), np.asarray(m.faces))
    assert gate["manifold_status"] == "NoError"
    if ext == ".3mf":  # millimetres: the longest side is print.size_mm
        ext_mm = m.bounds[1] - m.bounds[0]
        assert abs(ext_mm.max() - res.stats["size_mm"]) < 1e-3 * res.stats["size_mm"]


def test_simplified_mesh_is_valid_and_smaller():
    s = small(EXAMPLES / "classic.toml", 96)
    full = mesh(s, simplify=False)
    red = mesh(s, target_faces=full.stats["faces"] // 10)
    assert red.stats["simplified"]
    assert red.stats["faces"] <= full.stats["faces"] // 10 + 10
    m = assert_closed_solid(red.vertices, red.faces)          # the written file, counted here
    assert abs(m.volume - full.stats["volume"]) / full.stats["volume"] < 0.02


def test_flat_base_stands_on_the_bed():
    s = small(EXAMPLES / "crane.toml", 64)
    s = dataclasses.replace(s, print=dataclasses.replace(s.print, flat_base=True))
    res = mesh(s, simplify=False)
    z = res.vertices[:, 2]
    assert abs(z.min()) < 1e-6
    # a real flat face: many vertices on the bed plane
    assert (np.abs(z) < 1e-4).sum() >= 20
    assert_closed_solid(res.vertices, res.faces)


@pytest.mark.parametrize("ext,by", [(".glb", None), (".ply", "iterations")])
def test_vertex_colors(tmp_path, capsys, ext, by):
    out = tmp_path / f"c{ext}"
    rc = main(["mesh", str(EXAMPLES / "classic.toml"), "-o", str(out), "--resolution", "48", "--colors",
               *([by] if by else []), "--no-simplify"])
    assert rc == 0
    m = trimesh.load(out, force="mesh", process=False)
    if ext == ".glb":   # linear COLOR_0 beside a material: trimesh keeps it raw, as a vertex attribute
        doc, prim, att = primitive(out.read_bytes())
        cols = display_colors(doc, prim, att["COLOR_0"])
    else:
        cols = np.asarray(m.visual.vertex_colors)
    assert cols.shape[0] == len(m.vertices) and len(np.unique(cols[:, :3], axis=0)) > (10 if by is None else 2)


def test_cli_mesh_stats_and_sidecar(tmp_path, capsys):
    out = tmp_path / "m.stl"
    js = tmp_path / "s.json"
    rc = main(["mesh", str(EXAMPLES / "classic.toml"), "-o", str(out), "--resolution", "64", "--json", str(js),
               "--target-faces", "3000"])
    assert rc == 0, capsys.readouterr().err
    st = json.loads(js.read_text())
    for k in ("elapsed_s", "resolution", "de_evals", "dense_evals", "active_blocks", "faces", "vertices",
              "components_kept", "components_dropped", "watertight", "manifold_status", "genus", "volume",
              "peak_rss_mb"):
        assert k in st, k
    assert st["dense_evals"] == 65 ** 3 and st["de_evals"] < st["dense_evals"]
    side = json.loads((tmp_path / "m.stl.json").read_text())
    assert side["stats"]["faces"] == st["faces"] and "versions" in side and "scene" in side
    m = trimesh.load(out, force="mesh")
    assert len(m.faces) == st["faces"]
    assert edge_defects(np.asarray(m.faces)) == {"boundary": 0, "repeated": 0, "self_loops": 0}


@pytest.mark.parametrize("argv,msg", [
    (["-o", "{d}/m.xyz"], "unknown output extension"),
    (["-o", "{d}/nodir/m.stl"], "does not exist"),
    (["-o", "{d}/m.stl", "--resolution", "2"], "mesh.resolution"),
    (["-o", "{d}/m.stl", "--resolution", "4096", "--dense"], "GB"),   # (without --dense: bricks)
    (["-o", "{d}/m.stl", "--level", "50", "--bounds", "1.2", "--resolution", "32"], "more than the set's radius"),
    (["-o", "{d}/m.stl", "--level", "1.0", "--bounds", "1.2", "--resolution", "32"], "no surface in bounds"),
    (["-o", "{d}/m.stl", "--bounds", "0.01", "--resolution", "32"], "no surface in bounds"),
    (["-o", "{d}/m.stl", "--bounds", "-1"], "mesh.bounds"),
    (["-o", "{d}/m.stl", "--target-faces", "2"], "--target-faces"),
    (["-o", "{d}/m.stl", "--max-error", "-1"], "--max-error"),
    (["-o", "{d}/m.stl", "--max-error", "far"], "--max-error"),
])
def test_cli_mesh_bad_input(tmp_path, capsys, argv, msg):
    argv = [a.format(d=tmp_path) for a in argv]
    rc = main(["mesh", str(EXAMPLES / "classic.toml"), *argv])
    err = capsys.readouterr().err
    assert rc == 2 and msg in err and "Traceback" not in err
    assert not any(p.suffix in (".stl", ".xyz", ".json") for p in tmp_path.rglob("*"))


def test_mesh_interrupt_and_failure_keep_previous_file(tmp_path, capsys, monkeypatch):
    out = tmp_path / "keep.stl"
    out.write_bytes(b"precious")
    import qjulia.meshing.pipeline as P

    def boom(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(P, "mesh", boom)
    rc = main(["mesh", str(EXAMPLES / "classic.toml"), "-o", str(out), "--resolution", "32"])
    assert rc == 130 and out.read_bytes() == b"precious"
    monkeypatch.undo()
    rc = main(["mesh", str(EXAMPLES / "classic.toml"), "-o", str(out), "--bounds", "0.01", "--resolution", "32"])
    assert rc == 2 and out.read_bytes() == b"precious"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.stl"]
