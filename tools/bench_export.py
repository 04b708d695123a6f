"""Mesh writers' benchmark: each format's encode of one raw mesh (wall s, CPU-s, bytes, peak
RSS growth), this tree against a baseline checkout, interleaved run by run in fresh processes.

    python tools/bench_export.py [--resolution 512] [--formats .3mf .stl .obj .ply .glb]
                                 [--base /tmp/qj_base] [--repeats 3]

The mesh: examples/classic.toml at --resolution, --no-simplify (meshed once, by this tree,
kept as .npy under --work); each run loads it, warms the writer on a tiny mesh (numba's
cache, not timed) and encodes the whole mesh to a file. Figures: medians, with min-max.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

ONE = r"""
import json, os, resource, sys, time
import numpy as np
from qjulia.meshing.export import write_mesh
v = np.load(sys.argv[1]); f = np.load(sys.argv[2]); out = sys.argv[3]
write_mesh(out, v[:3], np.array([[0, 1, 2]]))          # the writer's kernels loaded (not timed)
r0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t, c = time.perf_counter(), time.process_time()
write_mesh(out, v, f)
print(json.dumps({"wall_s": time.perf_counter() - t, "cpu_s": time.process_time() - c, "bytes": os.path.getsize(out),
                  "rss_mb": (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - r0) / 1024}))
"""


def run_one(tree: Path, v: Path, f: Path, out: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    r = subprocess.run([sys.executable, "-c", ONE, str(v), str(f), str(out)], env=env, cwd=out.parent,
                       capture_output=True, text=True, check=True)   # (cwd: not a checkout, which -c puts first)
    return json.loads(r.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", type=int, default=512)
    ap.add_argument("--formats", nargs="+", default=[".3mf", ".stl", ".obj", ".ply", ".glb"])
    ap.add_argument("--base", default="", help="baseline checkout (PYTHONPATH); '' for none")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--work", default="/tmp/qjulia_bench_export")
    a = ap.parse_args()
    work = Path(a.work)
    work.mkdir(parents=True, exist_ok=True)
    vp, fp = work / f"classic{a.resolution}_v.npy", work / f"classic{a.resolution}_f.npy"
    if not (vp.exists() and fp.exists()):
        sys.path.insert(0, str(ROOT))
        import numpy as np
        from qjulia.meshing.pipeline import mesh
        from qjulia.scene import Scene
        r = mesh(Scene.from_toml(ROOT / "examples" / "classic.toml"), resolution=a.resolution, simplify=False)
        np.save(vp, r.vertices_f32 if r.vertices_f32 is not None else r.vertices)
        np.save(fp, r.faces)
    trees = [("this", ROOT)] + ([("base", Path(a.base))] if a.base else [])
    res: dict = {}
    for ext in a.formats:
        for _ in range(a.repeats):
            for name, tree in trees:
                res.setdefault((ext, name), []).append(run_one(tree, vp, fp, work / f"out_{name}{ext}"))
    print(f"classic at {a.resolution}, --no-simplify; medians (min-max) of {a.repeats} interleaved runs")
    print(f"{'format':7s} {'tree':5s} {'wall s':>18s} {'CPU-s':>18s} {'MB':>8s} {'RSS +MB':>8s}")
    for (ext, name), rows in res.items():
        def col(k):
            x = [r[k] for r in rows]
            return f"{statistics.median(x):.2f} ({min(x):.2f}-{max(x):.2f})"
        print(f"{ext:7s} {name:5s} {col('wall_s'):>18s} {col('cpu_s'):>18s} {rows[0]['bytes'] / 1e6:8.2f} "
              f"{statistics.median(r['rss_mb'] for r in rows):8.0f}")
    if a.base:
        for ext in a.formats:
            b = statistics.median(r["cpu_s"] for r in res[(ext, "base")])
            t = statistics.median(r["cpu_s"] for r in res[(ext, "this")])
            print(f"{ext}: base / this CPU-s {b / t:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
