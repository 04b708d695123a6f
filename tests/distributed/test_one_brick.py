"""One brick is the in-process job (issue 22): a bricked job whose plan is one brick runs the
same stages as qjulia.meshing.pipeline.mesh without bricks (qjulia.meshing.stages.brick.one_brick),
so its mesh is that mesh bit for bit, with what one process allows (the dense grid, thickening
with mesh.keep "largest", a face target) and its stats; the cache keeps it as one brick task.
Several bricks still refuse what needs the whole mesh, in one line."""
import dataclasses

import numpy as np
import pytest

from conftest import example_scene
from qjulia.distributed.meshjob import BrickError, Bricks, mesh_bricked
from qjulia.meshing.pipeline import mesh

N = 64


@pytest.fixture(scope="module")
def scene():
    return example_scene("classic", N, size_mm=10.0)


def _same(a, b):
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)
    assert np.array_equal(a.vertices_f32, b.vertices_f32)
    assert np.array_equal(a.raw_vertices, b.raw_vertices) and np.array_equal(a.raw_faces, b.raw_faces)
    # (not de_evals: the sampler's count varies by a few evaluations from run to run of one job, on main too)
    for k in ("faces", "faces_raw", "genus", "bodies", "simplified", "hausdorff_mm", "thicken", "tolerance_mm",
              "volume"):
        assert a.stats.get(k) == b.stats.get(k), k
    untimed = [{k: x for k, x in r.stats["simplify"].items() if not k.endswith("_s")} for r in (a, b)]
    assert untimed[0] == untimed[1] and "engine" in untimed[0]     # the simplifier's record, its seconds apart
    assert a.warnings == b.warnings


@pytest.mark.parametrize("brick", [None, 64, 100, 4096])
def test_one_brick_is_the_in_process_mesh_bit_for_bit(scene, brick):
    br = mesh_bricked(scene, brick=brick)
    b = br.stats["bricks"]
    assert b["brick"] >= N and b["bricks_per_axis"] == 1 and b["brick_tasks"] == 1 and b["seed_tasks"] == 0
    assert b["computed"] == {"seed": 0, "brick": 1}
    _same(br, mesh(scene))


def test_one_brick_allows_what_one_process_does_and_several_refuse_it(scene):
    largest = dataclasses.replace(scene, mesh=dataclasses.replace(scene.mesh, keep="largest"),
                                  print=dataclasses.replace(scene.print, min_thickness_mm=0.3))
    _same(mesh_bricked(largest, brick=N), mesh(largest))
    with pytest.raises(BrickError, match="largest"):
        mesh_bricked(largest, brick=N // 2)
    _same(mesh(scene, dense=True, bricks=Bricks(brick=N)), mesh(scene, dense=True))
    with pytest.raises(BrickError, match="--dense"):
        mesh(scene, dense=True, bricks=Bricks(brick=N // 2))
    one = mesh_bricked(scene, brick=N, target_faces=3000)
    _same(one, mesh(scene, target_faces=3000))
    assert one.stats["faces"] == 3000      # the one-process face target, exactly (bricks predict a tolerance)


def test_the_cache_keeps_the_one_brick_task(scene, tmp_path):
    dust = example_scene("dust", N, size_mm=10.0)   # a job with warnings (the dust note), kept with the task
    first = mesh_bricked(dust, brick=N, cache=tmp_path / "c")
    again = mesh_bricked(dust, brick=N, cache=tmp_path / "c")
    assert first.stats["bricks"]["computed"] == {"seed": 0, "brick": 1}
    assert again.stats["bricks"]["computed"] == {"seed": 0, "brick": 0} and again.stats["bricks"]["cached"] == 1
    assert any("dust" in w for w in first.warnings)
    _same(again, first)
    _same(first, mesh(dust))
    other = mesh_bricked(dust, brick=N, cache=tmp_path / "c", simplify=False)   # another goal: computed again
    assert other.stats["bricks"]["computed"] == {"seed": 0, "brick": 1} and not other.stats["simplified"]


def _strict(text: str):
    """JSON text parsed strictly: NaN / Infinity raise ValueError."""
    import json

    def bad(c):
        raise ValueError(f"not strict JSON: {c}")
    return json.loads(text, parse_constant=bad)


def test_the_one_brick_sidecar_is_strict_json_with_its_cpu_seconds(scene, tmp_path):
    """The brick's CPU seconds are measured (process_time) and kept with the cached task: the
    sidecar has no NaN, computed or from the cache."""
    first = mesh_bricked(scene, brick=N, cache=tmp_path / "c")
    again = mesh_bricked(scene, brick=N, cache=tmp_path / "c")
    (cpu,) = first.stats["bricks"]["brick_cpu_seconds"]
    assert cpu > 0 and again.stats["bricks"]["brick_cpu_seconds"] == [cpu]
    for r, name in ((first, "a.stl"), (again, "b.stl")):
        r.save(tmp_path / name)
        b = _strict((tmp_path / f"{name}.json").read_text())["stats"]["bricks"]
        assert b["brick_cpu_seconds"] == [cpu] and b["one_brick"]


@pytest.mark.parametrize("damage", ["not json", "no meta", "no warnings", "bad field", "not a zip"])
def test_a_damaged_one_brick_entry_is_computed_again(scene, tmp_path, damage):
    """A damaged cached one-brick task is a miss: computed again (and stored again), the same
    mesh, never a traceback."""
    import io
    import json

    first = mesh_bricked(scene, brick=N, cache=tmp_path / "c")
    (path,) = (tmp_path / "c").rglob("one-brick.npz")
    with np.load(path) as z:
        d = {k: z[k] for k in z.files}
    meta = json.loads(bytes(d["meta"]).decode())
    if damage == "not json":
        d["meta"] = np.frombuffer(b"{not json", np.uint8)
    elif damage == "no meta":
        del d["meta"]
    elif damage == "no warnings":
        del meta["warnings"]
        d["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    elif damage == "bad field":
        meta["solid"]["no_such_field"] = 1
        d["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    if damage == "not a zip":
        path.write_bytes(b"garbage")
    else:
        bio = io.BytesIO()
        np.savez(bio, **d)
        path.write_bytes(bio.getvalue())
    again = mesh_bricked(scene, brick=N, cache=tmp_path / "c")
    b = again.stats["bricks"]
    assert b["computed"] == {"seed": 0, "brick": 1} and b["cached"] == 0
    _same(again, first)
    third = mesh_bricked(scene, brick=N, cache=tmp_path / "c")     # stored again, whole
    assert third.stats["bricks"]["computed"] == {"seed": 0, "brick": 0} and third.stats["bricks"]["cached"] == 1


@pytest.mark.parametrize("what", ["dense", "certify", "largest"])
def test_the_cli_allows_with_one_brick_what_one_process_does(tmp_path, capsys, what):
    """--dense, --certify-error and thickening with mesh.keep "largest" with --brick / --cache
    when the plan is one brick: the one-process file byte for byte; with several bricks still
    refused in one line (exit 2) before any work."""
    from conftest import EXAMPLES
    from qjulia.cli import main
    toml = EXAMPLES / "classic.toml"
    extra = {"dense": ["--dense"], "certify": ["--certify-error", "--max-error", "0.5"],
             "largest": ["--min-thickness-mm", "0.8"]}[what]
    if what == "largest":
        toml = tmp_path / "largest.toml"
        toml.write_text((EXAMPLES / "classic.toml").read_text().replace("[mesh]\n", "[mesh]\nkeep = \"largest\"\n", 1))
    common = ["mesh", str(toml), "--resolution", "48", "--size-mm", "10", "-q", *extra]
    assert main([*common, "-o", str(tmp_path / "ref.stl")]) == 0, capsys.readouterr().err
    assert main([*common, "-o", str(tmp_path / "one.stl"), "--brick", "64", "--cache", str(tmp_path / "c")]) == 0, \
        capsys.readouterr().err
    assert (tmp_path / "one.stl").read_bytes() == (tmp_path / "ref.stl").read_bytes()
    capsys.readouterr()
    rc = main([*common, "-o", str(tmp_path / "two.stl"), "--brick", "24"])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert not (tmp_path / "two.stl").exists()
