"""``qjulia explore``: the interactive explorer in the browser (a local web server).

The server (qjulia.explore, starlette and uvicorn) is imported only when the command runs,
so the other commands do not pay for it."""
from __future__ import annotations

import sys

from .common import UsageError, add_engine_args, engine_for

__all__ = ["add_explore", "run_explore"]

EXPLORE_EPILOG = """examples:
  qjulia explore examples/classic.toml --open     # starts the server and opens the page
  qjulia explore --port 0                          # the default scene, on a free port
  qjulia explore my.toml --out prints/             # saved scenes and exported meshes go to prints/

The page: click or drag on the map to choose c (gold: connected, blue: dust); drag the view to
turn it (right button, shift or two fingers: pan; wheel or pinch: zoom); Save writes the scene as
TOML into the output folder (qjulia render reads it back); Export for print runs qjulia mesh's job
and offers the STL, 3MF and GLB. The server answers only to its own address: it binds 127.0.0.1
unless --host says otherwise. Ctrl-C stops it.
"""


def add_explore(sub) -> None:
    from ..scene import MAX_IMAGE_SIDE
    p = sub.add_parser("explore", help="an interactive explorer in the browser: find a shape, then print it",
                       description="Start a local web server with an interactive explorer: choose c on the map,\n"
                                   "turn and light the view (rendered on the server, coarse while moving),\n"
                                   "save the scene as TOML and export a mesh for printing.",
                       epilog=EXPLORE_EPILOG)
    p.add_argument("scene", nargs="?", help="scene TOML file to start from (default: the built-in scene)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on; anything but a loopback address lets other machines reach it")
    p.add_argument("--port", type=int, default=8765, help="port to listen on (0: a free one)")
    p.add_argument("--open", action="store_true", help="open the page in the web browser")
    p.add_argument("--out", default="qjulia-explore", metavar="DIR",
                   help="the output folder: saved scenes and exported meshes go here, and nothing outside it "
                        "is read or written")
    p.add_argument("--max-size", type=int, default=2048, metavar="PIXELS",
                   help=f"the largest frame side a page may ask for (at most {MAX_IMAGE_SIDE})")
    p.add_argument("--coarse-size", type=int, default=128, metavar="PIXELS",
                   help="the longest side of the frames drawn while the view moves")
    p.add_argument("--max-fps", type=float, default=30.0, help="frames per second per page, at most")
    p.add_argument("--max-resolution", type=int, default=384, metavar="CELLS",
                   help="the finest mesh grid an export may ask for (qjulia mesh allows up to 8192)")
    p.add_argument("--threads", type=int, default=2, metavar="N", help="render threads shared by the pages")
    p.add_argument("--no-validate", action="store_true",
                   help="skip the quick validation of exported meshes against the tracer")
    add_engine_args(p, what="bricks of the exports")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing but the URL")
    p.set_defaults(run=run_explore)


def run_explore(args) -> int:
    from pathlib import Path

    from ..scene import Scene
    try:
        from ..explore.server import Config, serve
        from ..explore.state import Limits
    except ImportError as e:
        raise UsageError(f"qjulia explore needs the explore extra ({e.name} is missing): "
                         "pip install 'qjulia[explore]'") from None
    scene = Scene.from_toml(args.scene) if args.scene else Scene()
    if not 0 <= args.port <= 65535:
        raise UsageError(f"--port: must be in [0, 65535], got {args.port}")
    if not 1 <= args.threads <= 64:
        raise UsageError(f"--threads: must be in [1, 64], got {args.threads}")
    try:
        limits = Limits(max_side=args.max_size, max_rays=args.max_size ** 2, coarse_side=args.coarse_size,
                        max_fps=args.max_fps, max_resolution=args.max_resolution)
    except ValueError as e:
        raise UsageError(f"--max-size / --coarse-size / --max-fps / --max-resolution: {e}") from None
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out: {out} exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError(f"--out: cannot create {out} ({e.strerror})") from None
    cfg = Config(scene=scene, out=out, host=args.host, port=args.port, limits=limits, workers=args.threads,
                 validate=not args.no_validate, source=args.scene)

    def ready(url: str) -> None:
        print(f"qjulia explore: {url}", flush=True)
        if not args.quiet:
            print(f"qjulia explore: output folder {out.resolve()}; Ctrl-C stops the server", file=sys.stderr)
            if args.host not in ("127.0.0.1", "localhost", "::1"):
                print(f"qjulia: warning: listening on {args.host}: other machines can reach this explorer",
                      file=sys.stderr)

    if args.cache is not None:   # the explorer writes only into its output folder
        raise UsageError("--cache: the explorer keeps no task cache; use qjulia mesh --cache")
    bricked = args.workers is not None or args.scheduler is not None
    with engine_for(args) as engine:
        cfg.engine = engine if bricked else None
        try:
            serve(cfg, open_browser=args.open, ready=ready)
        except OSError as e:   # the address is taken or cannot be bound
            raise UsageError(f"--host / --port: cannot listen on {args.host}:{args.port} "
                             f"({e.strerror or e})") from None
    if not args.quiet:
        print("qjulia explore: stopped", file=sys.stderr)
    return 0
