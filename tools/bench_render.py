"""Render benchmarks: the packet kernels against the previous (scalar) kernels and the first
version (73e806b), as ratios measured in one run.

    python tools/bench_render.py [--size 1024] [--repeats 3] [--numpy-size 256] [--base /tmp/qj_base]
                                 [--kernel packet|scalar] [--vector-width auto|256] [--skip NAME ...]
                                 [--out bench_render.json]

Every repeat runs the contenders back to back (this process: packet and scalar
kernels; a subprocess of --base for 73e806b, timed inside after its own warm-up),
so each ratio is taken under the same machine load; the median and the range over
the repeats are printed. Compile time is never in a figure: the kernels are loaded
(or compiled) before the first timing.

* ``primary``: rays at --size^2, c = (-0.2, 0.8, 0, 0), 128 iterations, bailout 4,
  eps = 0.001 (fixed), camera (0, -3.2, 0.6) looking at 0, fov 40. Julia iterations/s,
  and the packet results against the scalar kernel's (hit mask, steps, iterations,
  depth) and 73e806b's (hit mask).
* ``shaded``: classic.toml (73e806b's, see ``whole``) with that fractal at --size^2, ssaa 1,
  soft shadows, in this process (render()'s own elapsed_s: trace + normals + shadows + shading).
* ``numpy``: the numpy twin against the packet kernel on the same rays (--numpy-size^2).
* ``whole``: the whole render as a user runs it, ``qjulia render classic.toml -o x.png --json
  x.json --size S x S --ssaa 1 --iterations 128 --bailout 4 --epsilon 0.001`` (73e806b's
  examples/classic.toml, which both versions read: its camera distance is fixed), as a
  process, against 73e806b's CLI, pair by pair: --size^2 without shadows and (--size/2)^2
  with soft shadows; the render's own elapsed_s and the process's wall time, and the hit
  masks of the two (their --buffers, from one more run each).
* ``startup``: the same command at 128^2 without shadows (warm numba cache): the process's
  wall time minus the render's elapsed_s, against 73e806b's.
* ``asm``: the vector width of the primary-ray kernel, from its assembly (compiled in a
  subprocess with an empty numba cache, since numba does not disassemble cached code).

--kernel scalar makes the scalar kernels the subject of the throughput figures (the
previous kernel). --vector-width auto asks numba for 512-bit vectors on AVX-512 hosts,
as the qjulia command does (qjulia.fractal.simd); 256 keeps numba's default.
Each target of the packet-kernel issue prints as met / NOT MET with its numbers.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

JULIA_KW = dict(c=(-0.2, 0.8, 0.0, 0.0), iterations=128, bailout=4.0)
EYE = (0.0, -3.2, 0.6)
SECTIONS = ("primary", "shaded", "numpy", "whole", "startup", "asm")
#: the issue's render settings on the command line (both versions take them)
CLI_ARGS = ("--ssaa", "1", "--iterations", "128", "--bailout", "4", "--epsilon", "0.001")
CLI_MAIN = "import sys; from qjulia.cli import main; sys.exit(main())"

# the same measurements in a subprocess of another checkout (73e806b's layout: qjulia.camera,
# qjulia.trace, qjulia.renderer); prints one JSON line
BASE_CHILD = r"""
import dataclasses, json, sys, time
import numpy as np
what, size, npz = sys.argv[1], int(sys.argv[2]), sys.argv[3]
from qjulia.scene import Julia, Scene
from qjulia.renderer import render, warm_up
warm_up()
J = Julia(c=(-0.2, 0.8, 0.0, 0.0), iterations=128, bailout=4.0)
if what == "primary":
    from qjulia.camera import PinholeCamera
    from qjulia.trace import pack_julia, trace_dirs, trace_params
    cam = PinholeCamera.look_at((0.0, -3.2, 0.6), (0, 0, 0), (0, 0, 1), 40.0, size, size)
    P, T = pack_julia(J), trace_params(J, 0.001, 0.0, 1.0, 0.0, 512)
    dirs = cam.rays().reshape(-1, 3)
    trace_dirs(cam.position, dirs[:256], P, T)
    t0 = time.perf_counter()
    t, st, steps, it = trace_dirs(cam.position, dirs, P, T)
    dt = time.perf_counter() - t0
    np.savez(npz, t=t, status=st)
    print(json.dumps({"seconds": dt, "julia_iterations": int(it.sum())}))
else:
    sc = Scene.from_toml(sys.argv[4])
    sc = dataclasses.replace(sc, julia=dataclasses.replace(sc.julia, c=J.c, iterations=J.iterations,
                                                           bailout=J.bailout),
                             render=dataclasses.replace(sc.render, width=size, height=size, ssaa=1,
                                                        shadows="soft"))
    render(dataclasses.replace(sc, render=dataclasses.replace(sc.render, width=16, height=16)))
    print(json.dumps({"seconds": render(sc).stats["elapsed_s"]}))
"""

ASM_CHILD = r"""
import json, re, sys
sys.path.insert(0, sys.argv[1])
from qjulia.fractal import packets
packets.ensure_compiled(("trace",))
d = packets._TRACE
asm = d.inspect_asm(d.signatures[0])
lines = [l for l in asm.splitlines() if l.startswith("\t") and not l.startswith("\t.")]
count = lambda pat: sum(1 for l in lines if re.search(pat, l))
print(json.dumps({"zmm": count(r"%zmm"), "ymm": count(r"%ymm") , "packed_double": count(r"\tv\w+pd\s"),
                  "scalar_double": count(r"\tv\w+sd\s"), "instructions": len(lines)}))
"""


def spread(xs) -> dict:
    """median and range of a list of figures."""
    return {"median": statistics.median(xs), "min": min(xs), "max": max(xs), "all": list(xs)}


def fmt(s: dict, unit: str = "x", digits: int = 2) -> str:
    return f"{s['median']:.{digits}f}{unit} [{s['min']:.{digits}f}..{s['max']:.{digits}f}]"


def target(name: str, ok: bool, text: str) -> dict:
    print(f"  {'met    ' if ok else 'NOT MET'}  {name}: {text}")
    return {"target": name, "met": bool(ok), "figures": text}


def child_json(cmd, env) -> dict:
    """Run a child that prints one JSON line last; its cwd is empty, so `python -c` imports
    qjulia from the child's PYTHONPATH only."""
    with tempfile.TemporaryDirectory(prefix="qj_child_") as cwd:
        out = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=cwd)
    if out.returncode:
        raise RuntimeError(f"benchmark child failed ({out.returncode}):\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def base_env(base: str, env0: dict) -> dict:
    env = dict(env0)
    env["PYTHONPATH"] = base
    return env


def primary_setup(size: int):
    from qjulia.fractal.params import pack_julia, trace_params
    from qjulia.march.camera import PinholeCamera
    from qjulia.scene import Julia
    j = Julia(**JULIA_KW)
    cam = PinholeCamera.look_at(EYE, (0, 0, 0), (0, 0, 1), 40.0, size, size)
    return cam.position, cam.rays().reshape(-1, 3), pack_julia(j), trace_params(j, 0.001, 0.0, 1.0, 0.0, 512)


def timed_trace(backend, eye, dirs, P, T):
    from qjulia.march.tracer import trace_dirs
    t0 = time.perf_counter()
    res = trace_dirs(eye, dirs, P, T, backend=backend)
    return time.perf_counter() - t0, res


def bench_primary(a, env0) -> dict:
    import numpy as np
    eye, dirs, P, T = primary_setup(a.size)
    subject = "numba" if a.kernel == "packet" else "scalar"
    for b in ("numba", "scalar"):
        timed_trace(b, eye, dirs[:4096], P, T)
    rows = []
    npz = Path(tempfile.mkdtemp(prefix="qj_bench_")) / "base.npz"
    for _ in range(a.repeats):
        tp, rp = timed_trace("numba", eye, dirs, P, T)
        ts, rs = timed_trace("scalar", eye, dirs, P, T)
        row = {"packet_s": tp, "scalar_s": ts}
        if a.base:
            row["base_s"] = child_json([sys.executable, "-c", BASE_CHILD, "primary", str(a.size), str(npz)],
                                       base_env(a.base, env0))["seconds"]
        rows.append(row)
    iters = int(rp[3].sum())
    hit_p, hit_s = rp[1] != 0, rs[1] != 0
    both = hit_p & hit_s
    rel = float(np.max(np.abs(rp[0][both] - rs[0][both]) / rs[0][both])) if both.any() else 0.0
    out = {
        "size": a.size, "julia_iterations": iters, "de_evals": int(rp[2].sum()), "rays": int(dirs.shape[0]),
        "hit_fraction": float(hit_p.mean()),
        "packet_over_scalar": spread([r["scalar_s"] / r["packet_s"] for r in rows]),
        "subject_julia_iterations_per_s": spread([iters / r[("packet_s" if subject == "numba" else "scalar_s")]
                                                  for r in rows]),
        "hit_mask_changed_px": int((hit_p != hit_s).sum()),
        "steps_identical": bool(np.array_equal(rp[2], rs[2])),
        "iterations_identical": bool(np.array_equal(rp[3], rs[3])),
        "status_identical": bool(np.array_equal(rp[1], rs[1])),
        "max_rel_depth_diff": rel, "rows": rows,
    }
    if a.base:
        b = np.load(npz)
        out["packet_over_base"] = spread([r["base_s"] / r["packet_s"] for r in rows])
        out["hit_mask_changed_px_vs_base"] = int(((b["status"] != 0) != hit_p).sum())
    return out


def shaded_scene(size: int, path):
    import dataclasses
    from qjulia.scene import Scene
    sc = Scene.from_toml(path)
    jl = dataclasses.replace(sc.julia, **JULIA_KW)
    rs = dataclasses.replace(sc.render, width=size, height=size, ssaa=1, shadows="soft")
    return dataclasses.replace(sc, julia=jl, render=rs)


def kernel_timer():
    """Patch the tracer's kernel entry points (rays, point values, normals, shadows) to add
    their time to a counter; returns (counter, undo)."""
    from qjulia.march import tracer
    from qjulia.rendering import pipeline
    spent = [0.0]
    saved = [(m, n, getattr(m, n)) for m, n in ((tracer, "trace_dirs"), (tracer, "point_values"),
                                                (tracer, "surface_normals"), (pipeline, "hit_shadow_visibility"))]

    def timed(fn):
        def run(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                spent[0] += time.perf_counter() - t0
        return run

    for m, n, fn in saved:
        setattr(m, n, timed(fn))

    def undo():
        for m, n, fn in saved:
            setattr(m, n, fn)
    return spent, undo


def bench_shaded(a, env0) -> dict:
    import dataclasses
    import numpy as np
    from qjulia.rendering.pipeline import render
    sc = shaded_scene(a.size, cli_scene(a))
    small = dataclasses.replace(sc, render=dataclasses.replace(sc.render, width=16, height=16))
    for b in ("numba", "scalar"):
        render(small, backend=b)
    rows = []
    spent, undo = kernel_timer()
    for _ in range(a.repeats):
        spent[0] = 0.0
        rp = render(sc, backend="numba")
        kp = spent[0]
        spent[0] = 0.0
        rs = render(sc, backend="scalar")
        row = {"packet_s": rp.stats["elapsed_s"], "scalar_s": rs.stats["elapsed_s"], "packet_kernels_s": kp,
               "scalar_kernels_s": spent[0]}
        if a.base:
            row["base_s"] = child_json([sys.executable, "-c", BASE_CHILD, "shaded", str(a.size), "-",
                                        cli_scene(a)], base_env(a.base, env0))["seconds"]
        rows.append(row)
    undo()
    out = {"size": a.size, "packet_over_scalar": spread([r["scalar_s"] / r["packet_s"] for r in rows]),
           "kernels_packet_over_scalar": spread([r["scalar_kernels_s"] / r["packet_kernels_s"] for r in rows]),
           "kernel_share_packet": spread([r["packet_kernels_s"] / r["packet_s"] for r in rows]),
           "image_max_abs_diff": float(np.abs(rp.image - rs.image).max()), "rows": rows}
    if a.base:
        out["packet_over_base"] = spread([r["base_s"] / r["packet_s"] for r in rows])
    return out


def bench_numpy(a) -> dict:
    import numpy as np
    eye, dirs, P, T = primary_setup(a.numpy_size)
    timed_trace("numba", eye, dirs[:256], P, T)
    rows = []
    for _ in range(a.repeats):
        tn, rn = timed_trace("numpy", eye, dirs, P, T)
        tp, rp = timed_trace("numba", eye, dirs, P, T)
        rows.append(tn / tp)
    return {"size": a.numpy_size, "packet_over_numpy": spread(rows),
            "same_hit_mask": bool(np.array_equal(rn[1] != 0, rp[1] != 0)),
            "same_steps": bool(np.array_equal(rn[2], rp[2]))}


def cli_scene(a) -> str:
    """The scene file of the whole-process figures: 73e806b's classic.toml (a fixed camera
    distance, which both versions read), or ours without a base checkout."""
    base = Path(a.base, "examples", "classic.toml") if a.base else None
    return str(base if base is not None and base.exists() else ROOT / "examples" / "classic.toml")


def cli_render(pythonpath: str, env0: dict, scene: str, size: int, extra=(), buffers: str | None = None) -> dict:
    """One ``qjulia render`` process of the checkout at pythonpath: its wall and CPU seconds,
    the render's own elapsed_s, and their difference (start-up, set-up, PNG write)."""
    tmp = Path(tempfile.mkdtemp(prefix="qj_cli_"))
    png, js = tmp / "x.png", tmp / "x.json"
    cmd = [sys.executable, "-c", CLI_MAIN, "render", scene, "-o", str(png), "--json", str(js),
           "--size", f"{size}x{size}", *CLI_ARGS, *extra] + (["--buffers", buffers] if buffers else [])
    env = dict(env0)
    env["PYTHONPATH"] = pythonpath
    before = os.times()
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, env=env, cwd=tmp, capture_output=True)
    wall = time.perf_counter() - t0
    after = os.times()
    e = json.loads(js.read_text())["elapsed_s"]
    cpu = after.children_user - before.children_user + after.children_system - before.children_system
    return {"wall_s": wall, "elapsed_s": e, "overhead_s": wall - e, "cpu_s": cpu}


def bench_whole(a, env0) -> dict:
    """The whole render, without shadows at --size^2 and with soft shadows at (--size / 2)^2,
    as processes of this checkout and of --base in turn (see the module docs)."""
    import numpy as np
    scene = cli_scene(a)
    out = {"scene": scene}
    for name, size, extra in (("none", a.size, ("--shadows", "none")), ("soft", a.size // 2, ("--shadows", "soft"))):
        tmp = Path(tempfile.mkdtemp(prefix="qj_whole_"))
        cli_render(str(ROOT), env0, scene, size, extra, buffers=str(tmp / "new.npz"))   # warm, and the masks
        if a.base:
            cli_render(a.base, env0, scene, size, extra, buffers=str(tmp / "base.npz"))
        rows = []
        for _ in range(a.repeats):
            row = {"new": cli_render(str(ROOT), env0, scene, size, extra)}
            if a.base:
                row["base"] = cli_render(a.base, env0, scene, size, extra)
            rows.append(row)
        r = {"size": size, "shadows": extra[1], "rows": rows,
             "new_elapsed_s": spread([x["new"]["elapsed_s"] for x in rows]),
             "new_wall_s": spread([x["new"]["wall_s"] for x in rows])}
        if a.base:
            mn, mb = np.load(tmp / "new.npz")["mask"], np.load(tmp / "base.npz")["mask"]
            r.update(base_elapsed_s=spread([x["base"]["elapsed_s"] for x in rows]),
                     base_wall_s=spread([x["base"]["wall_s"] for x in rows]),
                     elapsed_base_over_new=spread([x["base"]["elapsed_s"] / x["new"]["elapsed_s"] for x in rows]),
                     wall_base_over_new=spread([x["base"]["wall_s"] / x["new"]["wall_s"] for x in rows]),
                     cpu_base_over_new=spread([x["base"]["cpu_s"] / x["new"]["cpu_s"] for x in rows]),
                     hit_mask_changed_px=int((mn != mb).sum()), hit_fraction=float(mn.mean()))
        out[name] = r
    return out


def bench_startup(a, env0) -> dict:
    scene = cli_scene(a)
    extra = ("--shadows", "none")
    cli_render(str(ROOT), env0, scene, 128, extra)       # warm the numba cache (the command's own vector width)
    if a.base:
        cli_render(a.base, env0, scene, 128, extra)
    rows = []
    for _ in range(a.repeats):
        w = cli_render(str(ROOT), env0, scene, 128, extra)
        row = {"new_wall_s": w["wall_s"], "new_render_s": w["elapsed_s"], "new_overhead_s": w["overhead_s"],
               "new_cpu_s": w["cpu_s"]}
        if a.base:
            w = cli_render(a.base, env0, scene, 128, extra)
            row.update(base_wall_s=w["wall_s"], base_render_s=w["elapsed_s"], base_overhead_s=w["overhead_s"],
                       base_cpu_s=w["cpu_s"])
        rows.append(row)
    out = {"new_overhead_s": spread([r["new_overhead_s"] for r in rows]), "rows": rows}
    if a.base:
        out["base_overhead_s"] = spread([r["base_overhead_s"] for r in rows])
        out["overhead_new_over_base"] = spread([r["new_overhead_s"] / r["base_overhead_s"] for r in rows])
        out["cpu_new_over_base"] = spread([r["new_cpu_s"] / r["base_cpu_s"] for r in rows])
    return out


def bench_asm() -> dict:
    env = dict(os.environ)
    env["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(prefix="qj_asm_")
    r = child_json([sys.executable, "-c", ASM_CHILD, str(ROOT)], env)
    r["vector_width_bits"] = 512 if r["zmm"] > r["ymm"] else (256 if r["ymm"] else 128)
    return r


def report(res: dict) -> list:
    """Print the issue's render targets as met / NOT MET; returns them."""
    out = []
    print("\ntargets (render):")
    p = res.get("primary")
    if p:
        r = p["packet_over_scalar"]
        out.append(target(f"primary rays {p['size']}^2 >= 5x the previous (scalar) kernel", r["median"] >= 5,
                          fmt(r) + (f"; vs 73e806b {fmt(p['packet_over_base'])}" if "packet_over_base" in p else "")))
        it = p["subject_julia_iterations_per_s"]
        out.append(target("primary >= 1 G Julia iterations/s (quiet machine: the best repeat)", it["max"] >= 1e9,
                          f"best {it['max'] / 1e9:.2f} G/s, median {it['median'] / 1e9:.2f} "
                          f"[{it['min'] / 1e9:.2f}..{it['max'] / 1e9:.2f}]"))
        same = p["hit_mask_changed_px"] == 0 and p["steps_identical"] and p["iterations_identical"] \
            and p["max_rel_depth_diff"] <= 1e-12
        out.append(target("same hit mask, identical steps/iterations, depth within 1e-12", same,
                          f"{p['hit_mask_changed_px']} px changed, steps identical {p['steps_identical']}, "
                          f"iterations identical {p['iterations_identical']}, max rel depth "
                          f"{p['max_rel_depth_diff']:.1e}"
                          + (f"; vs 73e806b {p['hit_mask_changed_px_vs_base']} px" if "packet_over_base" in p else "")))
    s = res.get("shaded")
    if s:
        r = s["packet_over_scalar"]
        out.append(target(f"shaded render, soft shadows, {s['size']}^2 >= 4x the previous kernel", r["median"] >= 4,
                          fmt(r) + (f"; vs 73e806b {fmt(s['packet_over_base'])}" if "packet_over_base" in s else "")
                          + f"; its kernels (rays, values, normals, shadows) {fmt(s['kernels_packet_over_scalar'])}, "
                          f"{100 * s['kernel_share_packet']['median']:.0f}% of the packet render"))
    n = res.get("numpy")
    if n:
        out.append(target(f"numba packet vs numpy twin ({n['size']}^2, same rays) > 50x",
                          n["packet_over_numpy"]["median"] > 50, fmt(n["packet_over_numpy"], digits=0)
                          + f", same hit mask {n['same_hit_mask']}, same steps {n['same_steps']}"))
    w = res.get("whole")
    for key, want in (("none", 5.0), ("soft", 4.0)):
        r = (w or {}).get(key)
        if r and "elapsed_base_over_new" in r:
            e, pw = r["elapsed_base_over_new"], r["wall_base_over_new"]
            out.append(target(f"whole render {r['size']}^2, shadows {r['shadows']}: >= {want:g}x 73e806b (elapsed_s)",
                              e["median"] >= want,
                              f"{fmt(e)} (new {fmt(r['new_elapsed_s'], ' s')}, 73e806b {fmt(r['base_elapsed_s'], ' s')}); "
                              f"whole process {fmt(pw)} (new {fmt(r['new_wall_s'], ' s')}, 73e806b "
                              f"{fmt(r['base_wall_s'], ' s')}); CPU-s {fmt(r['cpu_base_over_new'])}"))
            out.append(target(f"same hit mask as 73e806b ({r['size']}^2, shadows {r['shadows']})",
                              r["hit_mask_changed_px"] == 0,
                              f"{r['hit_mask_changed_px']} px changed, hit {100 * r['hit_fraction']:.1f}%"))
    u = res.get("startup")
    if u:
        o = u["new_overhead_s"]
        ok = "overhead_new_over_base" in u and u["overhead_new_over_base"]["median"] <= 0.7
        out.append(target("start-up (process wall - render elapsed_s, 128^2) <= 0.7x 73e806b",
                          ok, fmt(o, " s") + (f"; 73e806b {fmt(u['base_overhead_s'], ' s')}; new/base "
                                              f"{fmt(u['overhead_new_over_base'])}; whole-process CPU-s new/base "
                                              f"{fmt(u['cpu_new_over_base'])}" if "base_overhead_s" in u else "")))
    m = res.get("asm")
    if m:
        print(f"  primary-ray kernel assembly: {m['zmm']} instructions on zmm, {m['ymm']} on ymm, "
              f"{m['packed_double']} packed-double and {m['scalar_double']} scalar-double ops of "
              f"{m['instructions']}: {m['vector_width_bits']}-bit vectors")
    return out


def parse(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--numpy-size", type=int, default=256)
    ap.add_argument("--base", default="/tmp/qj_base", help="checkout of 73e806b ('' to skip)")
    ap.add_argument("--kernel", choices=("packet", "scalar"), default="packet")
    ap.add_argument("--vector-width", choices=("auto", "256"), default="auto")
    ap.add_argument("--skip", nargs="*", default=[], choices=SECTIONS)
    ap.add_argument("--out", default="bench_render.json")
    a = ap.parse_args(argv)
    if a.base and not Path(a.base, "qjulia").is_dir():
        print(f"--base {a.base}: not a qjulia checkout; skipping the 73e806b comparisons", file=sys.stderr)
        a.base = ""
    return a


def setup(a) -> dict:
    """Choose the vector width (before numba is imported) and load the kernels; returns the
    environment the children of other checkouts get (without our numba setting)."""
    env0 = dict(os.environ)
    if a.vector_width == "auto":
        from qjulia.fractal.simd import prefer_512_bit
        prefer_512_bit()
    from qjulia.march.tracer import warm_up
    warm_up("numba")
    warm_up("scalar")
    return env0


def run_all(a, env0) -> dict:
    res = {"vector_width": a.vector_width, "numba_cpu_features_set": "NUMBA_CPU_FEATURES" in os.environ,
           "kernel": a.kernel, "repeats": a.repeats}
    steps = [("primary", lambda: bench_primary(a, env0)), ("shaded", lambda: bench_shaded(a, env0)),
             ("numpy", lambda: bench_numpy(a)), ("whole", lambda: bench_whole(a, env0)),
             ("startup", lambda: bench_startup(a, env0)),
             ("asm", bench_asm)]
    for name, fn in steps:
        if name in a.skip:
            continue
        t0 = time.perf_counter()
        res[name] = fn()
        print(f"[{name}: {time.perf_counter() - t0:.0f} s]", file=sys.stderr)
    return res


def main(argv=None) -> int:
    a = parse(argv)
    env0 = setup(a)
    res = run_all(a, env0)
    res["targets"] = report(res)
    Path(a.out).write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
