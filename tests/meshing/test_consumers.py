"""The exported files as real consumers read them, to the letter: lib3mf (the 3MF
consortium's reader) in strict mode with the colour groups read back, glTF's metres and
+Y up through trimesh and pygltflib, the Khronos glTF validator (node, npm gltf-validator)
finding nothing at all in a GLB, STL normals exactly as a checker recomputes them, byte
determinism of every format, and PrusaSlicer's command line slicing a 3MF and an STL.

A consumer that is not installed fails its test under CI (``CI`` set, or
``QJULIA_REQUIRE_CONSUMERS``, which .ci/run sets) and skips it elsewhere, except
PrusaSlicer, which fails everywhere."""
import io
import json
import os
import shutil
import subprocess
import zipfile

import numpy as np
import pytest
import trimesh

from qjulia.cli import main
from qjulia.meshing.export import GLB_FROM_MM, MESH_FORMATS, encode_mesh, glb_to_mm
from qjulia.meshing.pipeline import mesh
from qjulia.scene import MATERIALS
from conftest import EXAMPLES, example_scene
from oracles.gltf import ValidatorMissing, khronos_validate


def small(name, n=48, **print_kw):
    return example_scene(name, n, **print_kw)


@pytest.fixture(scope="module")
def classic():
    return mesh(small("classic"), simplify=False, colors="iterations")


def lib3mf_read(data: bytes, strict: bool = True):
    """(model, reader) of lib3mf reading the bytes, strict mode on: any deviation from the
    specification raises."""
    import lib3mf
    model = lib3mf.get_wrapper().CreateModel()
    reader = model.QueryReader("3mf")
    reader.SetStrictModeActive(strict)
    reader.ReadFromBuffer(data)
    return model, reader


def lib3mf_mesh(model):
    it = model.GetMeshObjects()
    assert it.MoveNext()
    mo = it.GetCurrentMeshObject()
    assert not it.MoveNext()                       # one object
    v = np.array([list(x.Coordinates) for x in mo.GetVertices()], np.float32)
    f = np.array([list(t.Indices) for t in mo.GetTriangleIndices()], np.int64)
    return mo, v, f


def test_3mf_reads_in_lib3mf_strict_mode_with_the_gate_checked_vertices(classic):
    data = bytes(encode_mesh(".3mf", classic.vertices_f32, classic.faces))
    model, reader = lib3mf_read(data)
    assert reader.GetWarningCount() == 0
    import lib3mf
    assert model.GetUnit() == lib3mf.ModelUnit.MilliMeter
    mo, v, f = lib3mf_mesh(model)
    assert np.array_equal(v, classic.vertices_f32) and np.array_equal(f, classic.faces)
    assert mo.IsManifoldAndOriented()
    items = model.GetBuildItems()
    assert items.Count() == 1
    # each namespace is declared once, on <model>
    xml = zipfile.ZipFile(io.BytesIO(data)).read("3D/3dmodel.model").decode()
    assert xml.count("xmlns=") == 1 and "<item objectid=\"1\"/>" in xml


def test_3mf_colours_are_read_back_per_triangle_corner(classic):
    cols = classic.colors
    assert cols is not None and len(np.unique(cols, axis=0)) > 2
    model, reader = lib3mf_read(bytes(encode_mesh(".3mf", classic.vertices_f32, classic.faces, cols)))
    assert reader.GetWarningCount() == 0
    mo, _, f = lib3mf_mesh(model)
    props = mo.GetAllTriangleProperties()
    assert len(props) == len(f)
    group = model.GetColorGroupByID(props[0].ResourceID)
    table = {}
    for pid in group.GetAllPropertyIDs():
        c = group.GetColor(pid)
        table[pid] = (c.Red, c.Green, c.Blue, c.Alpha)
    got = np.array([[table[p] for p in t.PropertyIDs] for t in props], np.uint8)     # (F, 3, 4)
    assert np.array_equal(got, cols[classic.faces])


def test_glb_is_in_metres_with_the_height_along_y(tmp_path, capsys):
    out = tmp_path / "m.glb"
    assert main(["mesh", str(EXAMPLES / "spiral.toml"), "-o", str(out), "--resolution", "48", "--size-mm", "60",
                 "--no-simplify"]) == 0
    st = json.loads((tmp_path / "m.glb.json").read_text())["stats"]
    lo, hi = np.asarray(st["bbox"])
    ext_mm = hi - lo                                   # z up, spiral's height is its longest side
    assert ext_mm[2] == pytest.approx(60.0, rel=1e-6)
    g = trimesh.load(out, force="mesh")               # the node transforms applied
    ext_m = g.bounds[1] - g.bounds[0]
    assert np.allclose(ext_m, [ext_mm[0], ext_mm[2], ext_mm[1]] / np.float64(1000.0), rtol=1e-5)
    assert ext_m.max() == pytest.approx(0.060, rel=1e-5) and np.argmax(ext_m) == 1
    assert g.bounds[0][1] == pytest.approx(0.0, abs=1e-6)   # the bed is y = 0
    assert g.is_watertight and g.volume > 0                  # a proper rotation keeps the winding
    # pygltflib: a glTF 2.0 asset whose POSITION accessor bounds are the metre bounds
    import pygltflib
    gl = pygltflib.GLTF2().load(str(out))
    assert gl.asset.version == "2.0"
    acc = gl.accessors[gl.meshes[0].primitives[0].attributes.POSITION]
    assert np.allclose(acc.min, g.bounds[0], atol=1e-6) and np.allclose(acc.max, g.bounds[1], atol=1e-6)
    for node in gl.nodes:                              # no hidden rescaling anywhere
        assert node.scale in (None, [1, 1, 1]) and node.matrix in (None, list(np.eye(4).ravel()))
    assert np.allclose(glb_to_mm(np.asarray(g.vertices)).min(axis=0), lo, atol=1e-4)
    assert np.allclose(GLB_FROM_MM @ np.array([0.0, 0.0, 1000.0]), [0.0, 1.0, 0.0])


def test_khronos_gltf_validator_finds_nothing_in_the_glb(classic, tmp_path, capsys):
    """The Khronos glTF validator (the reference checker of the glTF working group) reads each
    GLB, plain, with colours, with another material, and one written by ``qjulia mesh`` under
    an upper-case .GLB name, and reports no error, warning, info or hint (no hint is left:
    bufferView targets are set, NORMAL is unit)."""
    files = {"plain": (classic.vertices_f32, None, None), "colours": (classic.vertices_f32, classic.colors, None),
             "gold": (classic.vertices_f32, None, MATERIALS["gold"]),
             "chalk-colours-f64": (classic.vertices, classic.colors, MATERIALS["chalk"])}
    paths = []
    for name, (v, cols, look) in files.items():
        p = tmp_path / f"{name}.glb"
        p.write_bytes(encode_mesh(".glb", v, classic.faces, cols, material=look))
        paths.append(p)
    cli = tmp_path / "CLI.GLB"
    assert main(["mesh", str(EXAMPLES / "crane.toml"), "-o", str(cli), "--resolution", "32", "--colors", "thickness",
                 "--material", "jade", "-q"]) == 0
    paths.append(cli)
    try:
        reports = khronos_validate(paths)
    except ValidatorMissing as e:
        if os.environ.get("CI") or os.environ.get("QJULIA_REQUIRE_CONSUMERS"):
            pytest.fail(f"{e} (CI / QJULIA_REQUIRE_CONSUMERS is set: this consumer must run)")
        pytest.skip(str(e))
    assert reports["validator"].startswith("2.")
    for p in paths:
        rep = reports[str(p)]
        assert "error" not in rep, rep
        issues = rep["issues"]
        counts = {k: issues[k] for k in ("numErrors", "numWarnings", "numInfos", "numHints")}
        assert counts == {"numErrors": 0, "numWarnings": 0, "numInfos": 0, "numHints": 0}, (p.name, issues["messages"])
        info = rep["info"]
        assert info["materialCount"] == 1 and info["drawCallCount"] == 1
        assert info["maxAttributes"] == (3 if "colours" in p.name or p.name == "CLI.GLB" else 2)
    assert reports[str(paths[0])]["info"]["totalTriangleCount"] == len(classic.faces)


def test_stl_normals_are_exactly_what_a_checker_recomputes(classic):
    """A checker (ADMesh) recomputes each facet normal from the three float32 corners stored
    in the file. Encoded from the float64 vertices, the stored normals must still be those
    of the stored float32 corners: recomputed here in float64 from the file's corners and
    rounded to float32, bit for bit."""
    v64 = classic.vertices                              # the float64 mm vertices, not the float32 copy
    data = bytes(encode_mesh(".stl", v64, classic.faces))
    rec = np.frombuffer(data, np.dtype([("n", "<f4", (3,)), ("v", "<f4", (3, 3)), ("a", "<u2")]), offset=84)
    t = rec["v"].astype(np.float64)
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    assert np.array_equal(n.astype(np.float32), rec["n"])
    # and the float64 normals differ from those of the float32 corners often enough that a
    # writer using them would be caught
    t64 = v64[classic.faces]
    n64 = np.cross(t64[:, 1] - t64[:, 0], t64[:, 2] - t64[:, 0])
    n64 /= np.linalg.norm(n64, axis=1, keepdims=True)
    assert (n64.astype(np.float32) != rec["n"]).any(axis=1).sum() > 0.01 * len(n)


def test_stl_records_hold_the_corners_chunk_by_chunk(classic, monkeypatch):
    """Each record holds its face's float32 corners and a zero attribute, also when the
    faces are written in many chunks through one reused buffer (the last one short); a face
    naming a vertex that is not there is an error, not a clipped corner."""
    import qjulia.meshing.export as E
    v32, f = classic.vertices_f32, classic.faces
    whole = bytes(encode_mesh(".stl", v32, f))
    rec = np.frombuffer(whole, E._STL_RECORD, offset=84)
    assert rec.size == len(f) and np.array_equal(rec["vertices"], v32[f]) and not rec["attr"].any()
    monkeypatch.setattr(E, "_CHUNK", 997)
    assert len(f) % 997 and bytes(encode_mesh(".stl", v32, f)) == whole
    for index in (len(v32), -1):   # past the end; negative (a clipping take would make it vertex 0)
        bad = f.copy()
        bad[len(f) // 2, 1] = index
        with pytest.raises(IndexError):
            encode_mesh(".stl", v32, bad)


@pytest.mark.parametrize("ext", list(MESH_FORMATS))
def test_every_format_is_byte_deterministic(classic, ext):
    cols = classic.colors if ext in (".3mf", ".glb", ".ply") else None
    a = bytes(encode_mesh(ext, classic.vertices_f32, classic.faces, cols))
    b = bytes(encode_mesh(ext, classic.vertices_f32.copy(), classic.faces.copy(), None if cols is None else cols.copy()))
    assert a == b
    if ext == ".3mf":   # fixed zip timestamps
        assert all(zi.date_time == (1980, 1, 1, 0, 0, 0) for zi in zipfile.ZipFile(io.BytesIO(a)).infolist())


def test_prusaslicer_slices_the_3mf_and_the_stl(tmp_path, capsys):
    """PrusaSlicer (Debian's prusa-slicer, installed by .ci/run) reads both files as one
    manifold part of the print size and slices them to G-code."""
    exe = shutil.which("prusa-slicer")
    assert exe, "prusa-slicer is not installed (Debian: apt-get install prusa-slicer; .ci/run does)"
    for ext, extra in ((".3mf", ["--colors", "thickness"]), (".stl", [])):
        out = tmp_path / f"p{ext}"
        assert main(["mesh", str(EXAMPLES / "classic.toml"), "-o", str(out), "--resolution", "48",
                     "--size-mm", "20", "--flat-base", *extra]) == 0
        info = subprocess.run([exe, "--info", str(out)], capture_output=True, text=True, timeout=120)
        assert info.returncode == 0, info.stderr[-500:]
        kv = dict(line.split(" = ", 1) for line in info.stdout.splitlines() if " = " in line)
        assert kv["manifold"].strip() == "yes" and kv["number_of_parts"].strip() == "1"
        assert max(float(kv[k]) for k in ("size_x", "size_y", "size_z")) == pytest.approx(20.0, abs=1e-3)
        gcode = tmp_path / f"p{ext}.gcode"
        r = subprocess.run([exe, "--export-gcode", "--output", str(gcode), str(out)], capture_output=True,
                           text=True, timeout=300)
        assert r.returncode == 0 and gcode.is_file(), r.stdout[-500:] + r.stderr[-500:]
        text = gcode.read_text(errors="replace")
        assert text.count(";LAYER_CHANGE") > 20 and "G1 " in text


# ----------------------------------------------------------------------------
# Open3D's mesh checks (in a child process: Open3D loads its own TBB, which numba's
# threading layer in this process must not meet)

OPEN3D_CHECKS = r"""
import json, sys
import numpy as np
import open3d as o3d
v, f = np.load(sys.argv[1]), np.load(sys.argv[2])
m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(f))
out = {"edge_manifold": m.is_edge_manifold(), "vertex_manifold": m.is_vertex_manifold(),
       "watertight": m.is_watertight(), "self_intersecting": m.is_self_intersecting()}
if out["self_intersecting"]:
    out["pairs"] = np.asarray(m.get_self_intersecting_triangles()).tolist()
print(json.dumps(out))
"""


@pytest.fixture(scope="module")
def open3d_checks(tmp_path_factory):
    """checks(vertices (V, 3), faces (F, 3)) -> Open3D's verdicts (and the pairs it calls
    self-intersecting), run in a child process; the tests fail where Open3D does not import under
    CI (or QJULIA_REQUIRE_CONSUMERS), and skip elsewhere."""
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-c", "import open3d"], capture_output=True, text=True, timeout=300)
    if r.returncode != 0:
        why = f"open3d does not import: {(r.stderr.strip().splitlines() or ['?'])[-1]}"
        if os.environ.get("CI") or os.environ.get("QJULIA_REQUIRE_CONSUMERS"):
            pytest.fail(f"{why} (CI / QJULIA_REQUIRE_CONSUMERS is set: this consumer must run)")
        pytest.skip(why)
    d = tmp_path_factory.mktemp("open3d")

    def checks(v, f):
        np.save(d / "v.npy", np.asarray(v, np.float64))
        np.save(d / "f.npy", np.asarray(f, np.int32))
        r = subprocess.run([sys.executable, "-c", OPEN3D_CHECKS, str(d / "v.npy"), str(d / "f.npy")],
                           capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stderr
        return json.loads(r.stdout.strip().splitlines()[-1])
    return checks


@pytest.mark.parametrize("name,size,print_kw", [
    ("dendrite", 30.0, {"flat_base": True}),
    ("classic", 30.0, {"flat_base": True}),
    ("dendrite", 30.0, {"flat_base": True, "hollow_mm": 2.5}),
    ("classic", 40.0, {"flat_base": True, "hollow_mm": 2.5}),
], ids=["dendrite-flat", "classic-flat", "dendrite-hollow", "classic-hollow"])
def test_open3d_finds_the_flat_based_and_hollowed_meshes_manifold_and_not_self_intersecting(
        open3d_checks, name, size, print_kw):
    """Issue 24 item 8: Open3D called hollowed meshes self-intersecting (not watertight).
    The cavity of the old voxel staircase had near-coincident vertices where a distance
    sat on the level (triangles 0.001 mm apart, touching at float32 precision: dendrite
    here, 9 pairs) and coplanar facets on slanted planes, and the round drills' slanted
    facets, which Open3D's Moller test misjudges when float32 rounding bends them
    (isl-org/Open3D#6462; every such pair was disjoint in exact arithmetic). The float32
    vertices that are written are checked; a pair Open3D reports is shown with what the
    exact test (tests/oracles/tritri.py) says of it."""
    from oracles.tritri import triangles_intersect
    res = mesh(small(name, size_mm=size, **print_kw))
    if "hollow_mm" in print_kw:
        assert res.stats["hollow"]["holes"] >= 1
    v, f = res.vertices_f32.astype(np.float64), res.faces
    got = open3d_checks(v, f)
    exact = [(a, b, triangles_intersect(v[f[a]], v[f[b]])) for a, b in got.pop("pairs", [])[:20]]
    assert got == {"edge_manifold": True, "vertex_manifold": True, "watertight": True,
                   "self_intersecting": False}, exact


def test_the_exact_triangle_test_on_touching_separated_and_crossing_triangles():
    from oracles.tritri import triangles_intersect
    t = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    assert triangles_intersect(t, t + [1.0, 0, 0])                    # coplanar, touching at a corner
    assert triangles_intersect(t, np.array([[0.5, 0.5, 0], [2, 2, 0], [2, 0.5, 0]]))   # a corner on an edge
    assert not triangles_intersect(t, t + [0.51, 0.51, 0])             # coplanar, apart
    assert triangles_intersect(t, np.array([[0.2, 0.2, -1], [0.2, 0.2, 1], [0.3, 0.1, 1]]))   # crossing
    assert not triangles_intersect(t, t + [0, 0, 1e-9])                # parallel, apart
    # a pair Open3D 0.20 reports as intersecting (from a hollowed dendrite at 96): 0.044 mm apart
    a = np.array([[-5.5, 22.76438713, 61.46912384], [-4.0, 23.85851097, 61.875], [-4.0, 23.51438713, 62.21912384]])
    b = np.array([[-5.875, 22.73351097, 61.125], [-4.0, 24.23351097, 61.5], [-4.0, 23.88938713, 61.84412384]])
    assert not triangles_intersect(a, b)
