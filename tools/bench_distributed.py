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
* --vs-one N: classic.toml at resolution N with the default tolerance, in one process
  against bricks of --brick cells in this process (issue 22: <= 1.3x the time, <= 1.15x the
  faces, watertight, the measured error both ways within the tolerance, IoU >= 0.99 in 14
  views), fresh ``qjulia mesh`` processes interleaved --repeats times; and the estimate the
  bricked job said before its bricks against what they took.
* --predict N: the time and memory of classic.toml at resolution N in bricks of --brick on
  --workers W, predicted from measured bricks: the seed tasks run (their time measured),
  then --sample bricks (the largest by seeds, and evenly spread ones) each in a fresh
  process (its time, raw and kept faces, peak RSS); a line through (seeds, seconds) and
  (seeds, RSS) gives every brick's cost, the bricks are scheduled longest first on W
  workers, and the driver's share is the measured one of --vs-one.
* --mesh-only: the bricked mesh alone on 1 and 2 workers, --repeats pairs (issue 22: >= 1.7x when the
  control shows two free cores), the control measured before each pair and after the last;
  per run and phase the wall, the driver's and the workers' CPU seconds, and from Dask's task
  stream the workers' seconds in tasks and their idle leads and tails; per pair the ratio
  predicted from CPU seconds (:func:`cpu_model`: the driver's serial CPU, the seam pass's
  lead, the workers' CPU), which a loaded machine changes little.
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
from qjulia.io.progress import Reporter  # noqa: E402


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
    ap.add_argument("--vs-one", type=int, default=0, metavar="N")
    ap.add_argument("--predict", type=int, default=0, metavar="N")
    ap.add_argument("--sample", type=int, default=4)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--mesh-only", action="store_true",
                    help="only the bricked mesh on 1 and 2 workers, with the control before and after")
    a = ap.parse_args()
    rep: dict = {}
    if a.predict:
        rep["predict"] = predict(a.predict, a.brick, a.sample, a.workers)
        if a.out:
            Path(a.out).write_text(json.dumps(rep, indent=1, default=float))
        return 0
    if a.vs_one:
        rep["vs_one"] = vs_one(a.vs_one, a.brick, a.repeats)
        if a.out:
            Path(a.out).write_text(json.dumps(rep, indent=1, default=float))
        return 0
    control = machine_parallelism()
    print(f"control: 2 plain processes vs 1 on this machine now: {control:.2f}x (the ceiling of the ratios below)")
    if a.mesh_only:
        rep["mesh_scaling"] = mesh_scaling(a.resolution, a.brick, control, a.repeats)
        if a.out:
            Path(a.out).write_text(json.dumps(rep, indent=1, default=float))
        return 0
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


def _cli_mesh(args: list[str], tag: str, tmp: Path) -> dict:
    import subprocess
    out = tmp / f"{tag}.stl"
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "qjulia", "mesh", str(ROOT / "examples" / "classic.toml"), "-o",
                        str(out), "--json", str(tmp / f"{tag}.json"), "-q", *args],
                       env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode:
        raise SystemExit(f"{tag}: qjulia mesh failed: {r.stderr.strip().splitlines()[-1:]}")
    st = json.loads((tmp / f"{tag}.json").read_text())
    return {"wall_s": wall, "stats": st, "mesh": out}


def vs_one(n: int, brick: int, repeats: int) -> dict:
    """One process against bricks of `brick` at resolution n (see the module docs)."""
    import tempfile
    import trimesh
    tmp = Path(tempfile.mkdtemp(prefix="qj_vs_one_"))
    one_t, br_t = [], []
    for _ in range(repeats):        # interleaved: the load hits both alike
        one = _cli_mesh(["--resolution", str(n)], "one", tmp)
        br = _cli_mesh(["--resolution", str(n), "--brick", str(brick)], "bricks", tmp)
        one_t.append(one["wall_s"])
        br_t.append(br["wall_s"])
    import subprocess
    vj = tmp / "validate.json"
    r = subprocess.run([sys.executable, "-m", "qjulia", "validate", str(ROOT / "examples" / "classic.toml"),
                        str(br["mesh"]), "--views", "14", "--size", "512x512", "--json", str(vj), "-q"],
                       env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True)
    so, sb = one["stats"], br["stats"]
    sb["validation"] = json.loads(vj.read_text()) if vj.exists() else {"error": r.stderr.strip()[-300:]}
    m = trimesh.load(br["mesh"], force="mesh")
    ratio_t = statistics_median([b / o for b, o in zip(br_t, one_t)])
    ratio_f = sb["faces"] / so["faces"]
    tol = sb["tolerance_mm"]
    est = sb["bricks"]["estimate"]
    out = {"resolution": n, "brick": brick, "seconds_one": one_t, "seconds_bricks": br_t, "time_ratio": ratio_t,
           "faces_one": so["faces"], "faces_bricks": sb["faces"], "face_ratio": ratio_f,
           "hausdorff_mm": sb.get("hausdorff_mm"), "tolerance_mm": tol, "watertight": bool(m.is_watertight),
           "validation": sb.get("validation"), "estimate": est,
           "brick_work_s": sum(sb["bricks"]["brick_seconds"]), "phase_s": sb["phase_s"]}
    v = sb.get("validation") or {}
    v = v.get("summary", v)
    print(f"classic {n}, default tolerance {tol} mm: one process {statistics_median(one_t):.1f} s, "
          f"{so['faces']} faces; bricks of {brick}: {statistics_median(br_t):.1f} s ({ratio_t:.2f}x, target <= 1.3x), "
          f"{sb['faces']} faces ({ratio_f:.3f}x, target <= 1.15x), watertight {m.is_watertight}, measured error "
          f"{sb.get('hausdorff_mm')} mm, validation min IoU {v.get('min_iou')}")
    print(f"estimate before the bricks: {est['bricks']} bricks, {est['seconds']:.0f} s; the bricks took "
          f"{sum(sb['bricks']['brick_seconds']):.0f} s of work, the job {statistics_median(br_t):.0f} s")
    return out


def _one_brick(args):
    """A brick task in a fresh process: (seconds, raw faces, faces, peak RSS MB, CPU seconds)."""
    from qjulia.distributed.bricks import brick_task
    spec, idx, ks = args
    t0, c0 = time.perf_counter(), time.process_time()
    r = brick_task(spec, idx, ks)
    return (time.perf_counter() - t0, int(r["raw_faces"]), int(r["faces"].shape[0]),
            resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, time.process_time() - c0)


def predict(n: int, brick: int, sample: int, workers: int) -> dict:
    """Predicted wall time and peak memory of a bricked job from measured bricks (module docs)."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor
    from qjulia.distributed import meshjob
    from qjulia.distributed.bricks import BrickSpec, bricks_of, seed_task
    from qjulia.meshing.pipeline import Goal, start
    from qjulia.meshing.sampling import line_spacing
    s = classic()
    s = dataclasses.replace(s, mesh=dataclasses.replace(s.mesh, resolution=n))
    job = start(s, goal=Goal())
    g, bs = job.grid, s.mesh.block
    spacing = line_spacing(n, bs)
    lines = 3 * meshjob.lines_per_axis(n, spacing)
    parts = max(1, min(-(-lines // meshjob.LINES_PER_TASK), 64))
    spec = BrickSpec(tuple(float(x) for x in g.lo), float(g.h), n, tuple(float(x) for x in job.P), float(job.level),
                     bs, brick, step_scale=0.5, spacing=spacing, line_parts=parts)
    t0 = time.perf_counter()
    res = [seed_task(spec, k) for k in range(parts)]
    seed_s = time.perf_counter() - t0
    seeds = np.unique(np.concatenate([r["keys"] for r in res]))
    boxes = np.stack([r["box"] for r in res])
    found = boxes[:, 1, 0] >= boxes[:, 0, 0]
    ext = float((boxes[found, 1].max(axis=0) - boxes[found, 0].min(axis=0)).max() - 3) * g.h
    k_mm = s.print.size_mm / ext
    _, tol, _ = job.goal.resolve(s, g.h, k_mm)
    spec = BrickSpec(**{**spec.__dict__, "tolerance_mm": tol, "k_mm": k_mm})
    fb = bricks_of(spec, seeds)
    flats, counts = np.unique(fb, return_counts=True)
    order = np.argsort(-counts)
    pick = sorted(set(order[:max(1, sample // 2)].tolist()) | set(order[np.linspace(0, order.size - 1, sample
                                                                                     ).astype(int)].tolist()))
    nbr = spec.bricks_per_axis
    tasks = []
    for i in pick:
        flat = int(flats[i])
        idx = (flat // (nbr * nbr), (flat // nbr) % nbr, flat % nbr)
        tasks.append((spec, idx, seeds[fb == flat]))
    meas = []
    env_threads = os.environ.get("NUMBA_NUM_THREADS")
    os.environ["NUMBA_NUM_THREADS"] = "1"            # as in a Dask worker
    ctx = mp.get_context("spawn")
    for t in tasks:                                    # one fresh process each: its own peak RSS
        with ProcessPoolExecutor(1, mp_context=ctx) as ex:
            ex.submit(_one_brick, (spec, t[1], t[2][:1])).result()     # warm the numba caches (one seed)
        with ProcessPoolExecutor(1, mp_context=ctx) as ex:
            meas.append(ex.submit(_one_brick, t).result())
    if env_threads is None:
        os.environ.pop("NUMBA_NUM_THREADS", None)
    else:
        os.environ["NUMBA_NUM_THREADS"] = env_threads
    sx = np.array([counts[i] for i in pick], np.float64)
    ts = np.array([m[0] for m in meas])
    rss = np.array([m[3] for m in meas])
    ct, c0 = np.polyfit(sx, ts, 1) if len(sx) > 1 else (ts[0] / sx[0], 0.0)
    mt, m0 = np.polyfit(sx, rss, 1) if len(sx) > 1 else (0.0, rss[0])
    per = np.maximum(ct * counts + c0, 0.0)
    load = [0.0] * workers
    for x in sorted(per, reverse=True):
        i = int(np.argmin(load))
        load[i] += x
    raw_faces = float(np.polyval(np.polyfit(sx, [m[1] for m in meas], 1), counts).sum()) if len(sx) > 1 else 0.0
    out = {"resolution": n, "brick": brick, "workers": workers, "bricks": int(flats.size), "seeds": int(seeds.size),
           "seed_s": seed_s, "measured": [{"seeds": int(sx[i]), "seconds": float(ts[i]), "cpu_s": meas[i][4],
                                            "raw_faces": meas[i][1], "faces": meas[i][2], "rss_mb": float(rss[i]),
                                            "model_cpu_s": meshjob.estimate([sx[i]], 1)["brick_seconds"],
                                            "model_rss_mb": 1000.0 * meshjob.worker_gb(sx[i])}
                                           for i in range(len(meas))],
           "model": meshjob.estimate(counts.tolist(), workers),
           "bricks_wall_s": max(load) + seed_s / workers, "brick_work_s": float(per.sum()),
           "worker_peak_mb": float(mt * counts.max() + m0), "raw_faces": raw_faces}
    print(f"classic {n} in {flats.size} bricks of {brick} ({seeds.size} seeds, seed tasks {seed_s:.1f} s in one "
          f"process): measured {len(meas)} bricks: " + ", ".join(f"{int(x)} seeds {t:.1f} s {r:.0f} MB"
                                                                    for x, t, r in zip(sx, ts, rss)))
    for m in out["measured"]:
        print(f"  brick of {m['seeds']} seeds: {m['cpu_s']:.1f} CPU s (the estimate's model "
              f"{m['model_cpu_s']:.1f} s: {m['cpu_s'] / m['model_cpu_s']:.2f}x), {m['seconds']:.1f} s wall, "
              f"{m['rss_mb']:.0f} MB (model {m['model_rss_mb']:.0f} MB: {m['rss_mb'] / m['model_rss_mb']:.2f}x)")
    e = out["model"]
    print(f"the job's estimate (meshjob.estimate): {e['bricks']} bricks, {e['seconds']:.0f} s on {workers} free cores, "
          f"{e['worker_gb']:.2f} GB per worker")
    print(f"predicted on {workers} workers: bricks {out['bricks_wall_s']:.0f} s wall ({out['brick_work_s']:.0f} s of "
          f"work), the largest brick's worker {out['worker_peak_mb']:.0f} MB, about {raw_faces / 1e6:.1f} M raw faces")
    return out


class PhaseCpu(Reporter):
    """A silent reporter that measures each phase of a job on an engine: wall seconds, CPU
    seconds of this process (the driver: on a LocalCluster also its scheduler and nannies) and
    of the engine's worker processes (psutil), and, from the Dask task stream, each worker's
    seconds in tasks during the phase, its idle lead (to its first task's start) and idle tail
    (from its last task's end)."""

    def __init__(self, pids: list[int]):
        super().__init__()
        import psutil
        self.procs = [psutil.Process()] + [psutil.Process(p) for p in pids]
        self.rows: dict[str, dict] = {}
        self._at = None

    def _snap(self):
        main = sum(sum(t[1:]) for t in self.procs[0].threads() if t.id == self.procs[0].pid)
        return time.time(), [sum(p.cpu_times()[:2]) for p in self.procs], main

    def on_start(self, ph) -> None:
        self._at = self._snap()

    def on_end(self, ph) -> None:
        (t0, c0, m0), (t1, c1, m1) = self._at, self._snap()
        row = self.rows.setdefault(ph.name, {"wall": 0.0, "driver_cpu": 0.0, "driver_main_cpu": 0.0,
                                             "workers_cpu": 0.0, "spans": []})
        row["wall"] += t1 - t0
        row["driver_cpu"] += c1[0] - c0[0]
        row["driver_main_cpu"] += m1 - m0
        row["workers_cpu"] += sum(c1[1:]) - sum(c0[1:])
        row["spans"].append((t0, t1))

    def tasks(self, stream: list[dict]) -> None:
        """Each phase's busy seconds, idle lead and idle tail per worker, from the task stream's records."""
        per: dict[str, list] = {}
        for rec in stream:
            for ss in rec["startstops"]:
                if ss["action"] == "compute":
                    per.setdefault(rec["worker"], []).append((ss["start"], ss["stop"]))
        for row in self.rows.values():
            busy, lead, tail = [], [], []
            for iv in per.values():
                b, first, last = 0.0, None, None
                for a, c in iv:
                    for t0, t1 in row["spans"]:
                        lo, hi = max(a, t0), min(c, t1)
                        if hi > lo:
                            b += hi - lo
                            first = min(first or lo, lo)
                            last = max(last or hi, hi)
                busy.append(b)
                lead.append(first - row["spans"][0][0] if first is not None else None)
                tail.append(row["spans"][-1][1] - last if last is not None else None)
            row["worker_busy"], row["worker_lead"], row["worker_tail"] = busy, lead, tail


def _pids(engine) -> list[int]:
    return sorted(engine.client.run(os.getpid).values())


def mesh_scaling(n: int, brick: int, control: float, repeats: int = 2) -> dict:
    """Issue 22's "2 workers >= 1.7x one worker": classic at n in bricks of `brick` on a
    1-worker and a 2-worker cluster, `repeats` pairs (1 then 2 workers), the busy-loop control
    before each pair (the load changes meanwhile; the first is the one main() measured) and
    after the last; the ratio of the best of each, and of each pair; the same mesh both ways.
    Each run prints its phases: wall seconds, the driver's CPU seconds, the workers' CPU
    seconds, and during the brick and seam phases the workers' seconds in tasks, idle leads
    (the phase's start to a worker's first task) and idle tails (what keeps 2 workers from 2x:
    the driver's CPU competes with them for the cores; serial driver phases and the driver's
    work before a phase's first task; a worker left idle at a phase's end)."""
    from distributed import get_task_stream
    s0 = classic()
    t = {1: [], 2: []}
    res, runs, controls, leads = {}, {1: [], 2: []}, [], {1: [], 2: []}
    with open_engine(workers=1) as e1, open_engine(workers=2) as e2:
        engines = {1: e1, 2: e2}
        pids = {w: _pids(e) for w, e in engines.items()}
        for e in engines.values():   # warm-up: each worker loads the numba caches
            mesh_run(e, s0, 64, 32)
        for i in range(repeats):
            controls.append(control if i == 0 else machine_parallelism())
            for w, e in engines.items():
                rep = PhaseCpu(pids[w])
                with get_task_stream(e.client) as ts:
                    tic = time.perf_counter()
                    r = mesh_bricked(s0, engine=e, brick=brick, resolution=n, progress=rep)
                    sec = time.perf_counter() - tic
                rep.tasks(ts.data)
                t[w].append(sec)
                runs[w].append({k: {x: y for x, y in v.items() if x != "spans"} for k, v in rep.rows.items()})
                leads[w].append(float((r.stats["bricks"].get("seam") or {}).get("lead_cpu_seconds", 0.0)))
                res[w] = r
    after = machine_parallelism()
    ratio = min(t[1]) / min(t[2])
    same = np.array_equal(res[1].faces, res[2].faces) and np.array_equal(res[1].vertices, res[2].vertices)
    b = res[2].stats["bricks"]
    model = [cpu_model(runs[1][i], leads[1][i], runs[2][i], leads[2][i]) for i in range(repeats)]
    out = {"resolution": n, "brick": brick, "brick_tasks": b["brick_tasks"], "seconds_1": t[1], "seconds_2": t[2],
           "cpu_model": model,
           "ratio": ratio, "pair_ratios": [a / c for a, c in zip(t[1], t[2])], "controls_before": controls,
           "control_after": after, "same_mesh": same, "faces": int(res[2].faces.shape[0]),
           "seam": {k: v for k, v in (b.get("seam") or {}).items() if k != "rounds"},
           "met_1_7x": ratio >= 1.7, "runs": runs}
    print(f"mesh: classic at {n} in bricks of {brick} ({b['brick_tasks']} brick tasks, {out['faces']} faces): "
          f"1 worker {min(t[1]):.2f} s, 2 workers {min(t[2]):.2f} s (best of {repeats}): {ratio:.2f}x (target >= 1.7x "
          f"when the control shows two free cores: {'met' if ratio >= 1.7 else 'NOT met'}); same mesh: {same}")
    for i in range(repeats):
        print(f"  pair {i + 1}: control {controls[i]:.2f}x, 1 worker {t[1][i]:.2f} s, 2 workers {t[2][i]:.2f} s: "
              f"{t[1][i] / t[2][i]:.2f}x")
    print(f"  control after: {after:.2f}x")
    print("  from CPU seconds (load-robust; see cpu_model): the driver's serial CPU s (stitch, check, report ...; "
          "the seam pass's lead) and the predicted ratio on two free cores")
    for i, m in enumerate(model):
        print(f"  pair {i + 1}: serial {m['serial_1']:.2f} / {m['serial_2']:.2f} s (seam lead {m['lead_1']:.2f} / "
              f"{m['lead_2']:.2f}), workers {m['work_1']:.2f} / {m['work_2']:.2f} CPU s, driver beside them "
              f"{m['beside_1']:.2f} / {m['beside_2']:.2f}: predicted {m['t1']:.2f} s / {m['t2']:.2f} s = "
              f"{m['ratio']:.2f}x")
    print("  per run and phase: wall s / driver CPU s (its main thread's: the job's own code; the rest: Dask's "
          "event loop, client, scheduler and nannies) / workers CPU s [workers' s in tasks; idle lead s; idle tail s]")
    for w in runs:
        for i, rows in enumerate(runs[w]):
            cells = []
            for k, v in rows.items():
                if v["wall"] < 0.005:
                    continue
                c = f"{k} {v['wall']:.2f}/{v['driver_cpu']:.2f} ({v['driver_main_cpu']:.2f})/{v['workers_cpu']:.2f}"
                if k in ("brick", "seam") and any(v["worker_busy"]):
                    c += " [" + "; ".join(" ".join("-" if x is None else f"{x:.2f}" for x in v[f"worker_{q}"])
                                          for q in ("busy", "lead", "tail")) + "]"
                cells.append(c)
            print(f"  {w} worker{'s' if w > 1 else ''}, run {i + 1} ({t[w][i]:.2f} s): " + ", ".join(cells))
    return out


#: the phases whose tasks run on the workers (the driver's CPU meanwhile runs beside them)
TASK_PHASES = ("seed", "target", "brick", "thin", "thicken", "seam")


def cpu_model(run1: dict, lead1: float, run2: dict, lead2: float) -> dict:
    """The 1-vs-2-worker ratio on two free cores predicted from a pair's CPU seconds (which a
    loaded machine changes little, unlike its wall seconds): per run (phase rows of
    :class:`PhaseCpu`) the driver's serial CPU (the phases without tasks, and the seam pass's
    lead: its CPU before the first cube's task could start, lead1/lead2), the workers' CPU in
    the task phases (work) and the driver's CPU beside them (beside: its scheduler, client,
    and the rest of its seam work). One worker: serial + work (the driver's CPU beside it
    runs on the other core); two: serial + (work + beside) / 2 (the driver takes its share of
    the two cores from the workers)."""
    def part(rows, lead):
        serial = sum(v["driver_cpu"] for k, v in rows.items() if k not in TASK_PHASES) + lead
        work = sum(v["workers_cpu"] for k, v in rows.items() if k in TASK_PHASES)
        beside = sum(v["driver_cpu"] for k, v in rows.items() if k in TASK_PHASES) - lead
        return serial, work, max(beside, 0.0)
    s1, w1, b1 = part(run1, lead1)
    s2, w2, b2 = part(run2, lead2)
    t1, t2 = s1 + w1, s2 + (w2 + b2) / 2
    return {"serial_1": s1, "serial_2": s2, "lead_1": lead1, "lead_2": lead2, "work_1": w1, "work_2": w2,
            "beside_1": b1, "beside_2": b2, "t1": t1, "t2": t2, "ratio": t1 / t2}


def statistics_median(xs):
    import statistics
    return statistics.median(xs)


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
