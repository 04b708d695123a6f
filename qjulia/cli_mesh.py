"""``qjulia mesh``: argparse and the run function; the work is in qjulia.pipeline."""
from __future__ import annotations

import sys
from pathlib import Path

from .cli import UsageError, _Progress, add_scene_args, load_scene, say_auto

__all__ = ["add_mesh", "run_mesh", "add_validate", "run_validate"]


def add_mesh(sub) -> None:
    p = sub.add_parser("mesh", help="export a watertight printable mesh (STL, GLB, 3MF, PLY, OBJ)")
    add_scene_args(p)
    p.add_argument("-o", "--output", required=True, help="output mesh; format by extension")
    p.add_argument("--resolution", type=int, help="grid cells along the longest side")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--target-faces", type=int, help="simplify to about F faces")
    g.add_argument("--max-error", help="simplify while staying within E voxels, or E mm with a suffix: 0.1mm")
    g.add_argument("--no-simplify", action="store_true", help="export the marching-cubes mesh as is")
    p.add_argument("--dense", action="store_true", help="sample the dense grid (reference path)")
    p.add_argument("--colors", nargs="?", const="trap", choices=("trap", "iterations"),
                   help="vertex colours from the render palette, by orbit trap (default) or escape "
                        "iterations (GLB, PLY)")
    p.add_argument("--level", type=float, help="DE iso-level in scene units")
    p.add_argument("--bounds", type=float, help="half-size of the meshed cube (scene units); default auto")
    p.add_argument("--size-mm", type=float, help="longest side of the print, mm")
    p.add_argument("--min-thickness-mm", type=float, help="raise the level so strands are this thick")
    p.add_argument("--flat-base", action="store_true", default=None, help="cut a flat bottom")
    p.add_argument("--max-memory-gb", type=float, default=8.0,
                   help="refuse jobs whose estimated peak memory exceeds this (default 8)")
    p.add_argument("--json", help="write mesh stats JSON here")
    p.add_argument("--validate", action="store_true", help="validate against the tracer after export")
    p.add_argument("--views", type=int, default=14, help="orbit views for --validate (default 14)")
    p.add_argument("--validate-size", default="512x512", help="image size for --validate (default 512x512)")
    p.set_defaults(run=run_mesh)


def estimate_memory_gb(resolution: int, dense: bool) -> float:
    """Rough peak memory: dense float32 grid plus MC output; sparse ~ surface-proportional."""
    n = resolution + 1
    if dense:
        return 4.0 * n ** 3 * 2.2 / 1e9 + 0.3
    return 2.2 * (resolution / 1024) ** 2 + 0.3


def run_mesh(args) -> int:
    import dataclasses
    from .export import MESH_FORMATS, check_output_path, write_json, write_mesh
    from .pipeline import mesh
    from .repair import MeshError
    from . import __version__
    scene = load_scene(args)
    out = check_output_path(args.output, tuple(MESH_FORMATS))
    if args.json:
        check_output_path(args.json, (".json",))
    mkw = {}
    if args.resolution is not None:
        mkw["resolution"] = args.resolution
    if args.level is not None:
        mkw["level"] = args.level
    if args.bounds is not None:
        mkw["bounds"] = args.bounds
    if mkw:
        scene = dataclasses.replace(scene, mesh=dataclasses.replace(scene.mesh, **mkw))
    pkw = {}
    if args.size_mm is not None:
        pkw["size_mm"] = args.size_mm
    if args.min_thickness_mm is not None:
        pkw["min_thickness_mm"] = args.min_thickness_mm
    if args.flat_base:
        pkw["flat_base"] = True
    if pkw:
        scene = dataclasses.replace(scene, print=dataclasses.replace(scene.print, **pkw))
    if args.target_faces is not None and args.target_faces < 4:
        raise UsageError("--target-faces: must be >= 4")
    max_error = max_error_mm = None
    if args.max_error is not None:
        text = args.max_error.strip().lower()
        try:
            val = float(text[:-2] if text.endswith("mm") else text)
        except ValueError:
            raise UsageError(f"--max-error: expected a number of voxels or e.g. 0.1mm, got {args.max_error!r}") from None
        if not (val > 0 and val < float("inf")):
            raise UsageError("--max-error: must be > 0")
        if text.endswith("mm"):
            max_error_mm = val
        else:
            max_error = val
    est = estimate_memory_gb(scene.mesh.resolution, args.dense)
    if est > args.max_memory_gb:
        raise UsageError(f"resolution {scene.mesh.resolution}{' (dense)' if args.dense else ''} needs about "
                         f"{est:.1f} GB, over the {args.max_memory_gb:g} GB budget; raise --max-memory-gb "
                         f"to run it anyway")
    try:
        res = mesh(scene, dense=args.dense, target_faces=args.target_faces, max_error=max_error,
                   max_error_mm=max_error_mm,
                   simplify=not args.no_simplify, colors=args.colors, progress=_Progress("mesh"))
    except MeshError as e:
        raise UsageError(str(e)) from None
    for w in res.warnings:
        print(f"qjulia: warning: {w}", file=sys.stderr)
    if args.validate:
        from .validate import validate_mesh
        w, h = _size(args.validate_size, "--validate-size")
        rep, _ = validate_mesh(scene, res.to_scene(res.vertices), res.faces, level=res.level, voxel=res.voxel,
                               iterations=res.stats["iterations"], views=args.views, size=(w, h),
                               raw_vertices=res.raw_vertices if res.stats["simplified"] else None)
        res.stats["validation"] = {**rep.summary, "vertex_level_error": rep.vertex_level_error,
                                   "views": len(rep.views), "size": [w, h]}
    write_mesh(out, res.vertices, res.faces, res.colors)
    import manifold3d, numpy, pymeshlab, skimage, trimesh
    side = {"output": str(out), "scene": scene.to_dict(), "stats": res.stats, "warnings": res.warnings,
            "versions": {"qjulia": __version__, "numpy": numpy.__version__, "scikit-image": skimage.__version__,
                         "trimesh": trimesh.__version__, "pymeshlab": getattr(pymeshlab, "__version__", "?"),
                         "manifold3d": getattr(manifold3d, "__version__", "?")}}
    write_json(Path(str(out) + ".json"), side)
    if args.json:
        write_json(args.json, res.stats)
    s = res.stats
    say_auto(s)
    print(f"wrote {out}: {s['faces']} faces, genus {s['genus']}, volume {s['volume']:.1f} mm^3, "
          f"{s['elapsed_s']:.2f}s, {100 * s['eval_fraction']:.1f}% of dense evaluations")
    if args.validate:
        v = s["validation"]
        print(f"validation: min IoU {v['min_iou']:.4f}, worst median depth {v['max_depth_median']:.2f} vox, "
              f"worst p95 {v['max_depth_p95']:.2f} vox: {'PASS' if v['passed'] else 'FAIL ' + ', '.join(v['views_failed'])}")
    return 0


def _size(text: str, name: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise UsageError(f"{name}: expected WxH, e.g. 512x512, got {text!r}") from None
    if w < 8 or h < 8 or w > 8192 or h > 8192:
        raise UsageError(f"{name}: width and height must be in [8, 8192], got {text}")
    return w, h


def add_validate(sub) -> None:
    p = sub.add_parser("validate", help="compare a mesh from qjulia mesh with the ray-marched surface")
    add_scene_args(p)
    p.add_argument("mesh", help="mesh file written by qjulia mesh (its .json sidecar is read too)")
    p.add_argument("--views", type=int, default=14, help="orbit views: 14 = axes + diagonals, else Fibonacci")
    p.add_argument("--size", default="512x512", help="validation image size WxH (default 512x512)")
    p.add_argument("--json", help="write the report JSON here")
    p.add_argument("--images", help="write per-view diff images (march-only red, mesh-only blue) here")
    from .validate import DEFAULT_MAX_DEPTH_ERR, DEFAULT_MIN_IOU
    p.add_argument("--min-iou", type=float, default=DEFAULT_MIN_IOU)
    p.add_argument("--max-depth-err", type=float, default=DEFAULT_MAX_DEPTH_ERR,
                   help="largest allowed 95th percentile depth error, voxels")
    p.set_defaults(run=run_validate)


def run_validate(args) -> int:
    import json
    import numpy as np
    from .export import check_output_path, write_json
    from .image import write_png
    from .validate import ValidationSetupError, diff_image, validate_mesh
    scene = load_scene(args)
    w, h = _size(args.size, "--size")
    if not 1 <= args.views <= 1000:
        raise UsageError("--views: must be in [1, 1000]")
    mpath = Path(args.mesh)
    if not mpath.is_file():
        raise UsageError(f"{args.mesh}: no such mesh file")
    side = Path(str(mpath) + ".json")
    if not side.is_file():
        raise UsageError(f"{side}: sidecar not found; validate needs the level and mm-to-scene mapping "
                         "that qjulia mesh writes next to the mesh")
    try:
        meta = json.loads(side.read_text())["stats"]
        scale, offset = float(meta["scale_mm_per_unit"]), np.asarray(meta["offset_mm"], float)
        level, voxel, iters = float(meta["level"]), float(meta["voxel"]), int(meta["iterations"])
    except (ValueError, KeyError, TypeError) as e:
        raise UsageError(f"{side}: not a qjulia mesh sidecar ({e})") from None
    if args.json:
        check_output_path(args.json, (".json",))
    if args.images:
        d = Path(args.images)
        if not d.is_dir():
            raise UsageError(f"--images: directory '{d}' does not exist")
    import trimesh
    try:
        m = trimesh.load(mpath, force="mesh")
    except Exception as e:  # trimesh raises many types for unreadable files
        raise UsageError(f"{args.mesh}: cannot read mesh ({type(e).__name__})") from None
    if len(m.faces) == 0:
        raise UsageError(f"{args.mesh}: mesh has no faces")
    v_scene = (np.asarray(m.vertices, np.float64) - offset) / scale
    try:
        rep, images = validate_mesh(scene, v_scene, np.asarray(m.faces), level=level, voxel=voxel,
                                    iterations=iters, views=args.views, size=(w, h), min_iou=args.min_iou,
                                    max_depth_err=args.max_depth_err, keep_images=bool(args.images))
    except ValidationSetupError as e:
        raise UsageError(str(e)) from None
    print(f"{'view':8s} {'IoU':>7s} {'march':>7s} {'mesh':>7s} {'bnd max':>8s} {'d med':>6s} {'d p95':>6s} {'d max':>7s}")
    for v in rep.views:
        print(f"{v.name:8s} {v.iou:7.4f} {v.march_only:7d} {v.mesh_only:7d} {v.boundary_max_px:8.1f} "
              f"{v.depth_median:6.2f} {v.depth_p95:6.2f} {v.depth_max:7.1f}  {'ok' if v.passed else 'FAIL'}")
    ve = rep.vertex_level_error["final"]
    print(f"vertex |DE - level|: median {ve['median']:.3f} vox, p95 {ve['p95']:.3f} vox")
    print("PASS" if rep.passed else f"FAIL: {', '.join(rep.summary['views_failed'])}")
    if args.json:
        write_json(args.json, rep.to_dict())
    if args.images:
        for name, (hits, smask) in images.items():
            write_png(Path(args.images) / f"{name}.png", diff_image(hits, smask))
    return 0 if rep.passed else 1
