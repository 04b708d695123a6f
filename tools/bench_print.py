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
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", default=["classic:60", "classic:30", "basilica:30", "dust:60"])
    ap.add_argument("--t", type=float, default=0.8, help="the minimum thickness, mm")
    ap.add_argument("--hollow", nargs="*", default=["classic:60:1.5", "crane:60:2"])
    ap.add_argument("--out", help="also write the figures as JSON here")
    a = ap.parse_args(argv)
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
