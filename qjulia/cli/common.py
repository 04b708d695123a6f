"""What the subcommands share: the usage error, the parser class, scene arguments and
overrides, size parsing, progress bars and the auto-detail message.

Subcommand modules import from here, never from each other.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys

import numpy as np

from ..scene import Scene, escape_radius_of

__all__ = ["UsageError", "Parser", "add_scene_args", "add_render_args", "load_scene", "parse_size",
           "Progress", "say_auto"]


class UsageError(ValueError):
    pass


class Parser(argparse.ArgumentParser):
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
            jl["bailout"] = max(scene.julia.bailout, escape_radius_of(jl["c"]) + 1e-9)
        scene = dataclasses.replace(scene, julia=dataclasses.replace(scene.julia, **jl))
    rs = {}
    if getattr(args, "size", None):
        try:
            w, h = (int(x) for x in args.size.lower().split("x"))
        except ValueError:
            raise UsageError(f"--size: expected WxH, e.g. 640x480, got {args.size!r}") from None
        rs["width"], rs["height"] = w, h  # ranges are checked by RenderSettings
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


class Progress:
    """A progress bar on stderr (tqdm), shown only when stderr is a terminal.

    Called as progress(done, total) in units of work of one phase.
    """

    def __init__(self, label: str):
        self.label = label
        self.bar = None

    def __call__(self, done: int, total: int) -> None:
        from tqdm import tqdm
        if self.bar is None:
            self.bar = tqdm(total=total, desc=self.label, file=sys.stderr, disable=None, leave=True,
                            dynamic_ncols=True)
        self.bar.total = total
        self.bar.n = done
        self.bar.refresh()
        if done >= total:
            self.bar.close()
            self.bar = None


def parse_size(text: str, name: str, lo: int = 1, hi: int = 32768) -> tuple[int, int]:
    """'WxH' -> (W, H), each in [lo, hi]; UsageError naming the flag otherwise."""
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise UsageError(f"{name}: expected WxH, e.g. 640x480, got {text!r}") from None
    if not (lo <= w <= hi and lo <= h <= hi):
        raise UsageError(f"{name}: width and height must be in [{lo}, {hi}], got {text}")
    return w, h


def say_auto(stats: dict) -> None:
    """Tell the user what iterations = "auto" chose."""
    a = stats.get("iterations_auto")
    if a:
        print(f"auto iterations: chose {stats['iterations']} (probe {a['probe_s']:.2f}s, within half a "
              f"{a['unit']} of {a['reference_iterations']} iterations)")
