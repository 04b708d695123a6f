"""Print-preparation figures: thickening only where thin, against the issue's target, and
what hollowing and the thickness report cost, measured by the pipeline's own reports.

    python tools/bench_print.py [--cases classic:60 classic:30 basilica:30 dust:60] [--t 0.8]
                                [--hollow classic:60:1.5] [--out bench_print.json]

For each case SCENE:SIZE_MM: the scene meshed at its resolution twice, without and with
--min-thickness-mm T (same grid, same level), and printed side by side: the wall-thickness
report of each (min, p1, p5, share of the surface under T, under 0.4 and 0.2 mm), the
volume the thickening added (scene units, the same scale: the material grown), the genus
before and after, and the seconds of the thickening and report phases. Target (issue 13,
on classic at 60 mm with T = 0.8 mm, and two more examples): p1 >= 0.95 T, <= 15 % volume
added, genus within 20 %. Each --hollow SCENE:SIZE:WALL case prints the cavities, the
smallest wall measured, the drain holes and the resin saved. Timings are one in-process
run after a warm-up (numba caches loaded), on whatever load the machine has.

    python tools/bench_print.py --report [--resolution 1024] [--vs /work/main] [--repeat 2]
                                [--scenes classic crane basilica dust classic:random:1 classic:dust:2]
                                [--scene-resolution 512]

--report measures the wall-thickness report (issue 21: <= 10 % of the default 1024 job):
(1) the share of the job, `qjulia mesh examples/classic.toml --resolution R` run as a user
runs it (a subprocess, default tolerance) with this tree and, with --vs, with another
checkout on PYTHONPATH, alternating, repeat times each, one warm-up each first: its
phase_s["report"] against elapsed_s (and elapsed_s less the compile) from the sidecar
JSON; (2) on each scene (NAME, or NAME:random:SEED / NAME:dust:SEED for a connected or a
dust c drawn by qjulia.fractal.classify.random_c) meshed in-process at --scene-resolution
with the default tolerance: the report the job wrote (thickness_survey on the written
mesh) against the exact one (Embree's chord at every vertex of the same mesh,
printprep.wall_thickness): the largest difference of the figures the survey measured
(min, and p1, p5, median where under its threshold T), the absolute one of the shares under
0.4 / 0.2 / 0.8 mm, and whether the exact value of each sampled figure lies inside the
survey's range_mm for it; with the seconds of each.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from qjulia import Scene  # noqa: E402
from qjulia.meshing.pipeline import mesh  # noqa: E402


def scene_of(name: str, size: float, **print_kw) -> Scene:
    s = Scene.from_toml(ROOT / "examples" / f"{name}.toml")
    return dataclasses.replace(s, print=dataclasses.replace(s.print, size_mm=size, **print_kw))


def thicken_case(name: str, size: float, t: float) -> dict:
    plain = mesh(scene_of(name, size), simplify=False)
    tic = time.perf_counter()
    thick = mesh(scene_of(name, size, min_thickness_mm=t), simplify=False)
    wall = time.perf_counter() - tic
    k = thick.stats["thicken"]
    from qjulia.meshing import printprep
    before = printprep.thickness_report(plain.thickness, printprep.vertex_areas(plain.vertices, plain.faces),
                                        limit=t)
    after = thick.stats["thickness"]
    g0, g1 = plain.stats["genus"], thick.stats["genus"]
    return {"case": f"{name}:{size:g}", "T_mm": t, "resolution": thick.stats["resolution"],
            "voxel_mm": thick.voxel * thick.scale, "before": before, "after": after,
            "volume_added": k.get("volume_added", 0.0), "core_points": k["core_points"],
            "genus_before": g0, "genus_after": g1,
            "thicken_s": thick.stats["phase_s"].get("thicken", 0.0), "report_s": thick.stats["phase_s"]["report"],
            "whole_s": wall,
            "met": bool(after["p1_mm"] >= 0.95 * t and k.get("volume_added", 0.0) <= 0.15
                        and abs(g1 - g0) <= 0.2 * max(g0, 1))}


def hollow_case(name: str, size: float, wall: float) -> dict:
    res = mesh(scene_of(name, size, flat_base=True, hollow_mm=wall), simplify=False)
    h = res.stats["hollow"]
    return {"case": f"{name}:{size:g}:{wall:g}", **h, "bodies": res.stats["bodies"], "voids": res.stats["voids"],
            "watertight": res.stats["watertight"], "hollow_s": res.stats["phase_s"].get("hollow", 0.0)}


def scene_spec(spec: str) -> Scene:
    """NAME, NAME:random:SEED or NAME:dust:SEED (the example with a drawn c)."""
    parts = spec.split(":")
    s = Scene.from_toml(ROOT / "examples" / f"{parts[0]}.toml")
    if len(parts) == 3:
        from qjulia.fractal.classify import random_c
        c = random_c(int(parts[2]), dust=parts[1] == "dust")
        s = dataclasses.replace(s, julia=dataclasses.replace(s.julia, c=tuple(c)))
    return s


def job_share(tree: Path, resolution: int, out: Path) -> dict:
    """One `qjulia mesh examples/classic.toml` job with tree on PYTHONPATH: its report
    seconds, elapsed and compile seconds (the sidecar's stats)."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    cmd = [sys.executable, "-m", "qjulia", "mesh", str(ROOT / "examples" / "classic.toml"), "-o", str(out),
           "--resolution", str(resolution), "-q"]
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=str(tree))
    st = json.loads(Path(str(out) + ".json").read_text())["stats"]
    ph = st["phase_s"]
    return {"tree": str(tree), "report_s": ph["report"], "elapsed_s": st["elapsed_s"], "compile_s": ph.get("compile", 0.0),
            "share": ph["report"] / (st["elapsed_s"] - ph.get("compile", 0.0)), "method": st["thickness"].get("method", "embree"),
            "rays": st["thickness"].get("rays")}


def report_case(spec: str, resolution: int) -> dict:
    """The survey the job wrote against the exact report on the same written mesh."""
    from qjulia.meshing import printprep
    res = mesh(scene_spec(spec), resolution=resolution)
    v, f = res.vertices, res.faces
    tic = time.perf_counter()
    sv, _ = printprep.thickness_survey(v, f, limit=0.8, above=0)   # the survey even where the job measured all
    t_sv = time.perf_counter() - tic
    tic = time.perf_counter()
    ex = printprep.thickness_report(printprep.wall_thickness(v, f), printprep.vertex_areas(v, f), limit=0.8)
    t_ex = time.perf_counter() - tic
    rng = {k: sv["range_mm"][k] for k in ("p1_mm", "p5_mm", "median_mm")}
    measured = ["min_mm"] + [k for k, (lo, hi) in rng.items() if lo == hi]
    sampled = [k for k in rng if k not in measured]
    rel = {k: abs(sv[k] - ex[k]) / ex[k] for k in measured}
    dmm = {k: abs(sv[k] - ex[k]) for k in measured}
    # (Embree's chords are float32: a range holds the exact figure to 1e-4)
    inside = {k: bool(rng[k][0] * (1 - 1e-4) <= ex[k] <= rng[k][1] * (1 + 1e-4)) for k in sampled}
    ab = {k: abs(sv["below_mm"][k] - ex["below_mm"][k]) for k in ex["below_mm"]}
    ab["0.8mm"] = abs(sv["below_limit"] - ex["below_limit"])
    return {"scene": spec, "vertices": int(v.shape[0]), "faces": int(f.shape[0]), "simplified": res.stats["simplified"],
            "job_method": res.stats["thickness"]["method"], "survey": sv, "exact": ex, "rel": rel, "abs_mm": dmm, "abs_share": ab, "sampled_in_range": inside,
            "survey_s": t_sv, "exact_s": t_ex, "job_report_s": res.stats["phase_s"]["report"],
            "job_s": res.stats["elapsed_s"]}


def report_main(a) -> int:
    trees = [ROOT] + ([Path(a.vs).resolve()] if a.vs else [])
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for tree in trees:   # warm-up: numba caches of each tree
            job_share(tree, 48, Path(tmp) / "warm.stl")
        for r in range(a.repeat):
            for tree in trees:
                runs.append(job_share(tree, a.resolution, Path(tmp) / "c.stl"))
                print(f"  {runs[-1]['tree']}: report {runs[-1]['report_s']:.2f} s of {runs[-1]['elapsed_s']:.1f} s",
                      flush=True)
    print(f"\n| tree | classic {a.resolution} default job s | report s | report share | method | rays |")
    print("|---|---|---|---|---|---|")
    for r in runs:
        print(f"| {r['tree']} | {r['elapsed_s']:.1f} (compile {r['compile_s']:.1f}) | {r['report_s']:.2f} | "
              f"{100 * r['share']:.1f} % | {r['method']} | {r['rays']} |")
    rows = [report_case(sp, a.scene_resolution) for sp in a.scenes] if a.scenes else []
    if rows:
        print(f"\n| scene ({a.scene_resolution}) | vertices (job's method) | survey min / p1 / p5 / median mm | "
              "T mm (area share under it) | measured: max diff mm (rel.) | sampled: in their range | shares under "
              "0.4 / 0.2 / 0.8 mm | max abs. diff of shares | survey s / exact s |")
        print("|---|---|---|---|---|---|---|---|---|")
        for r in rows:
            sv = r["survey"]
            samp = ", ".join(f"{k.split('_')[0]} {'in' if ok else 'OUT'}" for k, ok in r["sampled_in_range"].items())
            print(f"| {r['scene']} | {r['vertices']} ({r['job_method']}) | {sv['min_mm']:.4g} / {sv['p1_mm']:.4g} / "
                  f"{sv['p5_mm']:.4g} / {sv['median_mm']:.4g} | {sv['exact_below_mm']:.3g} "
                  f"({100 * sv['exact_share']:.1f} %) | {', '.join(k.split('_')[0] for k in r['abs_mm'])}: "
                  f"{max(r['abs_mm'].values()):.1e} ({max(r['rel'].values()):.1e}) | {samp or '-'} | "
                  f"{100 * sv['below_mm']['fdm_0.4']:.3f} / {100 * sv['below_mm']['resin_0.2']:.3f} / "
                  f"{100 * sv['below_limit']:.3f} % | {max(r['abs_share'].values()):.1e} | "
                  f"{r['survey_s']:.2f} / {r['exact_s']:.2f} |")
    if a.out:
        Path(a.out).write_text(json.dumps({"jobs": runs, "scenes": rows}, indent=1, default=float))
    # survey and Embree differ by Embree's float32 rounding only: 1e-4 mm or 1e-4 relative
    ok = all(all(r["sampled_in_range"].values()) and all(r["abs_mm"][k] <= max(1e-4, 1e-4 * r["exact"][k])
                                                         for k in r["abs_mm"])
             and max(r["abs_share"].values()) <= 1e-4 for r in rows)
    mine = [r["share"] for r in runs if r["tree"] == str(ROOT)]
    return 0 if ok and (not mine or max(mine) <= 0.10) else 1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", default=["classic:60", "classic:30", "basilica:30", "dust:60"])
    ap.add_argument("--t", type=float, default=0.8, help="the minimum thickness, mm")
    ap.add_argument("--hollow", nargs="*", default=["classic:60:1.5", "crane:60:2"])
    ap.add_argument("--out", help="also write the figures as JSON here")
    ap.add_argument("--report", action="store_true", help="measure the thickness report instead (see above)")
    ap.add_argument("--resolution", type=int, default=1024, help="--report: the classic job's resolution")
    ap.add_argument("--vs", help="--report: another checkout to run the same job with, side by side")
    ap.add_argument("--repeat", type=int, default=1, help="--report: jobs per tree")
    ap.add_argument("--scenes", nargs="*", default=["classic", "crane", "basilica", "dust", "classic:random:1"],
                    help="--report: scenes for the survey-vs-exact figures")
    ap.add_argument("--scene-resolution", type=int, default=512, help="--report: their resolution")
    a = ap.parse_args(argv)
    if a.report:
        return report_main(a)
    mesh(scene_of("classic", 60.0, min_thickness_mm=a.t), resolution=48, simplify=False)   # warm-up
    rows = [thicken_case(c.split(":")[0], float(c.split(":")[1]), a.t) for c in a.cases]
    print("| case | res (voxel mm) | p1 before / after mm | under T before / after | min after mm | "
          "volume added | genus before / after | thicken s | report s | target |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        b, f = r["before"], r["after"]
        print(f"| {r['case']} T={r['T_mm']:g} | {r['resolution']} ({r['voxel_mm']:.3f}) | {b['p1_mm']:.3f} / "
              f"{f['p1_mm']:.3f} | {100 * b['below_limit']:.2f} % / {100 * f['below_limit']:.3f} % | "
              f"{f['min_mm']:.3f} | {100 * r['volume_added']:.2f} % | {r['genus_before']} / {r['genus_after']} | "
              f"{r['thicken_s']:.2f} | {r['report_s']:.2f} | {'met' if r['met'] else 'NOT met'} |")
    hol = [hollow_case(c.split(":")[0], float(c.split(":")[1]), float(c.split(":")[2])) for c in a.hollow]
    if hol:
        print("\n| hollow case | cavities | min wall mm | holes | resin saved | bodies / voids | hollow s |")
        print("|---|---|---|---|---|---|---|")
        for h in hol:
            print(f"| {h['case']} | {h['cavities']} | {h['min_wall_mm'] if h['min_wall_mm'] is None else round(h['min_wall_mm'], 3)} | "
                  f"{h['holes']} | {h['resin_saved_mm3']:.0f} mm^3 ({100 * h['resin_saved']:.1f} %) | "
                  f"{h['bodies']} / {h['voids']} | {h['hollow_s']:.2f} |")
    if a.out:
        Path(a.out).write_text(json.dumps({"thicken": rows, "hollow": hol}, indent=1))
    return 0 if all(r["met"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
