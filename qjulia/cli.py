"""Command line: ``qjulia render|info|mesh|validate``. Nothing numerical lives here.

``main(argv=None) -> int``: 0 success, 1 a check failed (validate), 2 bad input,
130 interrupted. Errors are one line on stderr, never a traceback.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from .scene import Scene, SceneError

__all__ = ["main"]


class UsageError(ValueError):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2
        raise UsageError(message)


# ----------------------------------------------------------------------------
# scene overrides shared by the subcommands

def _floats(text: str, n: int, name: str) -> tuple[float, ...]:
    try:
        v = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise UsageError(f"{name}: expected {n} comma-separated numbers, got {text!r}") from None
    if len(v) != n:
        raise UsageError(f"{name}: expected {n} comma-separated numbers, got {len(v)}")
    return v


def add_scene_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("scene", help="scene TOML file")
    p.add_argument("--c", help="quaternion constant r,i,j,k, or 'random' (see --seed)")
    p.add_argument("--seed", type=int, default=0, help="seed for --c random (default 0)")
    p.add_argument("--iterations", help="max iterations N, or 'auto'")
    p.add_argument("--bailout", type=float, help="DE escape radius |q|")
    p.add_argument("--slice", type=float, help="w offset of the 3D slice")


def add_render_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--size", help="image size WxH, e.g. 800x600")
    p.add_argument("--ssaa", type=int, help="n x n samples per pixel")
    p.add_argument("--mode", help="shaded|steps|depth|normals|iterations")
    p.add_argument("--exposure", action="store_true", default=None, help="stretch value maps over hit pixels")
    p.add_argument("--epsilon", help="'pixel' or a fixed hit threshold")
    p.add_argument("--step-scale", type=float)
    p.add_argument("--max-steps", type=int)
    p.add_argument("--shadows", help="none|hard|soft")
    p.add_argument("--palette", help="none|trap|iterations")
    p.add_argument("--fov", type=float, help="vertical field of view, degrees")
    p.add_argument("--bit-depth", type=int, help="PNG bits per channel: 8 or 16")
    p.add_argument("--backend", default="numba", choices=("numba", "numpy"))


def load_scene(args) -> Scene:
    scene = Scene.from_toml(args.scene)
    jl = {}
    if args.c is not None:
        if args.c == "random":
            rng = np.random.default_rng(args.seed)
            jl["c"] = tuple(float(x) for x in np.round(rng.uniform(-1, 1, 4), 6))
        else:
            jl["c"] = _floats(args.c, 4, "--c")
    if args.iterations is not None:
        if args.iterations == "auto":
            jl["iterations"] = "auto"
        else:
            try:
                jl["iterations"] = int(args.iterations)
            except ValueError:
                raise UsageError(f"--iterations: expected an integer or 'auto', got {args.iterations!r}") from None
    if args.bailout is not None:
        jl["bailout"] = args.bailout
    if args.slice is not None:
        jl["slice"] = args.slice
    if jl:
        if "c" in jl and "bailout" not in jl:
            from .scene import escape_radius_of
            jl["bailout"] = max(scene.julia.bailout, escape_radius_of(jl["c"]) + 1e-9)
        scene = dataclasses.replace(scene, julia=dataclasses.replace(scene.julia, **jl))
    rs = {}
    if getattr(args, "size", None):
        try:
            w, h = (int(x) for x in args.size.lower().split("x"))
        except ValueError:
            raise UsageError(f"--size: expected WxH, e.g. 640x480, got {args.size!r}") from None
        rs["width"], rs["height"] = w, h
    for name in ("ssaa", "mode", "exposure", "step_scale", "max_steps", "shadows", "palette", "bit_depth"):
        v = getattr(args, name, None)
        if v is not None:
            rs[name] = v
    if getattr(args, "epsilon", None) is not None:
        if args.epsilon == "pixel":
            rs["epsilon"] = "pixel"
        else:
            try:
                rs["epsilon"] = float(args.epsilon)
            except ValueError:
                raise UsageError(f"--epsilon: expected 'pixel' or a number, got {args.epsilon!r}") from None
    if rs:
        scene = dataclasses.replace(scene, render=dataclasses.replace(scene.render, **rs))
    if getattr(args, "fov", None) is not None:
        scene = dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, fov=args.fov))
    return scene


class _Progress:
    """A one-line progress bar on stderr, only when stderr is a terminal."""

    def __init__(self, label: str):
        self.label = label
        self.on = sys.stderr.isatty()
        self.t0 = time.perf_counter()

    def __call__(self, done: int, total: int) -> None:
        if not self.on:
            return
        frac = done / max(total, 1)
        bar = "#" * int(30 * frac)
        sys.stderr.write(f"\r{self.label} [{bar:<30}] {100 * frac:5.1f}% {time.perf_counter() - self.t0:6.1f}s")
        if done >= total:
            sys.stderr.write("\n")
        sys.stderr.flush()


# ----------------------------------------------------------------------------
# subcommands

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
    from .export import check_output_path, write_json
    from .image import write_buffers, write_png
    from .renderer import render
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
    res = render(scene, backend=args.backend, progress=_Progress("render"))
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


def say_auto(stats: dict) -> None:
    """Tell the user what iterations = "auto" chose."""
    a = stats.get("iterations_auto")
    if a:
        print(f"auto iterations: chose {stats['iterations']} (probe {a['probe_s']:.2f}s, within half a "
              f"{a['unit']} of {a['reference_iterations']} iterations)")


def add_info(sub) -> None:
    p = sub.add_parser("info", help="R(c), dust or connected, bounds, settings")
    add_scene_args(p)
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.set_defaults(run=run_info)


def run_info(args) -> int:
    from .de import is_dust
    scene = load_scene(args)
    j = scene.julia
    r = j.escape_radius
    info = {
        "c": list(j.c), "slice": j.slice, "escape_radius": r, "slice_radius": j.slice_radius,
        "bounds": [[-j.slice_radius] * 3, [j.slice_radius] * 3],
        "connected": not is_dust(j.c), "iterations": j.iterations, "bailout": j.bailout,
        "render": dataclasses.asdict(scene.render), "mesh": dataclasses.asdict(scene.mesh),
        "print": dataclasses.asdict(scene.print),
    }
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    kind = "connected" if info["connected"] else "dust (totally disconnected: the DE oversteps, safe steps are used)"
    print(f"c            = ({', '.join(f'{x:g}' for x in j.c)})")
    print(f"set          : {kind}")
    print(f"R(c)         = {r:.6g}   slice w0 = {j.slice:g}   slice radius = {j.slice_radius:.6g}")
    b = j.slice_radius
    print(f"bounds       = [{-b:.4g}, {b:.4g}]^3")
    print(f"iterations   = {j.iterations}   bailout = {j.bailout:g}")
    rs = scene.render
    print(f"render       : {rs.width}x{rs.height} ssaa {rs.ssaa}, eps {rs.epsilon}, step {rs.step_scale}, mode {rs.mode}")
    ms = scene.mesh
    print(f"mesh         : resolution {ms.resolution}, level {ms.level}, voxel {2 * b / ms.resolution:.4g}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="qjulia", description=__doc__.splitlines()[0])
    from . import __version__
    p.add_argument("--version", action="version", version=f"qjulia {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    add_render(sub)
    add_info(sub)
    from . import cli_mesh
    cli_mesh.add_mesh(sub)
    cli_mesh.add_validate(sub)
    return p


def _join_negative_values(argv: list[str]) -> list[str]:
    """Let '--c -1,0.2,0,0' work: argparse would read '-1,...' as an option."""
    out, i = [], 0
    while i < len(argv):
        a = argv[i]
        if a.startswith("--") and "=" not in a and i + 1 < len(argv):
            nxt = argv[i + 1]
            if len(nxt) > 1 and nxt[0] == "-" and (nxt[1].isdigit() or nxt[1] == "."):
                out.append(f"{a}={nxt}")
                i += 2
                continue
        out.append(a)
        i += 1
    return out


def main(argv=None) -> int:
    from .export import OutputError
    argv = _join_negative_values(list(sys.argv[1:] if argv is None else argv))
    try:
        args = build_parser().parse_args(argv)
        return int(args.run(args))
    except (UsageError, SceneError, OutputError) as e:
        print(f"qjulia: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("qjulia: interrupted; no output was written", file=sys.stderr)
        return 130
    except SystemExit as e:  # --help / --version
        return int(e.code or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
