"""``qjulia cmap``: a map of c for choosing one by looking: the (Re c, |Im c|) plane coloured by
whether the Julia set is connected or dust, with scenes' c marked."""
from __future__ import annotations

import math
import sys
from pathlib import Path

from .common import UsageError, parse_size

__all__ = ["add_cmap", "run_cmap"]

CMAP_EPILOG = """A point (x, y) of the map is the set of c = (x, y, 0, 0); any c with Re c = x and
|(i, j, k)| = y gives the same shape, turned. Gold c give one connected body (printable as one
piece); blue c give dust, a cloud of pieces. The most intricate shapes sit just inside the gold
edge.

examples:
  qjulia cmap -o map.png                          # marks examples/*.toml when run in the repository
  qjulia cmap -o map.png my.toml --mark -0.12,0.75,0,0
"""


def add_cmap(sub) -> None:
    p = sub.add_parser("cmap", help="a map of c: where the set is connected or dust, with scenes marked",
                       description="Draw the (Re c, |Im c|) plane coloured by the kind of Julia set each c\n"
                                   "gives, with the c of scene files marked.",
                       epilog=CMAP_EPILOG)
    p.add_argument("scenes", nargs="*", metavar="SCENE",
                   help="scene files whose c to mark (default: examples/*.toml in the current directory, "
                        "if there are any)")
    p.add_argument("-o", "--output", required=True, help="output PNG file")
    p.add_argument("--mark", action="append", default=[], metavar="R,I,J,K",
                   help="also mark this c (repeatable) (default: none)")
    p.add_argument("--size", default="900x520", help="image size WxH in pixels")
    p.add_argument("--max-iter", type=int, default=256,
                   help="iterations of the critical orbit; more resolves the edge of the gold region")
    p.set_defaults(run=run_cmap)


def run_cmap(args) -> int:
    from ..io.files import check_output_path
    from ..rendering.cmap import CMAP_IM, CMAP_RE, cmap_image, on_map
    from ..rendering.image import write_png
    from ..scene import MAX_C, Scene
    out = check_output_path(args.output, (".png",))
    w, h = parse_size(args.size, "--size", 200, 8192)
    if not 1 <= args.max_iter <= 100000:
        raise UsageError("--max-iter: must be in [1, 100000]")
    paths = [Path(x) for x in args.scenes] or sorted(Path("examples").glob("*.toml"))
    marks = [(p.stem, Scene.from_toml(p).julia.c) for p in paths]
    for text in args.mark:
        try:
            c = tuple(float(x) for x in text.split(","))
        except ValueError:
            c = ()
        if len(c) != 4 or not all(math.isfinite(x) for x in c):
            raise UsageError(f"--mark: expected 4 comma-separated numbers r,i,j,k, got {text!r}")
        if math.hypot(*c) > MAX_C:
            raise UsageError(f"--mark: |c| must be <= {MAX_C:g}, got {text!r}")
        marks.append((text, c))
    off = [label for label, c in marks if not on_map(c)]
    write_png(out, cmap_image(w, h, max_iter=args.max_iter, marks=marks))
    if off:
        (r0, r1), (i0, i1) = CMAP_RE, CMAP_IM
        print(f"qjulia: warning: {len(off)} c outside the map (Re c in [{r0:g}, {r1:g}], |Im c| in "
              f"[{i0:g}, {i1:g}]), drawn at its edge with the label in brackets: {', '.join(off)}", file=sys.stderr)
    where = f", {len(off)} of them off the map" if off else ""
    print(f"wrote {out} ({w}x{h}, {len(marks)} c marked{where})")
    return 0
