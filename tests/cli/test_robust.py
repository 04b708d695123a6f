"""The defects of the "nothing lost, ever" issue, each as a test through the command line.

Every test here fails on the first version (73e806b) and passes now, except
``test_a_new_output_gets_the_umask_mode`` (already true there; kept beside the symlink case
it belongs with). To make that checkable,
the module imports only ``qjulia.cli.main`` (which both versions have) and writes its scenes
with keys both versions know; faults are injected through functions both call (``os.fsync``,
``os.replace``, ``skimage.measure.marching_cubes``). Run it against 73e806b from outside the
worktree: ``cd /tmp && PYTHONPATH=/tmp/qj_base python -m pytest WORKTREE/tests/cli/test_robust.py``.

What counts: exit status 2 with exactly one line on stderr (never a traceback), the files the
user had unchanged (byte for byte) and nothing else left in the directory.
"""
import errno
import json
import os
import re
import signal
import stat
import struct
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from qjulia.cli import main

from conftest import ROOT

SCENE = "[julia]\nc = [-0.2, 0.8, 0.0, 0.0]\niterations = 8\n"
MESH = ("--resolution", "24", "--no-simplify")


def run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


PHASE_LINE = re.compile(r"^qjulia: (render|mesh|validate): ")


def messages(err: str) -> list[str]:
    """stderr without the progress phase lines (logged when stderr is not a terminal)."""
    return [line for line in err.splitlines() if not PHASE_LINE.match(line)]


def one_error_line(err: str) -> bool:
    m = messages(err)
    return len(m) == 1 and m[0].startswith("qjulia: error: ") and "Traceback" not in err


def listing(d):
    return sorted(x.name for x in d.iterdir())


def snapshot(d):
    return {p.name: p.read_bytes() for p in d.iterdir() if p.is_file()}


@pytest.fixture
def scene(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(SCENE)
    return p


def stl_faces(path) -> int:
    return struct.unpack_from("<I", path.read_bytes(), 80)[0]


def stl_extent(path) -> float:
    """Longest side of a binary STL's bounding box (mm)."""
    data = path.read_bytes()
    n = struct.unpack_from("<I", data, 80)[0]
    rec = np.frombuffer(data[84:84 + 50 * n], np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]))
    v = rec["v"].reshape(-1, 3)
    return float((v.max(axis=0) - v.min(axis=0)).max())


# ----------------------------------------------------------------------------
# mesh and sidecar: one transaction

def test_a_sidecar_path_that_is_a_directory_fails_before_any_work(tmp_path, scene, capsys, monkeypatch):
    out = tmp_path / "m.stl"
    out.write_bytes(b"old mesh")
    (tmp_path / "m.stl.json").mkdir()
    import skimage.measure
    calls = []
    monkeypatch.setattr(skimage.measure, "marching_cubes", lambda *a, **k: calls.append(1) / 0)
    rc, _, err = run(capsys, "mesh", scene, "-o", out, *MESH)
    assert rc == 2 and one_error_line(err), err
    assert "m.stl.json" in err and "is a directory" in err
    assert calls == []                                  # checked before the meshing
    assert out.read_bytes() == b"old mesh" and listing(tmp_path) == ["m.stl", "m.stl.json", "s.toml"]


CHILD = textwrap.dedent('''
    import os, sys, time
    sys.path.insert(0, sys.argv[1])
    mode, argv = sys.argv[2], sys.argv[3:]
    real = os.replace
    def slow(src, dst):
        real(src, dst)
        if str(dst).endswith(".stl"):
            print("renamed", flush=True)
            if mode == "wait-for-other":   # until the other writer has reached its renames
                d, name = os.path.split(str(dst))
                ino = os.stat(dst).st_ino
                for _ in range(3000):
                    if os.stat(dst).st_ino != ino or any(f.startswith("." + name) and f.endswith(".part")
                                                         for f in os.listdir(d)):
                        break
                    time.sleep(0.01)
                time.sleep(0.5)
            else:
                time.sleep(float(mode))
    if mode != "plain":
        os.replace = slow
    from qjulia.cli import main
    sys.exit(main(argv))
''')


def child(mode, *argv):
    # SIGINT back to the default in the child: a parent started in the background ignores it
    return subprocess.Popen([sys.executable, "-c", CHILD, os.environ.get("QJ_UNDER_TEST", str(ROOT)), mode,
                             *map(str, argv)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=str(ROOT), preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def sidecar_matches(out) -> bool:
    """The sidecar describes the mesh beside it: same face count and print size."""
    side = json.loads((out.parent / (out.name + ".json")).read_text())["stats"]
    return side["faces"] == stl_faces(out) and abs(side["size_mm"] - stl_extent(out)) < 1e-3 * side["size_mm"]


@pytest.fixture
def old_pair(tmp_path, scene, capsys):
    out = tmp_path / "m.stl"
    rc, _, err = run(capsys, "mesh", scene, "-o", out, "--resolution", "16", "--no-simplify")
    assert rc == 0, err
    return out


def test_ctrl_c_right_after_the_mesh_rename_still_writes_a_matching_pair(old_pair, scene):
    """A real SIGINT just after the mesh was renamed into place: the sidecar is renamed too
    (signals are held over the renames), the exit is 130, and the message does not claim that
    nothing was written."""
    p = child("1.5", "mesh", scene, "-o", old_pair, *MESH)
    try:
        assert p.stdout.readline().strip() == "renamed", p.stderr.read()
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130 and "Traceback" not in err, err
    assert "no output was written" not in err and "interrupted after writing" in err
    assert sidecar_matches(old_pair)
    assert stl_faces(old_pair) > 0 and listing(old_pair.parent) == ["m.stl", "m.stl.json", "s.toml"]


def test_two_mesh_runs_on_one_path_leave_a_matching_pair(old_pair, scene):
    """Writer A (60 mm) pauses after renaming its mesh until writer B (80 mm) has reached its
    own renames: B's commit must wait for A's (the lock), so the pair is never A's sidecar
    beside B's mesh."""
    a = child("wait-for-other", "mesh", scene, "-o", old_pair, *MESH, "--size-mm", "60")
    try:
        assert a.stdout.readline().strip() == "renamed", a.stderr.read()
        b = child("plain", "mesh", scene, "-o", old_pair, *MESH, "--size-mm", "80")
        _, err_b = b.communicate(timeout=120)
        _, err_a = a.communicate(timeout=120)
    finally:
        if a.poll() is None:
            a.kill()
    assert a.returncode == 0 and b.returncode == 0, (err_a, err_b)
    assert sidecar_matches(old_pair)
    assert listing(old_pair.parent) == ["m.stl", "m.stl.json", "s.toml"]


def test_validate_refuses_a_mesh_that_is_not_the_one_its_sidecar_describes(tmp_path, scene, capsys):
    a, b = tmp_path / "a.stl", tmp_path / "b.stl"
    for out, res in ((a, "16"), (b, "24")):
        rc, _, err = run(capsys, "mesh", scene, "-o", out, "--resolution", res, "--no-simplify")
        assert rc == 0, err
    a.write_bytes(b.read_bytes())          # a.stl now beside a sidecar of another mesh
    rc, _, err = run(capsys, "validate", scene, a, "--views", "1", "--size", "16x16")
    assert rc == 2 and one_error_line(err), err
    assert "a.stl does not match its sidecar" in err


# ----------------------------------------------------------------------------
# symlinks and modes

def test_a_symlinked_output_is_written_through(tmp_path, scene, capsys):
    store = tmp_path / "store"
    store.mkdir()
    real = store / "real.png"
    real.write_bytes(b"old image")
    os.chmod(real, 0o640)
    link = tmp_path / "out.png"
    link.symlink_to(real)
    rc, _, err = run(capsys, "render", scene, "-o", link, "--size", "16x12")
    assert rc == 0, err
    assert link.is_symlink() and os.readlink(link) == str(real)
    assert real.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and stat.S_IMODE(real.stat().st_mode) == 0o640
    assert listing(store) == ["real.png"]


def test_a_new_output_gets_the_umask_mode(tmp_path, scene, capsys):
    old = os.umask(0o027)
    try:
        rc, _, err = run(capsys, "render", scene, "-o", tmp_path / "new.png", "--size", "16x12")
    finally:
        os.umask(old)
    assert rc == 0, err
    assert stat.S_IMODE((tmp_path / "new.png").stat().st_mode) == 0o640


# ----------------------------------------------------------------------------
# tracebacks that are one-line errors now

def test_toml_nested_5000_deep(tmp_path, capsys):
    p = tmp_path / "deep.toml"
    p.write_text("[julia]\nc = " + "[" * 5000 + "]" * 5000 + "\n")
    rc, _, err = run(capsys, "info", p)
    assert rc == 2 and one_error_line(err), err
    assert "nested too deeply" in err


def test_random_c_with_a_negative_seed(scene, capsys):
    rc, _, err = run(capsys, "info", scene, "--c", "random", "--seed", "-1")
    assert rc == 2 and one_error_line(err), err
    assert "--seed" in err and ">= 0" in err


def _fsync_enospc(real):
    def f(fd):
        if stat.S_ISREG(os.fstat(fd).st_mode):
            raise OSError(errno.ENOSPC, "No space left on device")
        real(fd)
    return f


def test_a_full_disk_keeps_the_old_outputs(old_pair, scene, capsys, monkeypatch):
    """ENOSPC from fsync (where delayed allocation reports it), injected: exit 2, one line,
    the old mesh and sidecar kept byte for byte, no temporary file left."""
    before = snapshot(old_pair.parent)
    monkeypatch.setattr(os, "fsync", _fsync_enospc(os.fsync))
    rc, _, err = run(capsys, "mesh", scene, "-o", old_pair, *MESH)
    assert rc == 2 and one_error_line(err), err
    assert "No space left on device" in err
    assert snapshot(old_pair.parent) == before


@pytest.mark.skipif(os.geteuid() != 0, reason="mounting a tmpfs needs root (CI runs as root)")
def test_a_real_full_disk_keeps_the_old_outputs(tmp_path, scene, capsys):
    """A 64 KiB tmpfs that a 24^3 STL does not fit in: the kernel's ENOSPC, exit 2, one line,
    the old pair kept."""
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)], check=True)
    try:
        out = mnt / "m.stl"
        rc, _, err = run(capsys, "mesh", scene, "-o", out, "--resolution", "8", "--no-simplify")
        assert rc == 0, err
        before = snapshot(mnt)
        rc, _, err = run(capsys, "mesh", scene, "-o", out, "--resolution", "48", "--no-simplify")
        assert rc == 2 and one_error_line(err), err
        assert "No space left on device" in err
        assert snapshot(mnt) == before
    finally:
        subprocess.run(["umount", str(mnt)], check=True)


def test_a_file_size_limit_keeps_the_old_outputs(old_pair, scene):
    """A real write failure from the kernel without root: RLIMIT_FSIZE below the new mesh's
    size makes write() fail with EFBIG half-way through the file."""
    before = snapshot(old_pair.parent)
    limit = len(old_pair.read_bytes()) + 1000    # the old pair fits, the 24^3 mesh does not

    def limited():
        import resource
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    p = subprocess.run([sys.executable, "-c", CHILD, os.environ.get("QJ_UNDER_TEST", str(ROOT)), "plain",
                        "mesh", str(scene), "-o", str(old_pair), *MESH],
                       capture_output=True, text=True, cwd=str(ROOT), preexec_fn=limited, timeout=120)
    assert p.returncode == 2 and one_error_line(p.stderr), p.stderr
    assert "File too large" in p.stderr
    assert snapshot(old_pair.parent) == before


def test_mesh_validate_without_pyrender_fails_before_any_work(tmp_path, scene, capsys, monkeypatch):
    import skimage.measure
    calls = []
    monkeypatch.setattr(skimage.measure, "marching_cubes", lambda *a, **k: calls.append(1) / 0)
    monkeypatch.setitem(sys.modules, "pyrender", None)      # import pyrender raises ImportError
    rc, _, err = run(capsys, "mesh", scene, "-o", tmp_path / "m.stl", *MESH, "--validate")
    assert rc == 2 and one_error_line(err), err
    assert "pyrender" in err and "install" in err
    assert calls == [] and listing(tmp_path) == ["s.toml"]


@pytest.fixture
def mesh_pair(tmp_path, scene, capsys):
    out = tmp_path / "m.stl"
    rc, _, err = run(capsys, "mesh", scene, "-o", out, *MESH)
    assert rc == 0, err
    return out


def test_validate_a_truncated_stl(mesh_pair, scene, capsys):
    data = mesh_pair.read_bytes()
    mesh_pair.write_bytes(data[: len(data) // 2])
    rc, _, err = run(capsys, "validate", scene, mesh_pair, "--views", "1", "--size", "16x16")
    assert rc == 2 and one_error_line(err), err
    assert "m.stl: truncated or damaged binary STL: its header counts" in err and "Error" not in err


def test_validate_a_glb_named_stl(tmp_path, scene, capsys):
    glb = tmp_path / "m.glb"
    rc, _, err = run(capsys, "mesh", scene, "-o", glb, *MESH)
    assert rc == 0, err
    fake = tmp_path / "x.stl"
    fake.write_bytes(glb.read_bytes())
    (tmp_path / "x.stl.json").write_bytes((tmp_path / "m.glb.json").read_bytes())
    rc, _, err = run(capsys, "validate", scene, fake, "--views", "1", "--size", "16x16")
    assert rc == 2 and one_error_line(err), err
    assert "x.stl: holds a GLB (binary glTF) file, not STL; name it x.glb" in err and "Error" not in err


# ----------------------------------------------------------------------------
# silent useless output

def test_a_camera_looking_away_from_the_set_warns(tmp_path, capsys):
    p = tmp_path / "away.toml"
    p.write_text(SCENE + "[camera]\nposition = [0.0, -3.0, 0.0]\nlook_at = [0.0, -6.0, 0.0]\n")
    rc, _, err = run(capsys, "render", p, "-o", tmp_path / "a.png", "--size", "16x12")
    assert rc == 0
    lines = messages(err)
    assert len(lines) == 1 and lines[0].startswith("qjulia: warning: no pixel hits the set"), err
    assert "looks 180 degrees away" in err


def test_mesh_bounds_far_beyond_the_set_are_refused(tmp_path, scene, capsys, monkeypatch):
    import skimage.measure
    calls = []
    monkeypatch.setattr(skimage.measure, "marching_cubes", lambda *a, **k: calls.append(1) / 0)
    rc, _, err = run(capsys, "mesh", scene, "-o", tmp_path / "m.stl", "--bounds", "900", "--resolution", "24")
    assert rc == 2 and one_error_line(err), err
    assert "voxel" in err and "bounds" in err and "auto" in err
    rc, _, err = run(capsys, "mesh", scene, "-o", tmp_path / "m.stl", "--bounds", "1e6", "--resolution", "24")
    assert rc == 2 and one_error_line(err), err
    assert "mesh.bounds: must be <= 1000" in err and "auto" in err
    assert calls == [] and listing(tmp_path) == ["s.toml"]


# ----------------------------------------------------------------------------
# progress that tells the truth

def test_phase_lines_when_stderr_is_not_a_terminal(tmp_path, scene, capsys):
    """One logged line per real phase, each with its units (capsys: stderr is not a tty)."""
    rc, _, err = run(capsys, "mesh", scene, "-o", tmp_path / "m.stl", "--resolution", "48", "--target-faces",
                     "2000")
    assert rc == 0, err
    names = [line.split(":")[2].strip() for line in err.splitlines() if line.startswith("qjulia: mesh: ")]
    assert [n for n in names if n != "compile"] == ["sample", "extract", "clean", "simplify", "check", "report",
                                                    "write"], err
    assert "qjulia: mesh: write: 2 files in " in err
    rc, _, err = run(capsys, "mesh", scene, "-o", tmp_path / "m.stl", "--resolution", "48", "--quiet")
    # --quiet silences the progress; warnings about the result are not progress and stay
    assert rc == 0 and all(line.startswith("qjulia: warning: ") for line in err.splitlines()), err


def test_one_bar_per_phase_on_a_terminal(tmp_path, scene, capsys, monkeypatch):
    """stderr a terminal: a tqdm bar per real phase, each complete (100 %) at its end, and no
    phase lines."""
    import io

    class Terminal(io.StringIO):
        def isatty(self):
            return True
    term = Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    rc = main(["mesh", str(scene), "-o", str(tmp_path / "m.stl"), "--resolution", "48", "--target-faces", "2000"])
    err = term.getvalue()
    assert rc == 0, err
    done = re.findall(r"mesh (\w+): 100%\|", err)
    assert [p for p in dict.fromkeys(done) if p != "compile"] == ["sample", "extract", "clean", "simplify", "check",
                                                                   "report", "write"], err
    assert not PHASE_LINE.search(err)


# ----------------------------------------------------------------------------
# found by the fuzz test (tests/cli/test_fuzz.py): tracebacks, numpy warnings or two-line errors

@pytest.mark.parametrize("argv,toml,msg", [
    (["info", "{scene}", "--c", "0,0,0,1e300"], SCENE, "julia.c: |c| must be <= 1000"),
    (["info", "{scene}"], SCENE + '"a\\nb" = 1\n', "'a\\nb': unknown key"),
    (["render", "{scene}", "-o", "{dir}/o.png", "--look-at", "0,0,1.3e154"], SCENE, "camera.look_at: components must be"),
    (["cmap", "{scene}", "-o", "{dir}/o.png", "--mark", "0,0,0,1.3e154"], SCENE, "--mark: |c| must be <= 1000"),
    (["render", "{scene}", "-o", "{dir}/o.png", "--fov", "1e-160"], SCENE, "camera.fov: must be in (0, 180)"),
], ids=["huge-c", "key-with-newline", "huge-look-at", "huge-mark", "tiny-fov"])
def test_found_by_fuzzing(tmp_path, capsys, argv, toml, msg):
    s = tmp_path / "s.toml"
    s.write_text(toml)
    rc, _, err = run(capsys, *(a.format(scene=s, dir=tmp_path) for a in argv))
    assert rc == 2 and one_error_line(err), err
    assert msg in err and listing(tmp_path) == ["s.toml"]
