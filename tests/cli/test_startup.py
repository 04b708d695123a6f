"""What the render command loads: only its own modules, and numba without what no kernel uses."""
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

CODE = r"""
import json, sys
sys.argv = ["qjulia", "render", sys.argv[1], "-o", sys.argv[2], "--size", "24x16", "--quiet", "--shadows", "none"]
from qjulia.cli.main import main
rc = main()
import numba.core.entrypoints as ep
print(json.dumps({"rc": rc, "loaded": sorted(m for m in sys.modules if m in (
    "scipy.linalg", "cffi", "qjulia.cli.mesh", "qjulia.cli.validate", "qjulia.cli.animate", "qjulia.cli.explore",
    "qjulia.validate.report", "qjulia.meshing")), "entry_points_scanned": ep._already_initialized}))
"""


def test_render_command_imports_only_what_it_needs(tmp_path):
    """A render through the command builds only its own sub-parser (the other commands' modules
    stay unimported), and numba's target starts without scipy.linalg and cffi (importable later)
    and without scanning for extension entry points (marked done, not run)."""
    out = subprocess.run([sys.executable, "-c", CODE, str(ROOT / "examples" / "classic.toml"), str(tmp_path / "a.png")],
                         capture_output=True, text=True, cwd=tmp_path, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
                         check=True)
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert r["rc"] == 0 and (tmp_path / "a.png").stat().st_size > 0
    assert r["loaded"] == []
    assert r["entry_points_scanned"] is True


def test_library_render_leaves_numba_as_it_is():
    """import qjulia and a render through the library do not hide numba's optional dependencies."""
    code = ("import sys; from qjulia.fractal import packets; packets.ensure_compiled(('trace',));"
            "import numba.core.entrypoints as ep; print(ep._already_initialized, 'scipy.linalg' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                         env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}, check=True)
    assert out.stdout.split() == ["True", "True"]
