"""Validate every example: mesh at --resolution, validate at --size over --views views,
unsimplified and as ``qjulia mesh`` exports it by default (simplified to the scene's
print.tolerance_mm, or --tolerance-mm), with the measured Hausdorff distance (both ways,
mm) of the default mesh to the raw one. Prints a markdown table.

    python tools/validate_examples.py [--resolution 256] [--size 512] [--views 14] [--tolerance-mm T] [--out validate_examples.json]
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
from qjulia.validate.report import validate_mesh  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", type=int, default=256)
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--views", type=int, default=14)
    ap.add_argument("--tolerance-mm", type=float, default=None,
                    help="simplification tolerance (default: each scene's print.tolerance_mm)")
    ap.add_argument("--scenes", nargs="*", default=None)
    ap.add_argument("--out", default="validate_examples.json")
    a = ap.parse_args(argv)
    paths = sorted((ROOT / "examples").glob("*.toml"))
    if a.scenes:
        paths = [p for p in paths if p.stem in a.scenes]
    rows = []
    print("| scene | faces | min IoU | worst median depth (vox) | worst p95 depth (vox) | vertex median/p95 (vox) | "
          "default faces | Hausdorff raw->/<-default (mm) | min IoU | worst p95 | pass |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for p in paths:
        s = Scene.from_toml(p)
        s = dataclasses.replace(s, mesh=dataclasses.replace(s.mesh, resolution=a.resolution))
        if a.tolerance_mm is not None:
            s = dataclasses.replace(s, print=dataclasses.replace(s.print, tolerance_mm=a.tolerance_mm))
        t0 = time.perf_counter()
        full = mesh(s, simplify=False)
        red = mesh(s)
        hd = red.stats.get("hausdorff_mm")
        out = {"scene": p.stem, "faces": full.stats["faces"], "faces_simplified": red.stats["faces"],
               "tolerance_mm": red.stats["tolerance_mm"], "hausdorff_mm": hd, "simplify": red.stats["simplify"]}
        for key, res in (("full", full), ("simplified", red)):
            rep, _ = validate_mesh(s, res.to_scene(res.vertices), res.faces, level=res.level, voxel=res.voxel,
                                   iterations=res.stats["iterations"], views=a.views, size=(a.size, a.size),
                                   raw_vertices=res.raw_vertices)
            out[key] = {**rep.summary, "vertex_level_error": rep.vertex_level_error,
                        "views": [dataclasses.asdict(v) for v in rep.views]}
        out["seconds"] = time.perf_counter() - t0
        f, r = out["full"], out["simplified"]
        ve = f["vertex_level_error"]["final"]
        ok = f["passed"] and r["passed"]
        hds = f"{hd[0]:.4f} / {hd[1]:.4f}" if hd else "not simplified"
        print(f"| {p.stem} | {out['faces']} | {f['min_iou']:.4f} | {f['max_depth_median']:.2f} | {f['max_depth_p95']:.2f} | "
              f"{ve['median']:.3f} / {ve['p95']:.2f} | {out['faces_simplified']} | {hds} | {r['min_iou']:.4f} | "
              f"{r['max_depth_p95']:.2f} | {'yes' if ok else 'NO ' + ','.join(f['views_failed'] + r['views_failed'])} |",
              flush=True)
        rows.append(out)
    Path(a.out).write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
