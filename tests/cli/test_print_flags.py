"""``qjulia mesh``'s print options: colours only where a format carries them (checked before
any work), the preview, hollowing and voids flags, the summary lines, and each warning
printed once."""
import json
import zipfile

import numpy as np
import pytest

from qjulia.cli import main
from conftest import EXAMPLES, decode_png

CLASSIC = str(EXAMPLES / "classic.toml")


def run(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.fixture
def no_meshing(monkeypatch):
    """The pipeline must not run: bad flags are refused before any work."""
    import qjulia.meshing.pipeline as P

    def boom(*a, **k):
        raise AssertionError("meshing started before the flags were checked")
    monkeypatch.setattr(P, "mesh", boom)


@pytest.mark.parametrize("argv,msg", [
    (["-o", "{d}/m.stl", "--colors"], "--colors: .stl files carry no vertex colours"),
    (["-o", "{d}/m.obj", "--colors", "thickness"], "--colors: .obj files carry no vertex colours"),
    (["-o", "{d}/m.3mf", "--preview", "{d}/p.jpg"], "unknown output extension"),
    (["-o", "{d}/m.3mf", "--hollow", "-1"], "print.hollow_mm"),
    (["-o", "{d}/m.3mf", "--hollow", "2", "--drain-mm", "0"], "print.drain_mm"),
])
def test_bad_print_flags_exit_2_before_any_work(tmp_path, capsys, no_meshing, argv, msg):
    argv = [a.format(d=tmp_path) for a in argv]
    rc, _, err = run(capsys, "mesh", CLASSIC, *argv)
    assert rc == 2 and msg in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_3mf_keeps_the_colours(tmp_path, capsys):
    out = tmp_path / "c.3mf"
    rc, _, err = run(capsys, "mesh", CLASSIC, "-o", str(out), "--resolution", "40", "--colors", "--no-simplify")
    assert rc == 0, err
    xml = zipfile.ZipFile(out).read("3D/3dmodel.model").decode()
    assert xml.count("<m:color ") == json.loads((tmp_path / "c.3mf.json").read_text())["stats"]["vertices"]
    assert 'pid="2" p1=' in xml


def test_summary_lines_name_size_bodies_thickness_and_contact(tmp_path, capsys):
    out = tmp_path / "m.stl"
    rc, o, err = run(capsys, "mesh", CLASSIC, "-o", str(out), "--resolution", "64", "--size-mm", "60",
                     "--min-thickness-mm", "0.8", "--no-simplify")
    assert rc == 0, err
    st = json.loads((tmp_path / "m.stl.json").read_text())["stats"]
    lo, hi = np.asarray(st["bbox"])
    size = " x ".join(f"{x:.2f}" for x in hi - lo)
    lines = o.strip().splitlines()
    assert lines[0].startswith(f"wrote {out}: {st['faces']} faces, 1 body, genus {st['genus']}, {size} mm")
    t = st["thickness"]
    assert (f"wall thickness (chord along the inward normal at each vertex): 1% of the surface is thinner than "
            f"{t['p1_mm']:.3g} mm, 5% than {t['p5_mm']:.3g} mm, the thinnest chord {t['min_mm']:.3g} mm at (") in o
    assert "under 0.8 mm" in o
    assert f"bed contact: {st['bed_contact']['area_mm2']:.1f} mm^2" in o
    assert "thickened to 0.8 mm where thinner (walls and strands, by the chord at each vertex)" in o
    # the thinnest chord's place: a vertex of the written mesh, whose chord an independent ray
    # caster (trimesh's numpy ray-triangle test) measures as reported
    at = ", ".join(f"{x:.1f}" for x in t["min_at_mm"])
    assert f"the thinnest chord {t['min_mm']:.3g} mm at ({at}) mm" in o
    import trimesh
    from trimesh.ray.ray_triangle import RayMeshIntersector
    m = trimesh.load(out, force="mesh")
    v, f = np.asarray(m.vertices, np.float64), np.asarray(m.faces)
    i = int(np.argmin(np.linalg.norm(v - t["min_at_mm"], axis=1)))
    assert np.linalg.norm(v[i] - t["min_at_mm"]) < 1e-4
    cr = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n = cr[(f == i).any(axis=1)].sum(axis=0)
    n /= np.linalg.norm(n)
    eps = 1e-5 * float(np.ptp(v, axis=0).max())
    loc, _, _ = RayMeshIntersector(m).intersects_location([v[i] - eps * n], [-n], multiple_hits=False)
    assert np.linalg.norm(loc[0] - v[i]) == pytest.approx(t["min_mm"], rel=1e-3, abs=1e-4)
    # the bed-contact advice is a warning, printed once
    assert err.count("--flat-base cuts a flat bottom") == 1


def test_hollow_summary_says_what_each_figure_is(tmp_path, capsys):
    """Issue 24 item 7: the hollow line said "walls >= 1.59 mm" next to a wall thickness
    minimum of 0.0184 mm: the first is the cavity's distance to the outer surface at its
    vertices, the second one vertex's chord (then beside a drill that thinned the wall).
    Each figure is named (the depth itself is tested against a box's own distances in
    tests/meshing/test_print.py), and the walls' 1st percentile is the wall asked for."""
    out = tmp_path / "h.stl"
    rc, o, err = run(capsys, "mesh", str(EXAMPLES / "dendrite.toml"), "-o", str(out), "--resolution", "48",
                     "--size-mm", "30", "--flat-base", "--hollow", "2.5")
    assert rc == 0, err
    st = json.loads((tmp_path / "h.stl.json").read_text())["stats"]
    h = st["hollow"]
    assert (f"hollowed: 1 cavity at least {h['min_wall_mm']:.3g} mm inside the outer surface (at its vertices), "
            f"{h['holes']} square drain hole{'s' if h['holes'] != 1 else ''} 3 mm wide; resin saved") in o
    assert h["min_wall_mm"] >= 2.5 and "walls >=" not in o
    t = st["thickness"]
    assert f"1% of the surface is thinner than {t['p1_mm']:.3g} mm" in o and t["p1_mm"] >= 0.98 * 2.5


def test_the_dust_warning_is_printed_once(tmp_path):
    """In a real process (no pytest logging capture): the library returns its warnings and
    the command prints them; logging's last-resort handler must not print them again."""
    import os
    import subprocess
    import sys
    from conftest import ROOT
    r = subprocess.run([sys.executable, "-m", "qjulia", "mesh", str(EXAMPLES / "dust.toml"), "-o",
                        str(tmp_path / "d.stl"), "--resolution", "48", "--no-simplify"], capture_output=True, text=True,
                       env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stderr.count("c is dust") == 1, r.stderr


def test_keep_voids_reaches_the_mesh(tmp_path, capsys):
    """c = (0.18, 0.88, 0.24, 0.16): a solid with closed cavities, every component kept."""
    sc = tmp_path / "v.toml"
    sc.write_text('[julia]\nc = [0.18, 0.88, 0.24, 0.16]\n[mesh]\nresolution = 48\nmin_component_faces = 0\n')
    argv = ["mesh", str(sc), "--no-simplify"]
    rc, o, _ = run(capsys, *argv, "-o", str(tmp_path / "a.stl"))
    filled = json.loads((tmp_path / "a.stl.json").read_text())["stats"]
    rc2, o2, _ = run(capsys, *argv, "-o", str(tmp_path / "b.stl"), "--keep-voids")
    kept = json.loads((tmp_path / "b.stl.json").read_text())["stats"]
    assert rc == rc2 == 0
    assert filled["voids"] == 0 and filled["voids_dropped"] > 0 and f"{filled['voids_dropped']} voids filled" in o
    assert kept["voids"] == filled["voids_dropped"] and f"{kept['voids']} voids kept" in o2


def test_keep_voids_keeps_the_small_voids_too(tmp_path, capsys):
    """Issue 24 item 9: examples/dust.toml at 96 has 8 cavities of 8-24 faces, under the
    default mesh.min_component_faces (64): --keep-voids said "8 voids filled" and wrote the
    mesh without them. The cavities counted here are the negative-volume shells of the
    written file (trimesh)."""
    import trimesh
    argv = ["mesh", str(EXAMPLES / "dust.toml"), "--resolution", "96", "--no-simplify"]
    rc, o, _ = run(capsys, *argv, "-o", str(tmp_path / "a.stl"))
    rc2, o2, _ = run(capsys, *argv, "-o", str(tmp_path / "b.stl"), "--keep-voids")
    assert rc == rc2 == 0
    filled = json.loads((tmp_path / "a.stl.json").read_text())["stats"]
    kept = json.loads((tmp_path / "b.stl.json").read_text())["stats"]

    def cavities(path):
        parts = trimesh.load(path, force="mesh").split(only_watertight=False)
        return sorted(len(m.faces) for m in parts if m.volume < 0), sum(m.volume for m in parts)
    (cf, vol_f), (ck, vol_k) = cavities(tmp_path / "a.stl"), cavities(tmp_path / "b.stl")
    assert cf == [] and len(ck) == filled["voids_dropped"] == 8 and max(ck) < 64
    assert kept["voids"] == 8 and kept["voids_dropped"] == 0 and kept["faces"] == filled["faces"] + sum(ck)
    assert "8 voids filled" in o and "8 voids kept" in o2 and "filled" not in o2.splitlines()[0]
    assert vol_k < vol_f and kept["volume"] == pytest.approx(vol_k, rel=1e-5)


def test_preview_shows_the_print_from_the_scene_camera(tmp_path, capsys):
    """The preview's silhouette is the mesh's, seen through the framed scene camera (the
    validator's rasteriser gives the reference mask)."""
    from qjulia import Scene
    from qjulia.march.camera import PinholeCamera
    from qjulia.march.framing import frame_scene
    from qjulia.validate.raster import MeshRasterizer
    import trimesh
    out, png = tmp_path / "m.stl", tmp_path / "p.png"
    rc, _, err = run(capsys, "mesh", CLASSIC, "-o", str(out), "--resolution", "48", "--preview", str(png),
                     "--no-simplify")
    assert rc == 0, err
    img = decode_png(png.read_bytes())
    scene = Scene.from_toml(CLASSIC)
    assert img.shape == (scene.render.height, scene.render.width, 3)
    st = json.loads((tmp_path / "m.stl.json").read_text())["stats"]
    framed, _ = frame_scene(scene, scene.render.width, scene.render.height, iterations=st["iterations"])
    m = trimesh.load(out, force="mesh")
    v = (np.asarray(m.vertices) - st["offset_mm"]) / st["scale_mm_per_unit"]
    r = MeshRasterizer(v, np.asarray(m.faces), scene.render.width, scene.render.height)
    try:
        mask, _ = r.render(PinholeCamera.from_spec(framed.camera, scene.render.width, scene.render.height))
    finally:
        r.close()
    bg = decode_png(png.read_bytes())[0, 0]
    drawn = np.any(np.abs(img.astype(int) - bg.astype(int)) > 8, axis=2)
    assert mask.sum() > 0.05 * mask.size
    assert (drawn & mask).sum() / (drawn | mask).sum() > 0.97
