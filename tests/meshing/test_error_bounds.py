"""``max_error`` (voxels) and ``max_error_mm`` bounds, checked by exact point-to-surface
distance from an independent library (trimesh.proximity over an rtree of the triangles),
not by the Hausdorff call the simplifier itself uses.

The promise (:func:`qjulia.meshing.repair.simplify_to_error`): every vertex of the
unsimplified mesh lies within the bound of the simplified surface. The bounds are chosen
so that the simplifier has to work against them: ten times looser, the result breaks them.
"""
import dataclasses
import json

import numpy as np
import pytest
import trimesh

from qjulia import Scene
from qjulia.cli import main
from qjulia.meshing.pipeline import mesh
from conftest import EXAMPLES

BASILICA = EXAMPLES / "basilica.toml"
N = 64


def scene():
    s = Scene.from_toml(BASILICA)
    return dataclasses.replace(s, mesh=dataclasses.replace(s.mesh, resolution=N))


def distances(points, vertices, faces):
    """Exact distance (P,) from each point to the triangle surface (same units)."""
    m = trimesh.Trimesh(np.asarray(vertices, float), np.asarray(faces, np.int64), process=False)
    _, d, _ = trimesh.proximity.closest_point(m, np.asarray(points, float))
    return d


@pytest.fixture(scope="module")
def raw():
    return mesh(scene(), simplify=False)


def test_distance_oracle_on_a_sphere():
    """Control: trimesh's distance from points at radius 1.3 to a fine unit icosphere is 0.3."""
    sph = trimesh.creation.icosphere(subdivisions=5)
    rng = np.random.default_rng(0)
    p = rng.normal(size=(500, 3))
    p *= 1.3 / np.linalg.norm(p, axis=1, keepdims=True)
    d = distances(p, sph.vertices, sph.faces)
    assert np.allclose(d, 0.3, atol=2e-3)


@pytest.mark.parametrize("max_error", [0.25, 0.5])
def test_max_error_in_voxels(raw, max_error):
    red = mesh(scene(), max_error=max_error)
    assert red.stats["simplified"] and red.stats["faces"] < raw.stats["faces"] // 2
    d = distances(raw.raw_vertices, red.to_scene(red.vertices), red.faces) / red.voxel
    assert d.max() <= max_error * (1 + 1e-6), (d.max(), max_error)


@pytest.mark.parametrize("max_error_mm", [0.1, 0.3])
def test_max_error_in_mm(raw, max_error_mm):
    """The bound in millimetres at the print size, measured in millimetres on the output."""
    red = mesh(scene(), max_error_mm=max_error_mm)
    assert red.stats["simplified"] and red.stats["faces"] < raw.stats["faces"]
    raw_mm = raw.raw_vertices * red.scale + red.offset      # the output's mm frame
    d = distances(raw_mm, red.vertices, red.faces)
    # 1 % slack: the bound is converted to scene units with the extent before simplification
    assert d.max() <= max_error_mm * 1.01, (d.max(), max_error_mm)


@pytest.mark.parametrize("flag,bound_mm", [("0.3mm", 0.3), ("0.5", None)])
def test_cli_max_error_reaches_the_file(tmp_path, capsys, raw, flag, bound_mm):
    """`qjulia mesh --max-error E[mm]`: the written STL, read back, is within E of every vertex
    of the unsimplified mesh (mapped to mm with the sidecar's scale and offset)."""
    out = tmp_path / "m.stl"
    rc = main(["mesh", str(BASILICA), "-o", str(out), "--resolution", str(N), "--max-error", flag])
    assert rc == 0, capsys.readouterr().err
    st = json.loads((tmp_path / "m.stl.json").read_text())["stats"]
    assert st["simplified"] and st["faces"] < st["faces_raw"]
    m = trimesh.load(out, force="mesh")
    raw_mm = raw.raw_vertices * st["scale_mm_per_unit"] + np.asarray(st["offset_mm"])
    d = distances(raw_mm, m.vertices, m.faces)
    if bound_mm is None:   # voxels
        bound_mm = float(flag) * st["voxel"] * st["scale_mm_per_unit"]
    assert d.max() <= bound_mm * 1.01 + 1e-4, (d.max(), bound_mm)     # + float32 STL rounding
    if flag.endswith("mm"):   # the simplifier got the flag's bound in mm (0.3 mm read as 0.3 voxels
        # would still pass the check above where a voxel is under 1 mm)
        assert st["simplify"]["max_error_mm"] == pytest.approx(bound_mm, rel=1e-9), (st["simplify"], bound_mm)
