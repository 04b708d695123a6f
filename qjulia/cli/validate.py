"""``qjulia validate``: compare a mesh written by ``qjulia mesh`` with the ray-marched surface."""
from __future__ import annotations

from pathlib import Path

from .common import UsageError, add_camera_args, add_scene_args, load_scene, parse_size

__all__ = ["add_validate", "run_validate"]


def add_validate(sub) -> None:
    p = sub.add_parser("validate", help="compare a mesh from qjulia mesh with the ray-marched surface",
                       epilog="example:\n  qjulia validate examples/classic.toml classic.3mf --images diffs/\n")
    add_scene_args(p)
    add_camera_args(p)
    p.add_argument("mesh", help="mesh file written by qjulia mesh (its .json sidecar is read too)")
    p.add_argument("--views", type=int, default=14, help="orbit views: 14 = axes + diagonals, else Fibonacci")
    p.add_argument("--size", default="512x512", help="validation image size WxH (default 512x512)")
    p.add_argument("--json", help="write the report JSON here (default: none)")
    p.add_argument("--images", help="write per-view diff images (march-only red, mesh-only blue) into this "
                                    "directory (default: none)")
    from ..validate.report import DEFAULT_MAX_DEPTH_ERR, DEFAULT_MIN_IOU
    p.add_argument("--min-iou", type=float, default=DEFAULT_MIN_IOU,
                   help="smallest allowed silhouette overlap (intersection over union) in any view")
    p.add_argument("--max-depth-err", type=float, default=DEFAULT_MAX_DEPTH_ERR,
                   help="largest allowed 95th percentile depth error, voxels")
    p.set_defaults(run=run_validate)


def run_validate(args) -> int:
    import json

    import numpy as np

    from ..io.files import check_output_path, write_json
    from ..rendering.image import write_png
    from ..validate.metrics import diff_image
    from ..validate.raster import ValidationSetupError
    from ..validate.report import validate_mesh
    scene = load_scene(args)
    w, h = parse_size(args.size, "--size", 8, 8192)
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
        cut = meta.get("cut_plane")           # a flat base: compare with the solid cut there
        cut_z = None if cut is None else float(cut["z_scene"])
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
    v_mm = np.asarray(m.vertices, np.float64)
    if mpath.suffix.lower() == ".glb":      # glTF: metres, +Y up
        from ..meshing.export import glb_to_mm
        v_mm = glb_to_mm(v_mm)
    v_scene = (v_mm - offset) / scale
    from ..march.framing import frame_scene
    scene, _ = frame_scene(scene, w, h, iterations=iters)   # the scene view as render frames it
    try:
        rep, images = validate_mesh(scene, v_scene, np.asarray(m.faces), level=level, voxel=voxel,
                                    iterations=iters, views=args.views, size=(w, h), min_iou=args.min_iou,
                                    max_depth_err=args.max_depth_err, keep_images=bool(args.images),
                                    cut_z=cut_z)
    except ValidationSetupError as e:
        raise UsageError(str(e)) from None
    print(f"{'view':8s} {'IoU':>7s} {'march':>7s} {'mesh':>7s} {'bnd max':>8s} {'d med':>6s} {'d p95':>6s} {'d max':>7s}")
    for v in rep.views:
        print(f"{v.name:8s} {v.iou:7.4f} {v.march_only:7d} {v.mesh_only:7d} {v.boundary_max_px:8.1f} "
              f"{v.depth_median:6.2f} {v.depth_p95:6.2f} {v.depth_max:7.1f}  {'ok' if v.passed else 'FAIL'}")
    ve = rep.vertex_level_error["final"]
    print(f"vertex |DE - level|: median {ve['median']:.3f} vox, p95 {ve['p95']:.3f} vox")
    if cut_z is not None:
        print(f"flat base: compared with the solid cut at z = {cut_z:.4g} (scene units)")
    if (meta.get("thicken") or {}).get("thickened"):
        print(f"note: the mesh was thickened to {meta['thicken']['limit_mm']:g} mm where thinner; the march "
              "shows the unthickened surface, so those parts differ")
    print("PASS" if rep.passed else f"FAIL: {', '.join(rep.summary['views_failed'])}")
    if args.json:
        write_json(args.json, rep.to_dict())
    if args.images:
        for name, (hits, smask) in images.items():
            write_png(Path(args.images) / f"{name}.png", diff_image(hits, smask))
    return 0 if rep.passed else 1
