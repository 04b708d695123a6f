"""Compile cost of each numba kernel, as a fresh install pays it.

    python tools/bench_compile.py                 # every packet kernel
    python tools/bench_compile.py --kinds trace   # some
    python tools/bench_compile.py --commands      # also the first CLI commands on one fresh cache
    python tools/bench_compile.py --mesh          # only the first mesh, kernel by kernel, and warm
    python tools/bench_compile.py --mesh --own --trees . ../other --repeat 2   # two trees side by side

Each kernel is compiled in a fresh process with a fresh, empty NUMBA_CACHE_DIR (so nothing
is loaded from a cache), and the figure is that process's CPU seconds (user + system) minus
the CPU seconds of the same process that only imports qjulia and sets numba up. Then the
same process runs again on the now warm cache: the load cost. CPU seconds, not wall
seconds, because the host is shared; the wall time is printed beside them.

With --commands, the commands a new user runs first (render classic, render crane, render
a dust c, mesh classic) run in turn on one fresh cache, each as a whole process, and their
CPU seconds are printed: what compiles on the user's path, and whether a second scene
compiles again.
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

CHILD = r"""
import json, os, resource, sys, time
sys.path.insert(0, sys.argv[1])
from qjulia.fractal.simd import prefer_512_bit
prefer_512_bit()
from qjulia.fractal import packets
from qjulia.rendering import kernels   # registers the shading kernel ("shade")
packets._numba_ready()
kind = sys.argv[2]
t0 = time.perf_counter()
if kind != "-":
    packets._prime(kind)
ru = resource.getrusage(resource.RUSAGE_SELF)
print(json.dumps({"cpu": ru.ru_utime + ru.ru_stime, "wall": time.perf_counter() - t0}))
"""


KERNELS_OF = r"""
import collections, json, resource, sys, time
from numba.core import event
stack, rec, own, sigs = [], collections.defaultdict(float), collections.defaultdict(float), collections.defaultdict(list)


class Listener(event.Listener):   # rec: top-level compiles, callees included; own: each compile less its callees'
    def on_start(self, ev):
        d = ev.data or {}
        fn = getattr(d.get("dispatcher"), "py_func", None)
        name = getattr(fn, "__module__", "?") + "." + getattr(fn, "__qualname__", "?")
        sigs[name].append(", ".join(str(a) for a in d.get("args", ())))
        stack.append([name, time.thread_time(), 0.0])

    def on_end(self, ev):
        name, t0, inner = stack.pop()
        dt = time.thread_time() - t0
        own[name] += dt - inner
        if stack:
            stack[-1][2] += dt
        else:
            rec[name] += dt


event.register("numba:compile", Listener())
sys.argv = ["qjulia", *sys.argv[1:]]
from qjulia.cli.main import main   # what `python -m qjulia` runs, less its exit (which skips this process's teardown)
rc = main()
if rc:
    raise SystemExit(rc)
ru = resource.getrusage(resource.RUSAGE_SELF)
print(json.dumps({"cpu": ru.ru_utime + ru.ru_stime, "kernels": rec, "own": own, "sigs": sigs}))
"""


def kernels_of(cache: str, argv: list[str], cwd: str, root: Path = ROOT) -> dict:
    """{"cpu": the whole process's CPU seconds, "kernels": {name: CPU seconds of its compile
    in the calling thread, callees included}, "own": {name: CPU seconds of its compiles less
    those of the callees they compiled}, "sigs": {name: [argument types of each compile]}} of
    one qjulia command of the tree root on the cache."""
    env = {**os.environ, "NUMBA_CACHE_DIR": cache, "PYTHONPATH": str(root)}
    p = subprocess.run([sys.executable, "-c", KERNELS_OF, *argv, "--quiet"], env=env, cwd=cwd,
                       capture_output=True, text=True, timeout=3600)
    if p.returncode:
        raise SystemExit(f"{' '.join(argv)}: failed:\n{p.stderr[-2000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def child(cache: str, kind: str) -> dict:
    env = {**os.environ, "NUMBA_CACHE_DIR": cache}
    p = subprocess.run([sys.executable, "-c", CHILD, str(ROOT), kind], env=env,
                       capture_output=True, text=True, timeout=1800)
    if p.returncode:
        raise SystemExit(f"{kind}: child failed:\n{p.stderr[-2000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def command_cpu(cache: str, argv: list[str], cwd: str) -> tuple[float, float]:
    """(CPU seconds, wall seconds) of one whole qjulia process."""
    env = {**os.environ, "NUMBA_CACHE_DIR": cache, "PYTHONPATH": str(ROOT)}
    t0 = time.perf_counter()
    before = os.times()
    p = subprocess.run([sys.executable, "-m", "qjulia", *argv, "--quiet"], env=env, cwd=cwd,
                       capture_output=True, text=True, timeout=3600)
    after = os.times()
    if p.returncode:
        raise SystemExit(f"{' '.join(argv)}: failed:\n{p.stderr[-2000:]}")
    return (after.children_user - before.children_user + after.children_system - before.children_system,
            time.perf_counter() - t0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    from qjulia.fractal.packets import KERNELS
    kinds = list(KERNELS) + ["shade"]      # the packet kernels and the shading kernel (qjulia.rendering.kernels)
    ap.add_argument("--kinds", nargs="+", default=kinds, choices=kinds)
    ap.add_argument("--commands", action="store_true", help="also time the first CLI commands on one fresh cache")
    ap.add_argument("--mesh", action="store_true",
                    help="only: the first `qjulia mesh` (classic, resolution 64, and --resolution N) on a fresh cache, "
                         "per kernel, then the same commands warm")
    ap.add_argument("--resolution", type=int, default=64, help="with --mesh: the resolution (default 64)")
    ap.add_argument("--trees", nargs="+", type=Path, default=[ROOT],
                    help="with --mesh: the source trees to compare (default this one), run in turn")
    ap.add_argument("--repeat", type=int, default=1, help="with --mesh: runs per tree (default 1)")
    ap.add_argument("--render-first", action="store_true", help="with --mesh: render the scene on the fresh cache first")
    ap.add_argument("--own", action="store_true",
                    help="with --mesh: also each kernel's own compile time and the kernels compiled twice")
    a = ap.parse_args(argv)
    if a.repeat < 1:
        ap.error(f"--repeat: at least 1, got {a.repeat}")
    for t in a.trees:   # (a tree without the package would import the installed one, silently)
        if not (t / "qjulia" / "__init__.py").is_file():
            ap.error(f"--trees: {t} has no qjulia/__init__.py")
    if a.mesh:
        return mesh_kernels(a.resolution, [t.resolve() for t in a.trees], a.repeat, a.render_first, a.own)
    with tempfile.TemporaryDirectory() as base:
        b = child(os.path.join(base, "base"), "-")
        print(f"import + numba setup: {b['cpu']:.2f} CPU-s (subtracted below)")
        print("| kernel | compile CPU-s | compile wall s | cached load CPU-s |")
        print("|---|---|---|---|")
        total = 0.0
        for k in a.kinds:
            d = os.path.join(base, k)
            cold = child(d, k)
            warm = child(d, k)
            total += cold["cpu"] - b["cpu"]
            print(f"| {k} | {cold['cpu'] - b['cpu']:.1f} | {cold['wall']:.1f} | "
                  f"{max(warm['cpu'] - b['cpu'], 0.0):.2f} |", flush=True)
        print(f"\nall of them: {total:.1f} CPU-s")
        if a.commands:
            ex = ROOT / "examples"
            cache = os.path.join(base, "commands")
            work = os.path.join(base, "work")
            os.mkdir(work)
            print("\n| command (one fresh cache, in this order) | CPU-s | wall s |")
            print("|---|---|---|")
            for argv in (["render", str(ex / "classic.toml"), "-o", "a.png", "--size", "128x128"],
                         ["render", str(ex / "classic.toml"), "-o", "a.png", "--size", "128x128"],
                         ["render", str(ex / "crane.toml"), "-o", "b.png", "--size", "128x128"],
                         ["render", str(ex / "dust.toml"), "-o", "c.png", "--size", "128x128"],
                         ["mesh", str(ex / "classic.toml"), "-o", "a.stl", "--resolution", "64"],
                         ["mesh", str(ex / "classic.toml"), "-o", "a.stl", "--resolution", "64"],
                         ["mesh", str(ex / "crane.toml"), "-o", "b.stl", "--resolution", "64"]):
                cpu, wall = command_cpu(cache, argv, work)
                print(f"| `qjulia {' '.join(Path(x).name if '/' in x else x for x in argv)}` | {cpu:.1f} | "
                      f"{wall:.1f} |", flush=True)
    return 0


def mesh_kernels(resolution: int, trees: list[Path], repeat: int = 1, render_first: bool = False,
                 own: bool = False) -> int:
    """The first mesh on a fresh cache: its CPU seconds, each kernel's compile CPU seconds,
    and the same command again on the warm cache (what the compile added). With several
    trees, each repeat runs them in turn (A B A B ...: a loaded host's drift hits all alike)
    and the tables have a column per tree (medians over the repeats). render_first: a
    render of the same scene runs on the fresh cache first (what a user who rendered first
    pays for the mesh). own: also each kernel's compile less its callees' (where inside a
    kernel the time goes) and the kernels compiled for more than one signature."""
    runs: dict[Path, list[tuple[dict, dict]]] = {t: [] for t in trees}
    for _ in range(repeat):
        for t in trees:
            argv = ["mesh", str(t / "examples" / "classic.toml"), "-o", "a.stl", "--resolution", str(resolution)]
            with tempfile.TemporaryDirectory() as base:
                cache = os.path.join(base, "cache")
                if render_first:
                    kernels_of(cache, ["render", str(t / "examples" / "classic.toml"), "-o", "a.png",
                                       "--size", "128x128"], base, t)
                cold = kernels_of(cache, argv, base, t)
                warm = kernels_of(cache, argv, base, t)
            runs[t].append((cold, warm))
    med = statistics.median
    first = "a render of classic.toml, then " if render_first else ""
    print(f"{first}`qjulia mesh classic.toml --resolution {resolution}` on a fresh NUMBA_CACHE_DIR, "
          f"{repeat} run(s) per tree (CPU-s; min / median / max over the runs)\n")
    print("| tree | first | warm | first over warm | kernels compiled |\n|---|---|---|---|---|")
    for t in trees:
        over = [c["cpu"] - w["cpu"] for c, w in runs[t]]
        print(f"| {t} | {med(c['cpu'] for c, _ in runs[t]):.1f} | {med(w['cpu'] for _, w in runs[t]):.1f} | "
              f"**{min(over):.1f} / {med(over):.1f} / {max(over):.1f}** | "
              f"{med(sum(c['kernels'].values()) for c, _ in runs[t]):.1f} |")
    for key, title in (("kernels", "kernel (top-level compile, callees included)"),
                       ("own", "kernel (its compiles less its callees')"))[:2 if own else 1]:
        names = {k for t in trees for c, _ in runs[t] for k in c[key]}
        col = {t: {k: med(c[key].get(k, 0.0) for c, _ in runs[t]) for k in names} for t in trees}
        rows = sorted(names, key=lambda k: -max(col[t][k] for t in trees))
        print(f"\n| {title} | " + " | ".join(t.name for t in trees) + " |\n|---|" + "---|" * len(trees))
        for k in rows:
            if max(col[t][k] for t in trees) >= 0.05:
                print(f"| {k} | " + " | ".join(f"{col[t][k]:.2f}" for t in trees) + " |")
    for t in trees:
        cold, warm = runs[t][0]
        if own:
            multi = {k: v for k, v in cold["sigs"].items() if len(v) > 1}
            print(f"\n{t.name}: kernels compiled for more than one signature: " + (", ".join(
                f"{k} ({len(v)}: " + " | ".join(f"({a})" for a in v) + ")" for k, v in sorted(multi.items())) or "none"))
        if warm["kernels"]:
            print(f"\n{t.name}: the warm run still compiled: " + ", ".join(
                f"{k} ({' | '.join(warm['sigs'].get(k, []))})" if own else k for k in sorted(warm["kernels"])))
    return 0


if __name__ == "__main__":
    sys.exit(main())
