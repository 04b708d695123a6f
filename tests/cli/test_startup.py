"""What the render command loads: only its own modules, and numba without what no kernel uses."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

CODE = r"""
import json, sys
sys.argv = ["qjulia", "render", sys.argv[1], "-o", sys.argv[2], "--size", "24x16", "--quiet", "--shadows", "none"]
from qjulia.cli.main import main
rc = main()
import numba.core.entrypoints as ep
from numba.np.ufunc import parallel
loaded = sorted(m for m in sys.modules if m in (
    "scipy", "scipy.linalg", "cffi", "yaml", "importlib.metadata", "multiprocessing", "qjulia.cli.mesh",
    "qjulia.cli.validate", "qjulia.cli.animate", "qjulia.cli.explore", "qjulia.validate.report", "qjulia.meshing",
    "numba.np.linalg", "numba.typed.typeddict", "numba.np.random.generator_methods"))
layer = parallel._is_initialized
scan = ep._already_initialized
import importlib.metadata, scipy.ndimage, yaml   # importable after the start
print(json.dumps({"rc": rc, "loaded": loaded, "entry_points_scanned": scan, "threading_layer": layer,
                  "metadata": callable(ep.importlib_metadata.entry_points),
                  "version": importlib.metadata.version("numpy") == __import__("numpy").__version__}))
"""


def test_render_command_imports_only_what_it_needs(tmp_path):
    """A render through the command builds only its own sub-parser (the other commands' modules
    stay unimported); numba is imported without yaml (no numba config file here), scipy and
    importlib.metadata's body (numba's stand-in reads the real module on demand), its target
    starts without scipy.linalg and cffi and without scanning for extension entry points (marked
    done, not run), and its threading layer is never launched (no multiprocessing); all of them
    importable later. With the kernels in numba's cache (the second run), loading them starts
    only numba's runtime, not the lowering modules a compile needs (numba_start._light_cache_loads),
    and the image is the same."""
    _command_render(tmp_path)                    # the kernels into the cache (compiled where they are not)
    first = (tmp_path / "a.png").read_bytes()
    r = _command_render(tmp_path)
    assert r["rc"] == 0 and (tmp_path / "a.png").read_bytes() == first
    assert r["loaded"] == []
    assert r["entry_points_scanned"] is True
    assert r["threading_layer"] is False
    assert r["metadata"] is True and r["version"] is True


def _python(code: str, *args, cwd=ROOT) -> str:
    """stdout of a fresh interpreter running code with args (qjulia from this checkout, a bare PATH)."""
    return subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True, cwd=cwd,
                          env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}, check=True).stdout


def _command_render(cwd):
    return json.loads(_python(CODE, ROOT / "examples" / "classic.toml", cwd / "a.png", cwd=cwd).strip().splitlines()[-1])


def test_a_numba_config_file_is_still_read(tmp_path):
    """With a .numba_config.yaml in the working directory numba imports yaml and applies it."""
    (tmp_path / ".numba_config.yaml").write_text("color_scheme: light_bg\n")
    code = CODE.split("import numba.core.entrypoints")[0] + (
        "import numba.core.config as cf; print(json.dumps({'scheme': cf.COLOR_SCHEME, 'yaml': 'yaml' in sys.modules}))")
    out = _python(code, ROOT / "examples" / "classic.toml", tmp_path / "a.png", cwd=tmp_path)
    assert json.loads(out.strip().splitlines()[-1]) == {"scheme": "light_bg", "yaml": True}


def test_library_render_leaves_numba_as_it_is():
    """import qjulia and a render through the library do not hide numba's optional dependencies."""
    code = ("import sys; from qjulia.fractal import packets; packets.ensure_compiled(('trace',));"
            "import numba.core.entrypoints as ep; print(ep._already_initialized, 'scipy.linalg' in sys.modules,"
            "type(ep.importlib_metadata).__name__)")
    assert _python(code).split() == ["True", "True", "module"]


def test_thread_count_follows_numba_without_its_threading_layer():
    """packets.get_num_threads is numba's default count before numba's threading layer starts
    (and does not start it), and follows numba.set_num_threads after."""
    code = ("import numba; from numba.np.ufunc import parallel as p; from qjulia.fractal import packets as K;"
            "a = K.get_num_threads(); s = p._is_initialized; numba.set_num_threads(1);"
            "print(a == numba.config.NUMBA_NUM_THREADS, s, K.get_num_threads())")
    assert _python(code).split() == ["True", "False", "1"]


EXIT_CODE = r"""
import sys, threading
sys.argv = ["qjulia", *sys.argv[1:]]
import atexit
atexit.register(lambda: print("teardown ran", file=sys.stderr, flush=True))
import qjulia.cli.main
M = sys.modules["qjulia.cli.main"]   # (the package exports the function main under that name)
if sys.argv[1] == "--thread":   # a live thread that is not a daemon at the exit: the ordinary exit
    del sys.argv[1]
    inner = M.main
    def main():   # the thread starts as main returns and outlives it (0.5 s): never gone early
        rc = inner()
        threading.Thread(target=threading.Event().wait, args=(0.5,)).start()
        return rc
    M.main = main
M.command()
"""


@pytest.mark.parametrize("thread", [False, True])
def test_the_command_exits_without_the_teardown_when_nothing_needs_it(tmp_path, thread):
    """command() (python -m qjulia, the console script) flushes its output and exits with
    main's status, its lines all there (stdout to a file: block-buffered), without the
    interpreter's teardown (the atexit hook never runs) when only daemon threads are left, and
    the ordinary way (the hook runs) while a thread that is not a daemon is alive; a bad input
    exits 2 either way."""
    args = (["--thread"] if thread else []) + ["info", str(ROOT / "examples" / "classic.toml")]
    r = subprocess.run([sys.executable, "-c", EXIT_CODE, *args], capture_output=True, text=True, cwd=tmp_path,
                       env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    from qjulia.cli.main import main
    import contextlib
    import io
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["info", str(ROOT / "examples" / "classic.toml")]) == 0
    assert r.returncode == 0 and r.stdout == buf.getvalue() and len(r.stdout) > 100
    assert ("teardown ran" in r.stderr) == thread
    bad = subprocess.run([sys.executable, "-c", EXIT_CODE, *args[:-1], str(tmp_path / "none.toml")],
                         capture_output=True, text=True, cwd=tmp_path, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert bad.returncode == 2 and bad.stderr.count("qjulia: error:") == 1 and "Traceback" not in bad.stderr


def test_the_command_with_stdout_closed_or_under_a_profiler(tmp_path):
    """Started with stdout closed (``>&-``: sys.stdout is None) the command still exits 0 with
    no traceback; under ``python -m cProfile -o F`` it takes the ordinary exit, so the profiler
    writes F (the bare exit would skip it)."""
    env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}
    scene = str(ROOT / "examples" / "classic.toml")
    r = subprocess.run([sys.executable, "-m", "qjulia", "info", scene], stdout=subprocess.DEVNULL,
                       stderr=subprocess.PIPE, text=True, cwd=tmp_path, env=env, close_fds=True,
                       preexec_fn=lambda: os.close(1))
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    prof = tmp_path / "x.prof"
    r = subprocess.run([sys.executable, "-m", "cProfile", "-o", str(prof), "-m", "qjulia", "info", scene],
                       capture_output=True, text=True, cwd=tmp_path, env=env)
    assert r.returncode == 0 and prof.stat().st_size > 1000, r.stderr


MESH_CODE = r"""
import json, sys
sys.argv = ["qjulia", "mesh", sys.argv[1], "-o", sys.argv[2], "--resolution", "64", "--no-simplify", "--quiet"]   # (sparse sampling: no scipy)
from qjulia.cli.main import main
rc = main()
loaded = sorted(m for m in sys.modules if m in ("qjulia.meshing.simplify", "qjulia.march.framing", "difflib"))
from qjulia.meshing import repair, simplify
same = repair.simplify_qem is simplify.simplify_qem and repair.SimplifySettings is simplify.SimplifySettings
print(json.dumps({"rc": rc, "loaded": loaded, "same": same}))
"""


def test_a_raw_mesh_command_leaves_the_simplifier_unimported(tmp_path):
    """qjulia mesh --no-simplify never imports the simplifier (repair reads it on first use),
    the framing module (only the camera flags' help needs its margin) or difflib (only a
    scene's unknown key needs it); repair.simplify_qem and SimplifySettings are the
    simplifier's once read."""
    out = _python(MESH_CODE, ROOT / "examples" / "classic.toml", tmp_path / "m.stl", cwd=tmp_path)
    r = json.loads(out.strip().splitlines()[-1])
    assert r == {"rc": 0, "loaded": [], "same": True}
    assert (tmp_path / "m.stl").stat().st_size > 84
