"""Make the README's hero image: four example scenes, each in its own material, side by side.

    python tools/make_hero.py [--tile 320] [--ssaa 3] [--out docs/hero.png]

Each tile is the example scene as it is (auto-framed camera, its material, DE ambient
occlusion) rendered at tile x tile pixels; nothing is retouched.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from qjulia import Scene, render  # noqa: E402
from qjulia.rendering.image import write_png  # noqa: E402

#: the examples in the hero, left to right
HERO = ("classic", "crane", "spiral", "dust")


def hero_image(tile: int, ssaa: int) -> np.ndarray:
    """(tile, len(HERO) * tile, 3) display values in [0, 1]."""
    tiles = []
    for name in HERO:
        s = Scene.from_toml(ROOT / "examples" / f"{name}.toml")
        s = dataclasses.replace(s, render=dataclasses.replace(s.render, width=tile, height=tile, ssaa=ssaa))
        res = render(s)
        tiles.append(res.image[..., :3])
        print(f"{name}: {res.stats['elapsed_s']:.1f}s, material {s.render.material}")
    return np.concatenate(tiles, axis=1)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tile", type=int, default=320, help="side of each square tile in pixels")
    ap.add_argument("--ssaa", type=int, default=3, help="n x n samples per pixel")
    ap.add_argument("--out", default=str(ROOT / "docs" / "hero.png"), help="output PNG")
    a = ap.parse_args(argv)
    write_png(a.out, hero_image(a.tile, a.ssaa))
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
