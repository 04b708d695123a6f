"""The standard benchmark set, one JSON, comparable run to run.

    python tools/bench.py [--out bench.json] [--baseline OLD.json] [--quick] [--repeats 3]
                          [--base /tmp/qj_base] [--kernel packet|scalar] [--vector-width auto|256]

Render (tools/bench_render.py: primary rays, shaded render, numpy twin, start-up,
vector width; packet kernels against the scalar ones and against 73e806b in one
run), mesh sampling at 1024 (512 with --quick: the seed-line march and sub-block
evaluation on the packet kernels against the scalar ones in this process and 73e806b
in a subprocess, and the same samples), mesh throughput and evaluation ratio
sparse/dense (128..512, dense at 256), peak RSS, and the growth exponent of sparse
evaluations with resolution. Every target of the packet-kernel issue prints as
met / NOT MET with the median and range over --repeats. With --baseline, prints
new/old for every figure both runs hold.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
sys.path.insert(0, str(ROOT))

import bench_render  # noqa: E402


MESH_JULIA = dict(c=(-0.2, 0.8, 0.0, 0.0), iterations=10, bailout=16.0)   # tools/bench_mesh.py's scene

BASE_SAMPLING_CHILD = r"""
import json, sys, time
from qjulia.scene import Julia
from qjulia.trace import pack_julia
from qjulia.sampling import Grid, sample_sparse
n = int(sys.argv[1])
P = pack_julia(Julia(c=(-0.2, 0.8, 0.0, 0.0), iterations=10, bailout=16.0))
sample_sparse(Grid.cube(1.5, 32), P, 0.05)
g = Grid.cube(1.5, n)
t0 = time.perf_counter()
sf = sample_sparse(g, P, 0.5 * g.h)
print(json.dumps({"seconds": time.perf_counter() - t0, "de_evals": int(sf.stats["de_evals"])}))
"""


def flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            out[key] = float(v)
    return out


def timed_sampling(backend: str, grid, P, level):
    """(whole sample_sparse seconds, kernel seconds: seed-line march + sub-block evaluation, field)."""
    from qjulia.fractal import grid_kernels, packets
    from qjulia.meshing.sampling import sample_sparse
    spent = [0.0]
    patched = [(packets, "march_lines"), (packets, "eval_subblocks"), (grid_kernels, "march_lines"),
               (grid_kernels, "eval_subblocks")]
    saved = [(m, n, getattr(m, n)) for m, n in patched]

    def timer(fn):
        def run(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                spent[0] += time.perf_counter() - t0
        return run

    for m, n, fn in saved:
        setattr(m, n, timer(fn))
    try:
        t0 = time.perf_counter()
        sf = sample_sparse(grid, P, level, backend=backend)
        whole = time.perf_counter() - t0
    finally:
        for m, n, fn in saved:
            setattr(m, n, fn)
    return whole, spent[0], sf


def bench_sampling(n: int, repeats: int, base: str, env0) -> dict:
    import numpy as np
    from qjulia.fractal.params import pack_julia
    from qjulia.meshing.sampling import Grid
    from qjulia.scene import Julia
    P = pack_julia(Julia(**MESH_JULIA))
    for b in ("numba", "scalar"):
        timed_sampling(b, Grid.cube(1.5, 32), P, 0.05)
    g = Grid.cube(1.5, n)
    rows = []
    for _ in range(repeats):
        wp, kp, sp = timed_sampling("numba", g, P, 0.5 * g.h)
        ws, ks, ss = timed_sampling("scalar", g, P, 0.5 * g.h)
        row = {"packet_s": wp, "packet_kernel_s": kp, "scalar_s": ws, "scalar_kernel_s": ks}
        if base:
            row["base_s"] = bench_render.child_json([sys.executable, "-c", BASE_SAMPLING_CHILD, str(n)],
                                                    bench_render.base_env(base, env0))["seconds"]
        rows.append(row)
    same = bool(np.array_equal(sp.origins, ss.origins) and np.array_equal(sp.values, ss.values)
                and np.array_equal(sp.active, ss.active))
    sr = bench_render.spread
    out = {"n": n, "de_evals": sp.stats["de_evals"], "line_evals": sp.stats["line_evals"],
           "same_samples": same,
           "kernels_packet_over_scalar": sr([r["scalar_kernel_s"] / r["packet_kernel_s"] for r in rows]),
           "sampling_packet_over_scalar": sr([r["scalar_s"] / r["packet_s"] for r in rows]), "rows": rows}
    if base:
        out["sampling_packet_over_base"] = sr([r["base_s"] / r["packet_s"] for r in rows])
    return out


def mesh_figures(quick: bool) -> dict:
    import numpy as np
    import bench_mesh
    res = {}
    mesh_sizes = (128, 256) if quick else (128, 256, 512)
    evals = []
    for n in mesh_sizes:
        s = bench_mesh.child(n, "sparse")
        evals.append(s["de_evals"])
        res[f"sparse_{n}"] = {"seconds": s["total_s"], "eval_fraction": s["de_evals"] / s["dense_evals"],
                              "peak_rss_mb": s["peak_rss_mb"], "faces": s["faces"],
                              "faces_per_s": s["faces"] / s["total_s"]}
    d = bench_mesh.child(256, "dense")
    res["dense_256"] = {"seconds": d["total_s"], "peak_rss_mb": d["peak_rss_mb"]}
    res["dense_over_sparse_time_ratio_256"] = d["total_s"] / res["sparse_256"]["seconds"]
    res["growth_exponent"] = float(np.polyfit(np.log(mesh_sizes), np.log(evals), 1)[0])
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="bench.json")
    ap.add_argument("--baseline")
    ap.add_argument("--quick", action="store_true", help="smaller sizes (a smoke run)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--base", default="/tmp/qj_base", help="checkout of 73e806b ('' to skip)")
    ap.add_argument("--kernel", choices=("packet", "scalar"), default="packet")
    ap.add_argument("--vector-width", choices=("auto", "256"), default="auto")
    a = ap.parse_args(argv)
    size = 512 if a.quick else 1024
    ra = bench_render.parse(["--size", str(size), "--repeats", str(a.repeats), "--base", a.base,
                             "--kernel", a.kernel, "--vector-width", a.vector_width, "--out", "-"])
    env0 = bench_render.setup(ra)
    res = {"render": bench_render.run_all(ra, env0)}
    t0 = time.perf_counter()
    res["sampling"] = bench_sampling(size, a.repeats, ra.base, env0)
    print(f"[sampling: {time.perf_counter() - t0:.0f} s]", file=sys.stderr)
    res["mesh"] = mesh_figures(a.quick)
    targets = bench_render.report(res["render"])
    s = res["sampling"]
    r = s["kernels_packet_over_scalar"]
    print("targets (mesh):")
    targets.append(bench_render.target(
        f"mesh sampling (seed lines + sub-block evaluation) at {s['n']} >= 3x, identical mesh",
        r["median"] >= 3 and s["same_samples"],
        f"kernels {bench_render.fmt(r)}; whole sample_sparse {bench_render.fmt(s['sampling_packet_over_scalar'])}"
        + (f", vs 73e806b {bench_render.fmt(s['sampling_packet_over_base'])}" if "sampling_packet_over_base" in s
           else "") + f"; identical samples (so the same mesh) {s['same_samples']}"))
    res["targets"] = targets
    Path(a.out).write_text(json.dumps(res, indent=2) + "\n")
    flat = flatten({k: v for k, v in res.items() if k != "targets"})
    print()
    for k, v in flat.items():
        if ".rows." not in k and ".all." not in k:
            print(f"{k:60s} {v:14.6g}")
    if a.baseline:
        old = flatten(json.loads(Path(a.baseline).read_text()))
        print(f"\n{'figure':60s} {'new/old':>10s}  (> 1 is better for rates and ratios, < 1 for seconds and MB)")
        for k, v in flat.items():
            if k in old and old[k]:
                print(f"{k:60s} {v / old[k]:10.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
