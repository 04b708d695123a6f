"""A preview of the print: the final mesh rendered by pyrender (EGL) from the scene camera,
so a user sees what will be printed before slicing.

The mesh is in scene units (``MeshResult.to_scene`` of the millimetre vertices), seen
through the same :class:`~qjulia.march.camera.PinholeCamera` as the renderer and the
validator (the scene framed by :func:`qjulia.march.framing.frame_scene`), lit by the
scene's directional lights plus a soft ambient term, flat shaded, in the vertex colours
when given (e.g. ``--colors thickness``) or a light print grey.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..march.camera import PinholeCamera
from ..scene import Scene
from .raster import setup_error

__all__ = ["render_preview", "write_preview", "PRINT_GREY"]

#: the colour of a print without vertex colours (linear RGB)
PRINT_GREY = (0.78, 0.78, 0.76)
_BACKGROUND = (0.93, 0.94, 0.96)


def render_preview(scene: Scene, vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray | None = None, *,
                   size: tuple[int, int] | None = None) -> np.ndarray:
    """Render the mesh (vertices (V, 3) scene units, faces (F, 3), colors (V, 4) uint8 or None)
    from scene.camera (a numeric distance: frame "auto" first) at size (W, H), default the
    scene's render size. Returns (H, W, 3) float64 display values in [0, 1]. Raises
    :class:`~qjulia.validate.raster.ValidationSetupError` when pyrender or EGL is missing."""
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    w, h = size or (scene.render.width, scene.render.height)
    cam = PinholeCamera.from_spec(scene.camera, w, h)
    try:
        import pyrender
        import trimesh
        tm = trimesh.Trimesh(np.asarray(vertices, np.float64), np.asarray(faces, np.int64), process=False)
        if colors is not None:
            tm.visual = trimesh.visual.ColorVisuals(tm, vertex_colors=np.asarray(colors, np.uint8))
            mat = None
        else:
            mat = pyrender.MetallicRoughnessMaterial(baseColorFactor=(*PRINT_GREY, 1.0), metallicFactor=0.0,
                                                     roughnessFactor=0.7)
        sc = pyrender.Scene(bg_color=(*_BACKGROUND, 1.0), ambient_light=(0.25, 0.25, 0.25))
        sc.add(pyrender.Mesh.from_trimesh(tm, material=mat, smooth=False))
        for light in scene.lights:
            d = np.asarray(light.direction, np.float64)
            d /= np.linalg.norm(d)
            # a pyrender directional light shines along its node's -z: point -z away from the light
            z = d
            x = np.cross([0.0, 0.0, 1.0] if abs(z[2]) < 0.9 else [1.0, 0.0, 0.0], z)
            x /= np.linalg.norm(x)
            pose = np.eye(4)
            pose[:3, 0], pose[:3, 1], pose[:3, 2] = x, np.cross(z, x), z
            sc.add(pyrender.DirectionalLight(color=np.asarray(light.color, np.float64), intensity=3.0), pose=pose)
        dist = float(np.linalg.norm(cam.position))
        radius = float(np.linalg.norm(vertices, axis=1).max()) if len(vertices) else 1.0
        fx, fy, cx, cy = cam.intrinsics()
        sc.add(pyrender.IntrinsicsCamera(fx, fy, cx, cy, znear=max(dist - 1.05 * radius, 1e-3 * dist),
                                         zfar=dist + 1.05 * radius), pose=cam.pose())
        r = pyrender.OffscreenRenderer(w, h)
        try:
            color, _ = r.render(sc)
        finally:
            r.delete()
    except Exception as e:  # ImportError, OpenGL/EGL errors: say what to install
        raise setup_error(e) from None
    return np.asarray(color[..., :3], np.float64) / 255.0


def write_preview(path: str | Path, scene: Scene, vertices: np.ndarray, faces: np.ndarray,
                  colors: np.ndarray | None = None, *, size: tuple[int, int] | None = None) -> np.ndarray:
    """Render (:func:`render_preview`) and write the PNG atomically; returns the image."""
    from ..rendering.image import write_png
    img = render_preview(scene, vertices, faces, colors, size=size)
    write_png(path, img)
    return img
