"""Render throughput: numba vs numpy on the same scene, in one run.

    python tools/bench_render.py [--size 1024] [--ratio-size 256] [--repeats 3] [--out bench_render.json]

Scene: c = (-0.2, 0.8, 0, 0), 128 iterations, bailout 4, fixed eps = 0.001
(the issue's benchmark). The numba path is timed at --size (median of
--repeats, JIT compile excluded by a warm-up); both paths are timed at
--ratio-size for the speed ratio (same rays, same results). Figures: Mpixel/s,
DE evaluations/s, Julia iterations/s.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from qjulia.march.camera import PinholeCamera  # noqa: E402
from qjulia.march.tracer import warm_up  # noqa: E402
from qjulia.scene import Julia  # noqa: E402
from qjulia.fractal.params import pack_julia, trace_params  # noqa: E402
from qjulia.march.tracer import trace_dirs  # noqa: E402

JULIA = Julia(c=(-0.2, 0.8, 0.0, 0.0), iterations=128, bailout=4.0)


def run(backend: str, size: int, repeats: int) -> dict:
    cam = PinholeCamera.look_at((0.0, -3.2, 0.6), (0, 0, 0), (0, 0, 1), 40.0, size, size)
    P = pack_julia(JULIA)
    T = trace_params(JULIA, 0.001, 0.0, 1.0, 0.0, 512)
    dirs = cam.rays().reshape(-1, 3)
    times, res = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = trace_dirs(cam.position, dirs, P, T, backend=backend)
        times.append(time.perf_counter() - t0)
    dt = statistics.median(times)
    steps, iters = int(res[2].sum()), int(res[3].sum())
    return {"backend": backend, "size": size, "seconds": dt, "all_seconds": times,
            "mpixel_per_s": size * size / dt / 1e6, "de_evals_per_s": steps / dt,
            "julia_iterations_per_s": iters / dt, "de_evals": steps, "julia_iterations": iters,
            "hit_fraction": float((res[1] > 0).mean()), "_t": res[0]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--ratio-size", type=int, default=256)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default="bench_render.json")
    a = ap.parse_args(argv)
    warm_up()
    big = run("numba", a.size, a.repeats)
    small_nb = run("numba", a.ratio_size, a.repeats)
    small_np = run("numpy", a.ratio_size, 1)
    ta, tb = small_nb["_t"], small_np["_t"]
    both = np.isfinite(ta) & np.isfinite(tb)
    same_hits = bool(np.array_equal(np.isfinite(ta), np.isfinite(tb)))
    rel = float(np.max(np.abs(ta[both] - tb[both]) / tb[both])) if both.any() else 0.0
    for r in (big, small_nb, small_np):
        r.pop("_t")
    ratio = small_nb["julia_iterations_per_s"] / small_np["julia_iterations_per_s"]
    out = {"numba_full": big, "numba_ratio_run": small_nb, "numpy_ratio_run": small_np,
           "speed_ratio_numba_over_numpy": ratio, "same_hit_mask": same_hits, "max_rel_t_diff": rel,
           "target_ratio": 25.0, "target_julia_iterations_per_s": 150e6}
    for r in (big, small_nb, small_np):
        print(f"{r['backend']:6s} {r['size']:5d}^2  {r['seconds']:8.3f} s  {r['mpixel_per_s']:7.3f} Mpix/s  "
              f"{r['de_evals_per_s'] / 1e6:8.2f} M DE/s  {r['julia_iterations_per_s'] / 1e6:8.1f} M it/s")
    print(f"numba / numpy speed ratio at {a.ratio_size}^2: {ratio:.1f}x (target >= 25x); "
          f"same hit mask: {same_hits}, max relative t difference {rel:.1e}")
    print(f"numba at {a.size}^2: {big['julia_iterations_per_s'] / 1e6:.1f} M Julia iterations/s (target >= 150)")
    Path(a.out).write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
