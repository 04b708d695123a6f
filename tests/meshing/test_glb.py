"""The GLB encoder, read back to the byte: smooth outward unit vertex normals in the glTF frame,
a PBR material from the render look (``--material``), linear vertex colours, bufferView
targets and 4-byte alignment, exact POSITION bounds; and ``qjulia mesh --material``. The
Khronos validator's verdict on these files is in test_consumers.py."""
import json

import numpy as np
import pytest
import trimesh

from qjulia.cli import main
from qjulia.meshing.export import GLB_FROM_MM, encode_mesh, gltf_material, vertex_normals
from qjulia.scene import MATERIALS
from conftest import EXAMPLES
from oracles.gltf import display_colors, primitive, read_glb


@pytest.fixture(scope="module")
def ball():
    """A closed outward sphere of radius 10 mm centred at (3, -2, 10) mm (z up, the frame the
    encoders take), and its centre."""
    m = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    centre = np.array([3.0, -2.0, 10.0])
    return m.vertices + centre, np.asarray(m.faces), centre


def test_normals_are_unit_outward_and_in_the_gltf_frame(ball):
    v, f, centre = ball
    doc, prim, att = primitive(bytes(encode_mesh(".glb", v, f)))
    assert set(prim["attributes"]) == {"POSITION", "NORMAL"}
    pos, nrm = att["POSITION"], att["NORMAL"]
    assert nrm.dtype == np.float32 and nrm.shape == pos.shape
    assert np.allclose(np.linalg.norm(nrm.astype(np.float64), axis=1), 1.0, atol=1e-6)
    assert np.array_equal(att["indices"], f)
    # outward in the file's frame (metres, +Y up): along the position from the ball's centre
    radial = pos.astype(np.float64) - GLB_FROM_MM @ centre
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    cos = np.einsum("ij,ij->i", nrm, radial)
    assert cos.min() > 0.999                  # an icosphere's area-weighted normals are nearly radial
    # and they are the mm frame's normals rotated by GLB_FROM_MM (a proper rotation, scaled)
    n_mm = vertex_normals(v, f)
    assert np.allclose(nrm, n_mm @ (GLB_FROM_MM * 1000.0).T, atol=1e-5)


def test_vertex_normals_are_area_weighted():
    """Two faces at a vertex, one of four times the other's area: the normal leans 4:1."""
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 2], [0, 2, 0.0]])
    f = np.array([[0, 1, 2], [0, 3, 4]])       # normals +z (area 0.5) and -x (area 2)
    n = vertex_normals(v, f)
    want = np.array([-2.0, 0.0, 0.5]) / np.hypot(2.0, 0.5)
    assert np.allclose(n[0], want)
    assert np.allclose(n[1], [0, 0, 1]) and np.allclose(n[3], [-1, 0, 0])
    # a vertex on no face still gets a unit normal (+Y), so the file stays valid
    n = vertex_normals(np.vstack([v, [[5, 5, 5]]]), f)
    assert np.allclose(n[5], [0, 1, 0])


def test_buffer_views_have_targets_and_stay_aligned(ball):
    v, f, _ = ball
    cols = np.full((len(v), 4), 255, np.uint8)
    doc, prim, att = primitive(bytes(encode_mesh(".glb", v, f, cols)))
    views = doc["bufferViews"]
    for name, i in prim["attributes"].items():
        assert views[doc["accessors"][i]["bufferView"]]["target"] == 34962, name       # ARRAY_BUFFER
    assert views[doc["accessors"][prim["indices"]]["bufferView"]]["target"] == 34963    # ELEMENT_ARRAY_BUFFER
    assert all(bv["byteOffset"] % 4 == 0 and bv["byteLength"] % 4 == 0 for bv in views)
    acc = doc["accessors"][prim["attributes"]["POSITION"]]
    pos = att["POSITION"]
    assert acc["min"] == pos.min(axis=0).tolist() and acc["max"] == pos.max(axis=0).tolist()   # exact float32


@pytest.mark.parametrize("name", list(MATERIALS))
def test_material_follows_the_render_look(ball, name):
    v, f, _ = ball
    look = MATERIALS[name]
    doc, _ = read_glb(bytes(encode_mesh(".glb", v, f, material=look)))
    assert doc["meshes"][0]["primitives"][0]["material"] == 0
    (mat,) = doc["materials"]
    pbr = mat["pbrMetallicRoughness"]
    assert mat["name"] == name
    assert pbr["baseColorFactor"] == [*look.base_color, 1.0]
    assert pbr["metallicFactor"] == look.metal
    assert pbr["roughnessFactor"] == pytest.approx((2.0 / (look.shininess + 2.0)) ** 0.25, abs=1e-6)
    assert mat == gltf_material(look)


def test_material_roughness_orders_the_looks():
    rough = {k: gltf_material(m)["pbrMetallicRoughness"]["roughnessFactor"] for k, m in MATERIALS.items()}
    assert rough["chalk"] > rough["classic"] > rough["porcelain"]       # shininess 8 < 40 < 120
    assert all(0.0 < r <= 1.0 for r in rough.values())
    metal = {k: gltf_material(m)["pbrMetallicRoughness"]["metallicFactor"] for k, m in MATERIALS.items()}
    assert metal["gold"] > 0.5 and all(metal[k] == 0.0 for k in metal if k != "gold")


def test_default_material_is_classic(ball):
    v, f, _ = ball
    doc, _ = read_glb(bytes(encode_mesh(".glb", v, f)))
    assert doc["materials"][0]["name"] == "classic"
    assert doc["materials"][0]["pbrMetallicRoughness"]["baseColorFactor"] == [*MATERIALS["classic"].base_color, 1.0]


def test_colours_are_linear_and_the_base_colour_white(ball):
    """glTF's COLOR_0 is linear and multiplies baseColorFactor: the display (gamma 2.2) colours
    go in as (c / 255) ** 2.2 (16 bits), and the factor is white so they are the colour."""
    v, f, _ = ball
    rng = np.random.default_rng(3)
    cols = rng.integers(0, 256, (len(v), 4), dtype=np.uint8)
    cols[:, 3] = 255
    doc, prim, att = primitive(bytes(encode_mesh(".GLB", v, f, cols, material=MATERIALS["jade"])))
    acc = doc["accessors"][prim["attributes"]["COLOR_0"]]
    assert acc["normalized"] is True and acc["type"] == "VEC4" and acc["componentType"] == 5123
    lin = att["COLOR_0"] / 65535.0
    assert np.allclose(lin[:, :3], (cols[:, :3] / 255.0) ** 2.2, atol=0.5 / 65535)
    assert np.all(lin[:, 3] == 1.0)
    back = display_colors(doc, prim, att["COLOR_0"])           # the display colours come back: all but
    ok = cols >= 2                                              # 1/255, under a 16-bit linear step
    assert np.array_equal(back[ok], cols[ok]) and np.abs(back.astype(int) - cols).max() <= 1
    pbr = doc["materials"][0]["pbrMetallicRoughness"]
    assert pbr["baseColorFactor"] == [1.0, 1.0, 1.0, 1.0] and pbr["metallicFactor"] == MATERIALS["jade"].metal


def test_glb_reads_back_closed_in_trimesh_with_the_normals(ball):
    v, f, centre = ball
    m = trimesh.load(trimesh.util.wrap_as_stream(bytes(encode_mesh(".glb", v, f))), file_type="glb",
                     force="mesh", process=False)
    assert m.is_watertight and m.is_winding_consistent and m.volume > 0
    assert len(m.faces) == len(f)


def test_cli_mesh_material(tmp_path, capsys):
    """``qjulia mesh --material`` as ``qjulia render --material``: the GLB's material; without it
    the scene's look (classic.toml names porcelain)."""
    out = tmp_path / "gold.glb"
    assert main(["mesh", str(EXAMPLES / "classic.toml"), "-o", str(out), "--resolution", "32", "--no-simplify",
                 "--material", "gold", "-q"]) == 0
    doc, _, att = primitive(out.read_bytes())
    mat = doc["materials"][0]
    assert mat["name"] == "gold" and mat["pbrMetallicRoughness"]["baseColorFactor"] == [*MATERIALS["gold"].base_color, 1]
    side = json.loads((tmp_path / "gold.glb.json").read_text())
    assert side["scene"]["render"]["material"] == "gold"
    n = att["NORMAL"].astype(np.float64)
    p = att["POSITION"].astype(np.float64)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-6)
    # outward on the real surface: the normals point away from the body more often than not by far
    assert np.mean(np.einsum("ij,ij->i", n, p - p.mean(axis=0)) > 0) > 0.9
    out2 = tmp_path / "scene.glb"
    assert main(["mesh", str(EXAMPLES / "classic.toml"), "-o", str(out2), "--resolution", "32", "--no-simplify",
                 "-q"]) == 0
    assert read_glb(out2.read_bytes())[0]["materials"][0]["name"] == "porcelain"


@pytest.mark.parametrize("argv,msg", [
    (["-o", "{d}/m.glb", "--material", "brass"], "argument --material: invalid choice: 'brass'"),
    (["-o", "{d}/m.stl", "--material", "gold"], "--material: .stl files carry no material"),
])
def test_cli_mesh_bad_material(tmp_path, capsys, argv, msg):
    argv = [a.format(d=tmp_path) for a in argv]
    rc = main(["mesh", str(EXAMPLES / "classic.toml"), *argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and msg in err[0], err
    assert not list(tmp_path.iterdir())
