"""Render every example scene and a preview of its mesh into docs/gallery/ (small PNGs).

    python tools/make_gallery.py [--size 240] [--resolution 128]

The mesh preview is the exported mesh (simplified to 30 000 faces) rasterised by
pyrender offscreen from the scene camera, with a headlight, so a person can see
what the printer will get next to what the ray marcher shows.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np  # noqa: E402

from qjulia import Scene, render  # noqa: E402
from qjulia.march.camera import PinholeCamera  # noqa: E402
from qjulia.march.framing import frame_scene  # noqa: E402
from qjulia.rendering.image import write_png  # noqa: E402
from qjulia.meshing.pipeline import mesh  # noqa: E402


def mesh_preview(scene: Scene, v_scene: np.ndarray, faces: np.ndarray, size: int) -> np.ndarray:
    import pyrender
    import trimesh
    cam = PinholeCamera.from_spec(scene.camera, size, size)
    tm = trimesh.Trimesh(v_scene, faces, process=False)
    sc = pyrender.Scene(bg_color=[0.1, 0.11, 0.14, 1.0], ambient_light=[0.15, 0.15, 0.15])
    mat = pyrender.MetallicRoughnessMaterial(baseColorFactor=[0.62, 0.58, 0.52, 1.0], metallicFactor=0.0,
                                             roughnessFactor=0.6)
    sc.add(pyrender.Mesh.from_trimesh(tm, material=mat, smooth=False))
    fx, fy, cx, cy = cam.intrinsics()
    sc.add(pyrender.IntrinsicsCamera(fx, fy, cx, cy, znear=0.05, zfar=50), pose=cam.pose())
    sc.add(pyrender.DirectionalLight(intensity=2.2), pose=cam.pose())
    r = pyrender.OffscreenRenderer(size, size)
    try:
        color, _ = r.render(sc)
    finally:
        r.delete()
    return color[..., :3] / 255.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=240)
    ap.add_argument("--resolution", type=int, default=128)
    ap.add_argument("--out", default=str(ROOT / "docs" / "gallery"))
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    for p in sorted((ROOT / "examples").glob("*.toml")):
        s = Scene.from_toml(p)
        s = dataclasses.replace(s, render=dataclasses.replace(s.render, width=a.size, height=a.size, ssaa=2),
                                mesh=dataclasses.replace(s.mesh, resolution=a.resolution))
        s, _ = frame_scene(s)   # one camera for the render and the mesh preview
        write_png(out / f"{p.stem}.png", render(s).image)
        m = mesh(s, target_faces=30000)
        write_png(out / f"{p.stem}_mesh.png", mesh_preview(s, m.to_scene(m.vertices), m.faces, a.size))
        print(f"{p.stem}: render + mesh preview ({m.stats['faces']} faces, genus {m.stats['genus']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
