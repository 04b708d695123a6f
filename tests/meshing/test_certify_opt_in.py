"""The certified Hausdorff bound is opt-in (mesh.certify_error, ``qjulia mesh --certify-error``):
by default the simplifier accepts at the samples (main's acceptance), never imports the bound's
module (so none of its kernels compile), and says "at sampled points"; opted in, the stats'
hausdorff_mm is the certified bound and the line says "a proved bound"; a bricked job and a bad
value of the setting are refused in one line, exit status 2."""
import json
import os
import subprocess
import sys

import pytest

from qjulia.cli import main
from qjulia.scene import MeshSettings, SceneError
from conftest import EXAMPLES, ROOT

CLASSIC = str(EXAMPLES / "classic.toml")
#: a small job that simplifies (0.3 voxel of error) and whose certified bound runs
SMALL = ("--resolution", "40", "--max-error", "0.3")


def run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def mesh_stats(capsys, tmp_path, name, *argv, scene=CLASSIC):
    out = tmp_path / f"{name}.stl"
    rc, o, err = run(capsys, "mesh", scene, "-o", out, *SMALL, *argv)
    assert rc == 0, err
    st = json.loads((tmp_path / f"{name}.stl.json").read_text())["stats"]
    return st, o.splitlines()[0], out.read_bytes()


def test_default_is_sampled_and_certified_is_the_bound(capsys, tmp_path):
    """Default: hausdorff_mm is the samples' figure, method "sampled", the line says so and
    points to the flag. --certify-error and the scene setting give the same mesh, method
    "certified", hausdorff_mm the bound (over the samples, within the tolerance), "a proved
    bound"."""
    st, line, _ = mesh_stats(capsys, tmp_path, "default")
    assert st["simplified"] and st["hausdorff_method"] == "sampled"
    assert st["hausdorff_mm"] == st["hausdorff_sampled_mm"] == st["simplify"]["hausdorff_sampled_mm"][-1]
    assert "hausdorff_bound" not in st["simplify"]
    assert (f"within {st['hausdorff_mm'][0]:.3g} / {st['hausdorff_mm'][1]:.3g} mm of the raw mesh, "
            "at sampled points; --certify-error for a proved bound), ") in line
    cert, cline, cbytes = mesh_stats(capsys, tmp_path, "certified", "--certify-error")
    toml = tmp_path / "c.toml"
    toml.write_text(open(CLASSIC).read().replace("[mesh]", "[mesh]\ncertify_error = true", 1))
    assert "certify_error = true" in toml.read_text()
    scene_st, _, sbytes = mesh_stats(capsys, tmp_path, "scene", scene=toml)
    assert cbytes == sbytes and scene_st["hausdorff_mm"] == cert["hausdorff_mm"]
    for s in (cert, scene_st):
        assert s["simplified"] and s["hausdorff_method"] == "certified"
        assert all(b >= a for a, b in zip(s["hausdorff_sampled_mm"], s["hausdorff_mm"]))
        assert max(s["hausdorff_mm"]) <= s["tolerance_mm"]
        assert s["hausdorff_mm"] == s["simplify"]["hausdorff_mm"][-1]   # the accepted pass: the last
    assert f"within {cert['hausdorff_mm'][0]:.3g} / {cert['hausdorff_mm'][1]:.3g} mm of the raw mesh, " \
           "a proved bound)" in cline


def test_the_default_path_never_imports_the_bound():
    """simplify_to_error without certify (a torus collapse that is accepted) leaves
    qjulia.meshing.bound unimported, so none of its numba kernels can compile; with certify it
    is imported and its bound recorded."""
    code = ("import sys\nsys.path.insert(0, 'tests/meshing')\nfrom test_simplify import torus\n"
            "import numpy as np\nfrom qjulia.meshing import repair\nv, f = torus(12)\n"
            "e = np.linalg.norm(v[f[:, 1]] - v[f[:, 0]], axis=1).mean()\n"
            "vs, fs, info = repair.simplify_to_error(v, f, 0.4 * e, min_faces=10, certify=CERT)\n"
            "print(info['simplified'], 'qjulia.meshing.bound' in sys.modules, 'hausdorff_bound' in info)\n")
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + str(ROOT / "tests")}
    for cert, want in ((False, "True False False"), (True, "True True True")):
        r = subprocess.run([sys.executable, "-c", code.replace("CERT", str(cert))], cwd=ROOT, env=env,
                           capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stderr
        assert r.stdout.split("\n")[-2] == want, (cert, r.stdout)


@pytest.mark.parametrize("argv", [("--workers", "2", "--brick", "16", "--certify-error"), ("--brick", "16", "--certify-error"),
                                  ("--cache", "CACHE", "--brick", "16", "--certify-error"),
                                  ("--workers", "2", "--brick", "16", "SCENE")],
                         ids=["workers", "brick", "cache", "scene-setting"])
def test_bricked_jobs_refuse_certify_in_one_line(capsys, tmp_path, argv):
    """Several bricks (16 at 40) refuse it (one brick is the one-process job: allowed)."""
    toml = tmp_path / "c.toml"
    toml.write_text(open(CLASSIC).read().replace("[mesh]", "[mesh]\ncertify_error = true", 1))
    scene = str(toml) if "SCENE" in argv else CLASSIC
    argv = [str(tmp_path / "cache") if a == "CACHE" else a for a in argv if a != "SCENE"]
    rc, out, err = run(capsys, "mesh", scene, "-o", tmp_path / "x.stl", "--resolution", "40", *argv)
    assert rc == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert "--certify-error" in lines[0] and "measures the error at sampled points only" in lines[0]
    assert not (tmp_path / "x.stl").exists()


@pytest.mark.parametrize("value", ['"yes"', "1", "0", '"true"'])
def test_a_bad_setting_is_one_line_exit_2(capsys, tmp_path, value):
    toml = tmp_path / "bad.toml"
    toml.write_text(f"[mesh]\ncertify_error = {value}\n")
    rc, out, err = run(capsys, "mesh", toml, "-o", tmp_path / "x.stl", "--resolution", "40")
    assert rc == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err
    assert "mesh.certify_error: expected true or false, got" in lines[0]
    with pytest.raises(SceneError, match="mesh.certify_error"):
        MeshSettings(certify_error="yes")
    assert MeshSettings().certify_error is False


def test_the_figures_are_the_accepted_pass(capsys, tmp_path, monkeypatch):
    """The stats' hausdorff_mm and hausdorff_sampled_mm are those of the pass the simplifier
    accepted (its last), even where an earlier, rejected pass had the same face count."""
    from qjulia.meshing import repair
    real = repair.simplify_to_error

    def with_a_rejected_twin(*a, **k):
        v, f, info = real(*a, **k)
        if info["simplified"]:
            info["faces"].insert(0, info["faces"][-1])
            for key in ("hausdorff", "hausdorff_bound"):
                if key in info:
                    info[key].insert(0, [9.0, 9.0])
        return v, f, info
    st, _, _ = mesh_stats(capsys, tmp_path, "real")
    monkeypatch.setattr(repair, "simplify_to_error", with_a_rejected_twin)
    tw, _, _ = mesh_stats(capsys, tmp_path, "twin")
    assert st["simplified"] and tw["simplify"]["faces"][0] == tw["faces"]
    assert tw["hausdorff_mm"] == st["hausdorff_mm"] and max(tw["hausdorff_mm"]) < 9.0
    assert tw["hausdorff_sampled_mm"] == st["hausdorff_sampled_mm"]


def test_a_bricked_line_does_not_offer_the_flag_it_refuses(capsys, tmp_path):
    """A bricked job measures at sampled points and refuses --certify-error: its line says
    "at sampled points" without pointing to the flag; the one-process line points to it."""
    st, line, _ = mesh_stats(capsys, tmp_path, "bricked", "--brick", "24")
    assert "bricks" in st and st["simplified"]
    assert "of the raw mesh, at sampled points)" in line and "--certify-error" not in line
    st1, line1, _ = mesh_stats(capsys, tmp_path, "one")
    assert "bricks" not in st1 and "at sampled points; --certify-error for a proved bound)" in line1
