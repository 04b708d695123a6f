"""``qjulia mesh``: argparse and the run function; the work is in :mod:`qjulia.meshing.pipeline`."""
from __future__ import annotations

import argparse
import sys

from .common import (SIMPLIFIERS, UsageError, add_engine_args, add_material, add_quiet, add_scene_args, engine_for,
                     load_scene, parse_size, progress_for, say_auto, scene_default)

__all__ = ["add_mesh", "run_mesh", "estimate_memory_gb", "summary_lines"]


MESH_EPILOG = """examples:
  qjulia mesh examples/classic.toml -o classic.3mf
  qjulia mesh examples/classic.toml -o classic60.3mf --size-mm 60 --min-thickness-mm 0.8 \\
              --max-error 0.05mm --preview classic60.png
  qjulia mesh examples/classic.toml -o stands.3mf --size-mm 60 --flat-base --validate
  qjulia mesh examples/classic.toml -o resin.stl --size-mm 60 --flat-base --hollow 1.5
  qjulia mesh examples/basilica.toml -o thin.3mf --size-mm 30 --colors thickness
  qjulia mesh examples/crane.toml -o crane.glb --colors --resolution 384
  qjulia mesh examples/classic.toml -o classic.glb --material gold
  qjulia mesh examples/classic.toml -o print.stl --resolution 2048 --workers 2 --cache .qjulia-cache

Every run reports the wall thickness, the chord along the inward normal at each vertex
(under what 1 % and 5 % of the surface lie, the thinnest chord and where: edges, creases
and hole rims meeting a face at an acute angle measure short there; the share of the
surface thinner than a 0.4 mm nozzle and a 0.2 mm resin feature) and the bed contact.
"""


def add_mesh(sub) -> None:
    p = sub.add_parser("mesh", help="export a watertight printable mesh (STL, GLB, 3MF, PLY, OBJ)",
                       description="Mesh the surface the renderer shows into a closed, printable solid,\n"
                                   "scaled to millimetres with its lowest point on the bed (z = 0). A JSON\n"
                                   "sidecar OUT.json records the scene, stats and versions.",
                       epilog=MESH_EPILOG)
    add_scene_args(p)
    p.add_argument("-o", "--output", required=True, help="output mesh; the format follows the extension")
    p.add_argument("--resolution", type=int, metavar="N",
                   help="grid cells along the longest side (finer detail, ~N^2 time and memory) "
                        + scene_default("mesh.resolution"))
    g = p.add_mutually_exclusive_group()
    g.add_argument("--target-faces", type=int, metavar="F",
                   help="simplify to about F faces " + scene_default("mesh.target_faces"))
    g.add_argument("--max-error", metavar="E",
                   help="simplify while staying within E voxels, or E mm with a suffix: 0.1mm, measured "
                        "both ways (default: the scene's mesh.max_error, else print.tolerance_mm)")
    g.add_argument("--tolerance", type=float, metavar="MM",
                   help="error budget: choose the resolution and the simplification so that the printed mesh is "
                        "predicted within MM (symmetric Hausdorff, mm at the print size) of the converged surface, "
                        "at the least cost (the cost model of tools/speed_vs_error.py; default: none, the scene's "
                        "resolution)")
    g.add_argument("--no-simplify", action="store_true", help="export the marching-cubes mesh as is")
    p.add_argument("--simplifier", choices=SIMPLIFIERS,
                   help="simplification engine: qem (qjulia's manifold-safe quadric collapse) or pymeshlab "
                        "(the reference, slower) " + scene_default("mesh.simplifier"))
    p.add_argument("--manifold-gate", action="store_true", default=None,
                   help="also check the exported mesh with manifold3d (the validity predicate always runs) "
                        + scene_default("mesh.manifold_gate"))
    p.add_argument("--certify-error", action="store_true", default=None,
                   help="accept a simplification only when a proved upper bound of its distance from the raw "
                        "mesh, over every point both ways, is within the tolerance (slower; without it the "
                        "distance is measured at sampled points; one process or a plan of one brick, not several bricks) "
                        + scene_default("mesh.certify_error"))
    p.add_argument("--dense", action="store_true", help="sample the dense grid (the slow reference path)")
    p.add_argument("--colors", nargs="?", const="trap", choices=("trap", "iterations", "thickness"),
                   help="vertex colours: the render palette by orbit trap (the bare flag) or escape "
                        "iterations, or the wall thickness (red thinner than --min-thickness-mm, else "
                        "0.4 mm; yellow up to 1.5 times that; grey thicker); 3MF (colour groups), GLB and "
                        "PLY carry them, STL and OBJ cannot (default: none)")
    add_material(p, "; written as a GLB's PBR material (base colour, metallic, roughness), which the other "
                    "formats do not carry")
    p.add_argument("--level", type=float, metavar="L",
                   help="distance-estimate iso-level in scene units (half the thinnest strand) "
                        "(default: the scene's mesh.level; auto = half a voxel)")
    p.add_argument("--bounds", type=float, metavar="B",
                   help="half-size of the meshed cube in scene units (default: the scene's mesh.bounds; "
                        "auto = the escape ball)")
    p.add_argument("--size-mm", type=float, metavar="S", help="longest side of the print, mm "
                   + scene_default("print.size_mm"))
    p.add_argument("--min-thickness-mm", type=float, metavar="T",
                   help="thicken only the walls and strands thinner than T mm, to T (the rest keeps its "
                        "shape) " + scene_default("print.min_thickness_mm"))
    p.add_argument("--flat-base", action="store_true", default=None,
                   help="cut a flat bottom so the print stands (the longest side stays --size-mm) "
                        + scene_default("print.flat_base"))
    p.add_argument("--keep-voids", action="store_true", default=None,
                   help="keep closed cavities inside the solid (trapped resin, unprintable for FDM); by "
                        "default they are filled and counted " + scene_default("print.keep_voids"))
    p.add_argument("--hollow", type=float, metavar="WALL_MM",
                   help="hollow the thick cores for resin printing, walls at least WALL_MM thick, with "
                        "square drain holes through the bottom where the drill keeps that wall "
                        + scene_default("print.hollow_mm"))
    p.add_argument("--drain-mm", type=float, metavar="D",
                   help="width of the square drain holes of --hollow " + scene_default("print.drain_mm"))
    p.add_argument("--preview", metavar="OUT.png",
                   help="render the final mesh from the scene camera into this PNG, to see the print "
                        "before slicing (default: none)")
    p.add_argument("--max-memory-gb", type=float, default=8.0,
                   help="memory budget per process: a job estimated over it is meshed in bricks (and said so), "
                        "or refused where bricks cannot do it")
    p.add_argument("--brick", type=int, metavar="CELLS",
                   help="mesh out of core in bricks of CELLS grid cells per side, one task each (default: one "
                        "process; with --workers / --scheduler / --cache, or over the memory budget, the "
                        "largest brick whose task fits the budget)")
    add_engine_args(p, what="bricks")
    p.add_argument("--json", help="also write the mesh stats to this JSON file (default: none)")
    p.add_argument("--validate", action="store_true", help="check the mesh against the tracer after export")
    p.add_argument("--views", type=int, default=14, help="orbit views for --validate")
    p.add_argument("--validate-size", default="512x512", help="image size WxH for --validate")
    add_quiet(p)
    p.set_defaults(run=run_mesh)


def estimate_memory_gb(resolution: int, dense: bool) -> float:
    """Rough peak memory: dense float32 grid plus MC output; sparse ~ surface-proportional."""
    n = resolution + 1
    if dense:
        return 4.0 * n ** 3 * 2.2 / 1e9 + 0.3
    return 2.2 * (resolution / 1024) ** 2 + 0.3


def _simplify(args, budget, max_error_mm) -> bool:
    """Simplify unless --no-simplify, or a --tolerance budget leaves the simplifier nothing
    (max_error_mm None)."""
    return not args.no_simplify and (budget is None or max_error_mm is not None)


#: why a bricked job refuses mesh.certify_error (the bricks and seams accept at samples)
_CERTIFY_BRICKED = ("--certify-error (mesh.certify_error) needs the one-process mesher or a plan of one brick: "
                    "the path of several bricks (--brick under the resolution, or a job over --max-memory-gb) "
                    "measures the error at sampled points only")


def _refusal(flag: str, args, scene) -> str:
    """Why the CLI refuses flag (--certify-error, --dense) for a bricked job, in one line:
    --tolerance (a finer retry may need several bricks), a job over --max-memory-gb whose
    grid is one block (meshed as a bricked job, the budget's path), or several bricks."""
    if args.tolerance is not None:
        return (f"{flag} with --tolerance and --brick / --workers / --scheduler / --cache: a finer --tolerance "
                "retry may need several bricks, which do not allow it; leave out --tolerance (set --resolution) "
                "or the brick flags")
    from ..distributed.meshjob import brick_below
    n = scene.mesh.resolution
    if _over(args, scene) and brick_below(n, scene.mesh.block) is None:
        return (f"{flag}: resolution {n} needs about {estimate_memory_gb(n, args.dense):.1f} GB, over the "
                f"{args.max_memory_gb:g} GB budget, so it runs on the budget's bricked path (its grid is one "
                f"block of {scene.mesh.block} cells: it cannot be split), which does not allow {flag}; raise "
                "--max-memory-gb to run it in one process")
    return _CERTIFY_BRICKED


def _over(args, scene) -> bool:
    """Whether the one-process estimate at scene's resolution is over --max-memory-gb."""
    return estimate_memory_gb(scene.mesh.resolution, args.dense) > args.max_memory_gb


def _check_scheduler(address: str) -> None:
    """UsageError (one line) unless address is a scheduler address Dask's client accepts:
    a known scheme (tcp:// when none) and host:port (port 1..65535; inproc:// any name);
    nothing is connected."""
    from distributed.comm import parse_address, parse_host_port
    from distributed.comm.registry import backends
    try:
        proto, loc = parse_address(address)
        if proto not in backends:
            raise ValueError(f"unknown scheme {proto}:// (known: {', '.join(sorted(backends))})")
        if proto != "inproc":
            host, port = parse_host_port(loc)
            if not host or not 1 <= int(port) <= 65535:
                raise ValueError("expected host:port with a port in [1, 65535]")
        elif not loc:
            raise ValueError("expected inproc://NAME")
    except (ValueError, TypeError) as e:
        raise UsageError(f"--scheduler: not a scheduler address ({e}): expected e.g. tcp://10.0.0.5:8786, "
                         f"got {address!r}") from None


def _in_bricks(args, scene, bricked: bool, said: set | None = None) -> bool:
    """Whether the job at scene's resolution meshes in bricks: asked for (bricked), or its
    one-process estimate is over --max-memory-gb (said on stderr once per resolution kept in
    said, bricks asked for or not; a UsageError in one line when the job cannot be bricked)."""
    said = set() if said is None else said
    n = scene.mesh.resolution
    est = estimate_memory_gb(n, args.dense)
    if est <= args.max_memory_gb:
        return bricked
    why = _unbrickable(scene, args.dense)
    if why:
        raise UsageError(f"resolution {n}{' (dense)' if args.dense else ''} needs about {est:.1f} GB, over "
                         f"the {args.max_memory_gb:g} GB budget, and cannot be bricked ({why}); raise "
                         "--max-memory-gb to run it anyway")
    if not args.quiet and n not in said:
        print(f"qjulia: resolution {n} needs about {est:.1f} GB in one process, over the "
              f"{args.max_memory_gb:g} GB budget: meshing in bricks (--brick CELLS sets their edge, "
              "--workers N runs them in parallel)", file=sys.stderr)
    said.add(n)
    return True


def _brick(args, scene) -> int | None:
    """The brick edge (cells) a bricked job at scene's resolution asks for: --brick; else,
    when its one-process estimate is over --max-memory-gb (whatever the engine and cache
    flags), a brick under the grid (meshjob.brick_below, at most choose_brick's), so that
    its plan is several bricks and never the one-process job the budget refused; else None
    (choose_brick: the largest that fits --max-memory-gb)."""
    if args.brick is not None:
        return args.brick
    if not _over(args, scene):
        return None
    from ..distributed.meshjob import brick_below, choose_brick
    n, bs = scene.mesh.resolution, scene.mesh.block
    b, below = choose_brick(n, bs, args.max_memory_gb), brick_below(n, bs)
    return b if below is None else min(b, below)


def _one_brick(args, scene, brick: int | None) -> bool:
    """Whether a bricked job at scene's resolution with that brick is one brick (meshjob.Bricks.one)."""
    from ..distributed.meshjob import Bricks
    return Bricks(brick=brick, memory_gb=args.max_memory_gb).one(scene.mesh.resolution, scene.mesh.block)


def _unbrickable(scene, dense: bool) -> str | None:
    """Why the bricked job cannot mesh this scene (its own rule, meshjob.refuse_unbrickable),
    or None."""
    from ..distributed.meshjob import BrickError, refuse_unbrickable
    try:
        refuse_unbrickable(scene, None, dense=dense)
    except BrickError as e:
        return str(e)
    return None


def mesh_budget_message(b: dict) -> str:
    """The line reporting a --tolerance budget, from its figures: the split, then the measured
    max distance to the converged surface both ways, "met" exactly when it is <= the tolerance."""
    m = b["measured"]
    probe = (f" at level {b['level_voxels']:g} voxel, from a probe mesh at {b['probe']['resolution']} measured "
             f"{b['probe']['raw_max_mm']:.3g} mm" if "probe" in b else "")
    tries = f" ({len(b['tries'])} tries)" if len(b.get("tries", ())) > 1 else ""
    split = (f"resolution {b['resolution']}{tries} (raw mesh predicted within {b['predicted_raw_mm']:.3g} mm of the "
             f"converged surface{probe}), " + (f"simplified within {b['simplify_tolerance_mm']:.3g} mm of it"
                              if b["simplify_tolerance_mm"] > 0 else "not simplified (no budget left for it)"))
    meas = (f"measured against the converged surface (the set's boundary at {m['iterations']} iterations): max "
            f"{m['max_mm']:.3g} mm (surface to mesh {m['surface_to_mesh_max_mm']:.3g} mm over {m['surface_points']} "
            f"boundary points from rays and vertex walks, mesh to surface at most {m['mesh_to_surface_max_mm']:.3g} mm over "
            f"{m['vertices']} vertices)")
    verdict = "met" if m["max_mm"] <= b["tolerance_mm"] else "NOT met"
    return f"budget {b['tolerance_mm']:g} mm {verdict}: {split}; {meas}"


def run_mesh(args) -> int:
    import dataclasses
    from ..meshing.export import COLOR_FORMATS, MATERIAL_FORMATS
    from ..meshing.pipeline import mesh, output_paths
    from ..meshing.repair import MeshError
    scene = load_scene(args)
    out, _, _ = output_paths(args.output, args.json)   # the mesh, its sidecar and --json: before any work
    if args.colors and out.suffix.lower() not in COLOR_FORMATS:
        raise UsageError(f"--colors: {out.suffix.lower()} files carry no vertex colours; write "
                         f"{', '.join(COLOR_FORMATS)} (3MF keeps them for colour printers)")
    if args.material is not None and out.suffix.lower() not in MATERIAL_FORMATS:
        raise UsageError(f"--material: {out.suffix.lower()} files carry no material; write "
                         f"{', '.join(MATERIAL_FORMATS)} (or leave --material out)")
    if args.preview:
        from ..io.files import check_outputs
        check_outputs((args.preview, (".png",)), (args.output, None))
    if args.validate or args.preview:   # what they need, before the meshing they would throw away
        from ..validate.raster import ValidationSetupError, check_setup
        flag = "--validate" if args.validate else "--preview"
        try:
            check_setup()
        except ValidationSetupError as e:
            raise UsageError(f"{flag}: {e}") from None
    if args.validate:
        w, h = parse_size(args.validate_size, "--validate-size", 8, 8192)
        if not 1 <= args.views <= 1000:
            raise UsageError("--views: must be in [1, 1000]")
    mkw = {}
    if args.resolution is not None:
        mkw["resolution"] = args.resolution
    if args.level is not None:
        mkw["level"] = args.level
    if args.bounds is not None:
        mkw["bounds"] = args.bounds
    if args.simplifier is not None:
        mkw["simplifier"] = args.simplifier
    if args.manifold_gate:
        mkw["manifold_gate"] = True
    if args.certify_error:
        mkw["certify_error"] = True
    if mkw:
        scene = dataclasses.replace(scene, mesh=dataclasses.replace(scene.mesh, **mkw))
    pkw = {}
    if args.size_mm is not None:
        pkw["size_mm"] = args.size_mm
    if args.min_thickness_mm is not None:
        pkw["min_thickness_mm"] = args.min_thickness_mm
    if args.flat_base:
        pkw["flat_base"] = True
    if args.keep_voids:
        pkw["keep_voids"] = True
    if args.hollow is not None:
        pkw["hollow_mm"] = args.hollow
    if args.drain_mm is not None:
        pkw["drain_mm"] = args.drain_mm
    if pkw:
        scene = dataclasses.replace(scene, print=dataclasses.replace(scene.print, **pkw))
    if args.scheduler is not None:   # its syntax, before any work (a one-brick plan never connects)
        _check_scheduler(args.scheduler)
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
    bricked = asked = (args.brick is not None or args.workers is not None or args.scheduler is not None
                       or args.cache is not None)
    budget = None
    if args.tolerance is not None:
        if not (args.tolerance > 0 and args.tolerance < float("inf")):
            raise UsageError(f"--tolerance: expected a number of mm > 0, got {args.tolerance:g}")
        if args.resolution is not None:
            raise UsageError("--tolerance chooses the resolution: leave out --resolution")
        if asked:   # with a brick flag no --tolerance plan is one brick the CLI allows: refused before the probe
            why = _unbrickable(scene, args.dense)
            if why or scene.mesh.certify_error:
                raise UsageError(_refusal("--certify-error" if not why else "--dense" if args.dense
                                          else 'thickening with mesh.keep "largest"', args, scene))
        from ..validate.budget import choose_mesh, probe_mesh
        base_scene = scene
        scene, budget = choose_mesh(scene, args.tolerance, probe=probe_mesh(scene))
        max_error_mm = budget["simplify_tolerance_mm"] or None
    # a plan of one brick is the one-process job: it allows what that job does (not after a
    # --tolerance retry, which may need several bricks)
    # (nor over --max-memory-gb: that job is the budget's, several bricks whatever the flags)
    one = asked and budget is None and not _over(args, scene) and _one_brick(args, scene, _brick(args, scene))
    if bricked and not one and not _over(args, scene):   # why a bricked job cannot run, before any work
        why = _unbrickable(scene, args.dense)           # (over the budget: _in_bricks says why)
        if why:
            raise UsageError(f"--brick / --workers / --scheduler / --cache mesh in bricks, but {why}")
    if args.brick is not None and args.brick < 8:
        raise UsageError(f"--brick: must be >= 8 cells, got {args.brick}")
    if scene.mesh.certify_error and not one and (bricked or _over(args, scene)):   # before the budget line
        raise UsageError(_refusal("--certify-error", args, scene))
    said = set()   # the resolutions whose budget line was said
    bricked = _in_bricks(args, scene, bricked, said)
    eng_args = args
    if one and (args.workers is not None or args.scheduler is not None) and (args.workers is None
                                                                          or 1 <= args.workers <= 1024):
        # one brick runs in this process (the driver's threads beat one single-threaded worker): no cluster
        eng_args = argparse.Namespace(**{**vars(args), "workers": None, "scheduler": None})
        if not args.quiet:
            print(f"qjulia: resolution {scene.mesh.resolution} is one brick: meshing in this process, no "
                  f"{'cluster started' if args.workers is not None else 'connection to the scheduler'} "
                  "(--brick CELLS under the resolution runs bricks on the workers)", file=sys.stderr)
    with engine_for(eng_args) as engine, progress_for(args, "mesh") as progress:
        def make(scene, max_error_mm):
            try:
                if _in_bricks(args, scene, bricked, said):   # a finer --tolerance retry may need bricks
                    if scene.mesh.certify_error and not one:
                        raise UsageError(_refusal("--certify-error", args, scene))
                    from ..distributed.meshjob import BrickError, mesh_bricked
                    try:
                        return mesh_bricked(scene, engine=engine, brick=_brick(args, scene), dense=args.dense,
                                            target_faces=args.target_faces,
                                            max_error=max_error,
                                            max_error_mm=max_error_mm, simplify=_simplify(args, budget, max_error_mm), colors=args.colors,
                                            cache=args.cache, memory_gb=args.max_memory_gb, progress=progress)
                    except BrickError as e:
                        raise UsageError(str(e)) from None
                return mesh(scene, dense=args.dense, target_faces=args.target_faces, max_error=max_error,
                            max_error_mm=max_error_mm, simplify=_simplify(args, budget, max_error_mm), colors=args.colors,
                            progress=progress)
            except MeshError as e:
                raise UsageError(str(e)) from None
        if budget is None:
            res = make(scene, max_error_mm)
        else:   # measured against the converged surface; a miss meshes again on a finer grid
            from ..validate.budget import meet_mesh
            res, budget = meet_mesh(base_scene, args.tolerance, make, chosen=(scene, budget))
            res.stats["budget"] = budget
        v_scene = res.to_scene(res.vertices)
        if args.validate:
            from ..march.framing import frame_scene
            from ..validate.report import validate_mesh
            progress.phase("validate", total=args.views, unit="view")
            framed, _ = frame_scene(scene, w, h, iterations=res.stats["iterations"])   # the render's scene view
            cut = res.stats["cut_plane"]
            rep, _ = validate_mesh(framed, v_scene, res.faces, level=res.level, voxel=res.voxel,
                                   iterations=res.stats["iterations"], views=args.views, size=(w, h),
                                   raw_vertices=res.raw_vertices if res.stats["simplified"] else None,
                                   cut_z=cut["z_scene"] if cut else None)
            res.stats["validation"] = {**rep.summary, "vertex_level_error": rep.vertex_level_error,
                                       "views": len(rep.views), "size": [w, h]}
        extra = []
        if args.preview:   # written with the mesh and its sidecar, as one output set
            from ..march.framing import frame_scene
            from ..rendering.image import encode_png
            from ..validate.preview import render_preview
            from ..validate.raster import ValidationSetupError
            progress.phase("preview", total=1, unit="image")
            rs = scene.render
            framed, _ = frame_scene(scene, rs.width, rs.height, iterations=res.stats["iterations"])
            try:
                img = render_preview(framed, v_scene, res.faces, res.colors)
            except ValidationSetupError as e:
                raise UsageError(f"--preview: {e}") from None
            extra.append((args.preview, encode_png(img)))
        res.save(out, json=args.json, progress=progress, extra=extra)
    s = res.stats
    say_auto(s)
    if budget is not None:
        print(mesh_budget_message(budget))
    # (--certify-error's hint only where the CLI allows the flag: no bricks, or one brick it allows)
    for line in summary_lines(out, s, certify_hint="bricks" not in s or one):
        print(line)
    if args.validate:
        v = s["validation"]
        print(f"validation: min IoU {v['min_iou']:.4f}, worst median depth {v['max_depth_median']:.2f} vox, "
              f"worst p95 {v['max_depth_p95']:.2f} vox: {'PASS' if v['passed'] else 'FAIL ' + ', '.join(v['views_failed'])}")
    return 0


def _worker_compile(w: dict | None) -> str:
    """What the job's worker processes compiled (numba, on a cold cache), for the bricks line."""
    if not w or not w.get("kernels"):
        return ""
    n = int(w["kernels"])
    return (f"; the workers compiled {n} kernel{'s' if n != 1 else ''} in {w['cpu_seconds']:.1f} CPU-s "
            "(the first run: numba caches them for later runs)")


def _pct(x: float) -> str:
    return f"{100 * x:.2f}%"


def summary_lines(out, s: dict, certify_hint: bool = True) -> list[str]:
    """What ``qjulia mesh`` prints after writing: the mesh, its bodies and size, the wall
    thickness, the bed contact, and the thickening and hollowing when they ran. certify_hint:
    a sampled error points to --certify-error (where the CLI allows it for this job; never for
    several bricks)."""
    simp = ""
    if s["simplified"] and "hausdorff_mm" in s:
        how = ("a proved bound" if s.get("hausdorff_method") == "certified"
               else "at sampled points" if not certify_hint or "bricks" in s and not s["bricks"].get("one_brick")
               # (several bricks refuse --certify-error; one brick allows it)
               else "at sampled points; --certify-error for a proved bound")
        simp = (f" (of {s['faces_raw']}, within {s['hausdorff_mm'][0]:.3g} / {s['hausdorff_mm'][1]:.3g} mm "
                f"of the raw mesh, {how})")
    elif s["simplified"]:
        simp = f" (of {s['faces_raw']})"
    lo, hi = s["bbox"]
    size = " x ".join(f"{b - a:.2f}" for a, b in zip(lo, hi))
    nb = s["bodies"]
    bodies = f"{nb} bod{'y' if nb == 1 else 'ies'}, genus {s['genus']}"
    if nb > 1:
        bodies += f" ({', '.join(str(g) for g in s['genus_bodies'][:8])}{', ...' if nb > 8 else ''})"
    if s["voids"]:
        bodies += f", {s['voids']} void{'s' if s['voids'] != 1 else ''} kept"
    if s["voids_dropped"]:
        bodies += f", {s['voids_dropped']} void{'s' if s['voids_dropped'] != 1 else ''} filled"
    lines = [f"wrote {out}: {s['faces']} faces{simp}, {bodies}, {size} mm, volume {s['volume']:.1f} mm^3, "
             f"{s['elapsed_s'] + s['phase_s']['write']:.2f}s, {100 * s['eval_fraction']:.1f}% of dense evaluations"]
    t = s["thickness"]
    at = t.get("min_at_mm")
    where = "" if at is None else " at (" + ", ".join(f"{x:.1f}" for x in at) + ") mm"
    th = (f"wall thickness (chord along the inward normal at each vertex): 1% of the surface is thinner than "
          f"{t['p1_mm']:.3g} mm, 5% than {t['p5_mm']:.3g} mm, the thinnest chord {t['min_mm']:.3g} mm{where}; "
          f"surface under 0.4 mm (FDM nozzle) {_pct(t['below_mm']['fdm_0.4'])}, under 0.2 mm (resin) "
          f"{_pct(t['below_mm']['resin_0.2'])}")
    if "limit_mm" in t:
        th += f", under {t['limit_mm']:g} mm {_pct(t['below_limit'])}"
    lines.append(th)
    c = s["bed_contact"]
    lines.append(f"bed contact: {c['area_mm2']:.1f} mm^2 in {c['islands']} island{'s' if c['islands'] != 1 else ''}"
                 + ("" if s["cut_plane"] is None else " (flat base)"))
    b = s.get("bricks")
    if b and b.get("one_brick"):
        lines.append(f"bricks: one brick of {b['brick']} cells (the whole grid), run {b['engine']}: the one-process "
                     f"job, {'computed' if b['computed']['brick'] else 'taken from the cache'}")
    elif b:
        comp = b["computed"]
        lines.append(f"bricks: {b['brick']} cells ({b['bricks_per_axis']}^3 grid), {b['brick_tasks']} brick tasks in "
                     f"{b['rounds']} round{'s' if b['rounds'] != 1 else ''} on {b['engine']}; computed "
                     f"{comp['brick'] + comp.get('thick', 0)} bricks and {comp['seed']} seed tasks, {b['cached']} from the cache"
                     + _worker_compile(b.get("worker_compile")))
    k = s.get("thicken")
    if k:
        lines.append(f"thickened to {k['limit_mm']:g} mm where thinner (walls and strands, by the chord at each "
                     "vertex): " + ((f"volume +{_pct(k['volume_added'])}"
                                     + (f", genus {k['genus_before']} -> {k['genus_after']}"
                                        if k.get("genus_before") is not None else ""))
                                    if k["thickened"] else "nothing was thinner"))
    hl = s.get("hollow")
    if hl and hl["cavities"]:
        lines.append(f"hollowed: {hl['cavities']} cavit{'y' if hl['cavities'] == 1 else 'ies'} at least "
                     f"{hl['min_wall_mm']:.3g} mm inside the outer surface (at {'its' if hl['cavities'] == 1 else 'their'} "
                     f"vertices), {hl['holes']} square drain hole{'s' if hl['holes'] != 1 else ''} {hl['drain_mm']:g} mm "
                     f"wide; resin saved {hl['resin_saved_mm3']:.1f} mm^3 ({_pct(hl['resin_saved'])})")
    return lines
