"""The standard benchmark set, one JSON, comparable run to run.

    python tools/bench.py [--out bench.json] [--baseline OLD.json] [--quick]

Render throughput (numba at 512^2 and 1024^2, numpy at 128^2 for the ratio),
mesh throughput and evaluation ratio sparse/dense (256, 512; dense at 256),
peak RSS, and the growth exponent of sparse evaluations with resolution
(128..512). With --baseline, prints new/old for every figure both runs hold.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

import bench_mesh  # noqa: E402
import bench_render  # noqa: E402

HIGHER_IS_BETTER = ("per_s", "ratio", "speedup")


def flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            out[key] = float(v)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="bench.json")
    ap.add_argument("--baseline")
    ap.add_argument("--quick", action="store_true", help="smaller sizes (a smoke run)")
    a = ap.parse_args(argv)
    from qjulia.march.tracer import warm_up
    warm_up()
    sizes = (256, 512) if a.quick else (512, 1024)
    res = {"render": {}, "mesh": {}}
    for s in sizes:
        r = bench_render.run("numba", s, 1 if a.quick else 3)
        r.pop("_t")
        res["render"][f"numba_{s}"] = {k: r[k] for k in ("seconds", "mpixel_per_s", "de_evals_per_s",
                                                        "julia_iterations_per_s")}
    rn = bench_render.run("numpy", 128, 1)
    rb = bench_render.run("numba", 128, 3)
    res["render"]["numba_over_numpy_ratio"] = rb["julia_iterations_per_s"] / rn["julia_iterations_per_s"]
    mesh_sizes = (128, 256) if a.quick else (128, 256, 512)
    evals = []
    for n in mesh_sizes:
        s = bench_mesh.child(n, "sparse")
        evals.append(s["de_evals"])
        res["mesh"][f"sparse_{n}"] = {"seconds": s["total_s"], "eval_fraction": s["de_evals"] / s["dense_evals"],
                                      "peak_rss_mb": s["peak_rss_mb"], "faces": s["faces"],
                                      "faces_per_s": s["faces"] / s["total_s"]}
    d = bench_mesh.child(256, "dense")
    res["mesh"]["dense_256"] = {"seconds": d["total_s"], "peak_rss_mb": d["peak_rss_mb"]}
    res["mesh"]["dense_over_sparse_time_ratio_256"] = d["total_s"] / res["mesh"]["sparse_256"]["seconds"]
    res["mesh"]["growth_exponent"] = float(np.polyfit(np.log(mesh_sizes), np.log(evals), 1)[0])
    Path(a.out).write_text(json.dumps(res, indent=2) + "\n")
    flat = flatten(res)
    for k, v in flat.items():
        print(f"{k:55s} {v:14.6g}")
    if a.baseline:
        old = flatten(json.loads(Path(a.baseline).read_text()))
        print(f"\n{'figure':55s} {'new/old':>10s}  (> 1 is better for rates and ratios, < 1 for seconds and MB)")
        for k, v in flat.items():
            if k in old and old[k]:
                print(f"{k:55s} {v / old[k]:10.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
