"""MeshResult.save: the atomic writer and the same JSON sidecar as ``qjulia mesh``."""
import hashlib
import json

import numpy as np
import pytest
import trimesh

from qjulia import Scene, mesh
from qjulia.cli import main
from qjulia.io.files import OutputError
from qjulia.scene import Julia, MeshSettings

from conftest import EXAMPLES


@pytest.fixture(scope="module")
def solid():
    return mesh(Scene(julia=Julia(c=(-0.2, 0.8, 0, 0), iterations=8), mesh=MeshSettings(resolution=32)),
                target_faces=3000)


@pytest.mark.parametrize("ext", [".3mf", ".stl", ".ply"])
def test_save_round_trip(solid, tmp_path, ext):
    out = solid.save(tmp_path / f"x{ext}", json=tmp_path / "stats.json")
    back = trimesh.load(out, force="mesh", process=False)
    assert len(back.faces) == len(solid.faces)
    # the same solid: same volume and bounds (the file may reorder or merge vertices)
    assert back.volume == pytest.approx(solid.stats["volume"], rel=1e-4)
    assert np.allclose(back.bounds, [solid.vertices.min(axis=0), solid.vertices.max(axis=0)], atol=1e-4)
    side = json.loads((tmp_path / f"x{ext}.json").read_text())
    assert set(side) == {"output", "file", "scene", "stats", "warnings", "versions"}
    data = out.read_bytes()   # the sidecar records the mesh file it was written with
    assert side["file"] == {"size": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    assert side["output"] == str(out) and Scene.from_dict(side["scene"]) == solid.scene
    # the sidecar's mm-to-scene mapping takes the file's vertices back to scene units
    v_scene = (np.asarray(back.vertices) - np.asarray(side["stats"]["offset_mm"])) / side["stats"]["scale_mm_per_unit"]
    assert np.allclose(v_scene.min(axis=0), solid.to_scene(solid.vertices).min(axis=0), atol=1e-6)
    assert json.loads((tmp_path / "stats.json").read_text())["faces"] == solid.stats["faces"]


def test_save_bad_paths_write_nothing(solid, tmp_path):
    with pytest.raises(OutputError):
        solid.save(tmp_path / "x.step")
    with pytest.raises(OutputError):
        solid.save(tmp_path / "x.stl", json=tmp_path / "no" / "s.json")
    assert list(tmp_path.iterdir()) == []


def test_cli_and_api_write_the_same_sidecar(tmp_path, capsys):
    scene = EXAMPLES / "ball.toml"
    rc = main(["mesh", str(scene), "-o", str(tmp_path / "cli.stl"), "--resolution", "24", "--no-simplify"])
    assert rc == 0, capsys.readouterr().err
    res = mesh(Scene.from_toml(scene), resolution=24, simplify=False)
    res.save(tmp_path / "api.stl")
    cli = json.loads((tmp_path / "cli.stl.json").read_text())
    api = json.loads((tmp_path / "api.stl.json").read_text())
    assert set(cli) == set(api) and cli["versions"] == api["versions"]
    assert cli["warnings"] == api["warnings"]
    timing = {"elapsed_s", "sample_mesh_s", "peak_rss_mb", "phase_s"}
    assert {k: v for k, v in cli["stats"].items() if k not in timing} == \
        {k: v for k, v in api["stats"].items() if k not in timing}
    assert (tmp_path / "cli.stl").read_bytes() == (tmp_path / "api.stl").read_bytes()
