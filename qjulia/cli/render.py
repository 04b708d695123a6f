"""``qjulia render``: sphere-trace a scene to a PNG (and optional stats and raw buffers)."""
from __future__ import annotations

import math
import sys

from .common import (UsageError, add_camera_args, add_engine_args, add_quiet, add_render_args, add_scene_args,
                     engine_for, load_scene, progress_for, say_auto)

__all__ = ["add_render", "run_render", "estimate_render_gb"]


RENDER_EPILOG = """examples:
  qjulia render examples/classic.toml -o classic.png
  qjulia render examples/crane.toml -o crane.png --material gold --ao de --size 800x600
  qjulia render examples/classic.toml -o poster.png --size 16384x16384 --workers 2 --cache .qjulia-cache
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
                   help="memory budget per process: a render estimated over it is split into tiles (and said "
                        "so), or refused where even the tiles do not fit; with --target-psnr, the finest supersampling "
                        "a try renders at (one piece, up to ssaa 16)")
    p.add_argument("--tile", type=int, metavar="PIXELS",
                   help="render in tiles of PIXELS x PIXELS, one task each, streamed into the PNG without a "
                        "full-size buffer (default: one piece; with --workers / --scheduler / --cache, or "
                        "over the memory budget, 512)")
    add_engine_args(p, what="tiles")
    b = p.add_mutually_exclusive_group()
    b.add_argument("--target-psnr", type=float, metavar="DB",
                   help="error budget: choose supersampling, hit threshold, step and iterations so that the image's "
                        "PSNR, measured against a reference shown to converge (see --measure-error), is at least DB: a "
                        "probe (a sparse lattice of the image's rays) predicts the cheapest setting, which is rendered "
                        "and measured, then finer ones until one meets DB, met meaning a figure of at least DB whose "
                        "reference is certified (one over DB without a certificate is measured against two more "
                        "reference levels, and is NOT met when that still certifies nothing), or the renderer's limit is "
                        "reached (ssaa 16 within --max-memory-gb, a pixel footprint / 256); a miss says so, with the "
                        "best certified and the best measured figures (the image is the best measured); overrides the "
                        "scene's ssaa, pixel_eps, step_scale and iterations; slow like --measure-error; default: none, "
                        "the scene's settings)")
    b.add_argument("--quality", choices=("draft", "good", "high", "best"),
                   help="a named budget: draft = 20 dB, good = 25, high = 30, best = 35 (see --target-psnr; default: none)")
    p.add_argument("--measure-error", action="store_true",
                   help="also render a sequence of ever finer references until the last two agree to 10 dB "
                        "better than the error measured (slow: up to hundreds of samples per pixel; a large image's "
                        "references are rendered on a random subset of tiles, and the error bar says so) and report "
                        "the image's PSNR, SSIM, silhouette and depth errors against the finest")
    p.add_argument("--reference-cache", metavar="DIR",
                   help="where --measure-error and --target-psnr keep their references, per scene, view and size "
                        "(default: $QJULIA_REFERENCE_CACHE, else ~/.cache/qjulia/references; 'none': no cache)")
    add_quiet(p)
    p.set_defaults(run=run_render)


#: bytes held per traced ray (directions, hits record, shading buffers), measured order of magnitude
RENDER_BYTES_PER_RAY = 200


def estimate_render_gb(width: int, height: int, ssaa: int) -> float:
    return width * height * ssaa * ssaa * RENDER_BYTES_PER_RAY / 1e9 + 0.2


def auto_tile(rs, max_memory_gb: float) -> int:
    """The tile edge of a tiled render without --tile: the largest of DEFAULT_TILE, its half,
    ... 16 whose tiled estimate fits the budget (at ssaa 13-16 a tile of 512 needs over 8 GB);
    DEFAULT_TILE when none does (the driver's image, not the tiles, is then over it)."""
    from ..distributed.tiles import DEFAULT_TILE, tiled_memory_gb
    tile = DEFAULT_TILE
    while tile >= 16:
        if tiled_memory_gb(rs.width, rs.height, rs.ssaa, tile, 4 if rs.transparent else 3,
                           rs.bit_depth) <= max_memory_gb:
            return tile
        tile //= 2
    return DEFAULT_TILE


def budget_try_gb(width: int, height: int, ssaa: int) -> float:
    """The memory (GB) a --target-psnr try at ssaa holds: its render in one piece (a budget's
    renders are never tiled) and the best try before it, which the budget keeps (twice the
    render's estimate; classic at 256x256: ssaa 16 after 12 peaked at 4.6 GB)."""
    return 2.0 * estimate_render_gb(width, height, ssaa)


def budget_max_ssaa(width: int, height: int, max_memory_gb: float) -> int:
    """The largest supersampling (1 .. scene.MAX_SSAA) a --target-psnr try renders at within
    the memory budget (:func:`budget_try_gb`); 0 when even ssaa 1 does not fit."""
    from ..scene import MAX_SSAA
    n = MAX_SSAA
    while n > 0 and budget_try_gb(width, height, n) > max_memory_gb:
        n -= 1
    return n


def _setting(res) -> tuple:
    """(ssaa, pixel_eps, step_scale, iterations) a render ran at; a fixed hit threshold
    (render.epsilon a number) as the pixel_eps it equals at the camera's distance."""
    from ..march.camera import PinholeCamera
    rs = res.scene.render
    if rs.epsilon == "pixel":
        pe = rs.pixel_eps
    else:
        cam = PinholeCamera.from_spec(res.scene.camera, rs.width, rs.height)
        pe = float(rs.epsilon) * rs.ssaa / (res.stats["camera"]["distance"] * cam.pixel_angle)
    return (int(rs.ssaa), float(pe), float(res.stats["step_scale"]), int(res.stats["iterations"]))


def _measure(res, progress, cache_dir) -> dict:
    """The render's errors against a reference shown to converge (qjulia.validate.reference);
    each reference level's render reports its phases to progress as "reference K trace" and
    "reference K shade"."""
    from ..io.progress import Prefixed
    from ..validate.accuracy import per_pixel_hits
    from ..validate.reference import measure
    hit, t = per_pixel_hits(res.hits.hit, res.hits.t, res.scene.render.ssaa)
    m = measure(res.image[..., :3], hit, t, res.scene, _setting(res), cache_dir=cache_dir,
                progress=lambda k: Prefixed(progress, f"reference {k}"))
    return m.as_dict()


def _say_measured(m: dict) -> str:
    """The line that reports a measurement: its figure, its error bar and its reference's
    certificate, from the figures it prints (never a claim they do not show)."""
    last = m["levels"][-1]
    ref = (f"reference level {m['reference_level']} (ssaa {last['ssaa']}, pixel_eps {last['pixel_eps']:g}, step "
           f"{last['step_scale']:.3g}, {last['iterations']} iterations"
           + (f", on {m['proxy']['tiles']} tiles = {100 * m['proxy']['fraction']:.0f}% of the image" if m["proxy"] else "")
           + f"; {last['step_psnr_db']:.1f} dB from level {m['reference_level'] - 1})")
    from ..validate.budget import figure_moves, figure_moves_text
    from ..validate.reference import MARGIN_DB
    prev = m.get("delta_prev_db")
    cert = {None: f"shown converged: its last step is at least {MARGIN_DB:g} dB under the error measured and the "
                  f"figure moved {figure_moves(prev, m['delta_db'])}",
            "step": f"NOT shown converged: its last step is under {MARGIN_DB:g} dB below the error measured",
            "figure": f"NOT shown converged: {figure_moves_text(prev, m['delta_db'])}"}[m["why_not"]]
    ss = "" if m["ssim"] is None else f", SSIM {m['ssim']:.4f}"
    return (f"measured against {ref}, {cert}: PSNR {m['psnr_db']:.2f} dB (bounds {m['psnr_low_db']:.1f} to "
            f"{m['psnr_high_db']:.1f} dB){ss}, silhouette IoU {m['iou']:.4f}, depth {m['depth_mean_px']:.2f} px mean")


def _cache_dir(args):
    from ..validate.reference import default_cache_dir
    c = getattr(args, "reference_cache", None)
    if c is None:
        return default_cache_dir()
    return None if c.lower() == "none" else c


def run_render(args) -> int:
    from ..io.files import check_outputs
    from ..rendering.pipeline import render
    if not (args.max_memory_gb > 0 and math.isfinite(args.max_memory_gb)):
        raise UsageError(f"--max-memory-gb: must be a positive number, got {args.max_memory_gb:g}")
    scene = load_scene(args)
    out, *_ = check_outputs((args.output, (".png",)), (args.json, (".json",)), (args.buffers, (".npz",)))
    budget = None
    target = args.target_psnr
    if args.quality is not None:
        from ..validate.budget import QUALITY_DB
        target = QUALITY_DB[args.quality]
    if target is not None:
        if not (target > 0 and target < 200):
            raise UsageError(f"--target-psnr: expected a number of dB in (0, 200), got {target:g}")
        if args.tile is not None or args.workers is not None or args.scheduler is not None or args.cache is not None:
            raise UsageError("--target-psnr / --quality: the budget is met as measured against a full-size reference; "
                             "a tiled render (--tile, --workers, --scheduler, --cache) cannot measure it")
        w, h = scene.render.width, scene.render.height
        cap = budget_max_ssaa(w, h, args.max_memory_gb)
        if cap == 0:   # (before the framing probe)
            raise UsageError(f"--target-psnr: {w}x{h} needs about {budget_try_gb(w, h, 1):.1f} GB for its tries "
                             f"(one piece, two held) even at ssaa 1, over the {args.max_memory_gb:g} GB budget")
        from ..march.framing import frame_scene
        scene = frame_scene(scene, backend=args.backend)[0]
    rs = scene.render
    est = estimate_render_gb(rs.width, rs.height, rs.ssaa)
    tiled = (args.tile is not None or args.workers is not None or args.scheduler is not None
             or args.cache is not None) and target is None
    if args.tile is not None and args.tile < 16:
        raise UsageError(f"--tile: must be >= 16 pixels, got {args.tile}")
    if not tiled and est > args.max_memory_gb and target is None:
        tiled = True
        if not args.quiet:
            print(f"qjulia: {rs.width}x{rs.height} with ssaa {rs.ssaa} needs about {est:.1f} GB in one piece, over "
                  f"the {args.max_memory_gb:g} GB budget: rendering in tiles (--tile PIXELS sets their edge, "
                  "--workers N renders them in parallel)", file=sys.stderr)
    if tiled:
        from ..distributed.tiles import render_tiled, tiled_memory_gb
        if args.measure_error:
            raise UsageError("--measure-error: the converged reference is a full-size render; a tiled render "
                             "(--tile, --workers, --scheduler, --cache, or over the memory budget) cannot measure it")
        if args.buffers:
            raise UsageError("--buffers: the raw buffers are full-size arrays; a tiled render (--tile, --workers, "
                             "--scheduler, --cache, or over the memory budget) cannot write them")
        tile = args.tile or auto_tile(rs, args.max_memory_gb)
        est_t = tiled_memory_gb(rs.width, rs.height, rs.ssaa, tile, 4 if rs.transparent else 3, rs.bit_depth)
        if est_t > args.max_memory_gb:
            raise UsageError(f"{rs.width}x{rs.height} in tiles of {tile} needs about {est_t:.1f} GB, over the "
                             f"{args.max_memory_gb:g} GB budget; raise --max-memory-gb to run it anyway"
                             + ("" if args.tile is None else " (or a smaller --tile)"))
        with engine_for(args) as engine, progress_for(args, "render") as progress:
            s = render_tiled(scene, out, engine=engine, tile=tile, json=args.json, cache=args.cache,
                             progress=progress, backend=args.backend)
        say_auto(s)
        print(f"wrote {out} ({s['width']}x{s['height']} in {s['tiles']} tiles of {s['tile']} on {s['engine']}, "
              f"{s['elapsed_s']:.2f}s, hit {100 * s['hit_fraction']:.1f}%"
              + (f", {s['cached_tiles']} tiles from the cache" if s["cached_tiles"] else "") + ")")
        return 0
    with progress_for(args, "render") as progress:
        if target is not None:
            from ..io.progress import Prefixed
            from ..validate.budget import BudgetError, meet_render
            try:
                res, budget = meet_render(scene, target, cache_dir=_cache_dir(args), backend=args.backend,
                                          progress=lambda k: Prefixed(progress, f"reference {k}"),
                                          max_ssaa=cap,
                                          render_progress=lambda i: Prefixed(progress, f"try {i}"))
            except BudgetError as e:
                raise UsageError(f"--target-psnr: {e}") from None
            res.stats["budget"] = budget
        else:
            res = render(scene, backend=args.backend, progress=progress)
        if args.measure_error and budget is None:
            res.stats["measured_error"] = _measure(res, progress, _cache_dir(args))
        res.save(out, json=args.json, buffers=args.buffers, progress=progress)
    s = res.stats
    say_auto(s)
    if budget is not None:
        from ..validate.budget import budget_message
        print(budget_message(budget))
    if "measured_error" in s:
        print(_say_measured(s["measured_error"]))
    if "framing" in s:
        print(f"camera: distance {s['camera']['distance']:.3g} from look_at (auto: the set fills the view "
              f"with a {100 * s['framing']['margin']:.0f}% margin)")
    print(f"wrote {out} ({s['width']}x{s['height']}, {s['elapsed_s']:.2f}s, "
          f"{s['de_evals'] / max(s['elapsed_s'], 1e-9) / 1e6:.1f} M DE/s, hit {100 * s['hit_fraction']:.1f}%)")
    return 0
