"""``qjulia animate``: argparse and the run function; the work is in :mod:`qjulia.distributed.frames`."""
from __future__ import annotations

import math

from .common import (UsageError, add_engine_args, add_quiet, add_render_args, add_scene_args, engine_for, load_scene,
                     progress_for, say_auto)

__all__ = ["add_animate", "run_animate", "parse_c_path"]

ANIMATE_EPILOG = """examples:
  qjulia animate examples/classic.toml -o turn.mp4 --frames 120 --size 640x480
  qjulia animate examples/classic.toml -o turn.gif --frames 36 --fps 12 --orbit 360 --size 320x320
  qjulia animate examples/classic.toml -o morph/ --frames 60 --c-path "-0.2,0.8,0,0; -0.4,0.6,0,0; -0.2,0.8,0,0"
  qjulia animate examples/classic.toml -o turn.mp4 --frames 240 --workers 2 --cache .qjulia-cache

A turntable turns the camera about the vertical (z) axis through camera.look_at; a whole
number of turns loops seamlessly. A c path runs c smoothly through the keys (a Catmull-Rom
spline, the first key on the first frame, the last on the last). The camera distance is
fitted once for the whole path, so the set does not pulse.
"""


def add_animate(sub) -> None:
    p = sub.add_parser("animate", help="render a turntable or a c path to MP4, GIF or a folder of PNG frames",
                       description="Render the frames of a camera turntable and/or a path of c, one task per\n"
                                   "frame (in this process or on Dask), to an MP4 (H.264), an endlessly\n"
                                   "looping GIF, or a folder of PNG frames (OUT ending in /).",
                       epilog=ANIMATE_EPILOG)
    add_scene_args(p)
    add_render_args(p)
    p.add_argument("-o", "--output", required=True, help="OUT.mp4, OUT.gif, or a folder DIR/ for PNG frames")
    p.add_argument("--frames", type=int, required=True, metavar="N", help="number of frames")
    p.add_argument("--fps", type=float, default=24.0, metavar="F", help="frames per second of the MP4 / GIF")
    p.add_argument("--orbit", type=float, metavar="DEGREES", dest="turn",
                   help="turn the camera this many degrees about the vertical axis over the animation "
                        "(default: 360 without --c-path, else 0)")
    p.add_argument("--c-path", metavar="\"C1; C2; ...\"",
                   help="keys of c, each R,I,J,K, separated by ';' (default: c stays the scene's)")
    p.add_argument("--json", help="also write the job's stats to this JSON file (default: none)")
    p.add_argument("--max-memory-gb", type=float, default=8.0,
                   help="memory budget of the driver, which holds every frame until the output is written: "
                        "a job estimated over it is refused before any frame is rendered")
    add_engine_args(p, what="frames")
    add_quiet(p)
    p.set_defaults(run=run_animate)


def parse_c_path(text: str) -> list[tuple[float, ...]]:
    """'r,i,j,k; r,i,j,k; ...' as a list of 4-tuples; UsageError naming --c-path."""
    keys = []
    for part in (x.strip() for x in text.split(";")):
        if not part:
            continue
        try:
            c = tuple(float(x) for x in part.split(","))
        except ValueError:
            raise UsageError(f"--c-path: expected keys R,I,J,K separated by ';', got {part!r}") from None
        if len(c) != 4 or not all(math.isfinite(x) for x in c):
            raise UsageError(f"--c-path: each key needs 4 finite numbers R,I,J,K, got {part!r}")
        keys.append(c)
    if not keys:
        raise UsageError("--c-path: no keys given")
    return keys


def run_animate(args) -> int:
    from ..distributed.frames import animate, animate_memory_gb, output_kind
    from ..io.files import check_outputs
    if not 1 <= args.frames <= 100000:
        raise UsageError(f"--frames: must be in [1, 100000], got {args.frames}")
    if not (args.fps > 0 and math.isfinite(args.fps)):
        raise UsageError(f"--fps: must be a positive number, got {args.fps:g}")
    if args.turn is not None and not math.isfinite(args.turn):
        raise UsageError("--orbit: must be a finite number of degrees")
    c_path = parse_c_path(args.c_path) if args.c_path is not None else None
    scene = load_scene(args)
    kind = output_kind(args.output)   # before any work: a bad output is one line, exit 2
    if args.json:
        check_outputs((args.json, (".json",)))
    rs = scene.render
    if kind == "mp4" and (rs.width % 2 or rs.height % 2):
        raise UsageError(f"{args.output}: MP4 (yuv420p) needs an even width and height, got {rs.width}x{rs.height}")
    if not (args.max_memory_gb > 0 and math.isfinite(args.max_memory_gb)):
        raise UsageError(f"--max-memory-gb: must be a positive number, got {args.max_memory_gb:g}")
    est = animate_memory_gb(args.frames, rs.width, rs.height, rs.ssaa, 4 if rs.transparent else 3, rs.bit_depth)
    if est > args.max_memory_gb:
        raise UsageError(f"{args.frames} frames of {rs.width}x{rs.height} need up to {est:.3g} GB held until the "
                         f"output is written, over the {args.max_memory_gb:g} GB budget; render fewer or smaller "
                         "frames (or in parts with --cache), or raise --max-memory-gb to run it anyway")
    with engine_for(args) as engine, progress_for(args, "animate") as progress:
        s = animate(scene, args.output, frames=args.frames, fps=args.fps, orbit=args.turn, c_path=c_path,
                    engine=engine, cache=args.cache, progress=progress, backend=args.backend, json=args.json)
    say_auto(s)
    cached = f", {s['cached_frames']} from the cache" if s["cached_frames"] else ""
    print(f"wrote {args.output} ({s['frames']} frames of {s['width']}x{s['height']} at {s['fps']:g} fps, "
          f"{s['elapsed_s']:.2f}s on {s['engine']}{cached})")
    return 0
