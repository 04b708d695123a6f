"""Regenerate the golden reference renders in tests/references/ (explicit, never by tests).

    python tools/make_references.py

Each example scene is rendered at 64x64, ssaa 1, and written as an 8-bit PNG.
"""
from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from qjulia import Scene, render  # noqa: E402
from qjulia.rendering.image import write_png  # noqa: E402

SIZE = 64


def reference_scene(path: Path) -> Scene:
    s = Scene.from_toml(path)
    return dataclasses.replace(s, render=dataclasses.replace(s.render, width=SIZE, height=SIZE, ssaa=1))


def main() -> int:
    out = ROOT / "tests" / "references"
    out.mkdir(exist_ok=True)
    for p in sorted((ROOT / "examples").glob("*.toml")):
        res = render(reference_scene(p))
        write_png(out / f"{p.stem}.png", res.image)
        print(f"wrote {out / (p.stem + '.png')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
