"""Dask scaling figures (issue 12): 2 single-threaded workers against 1 on a frame set and on
a bricked mesh, the same outputs, peak RSS of every process, and a cluster-scaling simulation.

    python tools/bench_distributed.py [--frames 24] [--size 256] [--resolution 384] [--brick 64]
                                      [--big 2048 [--big-only]] [--out bench_distributed.json]

* frames: a turntable of --frames frames at --size^2 (classic.toml, ssaa 1), through a
  LocalCluster of 1 and of 2 single-threaded worker processes, interleaved (1, 2, 1, 2: the
  best of two runs each); the PNG bytes of every frame must agree.
* mesh: classic.toml at --resolution in bricks of --brick cells with the default
  simplification, on 1 and on 2 workers, interleaved the same way; the meshes must agree
  (vertices and faces exactly).
* RSS: peak RSS (ru_maxrss) of every worker process (as each brick task reports it) and of
  the driver.
* simulation: the measured brick times, scheduled longest first onto W workers (the
  Dask scheduler's behaviour for independent tasks of known size is close to that), plus
  the seed phase split W ways and the driver's serial stitch / check / report: the job's
  wall time for W = 1 .. 256, and what limits it.
* --big N: classic.toml at resolution N with --workers 2 (wall, RSS of every process, faces
  before and after, validation IoU over 14 views at 512^2); minutes of work.

Each cluster is started before its timed runs (its start is not in the figures) and the
numba caches are warm (a warm-up run first). Ratios are measured in one run on whatever load
the machine has; a 2-core machine shared with other jobs reads low.
"""
from __future__ import annotations

import argparse
import dataclasses
import heapq
import json
import os
import resource
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from qjulia import Scene  # noqa: E402
from qjulia.distributed.engine import open_engine  # noqa: E402
from qjulia.distributed.frames import animation_frames, frame_task  # noqa: E402
from qjulia.distributed.meshjob import mesh_bricked  # noqa: E402


def classic(**kw) -> Scene:
    s = Scene.from_toml(ROOT / "examples" / "classic.toml")
    return dataclasses.replace(s, **kw) if kw else s


def worker_rss(engine) -> dict:
    """{pid: peak RSS MB} of the engine's worker processes."""
    def rss():
        return os.getpid(), resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return {str(p): r for p, r in engine.client.run(rss).values()}


def frame_run(engine, scenes, it) -> tuple[float, list[bytes]]:
    tic = time.perf_counter()
    out = [None] * len(scenes)
    for i, b in engine.run(frame_task, [(s, it, "numba") for s in scenes], names=[f"f{i}" for i in range(len(scenes))]):
        out[i] = b
    return time.perf_counter() - tic, out


def mesh_run(engine, scene, n, brick):
    tic = time.perf_counter()
    r = mesh_bricked(scene, engine=engine, brick=brick, resolution=n)
    return time.perf_counter() - tic, r


def _busy(n: int) -> int:
    s = 0
    for i in range(n):
        s += i * i
    return s


def machine_parallelism(n: int = 15_000_000) -> float:
    """The control: a pure-Python busy loop twice in a row against two processes at once
    (multiprocessing, no Dask, no numba): what 2 processes can gain on this machine now.
    Near 2 on an idle 2-core machine; near 1 when other jobs hold a core."""
    import multiprocessing as mp
    tic = time.perf_counter()
    _busy(n)
    _busy(n)
    seq = time.perf_counter() - tic
    with mp.get_context("spawn").Pool(2) as pool:
        pool.map(_busy, [1000, 1000])           # the pool's start is not timed
        tic = time.perf_counter()
        pool.map(_busy, [n, n])
        par = time.perf_counter() - tic
    return seq / par


def simulate(brick_s: list[float], seed_s: float, serial_s: float, workers=(1, 2, 4, 8, 16, 32, 64, 128, 256)):
    """Wall time per worker count: bricks longest first onto the least loaded worker (LPT),
    the seed phase split evenly, the driver's serial part added."""
    out = []
    for w in workers:
        load = [0.0] * w
        heapq.heapify(load)
        for t in sorted(brick_s, reverse=True):
            heapq.heappush(load, heapq.heappop(load) + t)
        makespan = max(load)
        wall = seed_s / w + makespan + serial_s
        out.append({"workers": w, "wall_s": wall, "bricks_makespan_s": makespan,
                    "speedup": (seed_s + sum(brick_s) + serial_s) / wall})
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--resolution", type=int, default=384)
    ap.add_argument("--brick", type=int, default=64)
    ap.add_argument("--big", type=int, default=0)
    ap.add_argument("--big-only", action="store_true", help="only the --big case (its figures merged into --out)")
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    rep: dict = {}
    control = machine_parallelism()
    print(f"control: 2 plain processes vs 1 on this machine now: {control:.2f}x (the ceiling of the ratios below)")
    if a.big_only:
        if a.out and Path(a.out).exists():
            rep = json.loads(Path(a.out).read_text())
        rep["control_big"] = control
        rep["big"] = big_case(a.big)
        if a.out:
            Path(a.out).write_text(json.dumps(rep, indent=1, default=float))
        return 0
    s0 = classic()
    fs = dataclasses.replace(s0, render=dataclasses.replace(s0.render, width=a.size, height=a.size, ssaa=1))
    scenes, info = animation_frames(fs, a.frames, orbit=360.0)
    it = info["iterations"]
    times = {1: [], 2: []}
    outs = {}
    mtimes = {1: [], 2: []}
    meshes = {}
    rss = {}
    with open_engine(workers=1) as e1, open_engine(workers=2) as e2:
        engines = {1: e1, 2: e2}
        for w, e in engines.items():   # warm-up: each worker loads the numba caches
            frame_run(e, scenes[:w], it)
            mesh_run(e, s0, 64, 32)
        for _ in range(2):
            for w, e in engines.items():
                t, o = frame_run(e, scenes, it)
                times[w].append(t)
                outs[w] = o
        for _ in range(2):
            for w, e in engines.items():
                t, r = mesh_run(e, s0, a.resolution, a.brick)
                mtimes[w].append(t)
                meshes[w] = r
        for w, e in engines.items():
            rss[w] = worker_rss(e)
    same_frames = outs[1] == outs[2]
    same_mesh = (np.array_equal(meshes[1].faces, meshes[2].faces)
                 and np.array_equal(meshes[1].vertices, meshes[2].vertices))
    fr = min(times[1]) / min(times[2])
    mr = min(mtimes[1]) / min(mtimes[2])
    rep["control"] = control
    rep["frames"] = {"frames": a.frames, "size": a.size, "seconds_1": times[1], "seconds_2": times[2],
                     "ratio": fr, "same_outputs": same_frames, "met_1_8x": fr >= 1.8}
    st = meshes[2].stats
    b = st["bricks"]
    rep["mesh"] = {"resolution": a.resolution, "brick": a.brick, "brick_tasks": b["brick_tasks"],
                   "rounds": b["rounds"], "faces_raw": st["faces_raw"], "faces": st["faces"],
                   "seconds_1": mtimes[1], "seconds_2": mtimes[2], "ratio": mr, "same_outputs": same_mesh,
                   "met_1_8x": mr >= 1.8, "phase_s": st["phase_s"]}
    rep["peak_rss_mb"] = {"driver": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
                          "workers_1": rss[1], "workers_2": rss[2]}
    m1 = meshes[1].stats
    serial = m1["phase_s"].get("stitch", 0) + m1["phase_s"].get("check", 0) + m1["phase_s"].get("report", 0)
    seed_s = m1["phase_s"].get("seed", 0.0)
    rep["simulation"] = {"brick_seconds_total": float(sum(m1["bricks"]["brick_seconds"])),
                         "brick_seconds_max": float(max(m1["bricks"]["brick_seconds"])),
                         "seed_s": seed_s, "serial_s": serial,
                         "table": simulate(m1["bricks"]["brick_seconds"], seed_s, serial)}
    print(f"frames: {a.frames} x {a.size}^2, 1 worker {min(times[1]):.2f}s, 2 workers {min(times[2]):.2f}s: "
          f"{fr:.2f}x (target >= 1.8x: {'met' if fr >= 1.8 else 'NOT met'}), same PNG bytes: {same_frames}")
    print(f"mesh: classic at {a.resolution} in bricks of {a.brick} ({b['brick_tasks']} tasks, {b['rounds']} rounds), "
          f"{st['faces_raw']} -> {st['faces']} faces, 1 worker {min(mtimes[1]):.2f}s, 2 workers "
          f"{min(mtimes[2]):.2f}s: {mr:.2f}x (target >= 1.8x: {'met' if mr >= 1.8 else 'NOT met'}), "
          f"same mesh: {same_mesh}")
    print("peak RSS MB: driver {:.0f}; 1-worker cluster {}; 2-worker cluster {}".format(
        rep["peak_rss_mb"]["driver"], ", ".join(f"{v:.0f}" for v in rss[1].values()),
        ", ".join(f"{v:.0f}" for v in rss[2].values())))
    sim = rep["simulation"]
    print(f"cluster simulation (measured at {a.resolution}: {len(m1['bricks']['brick_seconds'])} bricks, "
          f"{sim['brick_seconds_total']:.1f}s of brick work, longest {sim['brick_seconds_max']:.2f}s; seeds "
          f"{seed_s:.2f}s, driver serial {serial:.2f}s):")
    for row in sim["table"]:
        print(f"  {row['workers']:4d} workers: {row['wall_s']:7.2f}s  ({row['speedup']:.1f}x)")
    if a.big:
        rep["big"] = big_case(a.big)
    if a.out:
        Path(a.out).write_text(json.dumps(rep, indent=1, default=float))
    return 0


def big_case(n: int) -> dict:
    from qjulia.march.framing import frame_scene
    from qjulia.validate.report import validate_mesh
    s = classic()
    with open_engine(workers=2) as e:
        tic = time.perf_counter()
        r = mesh_bricked(s, engine=e, resolution=n)
        wall = time.perf_counter() - tic
    st = r.stats
    framed, _ = frame_scene(s, 512, 512, iterations=st["iterations"])
    vr, _ = validate_mesh(framed, r.to_scene(r.vertices), r.faces, level=r.level, voxel=r.voxel,
                          iterations=st["iterations"], views=14, size=(512, 512))
    out = {"resolution": n, "wall_s": wall, "faces_raw": st["faces_raw"], "faces": st["faces"],
           "peak_rss_mb": st["bricks"]["peak_rss_mb"], "brick": st["bricks"]["brick"],
           "brick_tasks": st["bricks"]["brick_tasks"], "min_iou": vr.summary["min_iou"],
           "hausdorff_mm": st.get("hausdorff_mm"), "passed": vr.summary["passed"]}
    print(f"big: classic at {n} on 2 workers: {wall:.1f}s, {st['faces_raw']} -> {st['faces']} faces, bricks of "
          f"{out['brick']} ({out['brick_tasks']} tasks), peak RSS MB "
          + ", ".join(f"{k} {v:.0f}" for k, v in out["peak_rss_mb"].items())
          + f", validation min IoU {out['min_iou']:.4f} ({'PASS' if out['passed'] else 'FAIL'})")
    return out


if __name__ == "__main__":
    sys.exit(main())
