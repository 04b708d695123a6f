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


def _sidecar(path):
    return _strict(path.with_name(path.name + ".json").read_text())["stats"]


@pytest.mark.parametrize("what", ["dense", "certify", "largest"])
def test_the_cli_allows_with_one_brick_what_one_process_does(tmp_path, capsys, what):
    """--dense, --certify-error and thickening with mesh.keep "largest" with --brick / --cache
    when the plan is one brick: the one-process file byte for byte, and what the flag does
    happened (the certified bound; a thickened largest body out of several, another file than
    the unthickened one); with several bricks still refused in one line (exit 2) before any work."""
    from conftest import EXAMPLES
    from qjulia.cli import main
    toml, n = EXAMPLES / "classic.toml", "48"
    extra = {"dense": ["--dense"], "certify": ["--certify-error", "--max-error", "0.5"],
             "largest": ["--min-thickness-mm", "0.8"]}[what]
    if what == "largest":   # dust at 32 with every component: two bodies, the largest one thickened
        toml, n = tmp_path / "largest.toml", "32"
        toml.write_text((EXAMPLES / "dust.toml").read_text().replace(
            "[mesh]\n", "[mesh]\nkeep = \"largest\"\nmin_component_faces = 0\n", 1))
    common = ["mesh", str(toml), "--resolution", n, "--size-mm", "10", "-q"]
    assert main([*common, *extra, "-o", str(tmp_path / "ref.stl")]) == 0, capsys.readouterr().err
    assert main([*common, *extra, "-o", str(tmp_path / "one.stl"), "--brick", "64", "--cache",
                 str(tmp_path / "c")]) == 0, capsys.readouterr().err
    assert (tmp_path / "one.stl").read_bytes() == (tmp_path / "ref.stl").read_bytes()
    s = _sidecar(tmp_path / "one.stl")
    assert s["bricks"]["one_brick"]
    if what == "certify":
        assert s["simplified"] and s["hausdorff_method"] == "certified"
    if what == "largest":
        assert s["thicken"]["thickened"] and s["thicken"]["limit_mm"] == 0.8
        assert s["bodies"] == 1 and s["components_dropped"] >= 1      # the largest of several
        assert main([*common, "-o", str(tmp_path / "thin.stl"), "--brick", "64"]) == 0, capsys.readouterr().err
        assert (tmp_path / "thin.stl").read_bytes() != (tmp_path / "one.stl").read_bytes()
    capsys.readouterr()
    rc = main([*common, *extra, "-o", str(tmp_path / "two.stl"), "--brick", "24"])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert not (tmp_path / "two.stl").exists()


def _cli(args, capsys):
    from qjulia.cli import main
    rc = main(args)
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.mark.parametrize("flag", ["--cache", "--workers"])
def test_the_budget_bricks_a_job_over_it_whatever_the_brick_flags(tmp_path, capsys, flag):
    """A job over --max-memory-gb is the budget's several bricks with --workers / --cache too
    (said on stderr), never the one-brick in-process job the budget refuses: the file of the
    run without those flags, byte for byte."""
    from conftest import EXAMPLES
    common = ["mesh", str(EXAMPLES / "classic.toml"), "--resolution", "128", "--size-mm", "10",
              "--max-memory-gb", "0.3"]
    rc, _, err = _cli([*common, "-o", str(tmp_path / "ref.stl")], capsys)
    assert rc == 0 and "over the 0.3 GB budget: meshing in bricks" in err, err
    more = [flag, str(tmp_path / "c")] if flag == "--cache" else [flag, "2"]
    rc, _, err = _cli([*common, *more, "-o", str(tmp_path / "f.stl")], capsys)
    assert rc == 0 and "over the 0.3 GB budget: meshing in bricks" in err and "is one brick" not in err, err
    b = _sidecar(tmp_path / "f.stl")["bricks"]
    assert not b.get("one_brick") and b["bricks_per_axis"] > 1
    assert (tmp_path / "f.stl").read_bytes() == (tmp_path / "ref.stl").read_bytes()


@pytest.mark.parametrize("more", [[], ["--cache", "C"]])
def test_dense_over_the_budget_is_refused_whatever_the_brick_flags(tmp_path, capsys, more):
    from conftest import EXAMPLES
    more = [str(tmp_path / "c") if a == "C" else a for a in more]
    rc, _, err = _cli(["mesh", str(EXAMPLES / "classic.toml"), "--resolution", "128", "--dense", "--max-memory-gb",
                       "0.3", *more, "-o", str(tmp_path / "d.stl"), "-q"], capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert "over the 0.3 GB budget, and cannot be bricked" in err and "--dense" in err, err
    assert not (tmp_path / "d.stl").exists() and not (tmp_path / "c").exists()


@pytest.mark.parametrize("case", ["tolerance certify", "tolerance dense", "one block certify"])
def test_the_refusals_name_why_when_the_plan_is_one_brick(tmp_path, capsys, case):
    """Where the plan is one brick but the CLI refuses --certify-error / --dense, the line
    names why (--tolerance; a one-block grid over the budget), not several bricks."""
    from conftest import EXAMPLES
    args = {"tolerance certify": ["--tolerance", "3", "--brick", "4096", "--certify-error"],
            "tolerance dense": ["--tolerance", "3", "--brick", "4096", "--dense"],
            "one block certify": ["--resolution", "8", "--max-memory-gb", "0.2", "--certify-error"]}[case]
    quiet = ["-q"] if case.startswith("tolerance") else []   # (the one-block refusal comes before the budget line)
    rc, _, err = _cli(["mesh", str(EXAMPLES / "classic.toml"), *args, "-o", str(tmp_path / "m.stl"), *quiet], capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert "several bricks (--brick under" not in err and "mesh in bricks, but" not in err, err
    assert ("--tolerance" in err) == case.startswith("tolerance") and ("one block" in err) == case.startswith("one"), err
    assert not (tmp_path / "m.stl").exists()


def test_the_certify_hint_only_where_the_cli_allows_the_flag(tmp_path, capsys):
    """The mesh line points to --certify-error for a one-brick job the CLI allows it for, not
    for --tolerance with a brick flag (which refuses it, though its plan is one brick).
    (A one-block grid over the budget also refuses it; at 8 cells nothing is simplified within
    a sampled bound, so no hint is printed there either way.)"""
    from conftest import EXAMPLES
    common = ["mesh", str(EXAMPLES / "classic.toml"), "--size-mm", "10", "--brick", "4096"]
    rc, out, err = _cli([*common, "--tolerance", "2", "-o", str(tmp_path / "a.stl")], capsys)
    assert rc == 0 and "one brick" in out and "at sampled points" in out and "--certify-error" not in out, out + err
    rc, out, err = _cli([*common, "--resolution", "32", "--max-error", "0.5", "-o", str(tmp_path / "b.stl")], capsys)
    assert rc == 0 and "at sampled points; --certify-error for a proved bound" in out, out + err


@pytest.mark.parametrize("address", ["notanaddress", "tcp://host", "tcp://host:0", "tcp://host:99999",
                                     "foo://host:1", "tcp://:8786"])
def test_a_malformed_scheduler_address_is_refused_without_connecting(tmp_path, capsys, address):
    from conftest import EXAMPLES
    rc, _, err = _cli(["mesh", str(EXAMPLES / "classic.toml"), "--resolution", "32", "--scheduler", address,
                       "-o", str(tmp_path / "m.stl")], capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "--scheduler: not a scheduler address" in err, err
    assert not (tmp_path / "m.stl").exists()


@pytest.mark.parametrize("address", ["tcp://127.0.0.1:1", "127.0.0.1:8786", "tls://h.example:8786"])
def test_a_well_formed_scheduler_address_passes_the_check(address):
    from qjulia.cli.mesh import _check_scheduler
    _check_scheduler(address)   # no UsageError, no connection
