"""The mesh side of validation: pyrender offscreen (EGL) depth and silhouettes of a mesh,
seen through the same :class:`~qjulia.march.camera.PinholeCamera` as the tracer.

Mesh vertices are in scene units; depth is returned as the distance t along
each pixel's unit ray (the tracer's convention).
"""
from __future__ import annotations

import math
import os

import numpy as np

from ..march.camera import PinholeCamera

__all__ = ["ValidationSetupError", "MeshRasterizer", "check_setup", "setup_error"]


class ValidationSetupError(RuntimeError):
    """pyrender / EGL could not be set up (one-line message naming what to install)."""


def setup_error(e: Exception) -> ValidationSetupError:
    """The one-line error for a failed pyrender / EGL set-up, naming what to install."""
    return ValidationSetupError(
        f"pyrender offscreen rendering is unavailable ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}); "
        "install the EGL/Mesa stack (Debian: libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri) and "
        "pip install pyrender, and set PYOPENGL_PLATFORM=egl")


def check_setup() -> None:
    """Before any work that ends in a validation: import pyrender and open (and close) an
    8 x 8 offscreen context; ValidationSetupError if that fails."""
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    try:
        import pyrender
        pyrender.OffscreenRenderer(8, 8).delete()
    except Exception as e:  # ImportError, OpenGL/EGL errors
        raise setup_error(e) from None


class MeshRasterizer:
    """pyrender offscreen renderer of one mesh (scene units), reused for every view."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, width: int, height: int):
        os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
        try:
            import pyrender
            import trimesh
            self._pr = pyrender
            tm = trimesh.Trimesh(np.asarray(vertices, np.float64), np.asarray(faces, np.int64), process=False)
            self.scene = pyrender.Scene()
            self.scene.add(pyrender.Mesh.from_trimesh(tm, smooth=False))
            self.offset = self._calibrate()
            self.renderer = pyrender.OffscreenRenderer(width, height)
        except Exception as e:  # ImportError, OpenGL/EGL errors: say what to install
            raise setup_error(e) from None
        self.radius = float(np.linalg.norm(vertices, axis=1).max()) if len(vertices) else 1.0
        self.width, self.height = width, height

    def _depth(self, scene, cam: PinholeCamera, radius: float, shift=(0.0, 0.0), renderer=None) -> np.ndarray:
        pr = self._pr
        renderer = renderer or self.renderer
        d = float(np.linalg.norm(cam.position))
        znear = max(d - radius * 1.05, 1e-3 * d)
        zfar = d + radius * 1.05
        fx, fy, cx, cy = cam.intrinsics()
        node = scene.add(pr.IntrinsicsCamera(fx, fy, cx - shift[0], cy - shift[1], znear=znear, zfar=zfar),
                         pose=cam.pose())
        try:
            return renderer.render(scene, flags=pr.RenderFlags.DEPTH_ONLY)
        finally:
            scene.remove_node(node)

    def _calibrate(self) -> tuple[float, float]:
        """Sub-pixel offset (cols, rows) of the rasteriser's samples from pixel centres.

        pyrender renders into a 4x multisampled buffer and its depth resolve keeps
        one sample, which is not at the pixel centre (measured here with Mesa's
        llvmpipe: (+0.125, -0.375) px, the standard 4x sample 0). The offset is
        measured once on a sphere whose silhouette centroid is known exactly and
        compensated through the principal point, so both sides sample pixel centres.
        """
        import trimesh
        pr = self._pr
        w = h = 256
        sph = trimesh.creation.icosphere(subdivisions=5, radius=1.0)
        sc = pr.Scene()
        sc.add(pr.Mesh.from_trimesh(sph, smooth=False))
        f = 0.3 * min(w, h) / math.tan(math.asin(0.25))  # silhouette radius 30 % of the image
        cam = PinholeCamera.look_at((0.0, -4.0, 0.0), (0, 0, 0), (0, 0, 1),
                                    math.degrees(2 * math.atan(0.5 * h / f)), w, h)
        r = pr.OffscreenRenderer(w, h)
        try:
            mask = self._depth(sc, cam, 1.0, renderer=r) > 0
        finally:
            r.delete()
        if mask.sum() < 50:
            return 0.0, 0.0
        ys, xs = np.nonzero(mask)
        return float(xs.mean() - (w - 1) / 2.0), float(ys.mean() - (h - 1) / 2.0)

    def render(self, cam: PinholeCamera) -> tuple[np.ndarray, np.ndarray]:
        """(mask (H, W) bool, t (H, W) float64 distance along the ray, inf off the mesh)."""
        depth = self._depth(self.scene, cam, self.radius, self.offset)
        mask = depth > 0
        t = np.where(mask, cam.zdepth_to_t(depth), np.inf)
        return mask, t

    def close(self) -> None:
        self.renderer.delete()
