"""Print preparation: the wall-thickness report against analytic solids, thickening only
where thin, cavities dropped and counted, genus per body, the flat base keeping the size,
bed contact, hollowing with drain holes, thickness colours."""
import dataclasses

import numpy as np
import pytest

from qjulia import Scene
from qjulia.meshing import printprep, repair
from qjulia.meshing.extract import mesh_dense
from qjulia.meshing.pipeline import mesh
from qjulia.scene import Julia, MeshSettings, SceneError
from conftest import example_scene
from oracles.solid import assert_closed_solid


def sdf_mesh(fn, half=1.5, n=60):
    """Marching cubes of an SDF sampled on a cube of half-size half: (v (V, 3) float64, f)."""
    x = np.linspace(-half, half, n + 1)
    X, Y, Z = np.meshgrid(x, x, x, indexing="ij")
    v, f = mesh_dense(fn(X, Y, Z).astype(np.float32))
    return v * (2 * half / n) - half, f


def torus(R, r):
    return lambda X, Y, Z: np.sqrt((np.sqrt(X * X + Y * Y) - R) ** 2 + Z * Z) - r


def small(name, n=64, **print_kw):
    return example_scene(name, n, **print_kw)


# ----------------------------------------------------------------------------
# the thickness report

@pytest.mark.parametrize("shape,thick,n,tol", [
    ("tube", 0.7, 40, 0.02),     # a torus tube of radius 0.35: 2 r everywhere, 9 voxels across
    ("tube", 0.2, 80, 0.05),     # a thin tube, 5 voxels across
    ("ball", 2.0, 40, 0.01),     # a ball: its diameter
    ("plate", 0.3, 40, 1e-3),    # a plate: its thickness
])
def test_wall_thickness_of_analytic_solids(shape, thick, n, tol):
    fn = {"tube": torus(0.9, 0.5 * thick), "ball": lambda X, Y, Z: np.sqrt(X * X + Y * Y + Z * Z) - 1.0,
          "plate": lambda X, Y, Z: np.maximum(np.abs(Z) - 0.15, np.maximum(np.abs(X), np.abs(Y)) - 1.0)}[shape]
    v, f = sdf_mesh(fn, n=n)
    t = printprep.wall_thickness(v, f)
    rep = printprep.thickness_report(t, printprep.vertex_areas(v, f), limit=0.9 * thick)
    # marching cubes puts the surface slightly inside: the chords are short, never long
    assert thick * (1 - tol) <= rep["p1_mm"] <= thick * (1 + 1e-3), rep
    assert rep["median_mm"] == pytest.approx(thick, rel=tol)
    assert rep["below_limit"] < 0.01


def test_chords_leave_through_a_face_not_along_one():
    """Issue 24 item 7: a vertex on the rim where a drain hole's wall meets the cavity can
    have its normal in the wall's plane; its ray then runs along the wall, and Embree's
    first hit on it measured 0.07 mm (crane, 40 mm, hollow 2 mm: the report's thinnest
    chord) where the wall is 2 mm. The thinnest chords must end on a face they leave
    through: a face within 1e-5 mm of the chord's end (trimesh's closest points, all faces)
    that the ray meets at a cosine of at least GRAZE_COS."""
    from trimesh.triangles import closest_point
    res = mesh(small("crane", 48, size_mm=40.0, flat_base=True, hollow_mm=2.0))
    v, f = res.vertices, res.faces
    n = printprep.vertex_normals(v, f)
    t = printprep.wall_thickness(v, f, n)
    tri = v[f]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    fn /= np.linalg.norm(fn, axis=1, keepdims=True)
    for i in np.argsort(t)[:25]:
        end = v[i] - t[i] * n[i]
        d = np.linalg.norm(closest_point(tri, np.repeat(end[None], len(f), 0)) - end, axis=1)
        near = d < 1e-5 + 1e-6 * t[i]
        assert near.any() and (fn[near] @ -n[i]).max() >= printprep.GRAZE_COS, (i, t[i], v[i])
    assert t.min() > 0.2


def test_thickness_report_weights_by_area():
    t = np.array([0.1, 0.3, 1.0, 2.0])
    a = np.array([1.0, 1.0, 96.0, 2.0])
    rep = printprep.thickness_report(t, a, limit=0.5)
    assert rep["min_mm"] == 0.1 and rep["p1_mm"] == 0.1 and rep["p5_mm"] == 1.0 and rep["median_mm"] == 1.0
    assert rep["below_limit"] == pytest.approx(0.02) and rep["below_mm"]["fdm_0.4"] == pytest.approx(0.02)
    assert rep["below_mm"]["resin_0.2"] == pytest.approx(0.01)


def test_every_mesh_reports_its_thickness_and_bed_contact(tmp_path):
    res = mesh(small("basilica", 64, size_mm=30.0), simplify=False)
    t = res.stats["thickness"]
    assert t["rays"] == res.stats["vertices"] and t["min_mm"] <= t["p1_mm"] <= t["p5_mm"] <= t["median_mm"]
    # the report is the measured one: recomputed here from the written mesh
    again = printprep.thickness_report(printprep.wall_thickness(res.vertices, res.faces),
                                       printprep.vertex_areas(res.vertices, res.faces))
    assert again["p1_mm"] == pytest.approx(t["p1_mm"]) and again["below_mm"] == pytest.approx(t["below_mm"])
    assert res.thickness is not None and res.thickness.shape == (res.stats["vertices"],)
    c = res.stats["bed_contact"]
    assert 0 < c["area_mm2"] < c["footprint_mm2"]


# ----------------------------------------------------------------------------
# thickening only where thin

@pytest.fixture(scope="module")
def thin_and_thick():
    """basilica at 30 mm, resolution 192: about 8 % of its surface is thinner than 0.8 mm."""
    s = small("basilica", 192, size_mm=30.0)
    plain = mesh(s, simplify=False)
    thick = mesh(dataclasses.replace(s, print=dataclasses.replace(s.print, min_thickness_mm=0.8)), simplify=False)
    return plain, thick


def test_thickening_brings_every_region_to_the_minimum(thin_and_thick):
    plain, thick = thin_and_thick
    T = 0.8
    before = printprep.thickness_report(plain.thickness, printprep.vertex_areas(plain.vertices, plain.faces),
                                        limit=T)
    assert before["below_limit"] > 0.02                  # the scene has thin parts to thicken
    t = thick.stats["thickness"]
    assert t["p1_mm"] >= 0.95 * T and t["below_limit"] < 1e-3, t
    k = thick.stats["thicken"]
    assert k["thickened"] and 0 < k["volume_added"] <= 0.15
    assert abs(k["genus_after"] - k["genus_before"]) <= max(1, 0.2 * k["genus_before"])
    assert thick.level == plain.level
    assert_closed_solid(thick.vertices, thick.faces)


def test_thickening_leaves_the_thick_regions_where_they_were(thin_and_thick):
    """Raw vertices farther than 1.5 T from every vertex thinner than T (beyond the reach of
    the balls: a core point lies within T / 2 of its vertex, its ball reaches T / 2 and a
    quarter voxel further) lie on the thickened surface, in scene units (the print scale
    differs by the extent the thin parts gained)."""
    from scipy.spatial import cKDTree
    plain, thick = thin_and_thick
    T = 0.8
    thin = plain.vertices[plain.thickness < T]
    far = cKDTree(thin).query(plain.vertices, distance_upper_bound=1.5 * T)[0] > 1.5 * T
    assert thin.shape[0] > 100 and far.sum() > 5000
    pts = plain.to_scene(plain.vertices[far])
    d = repair.point_distances(pts, thick.to_scene(thick.vertices), thick.faces) / plain.voxel
    assert np.percentile(d, 99.9) < 1e-3 and d.max() < 0.05


def test_thickening_sparse_equals_dense():
    """The thickened field is re-evaluated on the sampler's sub-blocks and those near the
    thin core; the dense path evaluates every sub-block: the same surface (vertices within
    the float32 rounding of scikit-image's output, the same faces in every cube)."""
    s = Scene(julia=Julia(c=(-0.2, 0.8, 0, 0), iterations=8), mesh=MeshSettings(resolution=56))
    s = dataclasses.replace(s, print=dataclasses.replace(s.print, size_mm=25.0, min_thickness_mm=3.0))
    a = mesh(s, simplify=False)
    b = mesh(s, simplify=False, dense=True)
    assert a.stats["thicken"]["thickened"] and a.stats["thicken"]["core_points"] > 100
    assert not a.stats["dense"] and b.stats["dense"] and a.stats["faces"] == b.stats["faces"]
    from scipy.spatial import cKDTree
    va, vb = a.to_scene(a.vertices) / a.voxel, b.to_scene(b.vertices) / b.voxel
    assert max(cKDTree(vb).query(va)[0].max(), cKDTree(va).query(vb)[0].max()) < 5e-3

    def cube_hist(v, f):
        c = np.floor(v[f].mean(axis=1) + 1e3).astype(np.int64)
        return np.unique((c[:, 0] * 4096 + c[:, 1]) * 4096 + c[:, 2], return_counts=True)
    (ka, ca), (kb, cb) = cube_hist(va, a.faces), cube_hist(vb, b.faces)
    assert np.array_equal(ka, kb) and np.array_equal(ca, cb)


# ----------------------------------------------------------------------------
# cavities and genus per body

def genus4_with_8_voids(n=72):
    """A plate with 4 holes (genus 4) holding 8 small spherical cavities."""
    def fn(X, Y, Z):
        plate = np.maximum(np.abs(Z) - 0.3, np.maximum(np.abs(X), np.abs(Y)) - 1.2)
        for hx in (-0.6, 0.6):
            for hy in (-0.6, 0.6):
                plate = np.maximum(plate, 0.2 - np.sqrt((X - hx) ** 2 + (Y - hy) ** 2))
        for cx, cy in ((0, 0), (0.95, 0), (-0.95, 0), (0, 0.95), (0, -0.95), (0.95, 0.95), (-0.95, -0.95),
                       (0.95, -0.95)):
            plate = np.maximum(plate, 0.12 - np.sqrt((X - cx) ** 2 + (Y - cy) ** 2 + Z * Z))
        return plate
    return sdf_mesh(fn, n=n)


def test_genus_is_per_body_and_voids_apart():
    v, f = genus4_with_8_voids()
    sh = repair.shells(v, f)
    assert sh == {"bodies": 1, "voids": 8, "genus_bodies": [4], "genus_voids": [0] * 8}
    whole = 1 - (len(np.unique(f)) - len(f) // 2) // 2          # one Euler number for all shells
    assert whole == 4 - 8                                          # the -4 of the issue
    kept = repair.clean(v, f, voids=True)
    filled = repair.clean(v, f, voids=False)
    assert kept.voids_dropped == 0 and kept.genus_voids == [0] * 8
    assert filled.voids_dropped == 8 and filled.kept == 1 and filled.genus_bodies == [4]
    assert filled.volume > kept.volume
    assert repair.check_mesh(filled.vertices, filled.faces).ok


def plate_with_small_voids_and_a_hollow_bead(n=40):
    """A plate holding 3 small spherical cavities (48-56 faces each) and, apart, a small
    hollow bead (a body of 184 faces around a 24-face cavity)."""
    def fn(X, Y, Z):
        plate = np.maximum(np.abs(Z) - 0.4, np.maximum(np.abs(X), np.abs(Y)) - 1.0)
        for cx in (-0.5, 0.0, 0.5):
            plate = np.maximum(plate, 0.09 - np.sqrt((X - cx) ** 2 + Y ** 2 + Z ** 2))
        r = np.sqrt((X - 1.3) ** 2 + (Y - 1.3) ** 2 + Z ** 2)
        return np.minimum(plate, np.maximum(r - 0.17, 0.07 - r))
    return sdf_mesh(fn, n=n)


def test_small_voids_stay_with_their_body_whatever_the_size_rule():
    """Issue 24 item 9: cavities smaller than min_faces were dropped by the size rule even
    with voids=True (and counted as filled). A cavity is a boundary of its body: kept with
    it, filled only by voids=False, and gone (not filled) with a dropped body."""
    import trimesh
    v, f = plate_with_small_voids_and_a_hollow_bead()
    parts = trimesh.Trimesh(v, f, process=False).split(only_watertight=False)
    sizes = sorted((len(m.faces), int(np.sign(m.volume))) for m in parts)   # independent: trimesh
    assert sizes == [(24, -1), (48, -1), (48, -1), (56, -1), (184, 1), (5288, 1)]
    kept = repair.clean(v, f, min_faces=200, voids=True)
    assert kept.sizes == [5288, 56, 48, 48] and kept.voids_dropped == 0 and kept.genus_voids == [0, 0, 0]
    vol_plate = [m.volume for m in parts if len(m.faces) == 5288][0]
    vol_voids = sum(m.volume for m in parts if len(m.faces) in (48, 56))
    assert kept.volume == pytest.approx(vol_plate + vol_voids, rel=1e-9)
    filled = repair.clean(v, f, min_faces=200, voids=False)
    assert filled.sizes == [5288] and filled.voids_dropped == 3 and filled.dropped == 5
    assert filled.volume == pytest.approx(vol_plate, rel=1e-9)
    # keep "largest": the largest body and its own cavities
    assert repair.clean(v, f, keep="largest", voids=True).sizes == [5288, 56, 48, 48]
    # no size rule: the bead and its cavity stay too
    assert repair.clean(v, f, min_faces=0, voids=True).sizes == [5288, 184, 56, 48, 48, 24]
    assert repair.clean(v, f, min_faces=0, voids=False).voids_dropped == 4


def test_winding_numbers_of_a_closed_shell():
    v, f = sdf_mesh(lambda X, Y, Z: np.sqrt(X * X + Y * Y + Z * Z) - 1.0, n=30)
    w = repair.winding_numbers(np.array([[0.0, 0, 0], [0.5, 0.2, -0.3], [1.4, 0, 0], [0, 3, 0]]), v, f)
    assert np.allclose(w, [1, 1, 0, 0], atol=1e-6)
    assert np.allclose(repair.winding_numbers(np.zeros((1, 3)), v, f[:, ::-1]), -1, atol=1e-6)


@pytest.fixture(scope="module")
def voided_scene():
    """c = (0.18, 0.88, 0.24, 0.16) at 64 (dense): a solid with dozens of closed cavities."""
    return Scene(julia=Julia(c=(0.18, 0.88, 0.24, 0.16), iterations=12),
                 mesh=MeshSettings(resolution=64, keep="all", min_component_faces=0))


def test_voids_are_dropped_by_default_and_counted(voided_scene):
    filled = mesh(voided_scene, simplify=False, dense=True)
    s = filled.stats
    assert s["voids"] == 0 and s["voids_dropped"] >= 10 and s["bodies"] >= 1
    assert s["genus"] == sum(s["genus_bodies"]) and len(s["genus_bodies"]) == s["bodies"]
    # the dust warning counts pieces and voids apart
    (w,) = [w for w in filled.warnings if "dust" in w]
    assert f"({s['voids_dropped']} internal voids)" in w
    kept = mesh(dataclasses.replace(voided_scene, print=dataclasses.replace(voided_scene.print, keep_voids=True)),
                simplify=False, dense=True)
    assert kept.stats["voids"] == s["voids_dropped"] and kept.stats["voids_dropped"] == 0
    assert kept.stats["bodies"] == s["bodies"] and kept.stats["volume"] < s["volume"]
    assert_closed_solid(filled.vertices, filled.faces)


def test_print_keys_are_validated():
    for key, bad in (("keep_voids", 1), ("hollow_mm", -1.0), ("drain_mm", 0.0)):
        with pytest.raises(SceneError, match=f"print.{key}"):
            Scene.from_dict({"print": {key: bad}})


# ----------------------------------------------------------------------------
# flat base, bed contact

@pytest.mark.parametrize("name", ["spiral", "ball"])
def test_flat_base_keeps_the_size(name):
    """spiral's and the ball's height is their longest side: the cut must not shorten it."""
    res = mesh(small(name, 48, size_mm=80.0, flat_base=True), simplify=False)
    ext = np.ptp(res.vertices, axis=0)
    assert ext.max() == pytest.approx(80.0, rel=1e-6)
    z = res.vertices[:, 2]
    assert abs(z.min()) < 1e-9 and (np.abs(z) < 1e-6).sum() >= 20
    assert res.stats["cut_plane"]["z_mm"] == 0.0
    assert res.to_scene(np.zeros((1, 3)))[0, 2] == pytest.approx(res.stats["cut_plane"]["z_scene"])
    assert_closed_solid(res.vertices, res.faces)


def _nested_boxes():
    """A 10 mm box with a 6 mm cavity (inward faces) holding a 2 mm box: sections through
    the middle have an outer contour, a hole and an island in the hole."""
    import trimesh
    vs, fs, n = [], [], 0
    for size, inward in ((10.0, False), (6.0, True), (2.0, False)):
        b = trimesh.creation.box(extents=(size, size, size))
        fb = np.asarray(b.faces)[:, ::-1] if inward else np.asarray(b.faces)
        vs.append(np.asarray(b.vertices))
        fs.append(fb + n)
        n += len(b.vertices)
    return np.concatenate(vs), np.concatenate(fs).astype(np.int32)


@pytest.mark.parametrize("name", ["classic", "basilica", "dust", "nested boxes"])
def test_plane_section_equals_manifold3d_slices(name):
    """The bed contact's own cross-section (area and islands from the arrays) against
    manifold3d's slice and decompose at planes through the whole solid."""
    import manifold3d
    if name == "nested boxes":
        v, f = _nested_boxes()
        area, islands = printprep.plane_section(v, f, 0.3)
        assert area == pytest.approx(100 - 36 + 4) and islands == 2
    else:
        res = mesh(small(name, 96), simplify=False)
        v, f = res.vertices_f32.astype(np.float64), res.faces
    m = manifold3d.Manifold(manifold3d.Mesh(vert_properties=v.astype(np.float32), tri_verts=f.astype(np.uint32)))
    for z in np.linspace(v[:, 2].min() + 0.05, v[:, 2].max() - 0.05, 9):
        cs = m.slice(float(z))
        area, islands = printprep.plane_section(v, f, float(z))
        assert area == pytest.approx(cs.area(), rel=1e-6, abs=1e-9) and islands == len(cs.decompose())
    assert printprep.plane_section(v, f, float(v[:, 2].max()) + 1.0) == (0.0, 0)


def test_bed_contact_and_the_flat_base_recommendation():
    plain = mesh(small("classic", 64, size_mm=60.0), simplify=False)
    c = plain.stats["bed_contact"]
    assert c["area_mm2"] < 0.02 * c["footprint_mm2"]
    assert any("--flat-base" in w for w in plain.warnings)
    cut = mesh(small("classic", 64, size_mm=60.0, flat_base=True), simplify=False)
    cc = cut.stats["bed_contact"]
    assert not any("--flat-base" in w for w in cut.warnings)
    # the contact is the cut face: the area of the faces lying on the bed
    v, f = cut.vertices, cut.faces
    on_bed = np.all(np.abs(v[f][:, :, 2]) < 1e-9, axis=1)
    a2, _ = repair.face_geometry(v, f[on_bed])
    # (the slice half a layer up is a little wider than the cut face itself)
    assert a2.sum() / 2 <= cc["area_mm2"] <= 1.15 * a2.sum() / 2 and cc["area_mm2"] > 5 * c["area_mm2"]


# ----------------------------------------------------------------------------
# hollowing, thickness colours

def in_drills(v, info, tol=1e-4):
    """(V,) bool: the vertices within the xy squares of the drain drills info["drills_mm"]."""
    out = np.zeros(len(v), bool)
    for x0, x1, y0, y1, _, _ in info["drills_mm"]:
        out |= (v[:, 0] >= x0 - tol) & (v[:, 0] <= x1 + tol) & (v[:, 1] >= y0 - tol) & (v[:, 1] <= y1 + tol)
    return out


def test_hollow_ball_keeps_the_wall_and_drains():
    """A ball of radius 20 mm hollowed to 2 mm walls: the cavity vertices are at least 2 mm
    inside (radius <= 18 mm), one closed body, the cavity open through drain holes at the
    bottom, most of the resin saved."""
    v, f = sdf_mesh(lambda X, Y, Z: np.sqrt(X * X + Y * Y + Z * Z) - 1.0, half=1.1, n=60)
    v = v * 20.0
    v[:, 2] -= v[:, 2].min()
    vh, fh, info = printprep.hollow(v, f, 2.0, drain=3.0)
    c = repair.check_mesh(vh, fh)
    assert c.ok and c.components == 1 and repair.shells(vh, fh)["voids"] == 0
    assert info["cavities"] == 1 and info["holes"] >= 1 and info["min_wall_mm"] >= 2.0
    centre = np.array([0.0, 0.0, 20.0])
    r = np.linalg.norm(vh - centre, axis=1)
    outer = np.linalg.norm(v - centre, axis=1).min()
    inner = r < outer - 0.5
    holes = in_drills(vh, info)
    assert inner.sum() > 100 and r[inner & ~holes].max() <= outer - 2.0 + 1e-6
    assert info["min_wall_mm"] == pytest.approx(outer - r[inner & ~holes].max(), abs=0.05)
    assert vh[holes, 2].min() == pytest.approx(0.0, abs=0.6)     # the hole reaches the bed
    assert 0.4 < info["resin_saved"] < 0.8
    assert info["volume_after_mm3"] == pytest.approx(c.volume, rel=1e-6)
    repair.manifold_gate(vh.astype(np.float32), fh.astype(np.int32))


def test_hollow_box_keeps_the_wall_around_the_drain_holes():
    """Issue 24 item 7: a 40 x 30 x 20 mm box hollowed to 2 mm walls, a case with a known
    answer: the cavity is the box 2 mm in (at the level, wall + p / 10), so every chord
    of the thickness report is at least 2 mm, and the drain holes go straight down through
    the 2 mm floor. The drill used to start at the cavity's lowest vertex (any of the
    floor's, a corner here) and reach a drain radius past it: it ate 1 mm into the side
    wall (the report's thinnest chord 1.005 mm next to "walls >= 2.05 mm")."""
    import trimesh
    b = trimesh.creation.box(extents=(40.0, 30.0, 20.0))
    v = np.asarray(b.vertices, np.float64) + [0.0, 0.0, 10.0]
    vh, fh, info = printprep.hollow(v, np.asarray(b.faces, np.int64), 2.0, drain=3.0)
    assert repair.check_mesh(vh, fh).ok and info["cavities"] == 1 and info["holes"] == 2
    p = info["voxel_mm"]
    # the figures against the box's own distances
    d = np.minimum(vh - [-20.0, -15.0, 0.0], [20.0, 15.0, 20.0] - vh)
    inner = d.min(axis=1) > 0.1
    holes = in_drills(vh, info)
    assert info["min_wall_mm"] == pytest.approx(d[inner & ~holes].min(), abs=1e-5)
    assert 2.0 <= info["min_wall_mm"] <= 2.0 + 0.15 * p
    assert d[inner & holes][:, :2].min() >= 2.0                  # the holes keep the side walls
    assert info["drain_above_floor_mm"] == pytest.approx(0.0, abs=1e-6)
    for x0, x1, y0, y1, z0, z1 in info["drills_mm"]:            # square, drain wide, through the floor
        assert 3.0 <= x1 - x0 <= 3.0 + 0.3 * p and 3.0 <= y1 - y0 <= 3.0 + 0.3 * p and z0 < 0.0 < 2.0 < z1
    contact = printprep.bed_contact(vh, fh)
    assert contact["area_mm2"] == pytest.approx(1200.0 - sum((x1 - x0) * (y1 - y0) for x0, x1, y0, y1, _, _
                                                             in info["drills_mm"]), rel=1e-6)
    rep = printprep.thickness_report(printprep.wall_thickness(vh, fh), printprep.vertex_areas(vh, fh))
    assert rep["min_mm"] >= 2.0 and rep["p1_mm"] == pytest.approx(info["min_wall_mm"], abs=1e-3)


def _boxes(*corners):
    """The union of boxes ((x0, y0, z0), (x1, y1, z1)) mm (manifold3d): (v (V, 3), f (F, 3))."""
    import manifold3d
    m = None
    for (x0, y0, z0), (x1, y1, z1) in corners:
        b = manifold3d.Manifold.cube((x1 - x0, y1 - y0, z1 - z0)).translate((x0, y0, z0))
        m = b if m is None else m + b
    mm = m.to_mesh()
    return np.asarray(mm.vert_properties[:, :3], np.float64), np.asarray(mm.tri_verts, np.int64)


def test_hollow_says_where_no_drain_hole_fits():
    """A box on a 6 mm leg, 2 mm walls: the leg's cavity (2 mm wide) takes no 3 mm drill,
    so the hole opens in the box's floor, 8 mm over the leg cavity's bottom (10.05 - 2.05
    mm, the walls at the level); an 8 mm slab's cavity (4 mm high) takes none at all and
    the print stays solid, said so."""
    v, f = _boxes(((-20, -15, 8), (20, 15, 28)), ((-3, -3, 0), (3, 3, 8.5)))
    vh, fh, info = printprep.hollow(v, f, 2.0, drain=3.0)
    assert info["cavities"] == 1 and info["holes"] >= 1 and info["too_narrow"] == 0
    assert info["drain_above_floor_mm"] == pytest.approx(8.0, abs=1e-3)
    assert all(z0 > 7.0 for *_, z0, _ in info["drills_mm"])      # ends under the box, not through the leg
    v, f = _boxes(((-20, -15, 0), (20, 15, 8)))
    vh, fh, info = printprep.hollow(v, f, 2.0, drain=3.0)
    assert (info["cavities"], info["holes"], info["too_narrow"]) == (0, 0, 1) and vh is v


def test_the_pipeline_warns_of_undrained_cavities(monkeypatch):
    """The pipeline says when hollow left a cavity solid or drains one from above its
    lowest point (hollow's own figures stand in for those cases here)."""
    real = printprep.hollow
    seen = []

    def narrow(v, f, wall, **kw):
        vh, fh, info = real(v, f, wall, **kw)
        seen.append(info["cavities"])
        return v, f, {**info, "cavities": 0, "holes": 0, "too_narrow": 1}

    def high(v, f, wall, **kw):
        vh, fh, info = real(v, f, wall, **kw)
        return vh, fh, {**info, "drain_above_floor_mm": 8.0}
    scene = small("classic", 48, size_mm=40.0, flat_base=True, hollow_mm=2.5)
    monkeypatch.setattr(printprep, "hollow", narrow)
    res = mesh(scene)
    assert seen == [1] and res.stats["hollow"]["too_narrow"] == 1
    assert any("1 cavity but no 3 mm drain hole fits it" in w and "stays solid" in w for w in res.warnings)
    monkeypatch.setattr(printprep, "hollow", high)
    res = mesh(scene)
    assert any("a drain hole opens 8.0 mm above the lowest point of its cavity" in w for w in res.warnings)


def test_drill_faces_keep_off_the_voxel_centre_planes():
    """Issue 24 item 8: the cavity's vertices lie on lines through the voxel centres; a
    drill face on such a plane holds the cavity's edges and the boolean leaves triangles
    that touch without sharing vertices. The drill's box keeps off those planes, is float32
    exact and at least the drain wide."""
    origin, p, r = np.array([-1.5, -2.25, -0.75]), 0.5, 1.5
    for top in (np.array([0.25, 0.5, 7.25]), np.array([3.25, -0.25, 4.75]), np.array([0.75, 0.0, 2.25])):
        box = printprep._drill_box(top, r, p, origin, -0.5)
        for k, (a, b) in enumerate([box[0:2], box[2:4]]):
            assert b - a >= 2 * r and b - a <= 2 * r + 0.3 * p
            for x in (a, b):
                c = (x - origin[k]) / p - 0.5
                assert abs(c - round(c)) >= 0.05 - 1e-6 and float(np.float32(x)) == x
        assert box[4] == -0.5 and box[5] == pytest.approx(top[2] - 0.5 * p)


def test_hollow_in_the_pipeline_is_one_watertight_body(tmp_path):
    res = mesh(small("crane", 64, size_mm=60.0, flat_base=True, hollow_mm=2.0), simplify=False)
    h = res.stats["hollow"]
    assert h["cavities"] >= 1 and h["resin_saved"] > 0.2 and h["min_wall_mm"] >= 2.0
    assert res.stats["bodies"] == 1 and res.stats["voids"] == 0
    assert res.stats["volume"] == pytest.approx(h["volume_after_mm3"], rel=1e-6)
    assert_closed_solid(res.vertices, res.faces)


def test_thickness_colours_mark_the_thin_parts():
    res = mesh(small("basilica", 192, size_mm=30.0), simplify=False, colors="thickness")
    t, col = res.thickness, res.colors
    thin, thick = t < 0.4, t > 1.2
    assert thin.sum() > 0 and thick.sum() > 0
    assert np.all(col[thin, 0] >= 110) and np.all(col[thin, 1:3] <= 20)
    assert np.all(np.abs(col[thick, :3].astype(int) - 215) <= 5)
    assert np.array_equal(printprep.thickness_colors(np.array([0.2, 0.5, 2.0]), 0.4)[:, 3], [255, 255, 255])
