"""``qjulia render``: sphere-trace a scene to a PNG (and optional stats and raw buffers)."""
from __future__ import annotations

import numpy as np

from .common import Progress, UsageError, add_render_args, add_scene_args, load_scene, say_auto

__all__ = ["add_render", "run_render", "estimate_render_gb"]


def add_render(sub) -> None:
    p = sub.add_parser("render", help="sphere-trace the scene to a PNG")
    add_scene_args(p)
    add_render_args(p)
    p.add_argument("-o", "--output", required=True, help="output PNG")
    p.add_argument("--json", help="write render stats JSON here")
    p.add_argument("--buffers", help="write raw buffers (mask, depth, normals, steps) as .npz here")
    p.add_argument("--max-memory-gb", type=float, default=8.0,
                   help="refuse renders whose estimated peak memory exceeds this (default 8)")
    p.set_defaults(run=run_render)


#: bytes held per traced ray (directions, hits record, shading buffers), measured order of magnitude
RENDER_BYTES_PER_RAY = 200


def estimate_render_gb(width: int, height: int, ssaa: int) -> float:
    return width * height * ssaa * ssaa * RENDER_BYTES_PER_RAY / 1e9 + 0.2


def run_render(args) -> int:
    from ..io.files import check_output_path, write_json
    from ..rendering.image import write_buffers, write_png
    from ..rendering.pipeline import render
    scene = load_scene(args)
    out = check_output_path(args.output, (".png",))
    if args.json:
        check_output_path(args.json, (".json",))
    if args.buffers:
        check_output_path(args.buffers, (".npz",))
    rs = scene.render
    est = estimate_render_gb(rs.width, rs.height, rs.ssaa)
    if est > args.max_memory_gb:
        raise UsageError(f"{rs.width}x{rs.height} with ssaa {rs.ssaa} needs about {est:.1f} GB, over the "
                         f"{args.max_memory_gb:g} GB budget; raise --max-memory-gb to run it anyway")
    res = render(scene, backend=args.backend, progress=Progress("render"))
    write_png(out, res.image, scene.render.bit_depth)
    if args.buffers:
        h = res.hits
        write_buffers(args.buffers, mask=h.hit, depth=np.where(h.hit, h.t, np.inf), normals=h.normal,
                      steps=h.steps, escape=h.escape)
    if args.json:
        write_json(args.json, {**res.stats, "output": str(out), "scene": scene.to_dict()})
    s = res.stats
    say_auto(s)
    print(f"wrote {out} ({s['width']}x{s['height']}, {s['elapsed_s']:.2f}s, "
          f"{s['de_evals'] / max(s['elapsed_s'], 1e-9) / 1e6:.1f} M DE/s, hit {100 * s['hit_fraction']:.1f}%)")
    return 0
