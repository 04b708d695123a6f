"""``qjulia render``: sphere-trace a scene to a PNG (and optional stats and raw buffers)."""
from __future__ import annotations

from .common import (UsageError, add_camera_args, add_quiet, add_render_args, add_scene_args, load_scene, progress_for,
                     say_auto)

__all__ = ["add_render", "run_render", "estimate_render_gb"]


RENDER_EPILOG = """examples:
  qjulia render examples/classic.toml -o classic.png
  qjulia render examples/crane.toml -o crane.png --material gold --ao de --size 800x600
  qjulia render examples/classic.toml -o turn.png --orbit 60,25 --zoom 1.5
  qjulia render examples/classic.toml -o new.png --c random --seed 3     # prints the c it drew
  qjulia render examples/dust.toml -o dust.png --transparent --glow 0.6
  qjulia render examples/classic.toml -o steps.png --mode steps          # where the tracer works hard
"""


def add_render(sub) -> None:
    p = sub.add_parser("render", help="sphere-trace the scene to a PNG image",
                       description="Sphere-trace the scene's Julia set to a PNG image. Options override\n"
                                   "the scene file; the camera fits the set into the view unless the\n"
                                   "scene or --distance fixes the distance.",
                       epilog=RENDER_EPILOG)
    add_scene_args(p)
    add_camera_args(p)
    add_render_args(p)
    p.add_argument("-o", "--output", required=True, help="output PNG file")
    p.add_argument("--json", help="also write the render's stats and the scene as rendered to this JSON file "
                                  "(default: none)")
    p.add_argument("--buffers", help="also write raw buffers (mask, depth, normals, steps, escape) to this .npz "
                                     "(default: none)")
    p.add_argument("--max-memory-gb", type=float, default=8.0,
                   help="refuse renders whose estimated peak memory exceeds this many GB")
    add_quiet(p)
    p.set_defaults(run=run_render)


#: bytes held per traced ray (directions, hits record, shading buffers), measured order of magnitude
RENDER_BYTES_PER_RAY = 200


def estimate_render_gb(width: int, height: int, ssaa: int) -> float:
    return width * height * ssaa * ssaa * RENDER_BYTES_PER_RAY / 1e9 + 0.2


def run_render(args) -> int:
    from ..io.files import check_outputs
    from ..rendering.pipeline import render
    scene = load_scene(args)
    out, *_ = check_outputs((args.output, (".png",)), (args.json, (".json",)), (args.buffers, (".npz",)))
    rs = scene.render
    est = estimate_render_gb(rs.width, rs.height, rs.ssaa)
    if est > args.max_memory_gb:
        raise UsageError(f"{rs.width}x{rs.height} with ssaa {rs.ssaa} needs about {est:.1f} GB, over the "
                         f"{args.max_memory_gb:g} GB budget; raise --max-memory-gb to run it anyway")
    with progress_for(args, "render") as progress:
        res = render(scene, backend=args.backend, progress=progress)
        res.save(out, json=args.json, buffers=args.buffers, progress=progress)
    s = res.stats
    say_auto(s)
    if "framing" in s:
        print(f"camera: distance {s['camera']['distance']:.3g} from look_at (auto: the set fills the view "
              f"with a {100 * s['framing']['margin']:.0f}% margin)")
    print(f"wrote {out} ({s['width']}x{s['height']}, {s['elapsed_s']:.2f}s, "
          f"{s['de_evals'] / max(s['elapsed_s'], 1e-9) / 1e6:.1f} M DE/s, hit {100 * s['hit_fraction']:.1f}%)")
    return 0
