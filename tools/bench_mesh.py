"""Mesh benchmark: sparse vs dense evaluations, wall time and peak memory.

    python tools/bench_mesh.py [--sizes 256 512 1024] [--dense-up-to 512] [--out bench_mesh.json]

Scene: c = (-0.2, 0.8, 0, 0), bounds +-1.5, 10 iterations, level half a voxel.
Each size runs in a fresh subprocess so its peak RSS is its own; the dense
numba path (evaluate the (N+1)^3 grid + one marching-cubes call) runs up to
--dense-up-to. Compile time is excluded (warm-up in each subprocess).
Prints a table and the fitted growth exponent of sparse evaluations with N.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, resource, sys, time
sys.path.insert(0, {root!r})
from qjulia.scene import Julia
from qjulia.fractal.params import pack_julia
from qjulia.meshing.sampling import Grid, sample_sparse, sample_dense
from qjulia.meshing.extract import mesh_blocks, mesh_dense
n, mode = int(sys.argv[1]), sys.argv[2]
j = Julia(c=(-0.2, 0.8, 0.0, 0.0), iterations=10, bailout=16.0)
P = pack_julia(j)
g0 = Grid.cube(1.5, 16)
sample_sparse(g0, P, 0.1); sample_dense(Grid.cube(1.5, 8), P, 0.1)
mesh_dense(sample_dense(Grid.cube(1.5, 8), P, 0.1))
g = Grid.cube(1.5, n)
level = 0.5 * g.h
t0 = time.perf_counter()
if mode == "sparse":
    sf = sample_sparse(g, P, level)
    t1 = time.perf_counter()
    v, f = mesh_blocks(sf.origins, sf.values, n, active=sf.active)
    evals, blocks = sf.stats["de_evals"], sf.stats["active_blocks"]
else:
    d = sample_dense(g, P, level)
    t1 = time.perf_counter()
    v, f = mesh_dense(d)
    evals, blocks = g.dense_samples, 0
t2 = time.perf_counter()
print(json.dumps({{"n": n, "mode": mode, "sample_s": t1 - t0, "mc_s": t2 - t1, "total_s": t2 - t0,
                  "de_evals": int(evals), "dense_evals": int(g.dense_samples), "active_blocks": int(blocks),
                  "faces": int(f.shape[0]), "vertices": int(v.shape[0]),
                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}}))
"""


def child(n: int, mode: str) -> dict:
    code = CHILD.format(root=str(ROOT))
    out = subprocess.run([sys.executable, "-c", code, str(n), mode], check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    import numpy as np
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[256, 512, 1024])
    ap.add_argument("--dense-up-to", type=int, default=512)
    ap.add_argument("--out", default="bench_mesh.json")
    a = ap.parse_args(argv)
    rows = []
    for n in a.sizes:
        s = child(n, "sparse")
        d = child(n, "dense") if n <= a.dense_up_to else None
        row = {"n": n, "sparse": s, "dense": d, "eval_fraction": s["de_evals"] / s["dense_evals"]}
        if d:
            row["dense_over_sparse_time"] = d["total_s"] / s["total_s"]
            row["same_faces"] = d["faces"] == s["faces"]
        rows.append(row)
        print(f"N={n:5d} sparse {s['total_s']:7.2f}s (sample {s['sample_s']:.2f}, mc {s['mc_s']:.2f})  "
              f"evals {100 * row['eval_fraction']:5.2f}% of dense  blocks {s['active_blocks']:7d}  "
              f"faces {s['faces']:9d}  peak RSS {s['peak_rss_mb']:7.0f} MB"
              + (f"  | dense {d['total_s']:7.2f}s  RSS {d['peak_rss_mb']:6.0f} MB  ratio {row['dense_over_sparse_time']:.1f}x"
                 f"  same faces {row['same_faces']}" if d else ""))
    ns = np.array([r["n"] for r in rows], float)
    ev = np.array([r["sparse"]["de_evals"] for r in rows], float)
    slope = float(np.polyfit(np.log(ns), np.log(ev), 1)[0]) if len(rows) > 1 else float("nan")
    print(f"growth exponent of sparse DE evaluations with N: {slope:.2f} (dense: 3)")
    Path(a.out).write_text(json.dumps({"rows": rows, "growth_exponent": slope,
                                       "targets": {"eval_fraction_256": 0.10, "eval_fraction_1024": 0.04,
                                                   "time_ratio_512": 5.0, "peak_rss_mb_1024": 3072}},
                                      indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
