"""The linear-time validity predicate, its kernels and numpy twins, the array writers, the
tolerance default and per-phase stats."""
import dataclasses
import io
import json
import math
import threading
import time

import numba
import numpy as np
import pytest
import trimesh

from qjulia import Scene
from qjulia.cli import main
from qjulia.meshing import export, repair
from qjulia.meshing.export import encode_mesh, face_normals_f32, stl_normals
from qjulia.meshing.extract import mesh_dense
from qjulia.meshing.pipeline import mesh
from qjulia.scene import SceneError
from conftest import EXAMPLES, example_scenes


def small(path, n=64, **print_kw):
    s = Scene.from_toml(path)
    s = dataclasses.replace(s, mesh=dataclasses.replace(s.mesh, resolution=n))
    if print_kw:
        s = dataclasses.replace(s, print=dataclasses.replace(s.print, **print_kw))
    return s


def torus(n=40):
    R, r, half = 0.9, 0.35, 1.5
    x = np.linspace(-half, half, n + 1)
    X, Y, Z = np.meshgrid(x, x, x, indexing="ij")
    vals = (np.sqrt((np.sqrt(X * X + Y * Y) - R) ** 2 + Z * Z) - r).astype(np.float32)
    v, f = mesh_dense(vals)
    return v * (2 * half / n) - half, f


@pytest.fixture(scope="module")
def classic():
    return mesh(small(EXAMPLES / "classic.toml", 64), simplify=False)


def test_kernels_equal_their_numpy_twins(classic):
    v, f = classic.vertices, classic.faces
    a2, v6 = repair.face_geometry(v, f)
    b2, w6 = repair.face_geometry_np(v, f)
    assert np.allclose(a2, b2, rtol=1e-12, atol=0) and np.allclose(v6, w6, rtol=1e-9, atol=1e-9 * np.abs(w6).max())
    rng = np.random.default_rng(1)
    for ff in (f, f[rng.permutation(len(f))[: len(f) - 7]], np.concatenate([f, f[:5], f[:3, ::-1]])):
        k = np.sort(repair.edge_keys_np(ff, v.shape[0]))
        assert tuple(repair._edge_buckets_nb(ff, v.shape[0])) == repair.edge_runs_np(k)
    tri = classic.vertices_f32[f]
    assert np.array_equal(face_normals_f32(classic.vertices_f32, f), stl_normals(tri))


def test_int64_faces_give_the_same_figures_through_the_int32_kernels(classic):
    """check_mesh, face_geometry and vertex_components cast int64 faces (print prep makes
    them) to int32 before their kernels: the same figures, and each kernel compiled for
    int32 faces only (a second signature is a second compile on a fresh cache)."""
    v, f = classic.vertices, classic.faces
    f64 = f.astype(np.int64)
    assert repair.check_mesh(v, f64) == repair.check_mesh(v, f)
    for a, b in zip(repair.face_geometry(v, f64), repair.face_geometry(v, f)):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(repair.vertex_components(v, f64), repair.vertex_components(v, f))
    for k in (repair._face_geometry_nb, repair._edge_buckets_nb, repair._vertex_labels_nb):
        faces = {sig[1] if k is repair._face_geometry_nb else sig[0] for sig in k.signatures}
        assert {t.dtype for t in faces} == {numba.int32}, (k, k.signatures)


def test_stl_records_are_the_numpy_fields_byte_for_byte(classic):
    """The STL writer's one-pass record kernel against the records filled field by field with
    the numpy twin, on faces with a zero-area one, a repeated corner and a reversed winding,
    into a reused buffer larger than the chunk that holds another chunk's bytes."""
    v32 = classic.vertices_f32
    f = np.concatenate([classic.faces[:500], [[0, 0, 1], [3, 3, 3]], classic.faces[:4, ::-1]]).astype(np.int32)

    def by_fields(ff):
        rec = np.zeros(ff.shape[0], export._STL_RECORD)
        rec["normal"] = stl_normals(v32[ff])
        rec["vertices"] = v32[ff]
        return rec.tobytes()
    buf = np.empty(2 * f.shape[0], export._STL_RECORD)
    export.stl_records(v32, classic.faces[-2 * f.shape[0]:].astype(np.int32), buf)   # stale bytes in buf
    got = export.stl_records(v32, f, buf)
    assert got.shape == (f.shape[0],) and got.tobytes() == by_fields(f)
    assert export.stl_records(v32, f).tobytes() == by_fields(f)
    assert np.all(got["normal"][f.shape[0] - 6:f.shape[0] - 4] == 0)   # the degenerate two: zero normals
    with pytest.raises(ValueError):   # a buffer too short: refused, never written past its end
        export.stl_records(v32, f, buf[:f.shape[0] - 1])


def test_int_rows_are_pythons_formatting_byte_for_byte():
    """The 3MF and OBJ writers' integer rows against Python's % formatting (their twin): signs,
    zero, every digit count, the int64 extremes, literals before, between and after, none."""
    rng = np.random.default_rng(7)
    a = np.concatenate([rng.integers(-10 ** 18, 10 ** 18, (300, 3)), 10 ** rng.integers(0, 19, (50, 3)) - 1,
                        [[0, 9, 10], [-1, -9, -10], [2 ** 63 - 1, -2 ** 63, 99]]]).astype(np.int64)
    for fmt in ('<triangle v1="%d" v2="%d" v3="%d"/>\n', "f %d %d %d\n", "%d%d%d"):
        assert export.int_rows(fmt, a) == ((fmt * a.shape[0]) % tuple(a.ravel().tolist())).encode()
    assert export.int_rows("f %d %d %d\n", a[:0]) == b""
    for fmt, x in (("%d %x %d", a), ("f %d\n", a[:, 0]), ("%d\n", np.array([[2 ** 63 + 5]], np.uint64))):
        with pytest.raises(ValueError):
            export.int_rows(fmt, x)
    big = np.array([[2 ** 63 + 5]], np.uint64)   # the writers' path keeps Python's formatting for it
    assert b"".join(export._rows("%d\n", big)) == b"9223372036854775813\n"
    pieces = list(export._rows('<triangle v1="%d" v2="%d" v3="%d"/>\n', a))   # the writers' path
    assert b"".join(pieces) == export.int_rows('<triangle v1="%d" v2="%d" v3="%d"/>\n', a)


def test_g9_rows_are_pythons_formatting_byte_for_byte():
    """The 3MF writer's %.9g vertex rows against Python's % formatting (their twin) on float32
    values: every exponent of G9_RANGE (styles f and e, the -4 and 9 switches), random bit
    patterns, powers of ten and their float32 neighbours (the exponent guess off by one),
    dyadic values whose tenth digit is an exact tie (half to even), signed zeros; out-of-range,
    non-float32 and non-finite rows take Python's path, alone among the kernel's rows."""
    rng = np.random.default_rng(11)
    fmt = '<vertex x="%.9g" y="%.9g" z="%.9g"/>\n'

    def py(a):
        return ((fmt * a.shape[0]) % tuple(a.ravel().tolist())).encode()

    def f32(x):
        return np.asarray(x, np.float32).astype(np.float64).reshape(-1, 3)

    wide = rng.uniform(-1, 1, 60000) * 10.0 ** rng.uniform(-9, 15, 60000)
    bits = rng.integers(0, 2 ** 32, 90000, dtype=np.uint64).astype(np.uint32)
    bits = bits[(bits & 0x7F800000) != 0x7F800000].view(np.float32).astype(np.float64)   # the finite ones
    p10 = (10.0 ** np.arange(-8, 15)).astype(np.float32)
    near = np.concatenate([np.nextafter(p10, np.float32(0)), p10, np.nextafter(p10, np.float32(np.inf))])
    ties = rng.integers(1, 2 ** 24, 30000) / 2.0 ** rng.integers(0, 30, 30000)   # e.g. 10 + 1/256
    special = [0.0, -0.0, 10.00390625, 999999999.5, 99999999.5, 999999.94, 0.099999994, 1e-4, 9.9999999e-5,
               1e-5, 123456789, 16777217, -2.5e-5, 3.0, -123.456, 0.5, 8388607.5, 1e-8]
    for x in (wide, bits, near, ties, special):
        a = f32(np.resize(np.asarray(x, np.float64), -(-len(x) // 3) * 3))
        m = np.abs(a)
        a[~(((m >= export.G9_RANGE[0]) & (m < export.G9_RANGE[1])) | (a == 0))] = 1.0   # the kernel's range
        lit, cut = export._literals(fmt, "%.9g", 3)
        assert export._g9_rows_nb(a.view(np.uint64), lit, cut).tobytes() == py(a)   # the kernel itself
        assert export.g9_rows(fmt, a) == py(a)
    for odd in ([[1e-10, 1.0, 2.0]], [[1e16, 0.0, 1.0]], [[0.1, 0.2, 0.3]], [[np.nan, np.inf, -np.inf]]):
        a = np.array(odd, np.float64)   # outside the range, not float32 values, not finite
        assert export.g9_rows(fmt, a) == py(a)
        mixed = f32(rng.uniform(-80, 80, 3 * 500))   # such a row among others, first, last, twice
        for at in ([0], [499], [7, 8, 300]):
            mixed[at] = a[0]
            assert export.g9_rows(fmt, mixed) == py(mixed)
    assert export.g9_rows("%.9g%.9g%.9g", f32([[1.5, -2, 7]])[:0]) == b""
    for fmt_, x in (("%.9g %d", f32([1, 2, 3])[:, :2]), ("%.9g", f32([1, 2, 3])), ("%.9g", np.ones((2, 1), int))):
        with pytest.raises(ValueError):
            export.g9_rows(fmt_, x)
    v = f32(rng.uniform(-80, 80, 3000))
    assert b"".join(export._rows(fmt, v)) == py(v)   # the writers' path


def tetra():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], np.int32)
    return v, f


def test_predicate_accepts_closed_meshes_with_their_genus_area_volume():
    v, f = tetra()
    c = repair.check_mesh(v, f)
    assert c.ok and c.edges == 6 and c.genus == 0 and c.components == 1
    assert math.isclose(c.volume, 1 / 6) and math.isclose(c.area, 1.5 + math.sqrt(3) / 2)
    vt, ft = torus()
    ct = repair.check_mesh(vt, ft)
    m = trimesh.Trimesh(vt, ft, process=False)
    assert ct.ok and ct.genus == 1 and ct.components == 1
    assert math.isclose(ct.volume, m.volume, rel_tol=1e-9) and math.isclose(ct.area, m.area, rel_tol=1e-9)
    # two disjoint pieces: genus adds up, components counted
    v2 = np.concatenate([vt, v + 5.0])
    f2 = np.concatenate([ft, f + len(vt)])
    c2 = repair.check_mesh(v2, f2)
    assert c2.ok and c2.components == 2 and c2.genus == 1


@pytest.mark.parametrize("case", ["hole", "flipped_face", "duplicate", "nonmanifold", "repeated", "inside_out"])
def test_predicate_rejects_each_defect(case):
    vt, ft = torus()
    v, f = vt, ft.copy()
    if case == "hole":
        f = f[1:]
    elif case == "flipped_face":
        f[0] = f[0, ::-1]
    elif case == "duplicate":
        f = np.concatenate([f, f[:1]])
    elif case == "nonmanifold":   # a fin of two faces on an existing edge
        a, b = f[0, 0], f[0, 1]
        v = np.concatenate([vt, [[5.0, 5.0, 5.0]]])
        w = len(vt)
        f = np.concatenate([f, [[a, b, w], [b, a, w]]])
    elif case == "repeated":
        f = np.concatenate([f, [[f[0, 0], f[0, 0], f[0, 1]]]])
    elif case == "inside_out":
        f = f[:, ::-1]
    c = repair.check_mesh(v, f)
    assert not c.ok
    expect = {"hole": c.boundary_edges == 3, "flipped_face": c.misoriented_edges == 3,
              "duplicate": c.nonmanifold_edges == 3, "nonmanifold": c.nonmanifold_edges == 1,
              "repeated": c.degenerate_faces == 1, "inside_out": c.volume < 0 and c.watertight
              and c.winding_consistent}
    assert expect[case], c


def test_pipeline_stats_come_from_one_pass_and_agree_with_manifold3d(classic):
    import manifold3d
    s = classic.stats
    m = manifold3d.Manifold(manifold3d.Mesh(vert_properties=classic.vertices_f32,
                                            tri_verts=classic.faces.view(np.uint32)))
    assert s["components"] == 1 and s["genus"] == m.genus()
    assert math.isclose(s["volume"], m.volume(), rel_tol=1e-4)
    assert math.isclose(s["area"], m.surface_area(), rel_tol=1e-4)
    assert classic.faces.dtype == np.int32 and classic.vertices_f32.dtype == np.float32


def test_stl_is_written_from_the_arrays_and_needs_no_fixing(classic):
    v32, f = classic.vertices_f32, classic.faces
    data = encode_mesh(".stl", v32, f)
    assert not bytes(data[:5]).lower().startswith(b"solid")
    assert int(np.frombuffer(bytes(data[80:84]), "<u4")[0]) == len(f) and len(data) == 84 + 50 * len(f)
    rec = np.frombuffer(bytes(data), np.dtype([("n", "<f4", (3,)), ("v", "<f4", (3, 3)), ("a", "<u2")]),
                        offset=84)
    assert np.array_equal(rec["v"], v32[f]) and not rec["a"].any()
    # what ADMesh does: recompute each normal from the float32 corners and compare
    t = rec["v"].astype(np.float64)
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    assert np.abs(n - rec["n"]).max() < 1e-6
    # exact-match topology: distinct vertices stay distinct in float32 and the file is closed
    assert len(np.unique(v32, axis=0)) == len(v32)
    m = trimesh.load(io.BytesIO(bytes(data)), file_type="stl")
    assert m.is_watertight and m.is_winding_consistent and len(m.faces) == len(f)


def test_ply_and_obj_round_trip(classic):
    v32, f = classic.vertices_f32, classic.faces
    cols = np.tile(np.array([[10, 20, 30, 255]], np.uint8), (len(v32), 1))
    cols[::7, 0] = 200
    m = trimesh.load(io.BytesIO(bytes(encode_mesh(".ply", v32, f, cols))), file_type="ply", process=False)
    assert np.array_equal(np.asarray(m.vertices, np.float32), v32) and np.array_equal(m.faces, f)
    assert np.array_equal(np.asarray(m.visual.vertex_colors), cols)
    o = trimesh.load(io.BytesIO(encode_mesh(".obj", v32, f)), file_type="obj", process=False)
    assert np.abs(np.asarray(o.vertices) - v32).max() < 1e-6 and np.array_equal(o.faces, f)


def test_outputs_are_byte_deterministic():
    s = small(EXAMPLES / "basilica.toml", 64)
    a = mesh(s, max_error=0.6)
    b = mesh(s, max_error=0.6)
    assert a.stats["simplified"]
    for ext in (".stl", ".ply", ".obj"):
        assert bytes(encode_mesh(ext, a.vertices_f32, a.faces)) == bytes(encode_mesh(ext, b.vertices_f32, b.faces))


def test_max_error_is_measured_both_ways_and_respected():
    s = small(EXAMPLES / "basilica.toml", 80)
    res = mesh(s, max_error=0.6)
    st = res.stats
    assert st["simplified"] and st["faces"] < st["faces_raw"] and st["simplify"]["passes"] in (1, 2)
    bound_mm = 0.6 * res.voxel * res.scale
    assert max(st["hausdorff_mm"]) <= bound_mm
    # an independent measurement in scene units agrees
    ab, ba = repair.hausdorff_both(res.raw_vertices, res.raw_faces, res.to_scene(res.vertices), res.faces)
    assert max(ab, ba) <= 0.6 * res.voxel * 1.0001


def test_tolerance_default_and_no_simplify():
    assert Scene().print.tolerance_mm == 0.025
    with pytest.raises(SceneError, match="print.tolerance_mm"):
        Scene.from_dict({"print": {"tolerance_mm": -1}})
    coarse = small(EXAMPLES / "basilica.toml", 80, tolerance_mm=1.2)
    res = mesh(coarse)    # the default: simplified to the scene's tolerance
    assert res.stats["simplified"] and res.stats["tolerance_mm"] == 1.2
    assert max(res.stats["hausdorff_mm"]) <= 1.2
    raw = mesh(coarse, simplify=False)
    assert not raw.stats["simplified"] and raw.stats["faces"] == res.stats["faces_raw"]
    off = mesh(small(EXAMPLES / "basilica.toml", 80, tolerance_mm=0.0))
    assert not off.stats["simplified"] and off.stats["tolerance_mm"] is None


def test_cli_reports_every_phase(tmp_path, capsys):
    out, js = tmp_path / "m.stl", tmp_path / "m.json"
    rc = main(["mesh", str(EXAMPLES / "classic.toml"), "-o", str(out), "--resolution", "64", "--no-simplify",
               "--json", str(js)])
    assert rc == 0, capsys.readouterr().err
    ph = json.loads(js.read_text())["phase_s"]
    for k in ("sample", "extract", "weld", "clean", "simplify", "check", "write"):
        assert k in ph and ph[k] >= 0, k
    side = json.loads((tmp_path / "m.stl.json").read_text())
    assert side["stats"]["phase_s"]["write"] == ph["write"] and side["versions"]["numpy"] == np.__version__


def test_default_tolerance_applies_at_every_size_and_the_gate_is_reported(tmp_path, capsys):
    """No face-count guard: the default tolerance simplifies (qem), measured both ways; the
    gate that ran is in the stats; --simplifier and --manifold-gate reach them."""
    res = mesh(small(EXAMPLES / "classic.toml", 96))
    st = res.stats
    assert st["simplified"] and st["simplify"]["engine"] == "qem" and "skipped" not in st["simplify"]
    assert max(st["hausdorff_mm"]) <= st["tolerance_mm"] == Scene().print.tolerance_mm
    assert st["gate"] == "check_mesh" and st["manifold_status"] is None
    out, js = tmp_path / "m.stl", tmp_path / "m.json"
    rc = main(["mesh", str(EXAMPLES / "classic.toml"), "-o", str(out), "--resolution", "64", "--json", str(js),
               "--simplifier", "pymeshlab", "--manifold-gate", "--max-error", "0.2mm"])
    assert rc == 0, capsys.readouterr().err
    st = json.loads(js.read_text())
    assert st["gate"] == "check_mesh+manifold3d" and st["manifold_status"] == "NoError"
    assert st["simplify"]["engine"] == "pymeshlab" and st["simplified"]
    with pytest.raises(SceneError, match="mesh.simplifier"):
        Scene.from_dict({"mesh": {"simplifier": "meshoptimizer"}})
    with pytest.raises(SceneError, match="mesh.manifold_gate"):
        Scene.from_dict({"mesh": {"manifold_gate": "yes"}})
    assert Scene.from_dict({"mesh": {"manifold_gate": True, "simplifier": "pymeshlab"}}).mesh.manifold_gate


@pytest.mark.parametrize("path", example_scenes(), ids=lambda p: p.stem)
def test_every_example_default_path_is_a_simplified_closed_solid(path):
    """The default path (qem, print.tolerance_mm, the linear gate) on every example: the
    written float32 mesh is closed and oriented by an independent count (trimesh),
    manifold3d says NoError, fewer faces than raw, measured error within the tolerance."""
    res = mesh(small(path, 96))
    st = res.stats
    assert st["simplified"] and st["faces"] < st["faces_raw"], st["simplify"]
    assert max(st["hausdorff_mm"]) <= st["tolerance_mm"] == Scene().print.tolerance_mm
    assert st["gate"] == "check_mesh"
    m = trimesh.Trimesh(res.vertices_f32, res.faces, process=False)
    assert m.is_watertight and m.is_winding_consistent and m.volume > 0
    assert repair.manifold_gate(res.vertices_f32, res.faces)["manifold_status"] == "NoError"



@pytest.mark.parametrize("kind", ["repeated", "zero_area"])
def test_clean_splits_the_pieces_a_degenerate_face_joined(kind):
    """A degenerate face (a repeated corner, or three distinct collinear corners: zero area)
    between two tetrahedra is dropped, and the components are those of the faces kept: two
    bodies, not one (the union-find runs again on the kept faces), the midpoint vertex of the
    zero-area face gone with it."""
    v, f = tetra()
    v2 = np.concatenate([v, v + 5.0])
    f2 = np.concatenate([f, f + 4])
    if kind == "repeated":
        bridge = np.array([[0, 0, 4]], np.int32)
    else:
        v2 = np.concatenate([v2, 0.5 * (v2[:1] + v2[4:5])])   # on the segment 0 - 4
        bridge = np.array([[0, 4, 8]], np.int32)
    c = repair.clean(v2, np.concatenate([f2, bridge]).astype(np.int32), min_faces=0)
    assert c.degenerate_removed == 1 and c.kept == 2 and c.sizes == [4, 4] and c.bodies == 2
    assert c.vertices.shape[0] == 8 and np.array_equal(c.faces, f2)
    assert math.isclose(c.volume, 2 / 6) and c.genus_bodies == [0, 0]


def test_clean_and_check_on_one_thread_are_those_on_two(classic):
    """clean and check_mesh run their kernels side by side on two threads: on numba's one
    thread (NUMBA_NUM_THREADS=1, one after the other) every figure and array is the same."""
    v, f = classic.vertices, classic.faces
    rng = np.random.default_rng(3)
    f2 = np.concatenate([f, f[:1, [0, 0, 1]], f[rng.permutation(len(f))[:40]] + 0]).astype(np.int32)
    runs = []
    prev = numba.get_num_threads()
    try:
        for n in (1, min(2, numba.config.NUMBA_NUM_THREADS)):
            numba.set_num_threads(n)
            c = repair.clean(v, f2, min_faces=0)
            runs.append((c, repair.check_mesh(v, f2), repair.check_mesh(v, f)))
    finally:
        numba.set_num_threads(prev)
    (a, ka, ca), (b, kb, cb) = runs
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)
    assert dataclasses.replace(a, vertices=None, faces=None) == dataclasses.replace(b, vertices=None, faces=None)
    assert ka == kb and ca == cb and not ka.ok and ka.misoriented_edges > 0 and ca.ok and a.degenerate_removed == 1


def test_used_mask_kernel_is_its_numpy_twin(classic):
    """_used_mask_nb (the nogil kernel check_mesh runs beside the edge counts, into a mask it
    made) marks exactly the vertices _used_mask (numpy) does: on a mesh, on faces that leave
    some vertices out (unused at the ends and in the middle), and on no faces."""
    rng = np.random.default_rng(5)
    f = classic.faces.astype(np.int32)
    cases = [(classic.vertices.shape[0], f), (classic.vertices.shape[0] + 7, f[rng.permutation(len(f))[:50]]),
             (10, np.array([[3, 3, 8], [8, 5, 3]], np.int32)), (4, np.zeros((0, 3), np.int32))]
    for nv, fc in cases:
        mask = np.zeros(nv, np.bool_)
        repair._used_mask_nb(np.ascontiguousarray(fc), mask)
        twin = repair._used_mask(nv, fc)
        assert np.array_equal(mask, twin) and mask.dtype == twin.dtype
        assert twin.any() == (fc.size > 0) and (twin.all() or nv != classic.vertices.shape[0])
    assert np.flatnonzero(mask).tolist() == [] and np.flatnonzero(repair._used_mask(10, cases[2][1])).tolist() == [3, 5, 8]


@pytest.mark.parametrize("fails", ["main", "side"])
@pytest.mark.parametrize("where", ["clean", "check"])
def test_the_side_thread_is_joined_and_its_error_reaches_the_caller(classic, monkeypatch, where, fails):
    """clean and check_mesh run a kernel on a second thread beside their own work (stand-ins
    here: a slow side part, a failing one). When the part in the calling thread raises, that
    error comes only after the side thread has ended (it writes into the caller's arrays, so it
    must not run on); when the side part raises, the caller gets its error."""
    side_name, main_name = (("_face_geometry_nb", "vertex_components") if where == "clean"
                            else ("_used_mask_nb", "_edge_buckets_nb"))
    ended = []

    def side(*args):
        time.sleep(0.3)
        ended.append(True)
        if fails == "side":
            raise RuntimeError("side part failed")

    def main(*args):
        if fails == "main":
            raise ValueError("main part failed")
        return real_main(*args)
    real_main = getattr(repair, main_name)
    monkeypatch.setattr(repair, side_name, side)
    monkeypatch.setattr(repair, main_name, main)
    prev = numba.get_num_threads()
    numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
    try:
        with pytest.raises(ValueError if fails == "main" else RuntimeError, match=f"{fails} part failed"):
            if where == "clean":
                repair.clean(classic.vertices, classic.faces)
            else:
                repair.check_mesh(classic.vertices, classic.faces)
        assert ended == [True]   # (before the fix: the side thread still ran when main's error came)
    finally:
        numba.set_num_threads(prev)
        for t in threading.enumerate():
            if t.name == "qjulia-beside":
                t.join()


def test_ctrl_c_while_waiting_for_the_side_thread_comes_after_it_ended():
    """A SIGINT while _beside waits for its side thread: the KeyboardInterrupt is raised once the
    side part has ended, not while it still writes."""
    import signal
    ended = []

    def side():
        time.sleep(0.4)
        ended.append(True)
    main_thread = threading.main_thread().ident
    prev = numba.get_num_threads()
    numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
    try:
        threading.Timer(0.1, signal.pthread_kill, (main_thread, signal.SIGINT)).start()
        with pytest.raises(KeyboardInterrupt):
            repair._beside(lambda: None, side)
        assert ended == [True]
    finally:
        numba.set_num_threads(prev)
