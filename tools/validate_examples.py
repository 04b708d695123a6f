"""Validate every example: mesh at --resolution, validate at --size over --views views,
unsimplified and simplified to --ratio of the faces. Prints a markdown table.

    python tools/validate_examples.py [--resolution 256] [--size 512] [--views 14] [--ratio 0.1] [--out validate_examples.json]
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
    ap.add_argument("--ratio", type=float, default=0.1)
    ap.add_argument("--scenes", nargs="*", default=None)
    ap.add_argument("--out", default="validate_examples.json")
    a = ap.parse_args(argv)
    paths = sorted((ROOT / "examples").glob("*.toml"))
    if a.scenes:
        paths = [p for p in paths if p.stem in a.scenes]
    rows = []
    print("| scene | faces | min IoU | worst median depth (vox) | worst p95 depth (vox) | vertex median/p95 (vox) | "
          f"faces at {a.ratio:g} | min IoU | worst p95 | pass |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for p in paths:
        s = Scene.from_toml(p)
        s = dataclasses.replace(s, mesh=dataclasses.replace(s.mesh, resolution=a.resolution))
        t0 = time.perf_counter()
        full = mesh(s, simplify=False)
        red = mesh(s, target_faces=max(int(full.stats["faces"] * a.ratio), 100))
        out = {"scene": p.stem, "faces": full.stats["faces"], "faces_simplified": red.stats["faces"]}
        for key, res in (("full", full), ("simplified", red)):
            rep, _ = validate_mesh(s, res.to_scene(res.vertices), res.faces, level=res.level, voxel=res.voxel,
                                   iterations=res.stats["iterations"], views=a.views, size=(a.size, a.size),
                                   raw_vertices=res.raw_vertices)
            out[key] = {**rep.summary, "vertex_level_error": rep.vertex_level_error,
                        "views": [dataclasses.asdict(v) for v in rep.views]}
        out["seconds"] = time.perf_counter() - t0
        f, r = out["full"], out["simplified"]
        ve = f["vertex_level_error"]["final"]
        ok = f["passed"] and r["min_iou"] >= 0.985
        print(f"| {p.stem} | {out['faces']} | {f['min_iou']:.4f} | {f['max_depth_median']:.2f} | {f['max_depth_p95']:.2f} | "
              f"{ve['median']:.3f} / {ve['p95']:.2f} | {out['faces_simplified']} | {r['min_iou']:.4f} | "
              f"{r['max_depth_p95']:.2f} | {'yes' if ok else 'NO ' + ','.join(f['views_failed'])} |", flush=True)
        rows.append(out)
    Path(a.out).write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
