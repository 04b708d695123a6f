"""Mesh benchmark: the whole ``qjulia mesh`` job (subprocess) and its phases, against a
baseline checkout in the same run, with the targets of the mesh-speed issue.

    python tools/bench_mesh.py [--base /tmp/qj_base] [--repeats 3] [--cases 512raw 1024raw 1024tol maxerr]
                               [--out bench_mesh.json]
    python tools/bench_mesh.py --core [--sizes 256 512 1024] [--dense-up-to 512]

Scene: examples/classic.toml. Every run is a fresh ``qjulia mesh`` process (wall
time measured from outside, peak RSS from its rusage, numba caches warm: one untimed run
of each version first), the new version and the baseline interleaved run by run so that
load on the shared machine hits both alike; figures are medians with the spread (min-max)
over the repeats. Per-phase times of the new version come from its STATS (``phase_s``);
the baseline's from the same process run in-process with timers wrapped around its stage
functions (sample, extract+weld, clean, simplify, check, write; the names are the
baseline's, e.g. its keep_components, which the new version no longer has).

Cases and targets:

* ``512raw``:  --resolution 512 --no-simplify: whole job <= 2x its sampling + marching
  cubes (sample + extract + weld) and >= 3x faster than the baseline.
* ``1024raw``: --resolution 1024 --no-simplify: <= 10 s whole and <= 1.5 GB peak RSS.
* ``1024tol``: --resolution 1024 with the default tolerance: <= 20 s whole, <= 1/5 of the
  raw faces, measured Hausdorff (both ways, exact point-to-triangle distances, in mm)
  within the tolerance, and ``qjulia validate`` IoU >= 0.99 in every view (the validation
  is not timed); the baseline's default at 1024 (which does not simplify) run after it.
* ``maxerr``:  --max-error 0.1mm at the scene's resolution: the simplify phase <= 2x one
  quadric-collapse pass (``--target-faces`` to the same face count), and the whole job
  against the baseline's binary search.

``--core`` is the sampling + marching cubes benchmark (sparse vs dense evaluations, wall
time, peak memory), in-process per size as before.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import shutil
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "examples" / "classic.toml"

# the baseline's stage functions, timed in-process (flat layout of 73e806b)
BASE_PHASES = r"""
import json, sys, time
sys.path.insert(0, {base!r})
import qjulia.pipeline as P, qjulia.repair as R, qjulia.export as E
phase = {{}}
def wrap(mod, name, key):
    fn = getattr(mod, name)
    def timed(*a, **k):
        t = time.perf_counter()
        try:
            return fn(*a, **k)
        finally:
            phase[key] = phase.get(key, 0.0) + time.perf_counter() - t
    setattr(mod, name, timed)
wrap(P, "resolve_iterations", "detail")
wrap(P, "sample_sparse", "sample")
wrap(P, "mesh_blocks", "extract+weld")
for n in ("remove_degenerate", "keep_components", "orient_outward"):
    wrap(R, n, "clean")
for n in ("simplify", "simplify_to_error"):
    wrap(R, n, "simplify")
for n in ("check_mesh", "manifold_gate"):
    wrap(R, n, "check")
wrap(E, "write_mesh", "write")
from qjulia.cli import main
t = time.perf_counter()
rc = main(sys.argv[1:])
phase["total_in_process"] = time.perf_counter() - t
print("PHASES " + json.dumps(phase))
sys.exit(rc)
"""

CORE_CHILD = r"""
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


def run_process(argv: list[str], pythonpath: str, timeout: float = 1800) -> dict:
    """Run argv as a fresh process; wall seconds measured from outside. It runs in a scratch
    directory: ``python -c`` puts the working directory first on sys.path, so run from a
    checkout it would import that checkout's qjulia whatever PYTHONPATH says."""
    env = dict(os.environ, PYTHONPATH=pythonpath, PYOPENGL_PLATFORM=os.environ.get("PYOPENGL_PLATFORM", "egl"))
    t0 = time.perf_counter()
    p = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         cwd=tempfile.gettempdir())
    out, err = p.communicate(timeout=timeout)
    wall = time.perf_counter() - t0
    return {"rc": p.returncode, "wall_s": wall, "stdout": out, "stderr": err[-2000:]}


def scene_for(pythonpath: str) -> Path:
    """examples/classic.toml of that checkout (the baseline does not know the newer render
    keys; the mesh keys are the same)."""
    own = Path(pythonpath) / "examples" / SCENE.name
    return own if own.exists() else SCENE


def run_mesh_cli(pythonpath: str, args: list[str], tmp: Path, tag: str) -> dict:
    """Whole ``python -m qjulia mesh`` process; returns wall, peak RSS (the process's own
    ru_maxrss, printed as it exits) and the STATS JSON."""
    out = tmp / f"{tag}.stl"
    js = tmp / f"{tag}.json"
    argv = [sys.executable, "-c", "import resource, sys, qjulia\nprint('QJULIA', qjulia.__file__)\n"
            "from qjulia.cli import main\nrc = main(sys.argv[1:])\n"
            "print('MAXRSS', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\nsys.exit(rc)",
            "mesh", str(scene_for(pythonpath)), "-o", str(out), "--json", str(js), *args]
    r = run_process(argv, pythonpath)
    if r["rc"] != 0:
        raise RuntimeError(f"qjulia mesh {' '.join(args)} ({pythonpath}) failed: {r['stderr']}")
    got = [x.split(None, 1)[1] for x in r["stdout"].splitlines() if x.startswith("QJULIA ")]
    if not got or not Path(got[0]).resolve().is_relative_to(Path(pythonpath).resolve()):
        raise RuntimeError(f"the run for {pythonpath} imported qjulia from {got}")
    rss = [int(x.split()[1]) for x in r["stdout"].splitlines() if x.startswith("MAXRSS")]
    r["peak_rss_mb"] = rss[-1] / 1024 if rss else float("nan")
    r["stats"] = json.loads(js.read_text())
    r["output"] = str(out)
    return r


def base_phases(base: str, args: list[str], tmp: Path) -> dict:
    code = BASE_PHASES.format(base=base)
    r = run_process([sys.executable, "-c", code, "mesh", str(scene_for(base)), "-o", str(tmp / "bp.stl"), *args], base)
    line = [x for x in r["stdout"].splitlines() if x.startswith("PHASES ")]
    if r["rc"] != 0 or not line:
        raise RuntimeError(f"baseline phases failed: {r['stderr']}")
    return json.loads(line[-1][7:])


def med(xs):
    return statistics.median(xs)


def spread(xs):
    return f"{med(xs):.2f} s ({min(xs):.2f}-{max(xs):.2f}, n={len(xs)})"


def core(new) -> float:
    p = new["stats"]["phase_s"]
    return p["sample"] + p["extract"] + p["weld"]


def verdict(ok: bool) -> str:
    return "met" if ok else "NOT MET"


def fmt_phases(p: dict) -> str:
    keys = [k for k in ("detail", "sample", "extract", "extract+weld", "weld", "clean", "thicken", "simplify", "base",
                        "hollow", "check", "report", "colors", "write")
            if k in p]
    return ", ".join(f"{k} {p[k]:.2f}" for k in keys)


class _Lines(list):
    """The report lines, printed as they are added."""

    def append(self, line: str) -> None:
        print(line, flush=True)
        super().append(line)


def bench_cases(a) -> int:
    tmp = Path(tempfile.mkdtemp(prefix="bench_mesh_"))
    new_pp = str(ROOT)
    report: dict = {"base": a.base, "cases": {}}
    lines = _Lines()
    # warm the numba caches of both versions (and the OS file cache) untimed
    run_mesh_cli(new_pp, ["--resolution", "64", "--no-simplify"], tmp, "warm_new")
    if a.base:
        run_mesh_cli(a.base, ["--resolution", "64", "--no-simplify"], tmp, "warm_base")

    if "512raw" in a.cases:
        args = ["--resolution", "512", "--no-simplify"]
        new, base = [], []
        for i in range(a.repeats):
            new.append(run_mesh_cli(new_pp, args, tmp, f"n512_{i}"))
            if a.base:
                base.append(run_mesh_cli(a.base, args, tmp, f"b512_{i}"))
        wall = [r["wall_s"] for r in new]
        ratio_core = [r["wall_s"] / core(r) for r in new]
        case = {"new_wall_s": wall, "new_core_s": [core(r) for r in new], "whole_over_core": ratio_core,
                "new_phase_s": [r["stats"]["phase_s"] for r in new], "new_rss_mb": [r["peak_rss_mb"] for r in new],
                "faces": new[0]["stats"]["faces"]}
        lines.append(f"512 --no-simplify: new whole {spread(wall)}, core (sample+extract+weld) "
                     f"{spread(case['new_core_s'])}, peak RSS {med(case['new_rss_mb']):.0f} MB, "
                     f"{case['faces']} faces")
        lines.append(f"  new phases (median run): {fmt_phases(new[len(new) // 2]['stats']['phase_s'])}")
        lines.append(f"  target whole <= 2x core: {med(ratio_core):.2f}x (runs {min(ratio_core):.2f}-"
                     f"{max(ratio_core):.2f}) -> {verdict(med(ratio_core) <= 2.0)}")
        if base:
            bw = [r["wall_s"] for r in base]
            speed = [b / n for b, n in zip(bw, wall)]
            bp = base_phases(a.base, args, tmp)
            case.update(base_wall_s=bw, speedup=speed, base_rss_mb=[r["peak_rss_mb"] for r in base],
                        base_phase_s=bp)
            lines.append(f"  baseline whole {spread(bw)}, peak RSS {med(case['base_rss_mb']):.0f} MB; "
                         f"baseline phases: {fmt_phases(bp)}")
            lines.append(f"  target >= 3x faster than the baseline: {med(speed):.2f}x (pairs {min(speed):.2f}-"
                         f"{max(speed):.2f}) -> {verdict(med(speed) >= 3.0)}")
        report["cases"]["512raw"] = case

    if "1024raw" in a.cases:
        args = ["--resolution", "1024", "--no-simplify"]
        new = [run_mesh_cli(new_pp, args, tmp, f"n1024_{i}") for i in range(a.repeats_1024)]
        wall = [r["wall_s"] for r in new]
        rss = [r["peak_rss_mb"] for r in new]
        case = {"new_wall_s": wall, "new_rss_mb": rss, "new_phase_s": [r["stats"]["phase_s"] for r in new],
                "faces": new[0]["stats"]["faces"], "core_s": [core(r) for r in new]}
        lines.append(f"1024 --no-simplify: new whole {spread(wall)}, core {spread(case['core_s'])}, "
                     f"peak RSS {max(rss):.0f} MB, {case['faces']} faces")
        lines.append(f"  new phases: {fmt_phases(new[0]['stats']['phase_s'])}")
        if a.base:
            b = run_mesh_cli(a.base, args, tmp, "b1024")
            case.update(base_wall_s=b["wall_s"], base_rss_mb=b["peak_rss_mb"])
            lines.append(f"  baseline whole {b['wall_s']:.2f} s, peak RSS {b['peak_rss_mb']:.0f} MB "
                         f"({b['wall_s'] / med(wall):.2f}x the new time)")
        lines.append(f"  target <= 10 s whole: {med(wall):.2f} s -> {verdict(med(wall) <= 10.0)}; "
                     f"<= 1.5 GB peak RSS: {max(rss):.0f} MB -> {verdict(max(rss) <= 1536)}")
        report["cases"]["1024raw"] = case

    for key in ("1024tol",):
        if key not in a.cases:
            continue
        args = ["--resolution", "1024"]
        r = run_mesh_cli(new_pp, args, tmp, f"n{key}")
        st = r["stats"]
        tol = st.get("tolerance_mm")
        hd = st.get("hausdorff_mm")
        case = {"new_wall_s": r["wall_s"], "new_rss_mb": r["peak_rss_mb"], "phase_s": st["phase_s"],
                "faces": st["faces"], "faces_raw": st["faces_raw"], "simplify": st["simplify"],
                "tolerance_mm": tol, "hausdorff_mm": hd}
        lines.append(f"1024 default tolerance ({tol} mm): "
                     f"whole {r['wall_s']:.2f} s, peak RSS "
                     f"{r['peak_rss_mb']:.0f} MB, faces {st['faces']} of {st['faces_raw']} "
                     f"(1/{st['faces_raw'] / max(st['faces'], 1):.1f}), simplify {st['simplify']}")
        lines.append(f"  phases: {fmt_phases(st['phase_s'])}")
        vj = tmp / f"val_{key}.json"
        v = run_process([sys.executable, "-m", "qjulia", "validate", str(SCENE), r["output"], "--json", str(vj)],
                        new_pp)
        val = json.loads(vj.read_text()) if v["rc"] in (0, 1) and vj.exists() else None
        min_iou = min(x["iou"] for x in val["views"]) if val else float("nan")
        case["validation_min_iou"] = min_iou
        lines.append(f"  target <= 20 s whole: {r['wall_s']:.2f} s -> {verdict(r['wall_s'] <= 20)}; "
                     f"<= 1/5 raw faces: {st['faces'] / st['faces_raw']:.3f} -> "
                     f"{verdict(st['faces'] * 5 <= st['faces_raw'])}; Hausdorff within {tol} mm: {hd} -> "
                     f"{verdict(bool(hd) and max(hd) <= tol)}; min IoU over views {min_iou:.4f} -> "
                     f"{verdict(min_iou >= 0.99)}")
        if a.base:
            b = run_mesh_cli(a.base, args, tmp, f"b{key}")
            case.update(base_wall_s=b["wall_s"], base_rss_mb=b["peak_rss_mb"], base_faces=b["stats"]["faces"])
            lines.append(f"  baseline default at 1024: whole {b['wall_s']:.2f} s, peak RSS {b['peak_rss_mb']:.0f} MB, "
                         f"{b['stats']['faces']} faces; new/baseline: wall {r['wall_s'] / b['wall_s']:.2f}, "
                         f"peak RSS {r['peak_rss_mb'] / b['peak_rss_mb']:.2f}, faces {st['faces'] / b['stats']['faces']:.3f}")
        report["cases"][key] = case

    if "maxerr" in a.cases:
        args = ["--max-error", "0.1mm"]
        new, base, one = [], [], []
        for i in range(a.repeats):
            new.append(run_mesh_cli(new_pp, args, tmp, f"nme_{i}"))
            one.append(run_mesh_cli(new_pp, ["--target-faces", str(new[-1]["stats"]["faces"])], tmp, f"n1p_{i}"))
            if a.base:
                base.append(run_mesh_cli(a.base, args, tmp, f"bme_{i}"))
        simp = [r["stats"]["phase_s"]["simplify"] for r in new]
        onep = [r["stats"]["phase_s"]["simplify"] for r in one]
        ratio = [s / o for s, o in zip(simp, onep)]
        st = new[0]["stats"]
        case = {"new_wall_s": [r["wall_s"] for r in new], "simplify_s": simp, "one_pass_s": onep,
                "ratio": ratio, "faces": st["faces"], "faces_raw": st["faces_raw"], "simplify": st["simplify"]}
        lines.append(f"--max-error 0.1mm at resolution {st['resolution']}: whole {spread(case['new_wall_s'])}, "
                     f"simplify phase {spread(simp)}, one pass {spread(onep)}; faces {st['faces']} of "
                     f"{st['faces_raw']}, measured Hausdorff {st.get('hausdorff_mm')} mm, "
                     f"passes {st['simplify'].get('passes')}")
        if base:
            bw = [r["wall_s"] for r in base]
            case.update(base_wall_s=bw, base_faces=base[0]["stats"]["faces"])
            lines.append(f"  baseline whole {spread(bw)} ({base[0]['stats']['faces']} faces): "
                         f"{med(bw) / med(case['new_wall_s']):.2f}x the new time")
        lines.append(f"  target simplify <= 2x one pass: {med(ratio):.2f}x (runs {min(ratio):.2f}-{max(ratio):.2f})"
                     f" -> {verdict(med(ratio) <= 2.0)}")
        report["cases"]["maxerr"] = case

    report["lines"] = lines
    Path(a.out).write_text(json.dumps(report, indent=2, default=str) + "\n")
    shutil.rmtree(tmp, ignore_errors=True)
    return 0


def bench_core(a) -> int:
    import numpy as np
    rows = []
    for n in a.sizes:
        s = core_child(n, "sparse")
        d = core_child(n, "dense") if n <= a.dense_up_to else None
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
    Path(a.out).write_text(json.dumps({"rows": rows, "growth_exponent": slope}, indent=2) + "\n")
    return 0


def core_child(n: int, mode: str) -> dict:
    code = CORE_CHILD.format(root=str(ROOT))
    out = subprocess.run([sys.executable, "-c", code, str(n), mode], check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", default="/tmp/qj_base", help="baseline checkout (PYTHONPATH); '' for none")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--repeats-1024", type=int, default=1)
    ap.add_argument("--cases", nargs="+", default=["512raw", "1024raw", "1024tol", "maxerr"],
                    choices=["512raw", "1024raw", "1024tol", "maxerr"])
    ap.add_argument("--core", action="store_true", help="the sampling + marching cubes benchmark instead")
    ap.add_argument("--sizes", type=int, nargs="+", default=[256, 512, 1024])
    ap.add_argument("--dense-up-to", type=int, default=512)
    ap.add_argument("--out", default="bench_mesh.json")
    a = ap.parse_args(argv)
    if a.base and not Path(a.base, "qjulia").is_dir():
        ap.error(f"--base {a.base}: no qjulia checkout there")
    return bench_core(a) if a.core else bench_cases(a)


if __name__ == "__main__":
    sys.exit(main())
