"""What the subcommands share: the usage error, the parser class and its help format,
scene, camera and render arguments and the overrides they make, size parsing, progress
(tqdm bars on a terminal, phase lines through logging otherwise, nothing with --quiet)
and the auto-detail message.

Subcommand modules import from here, never from each other.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from contextlib import ExitStack, contextmanager

from ..io.progress import LogReporter, Reporter, watch_compiles
from ..scene import (MATERIALS, RENDER_MODES, SIMPLIFIERS, Camera, Julia, MeshSettings, PrintSettings, RenderSettings,
                     Scene, escape_radius_of)

__all__ = ["SIMPLIFIERS", "UsageError", "Parser", "HelpFormatter", "scene_default", "add_scene_args", "add_render_args",
           "add_camera_args", "add_quiet", "load_scene", "parse_size", "TqdmReporter", "progress_for", "say_auto",
           "add_engine_args", "engine_for"]


class UsageError(ValueError):
    pass


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Descriptions and epilogs keep their line breaks; every option's help ends with its
    default ("(default: ...)", "(default: off)" for flags) or "(required)", unless the
    help text already says what the default is."""

    def _get_help_string(self, action):
        h = action.help or ""
        if (not action.option_strings or action.default is argparse.SUPPRESS or "default" in h
                or isinstance(action, (argparse._HelpAction, argparse._VersionAction))):
            return h
        if action.required:
            return f"{h} (required)"
        if action.default is False or (action.default is None and isinstance(action, argparse._StoreConstAction)):
            return f"{h} (default: off)"
        if action.default is None:
            return h
        return f"{h} (default: %(default)s)"


class Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message):  # one line, exit 2
        raise UsageError(message)


_SECTIONS = {"julia": Julia, "camera": Camera, "render": RenderSettings, "mesh": MeshSettings,
             "print": PrintSettings}


def _show(v) -> str:
    if isinstance(v, (tuple, list)):
        return ",".join(f"{x:g}" for x in v)
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, bool):
        return "on" if v else "off"
    return str(v)


def scene_default(*keys: str) -> str:
    """Help text for an option that overrides scene keys: "(default: the scene's KEY, else V)",
    V the built-in default used when the scene does not set KEY (percent signs escaped)."""
    vals = []
    for k in keys:
        sec, name = k.split(".")
        vals.append(_show(getattr(_SECTIONS[sec](), name)))
    text = f"(default: the scene's {' x '.join(keys)}, else {'x'.join(vals)})"
    return text.replace("%", "%%")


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
    p.add_argument("scene", help="scene TOML file (examples/ holds eight to start from)")
    p.add_argument("--c", metavar="R,I,J,K",
                   help="the quaternion constant c of q <- q^2 + c; 'random' draws a c whose set is "
                        "connected (one solid body), 'random-dust' one that is dust (a cloud of pieces); "
                        "both print the c they drew (see --seed, and qjulia cmap to choose c by looking) "
                        + scene_default("julia.c"))
    p.add_argument("--seed", type=int, default=0, help="seed (>= 0) of --c random / random-dust; each seed is a "
                                                         "different c")
    p.add_argument("--iterations", metavar="N",
                   help="iterations of q <- q^2 + c (more = finer detail, slower), or 'auto' for the "
                        "fewest that change nothing visible " + scene_default("julia.iterations"))
    p.add_argument("--bailout", type=float, metavar="B",
                   help="escape radius |q| of the distance estimate (larger = more accurate) "
                        + scene_default("julia.bailout"))
    p.add_argument("--slice", type=float, metavar="W",
                   help="4th coordinate of the 3D slice through the 4D set " + scene_default("julia.slice"))


def add_camera_args(p: argparse.ArgumentParser) -> None:
    from ..march.framing import MARGIN   # (the commands with a camera: not at import, the mesher has none)
    p.add_argument("--orbit", metavar="AZ,EL",
                   help="view from azimuth AZ and elevation EL in degrees around the look-at point: "
                        "0,0 looks from -y, 90,0 from +x, 0,90 from above (default: the scene's direction "
                        "from camera.look_at to camera.position)")
    p.add_argument("--distance", metavar="D",
                   help="eye distance from the look-at point in scene units, or 'auto' to fit the set "
                        f"into the view with a {100 * MARGIN:.0f}%% margin " + scene_default("camera.distance"))
    p.add_argument("--zoom", type=float, metavar="Z",
                   help="magnify Z times (narrows the field of view; the eye stays put) "
                        + scene_default("camera.zoom"))
    p.add_argument("--look-at", metavar="X,Y,Z",
                   help="the point the camera looks at and orbits " + scene_default("camera.look_at"))
    p.add_argument("--fov", type=float, metavar="DEG",
                   help="vertical field of view, degrees " + scene_default("camera.fov"))


def add_material(p: argparse.ArgumentParser, what: str = "") -> None:
    """--material NAME (one of MATERIALS), for render and mesh alike; what: how the mesh uses it."""
    p.add_argument("--material", choices=tuple(MATERIALS),
                   help="named look: " + ", ".join(MATERIALS) + " (classic is the original grey-blue "
                        "plastic)" + what + " " + scene_default("render.material"))


def add_render_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--size", metavar="WxH", help="image size in pixels, e.g. 800x600 "
                   + scene_default("render.width", "render.height"))
    p.add_argument("--ssaa", type=int, metavar="N",
                   help="N x N samples per pixel (smoother edges, N^2 times the work) " + scene_default("render.ssaa"))
    p.add_argument("--mode", choices=RENDER_MODES,
                   help="shaded surface, or a value map: steps (distance evaluations per pixel), depth "
                        "(near = bright), normals, iterations (escape count at the surface) "
                        + scene_default("render.mode"))
    p.add_argument("--exposure", nargs="?", const="on", choices=("auto", "on", "off"),
                   help="brightness range of value maps: auto stretches the 1st to 99th percentile, "
                        "on (the bare flag) the min to max, off uses the fixed range "
                        + scene_default("render.exposure"))
    p.add_argument("--epsilon", metavar="pixel|X",
                   help="hit threshold: 'pixel' (half a pixel's footprint, growing with distance) or a "
                        "fixed distance in scene units " + scene_default("render.epsilon"))
    p.add_argument("--step-scale", type=float, metavar="K",
                   help="each step is K times the distance estimate; smaller is safer for thin parts and "
                        "slower (dust sets use at most 0.4) " + scene_default("render.step_scale"))
    p.add_argument("--max-steps", type=int, metavar="N",
                   help="steps per ray before giving up (such rays count as hits) "
                        + scene_default("render.max_steps"))
    p.add_argument("--shadows", choices=("none", "hard", "soft"), help="shadow rays towards each light "
                   + scene_default("render.shadows"))
    add_material(p)
    p.add_argument("--palette", choices=("none", "trap", "iterations"),
                   help="surface colouring: trap (how close each point's orbit comes to 0), iterations "
                        "(escape count), none (the material's plain colour) " + scene_default("render.palette"))
    p.add_argument("--ao", choices=("none", "steps", "trap", "de"),
                   help="ambient occlusion (darker crevices): de samples the distance estimate along the "
                        "normal; steps and trap are cheaper stand-ins " + scene_default("render.ao"))
    p.add_argument("--fog", type=float, metavar="F",
                   help="depth fog towards the background, F per set radius of depth; 0 = none, 1 = "
                        "noticeable " + scene_default("render.fog"))
    p.add_argument("--glow", type=float, metavar="G",
                   help="halo around the silhouette; 0 = none, 0.5 = clearly visible " + scene_default("render.glow"))
    p.add_argument("--transparent", action="store_const", const=True,
                   help="transparent background: RGBA PNG, alpha = the set's coverage "
                        + scene_default("render.transparent"))
    p.add_argument("--bit-depth", type=int, choices=(8, 16), help="PNG bits per channel "
                   + scene_default("render.bit_depth"))
    p.add_argument("--backend", default="numba", choices=("numba", "numpy"),
                   help="numba (compiled kernels) or numpy (the slow reference twin, for checking)")


def _word_or_number(text: str, word: str, convert, name: str, what: str):
    """word itself, or text converted by convert (int or float); UsageError naming the flag."""
    if text == word:
        return word
    try:
        return convert(text)
    except ValueError:
        raise UsageError(f"{name}: expected {what} or '{word}', got {text!r}") from None


def _random_c(args) -> tuple[float, ...]:
    from ..fractal.classify import random_c
    if args.seed < 0:
        raise UsageError(f"--seed: must be >= 0, got {args.seed}")
    dust = args.c == "random-dust"
    c = random_c(args.seed, dust=dust)
    if getattr(args, "json", None) is not True:  # not while stdout carries JSON
        print(f"random c (seed {args.seed}): ({', '.join(f'{x:g}' for x in c)}), "
              f"{'dust' if dust else 'connected'}; keep it with --c {','.join(f'{x:g}' for x in c)}")
    return c


def _camera_overrides(args, cam: Camera) -> Camera:
    from ..march.camera import orbit_spec
    kw = {}
    if getattr(args, "look_at", None) is not None:
        kw["look_at"] = _floats(args.look_at, 3, "--look-at")
    if getattr(args, "fov", None) is not None:
        kw["fov"] = args.fov
    if getattr(args, "zoom", None) is not None:
        kw["zoom"] = args.zoom
    if getattr(args, "distance", None) is not None:
        kw["distance"] = _word_or_number(args.distance, "auto", float, "--distance", "a number")
    if kw:
        cam = dataclasses.replace(cam, **kw)
    if getattr(args, "orbit", None) is not None:
        az, el = _floats(args.orbit, 2, "--orbit")
        if not -90.0 <= el <= 90.0:
            raise UsageError(f"--orbit: elevation must be in [-90, 90], got {el:g}")
        cam = orbit_spec(cam, az, el)
    return cam


_EXPOSURE = {"auto": "auto", "on": True, "off": False}


def load_scene(args) -> Scene:
    scene = Scene.from_toml(args.scene)
    jl = {}
    if args.c is not None:
        if args.c in ("random", "random-dust"):
            jl["c"] = _random_c(args)
        else:
            jl["c"] = _floats(args.c, 4, "--c")
    if args.iterations is not None:
        jl["iterations"] = _word_or_number(args.iterations, "auto", int, "--iterations", "an integer")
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
        from ..scene import MAX_IMAGE_SIDE
        rs["width"], rs["height"] = parse_size(args.size, "--size", 1, MAX_IMAGE_SIDE)   # as every command words it
    for name in ("ssaa", "mode", "step_scale", "max_steps", "shadows", "palette", "bit_depth", "material", "ao",
                 "fog", "glow", "transparent"):
        v = getattr(args, name, None)
        if v is not None:
            rs[name] = v
    if getattr(args, "exposure", None) is not None:
        rs["exposure"] = _EXPOSURE[args.exposure]
    if getattr(args, "epsilon", None) is not None:
        rs["epsilon"] = _word_or_number(args.epsilon, "pixel", float, "--epsilon", "a number")
    if rs:
        scene = dataclasses.replace(scene, render=dataclasses.replace(scene.render, **rs))
    cam = _camera_overrides(args, scene.camera)
    if cam is not scene.camera:
        scene = dataclasses.replace(scene, camera=cam)
    return scene


def add_quiet(p: argparse.ArgumentParser) -> None:
    p.add_argument("-q", "--quiet", action="store_true",
                   help="no progress bars or phase lines on stderr (warnings and errors still show)")


class TqdmReporter(Reporter):
    """One tqdm bar on stderr per phase, over the phase's units (a timer for phases
    without units), its notes as the bar's postfix; a numba compilation gets a bar of its own
    while it runs (over the kernels) and one line for all of them at the end."""

    heartbeat_s = 1.0   # the bars' clocks tick while a phase waits for its first unit

    def __init__(self, label: str):
        super().__init__()
        self.label = label
        self.bars = {}
        self.compile_bar = None

    def on_start(self, ph) -> None:
        from tqdm import tqdm
        self._compile_done()
        kw = {"bar_format": "{desc}: {elapsed}"} if ph.unit is None else {"unit": f" {ph.unit}"}
        self.bars[id(ph)] = tqdm(total=ph.total, desc=f"{self.label} {ph.name}", file=sys.stderr, leave=True,
                                 dynamic_ncols=True, **kw)

    def on_update(self, ph) -> None:
        self._compile_done()
        bar = self.bars.get(id(ph))
        if bar is not None:
            if ph.total != bar.total:
                bar.total = ph.total
            bar.update(ph.done - bar.n)

    def on_note(self, ph, text: str) -> None:
        bar = self.bars.get(id(ph))
        if bar is not None:
            bar.set_postfix_str(text)

    def on_heartbeat(self, ph) -> None:
        bar = self.bars.get(id(ph))
        if bar is not None:
            bar.refresh()

    def on_end(self, ph) -> None:
        self._compile_done()
        bar = self.bars.pop(id(ph), None)
        if bar is not None:
            bar.total, bar.n = ph.total, ph.done
            bar.refresh()
            bar.close()

    def on_abandon(self, ph) -> None:
        self._compile_done()
        bar = self.bars.pop(id(ph), None)
        if bar is not None:
            bar.close()

    def compile_started(self, kernel: str) -> None:
        super().compile_started(kernel)
        if self.compile_bar is None:
            from tqdm import tqdm
            self.compile_bar = tqdm(total=None, desc=f"{self.label} compile", unit=" kernel", file=sys.stderr,
                                    leave=False, dynamic_ncols=True)

    def on_compile(self, kernels: int) -> None:
        if self.compile_bar is not None:
            self.compile_bar.update(1)

    def on_compiled(self, kernels: int, seconds: float) -> None:
        from tqdm import tqdm
        tqdm.write(f"{self.label} compile: {kernels} kernel{'s' if kernels != 1 else ''} in {seconds:.2f} s "
                   "(the first run: numba caches them for later runs)", file=sys.stderr)

    def _compile_done(self) -> None:
        if self.compile_bar is not None:
            self.compile_bar.close()
            self.compile_bar = None


@contextmanager
def progress_for(args, label: str):
    """The reporter a subcommand hands to the stages: nothing with --quiet, tqdm bars when
    stderr is a terminal, else one logged line per phase; numba compilations are said once
    (qjulia.io.progress). A phase still running when the block fails is dropped."""
    if getattr(args, "quiet", False):
        rep = Reporter()
    elif sys.stderr.isatty():
        rep = TqdmReporter(label)
    else:
        rep = LogReporter(label)
    try:
        with watch_compiles(rep):
            yield rep
    except BaseException:
        rep.abandon()
        raise
    rep.close()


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


# ----------------------------------------------------------------------------
# the engine: in-process, a local Dask cluster, or a cluster by address (qjulia.distributed)

def add_engine_args(p: argparse.ArgumentParser, *, what: str) -> None:
    """--workers, --scheduler and --cache; what: the job's tasks (e.g. "frames")."""
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, metavar="N",
                   help=f"run the {what} on a local Dask cluster of N single-threaded worker processes "
                        "(default: in this process)")
    g.add_argument("--scheduler", metavar="ADDRESS",
                   help=f"run the {what} on the Dask cluster whose scheduler is at ADDRESS, e.g. "
                        "tcp://10.0.0.5:8786 (default: in this process)")
    p.add_argument("--cache", metavar="DIR",
                   help=f"keep every finished task ({what}) in DIR, under a hash of the scene, the settings "
                        "and the code: a job run again computes only what is missing (default: none)")


@contextmanager
def engine_for(args):
    """The engine --workers / --scheduler ask for (qjulia.distributed.engine.open_engine),
    said on stderr (with the dashboard link) unless --quiet; UsageError (one line) when it
    cannot start."""
    from ..distributed.engine import EngineError, open_engine
    workers, scheduler = getattr(args, "workers", None), getattr(args, "scheduler", None)
    if workers is not None and not 1 <= workers <= 1024:
        raise UsageError(f"--workers: must be in [1, 1024], got {workers}")
    with ExitStack() as stack:
        try:
            engine = stack.enter_context(open_engine(workers, scheduler))
        except EngineError as e:
            raise UsageError(f"--{'workers' if workers is not None else 'scheduler'}: {e}") from None
        if engine.distributed and not getattr(args, "quiet", False):
            dash = f", dashboard {engine.dashboard}" if engine.dashboard else " (no dashboard: pip install bokeh)"
            print(f"qjulia: engine: {engine.describe}{dash}", file=sys.stderr)
        yield engine
