"""``qjulia validate``: compare a mesh written by ``qjulia mesh`` with the ray-marched surface."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from .common import UsageError, add_camera_args, add_quiet, add_scene_args, load_scene, parse_size, progress_for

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
    add_quiet(p)
    p.set_defaults(run=run_validate)


def run_validate(args) -> int:
    import math

    import numpy as np

    from ..io.files import OutputSet, check_output_path, json_bytes
    from ..io.sniff import check_mesh_file
    from ..meshing.pipeline import read_sidecar
    from ..rendering.image import encode_png
    from ..validate.metrics import diff_image
    from ..validate.raster import ValidationSetupError, check_setup
    from ..validate.report import validate_mesh
    scene = load_scene(args)
    w, h = parse_size(args.size, "--size", 8, 8192)
    if not 1 <= args.views <= 1000:
        raise UsageError("--views: must be in [1, 1000]")
    if not 0.0 <= args.min_iou <= 1.0:   # NaN fails both comparisons
        raise UsageError(f"--min-iou: must be in [0, 1] (the overlap of two silhouettes), got {args.min_iou:g}")
    if not 0.0 < args.max_depth_err < math.inf:
        raise UsageError(f"--max-depth-err: must be a number of voxels > 0, got {args.max_depth_err:g}")
    mpath = Path(args.mesh)
    if not mpath.is_file():
        raise UsageError(f"{args.mesh}: no such mesh file")
    check_mesh_file(mpath)            # truncated, empty, another format under this name
    meta = read_sidecar(mpath)        # and it describes this very file (size and SHA-256)
    side = Path(str(mpath) + ".json")
    try:
        st = meta["stats"]
        scale, offset = float(st["scale_mm_per_unit"]), np.asarray(st["offset_mm"], float).reshape(3)
        level, voxel, iters = float(st["level"]), float(st["voxel"]), int(st["iterations"])
    except (ValueError, KeyError, TypeError, OverflowError) as e:
        raise UsageError(f"{side}: not a qjulia mesh sidecar ({type(e).__name__}: {e})") from None
    if not (all(math.isfinite(x) for x in (scale, level, voxel, *offset)) and scale > 0 and level > 0
            and voxel > 0 and iters >= 1):
        raise UsageError(f"{side}: not a qjulia mesh sidecar (scale, level, voxel or iterations out of range)")
    cut = st.get("cut_plane")           # a flat base: compare with the solid cut there
    try:
        cut_z = None if cut is None else float(cut["z_scene"])
    except (ValueError, KeyError, TypeError) as e:
        raise UsageError(f"{side}: not a qjulia mesh sidecar (cut_plane: {e})") from None
    if args.json:
        check_output_path(args.json, (".json",))
    if args.images:
        d = Path(args.images)
        if d.exists() and not d.is_dir():
            raise UsageError(f"--images: '{d}' is a file, not a directory (diff images go into a directory)")
        if not d.is_dir():
            raise UsageError(f"--images: directory '{d}' does not exist")
        check_output_path(d / "view.png", (".png",))   # a directory that takes new files
    made_from = _other_scene(meta.get("scene"), scene)
    try:
        check_setup()
    except ValidationSetupError as e:
        raise UsageError(str(e)) from None
    import trimesh
    try:
        m = trimesh.load(mpath, force="mesh")
    except Exception as e:  # trimesh raises many types for unreadable files
        msg = str(e).splitlines()[0][:120] if str(e) else ""
        raise UsageError(f"{args.mesh}: cannot read the mesh ({type(e).__name__}{': ' + msg if msg else ''})") from None
    if len(getattr(m, "faces", ())) == 0:
        raise UsageError(f"{args.mesh}: the file holds no triangles")
    if made_from:
        print(f"qjulia: warning: {side} says the mesh was made from another set ({made_from}): it is "
              "validated against this scene's set, so expect a FAIL", file=sys.stderr)
    if meta["file"] is None:   # after every check that can fail: an error stays the only line
        print(f"qjulia: warning: {side} records no size and SHA-256 of {mpath.name} (written by an older "
              "qjulia), so it cannot be checked to belong to it", file=sys.stderr)
    v_mm = np.asarray(m.vertices, np.float64)
    if mpath.suffix.lower() == ".glb":      # glTF: metres, +Y up
        from ..meshing.export import glb_to_mm
        v_mm = glb_to_mm(v_mm)
    v_scene = (v_mm - offset) / scale
    from ..march.framing import frame_scene
    scene, _ = frame_scene(scene, w, h, iterations=iters)   # the scene view as render frames it
    with progress_for(args, "validate") as progress:
        progress.phase("validate", total=args.views, unit="view")
        try:
            rep, images = validate_mesh(scene, v_scene, np.asarray(m.faces), level=level, voxel=voxel,
                                        iterations=iters, views=args.views, size=(w, h), min_iou=args.min_iou,
                                        max_depth_err=args.max_depth_err, keep_images=bool(args.images),
                                        cut_z=cut_z, boundary=(st.get("budget") or {}).get("measured"))
        except ValidationSetupError as e:
            raise UsageError(str(e)) from None
        progress.end()
    ag = rep.summary["against"]
    print(f"views (IoU, depth in voxels): against {ag['views']}")
    print(f"{'view':8s} {'IoU':>7s} {'march':>7s} {'mesh':>7s} {'bnd max':>8s} {'d med':>6s} {'d p95':>6s} {'d max':>7s}")
    for v in rep.views:
        print(f"{v.name:8s} {v.iou:7.4f} {v.march_only:7d} {v.mesh_only:7d} {v.boundary_max_px:8.1f} "
              f"{v.depth_median:6.2f} {v.depth_p95:6.2f} {v.depth_max:7.1f}  {'ok' if v.passed else 'FAIL'}")
    ve = rep.vertex_level_error["final"]
    print(f"vertex |DE - level|: median {ve['median']:.3f} vox, p95 {ve['p95']:.3f} vox (against {ag['vertex_level_error']})")
    print(f"not compared: {ag['image']['text']}")
    print(f"against {ag['set_boundary']['text']}" if ag["set_boundary"] else
          "the set's boundary (escape test): not measured for this mesh (qjulia mesh --tolerance measures it)")
    if cut_z is not None:
        print(f"flat base: compared with the solid cut at z = {cut_z:.4g} (scene units)")
    if (st.get("thicken") or {}).get("thickened"):
        print(f"note: the mesh was thickened to {st['thicken']['limit_mm']:g} mm where thinner; the march "
              "shows the unthickened surface, so those parts differ")
    print("PASS" if rep.passed else f"FAIL: {', '.join(rep.summary['views_failed'])}")
    tx = OutputSet()   # the report and the diff images: all or none
    if args.images:
        for name, (hits, smask) in images.items():
            tx.add(Path(args.images) / f"{name}.png", encode_png(diff_image(hits, smask)), allowed=(".png",))
    if args.json:
        tx.add(args.json, json_bytes(rep.to_dict()), allowed=(".json",))
    tx.commit()
    return 0 if rep.passed else 1


def _other_scene(recorded, scene) -> str:
    """How the set a mesh's sidecar records (its scene dict, or None for an old sidecar) differs
    from the scene being validated: "" when the same (or unknown), else e.g.
    "julia.c -0.2,0.8,0,0 there, -1,0.2,0,0 here". Only the keys that shape the set count
    (c, slice, its basis, bailout); camera and looks do not."""
    if not isinstance(recorded, dict) or not isinstance(recorded.get("julia"), dict):
        return ""
    from ..scene import Julia, SceneError
    try:
        there = Julia(**recorded["julia"])
    except (SceneError, TypeError, ValueError):
        return ""
    here = scene.julia

    def show(x) -> str:
        return "none" if x is None else ",".join(f"{y:g}" for y in np.ravel(np.asarray(x, float)))

    return "; ".join(f"julia.{key} {show(getattr(there, key))} there, {show(getattr(here, key))} here"
                     for key in ("c", "slice", "basis", "bailout") if getattr(there, key) != getattr(here, key))
