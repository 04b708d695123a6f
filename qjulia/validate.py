"""Mesh-vs-march validation: the sphere tracer and a pyrender rasterisation of the mesh,
seen through the same cameras, compared pixel by pixel.

March side: the tracer with fixed eps = the mesh's level, same iterations and
bailout. Mesh side: pyrender offscreen (EGL) with intrinsics and pose from the
same :class:`~qjulia.camera.PinholeCamera`; its z-depth is converted to the
distance t along each pixel's ray. Depth errors are in voxels of the mesh grid.
Reports are dataclasses; nothing here asserts or prints.
"""
from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, field

import numpy as np

from .camera import PinholeCamera, orbit_directions
from .scene import Julia, RenderSettings, Scene
from .trace import pack_julia, trace

__all__ = ["ViewMetrics", "ValidationReport", "ValidationSetupError", "orbit_cameras", "MeshRasterizer",
           "compare_view", "vertex_level_error", "validate_mesh", "DEFAULT_MIN_IOU", "DEFAULT_MAX_DEPTH_ERR"]

#: defaults from measurements on the example scenes (see the issue #4 note)
DEFAULT_MIN_IOU = 0.99
DEFAULT_MAX_DEPTH_ERR = 1.5   # 95th percentile of |t_march - t_mesh| in voxels
DEFAULT_MAX_MEDIAN_DEPTH_ERR = 0.5
#: bisection steps refining each march hit towards DE = level
REFINE = 8


class ValidationSetupError(RuntimeError):
    """pyrender / EGL could not be set up (one-line message naming what to install)."""


@dataclass
class ViewMetrics:
    """One view. Pixel counts are of the validation image; distances in pixels; depth in voxels."""
    name: str
    iou: float
    march_pixels: int
    mesh_pixels: int
    march_only: int
    mesh_only: int
    boundary_max_px: float
    boundary_mean_px: float
    depth_median: float
    depth_p95: float
    depth_max: float
    passed: bool = False


@dataclass
class ValidationReport:
    views: list
    vertex_level_error: dict
    thresholds: dict
    size: tuple
    voxel: float
    level: float
    passed: bool = False
    summary: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)


def orbit_cameras(scene: Scene, k: int, width: int, height: int, fov: float = 40.0) -> list:
    """[(name, PinholeCamera)]: the scene camera, then k orbit views looking at the origin
    from a distance at which the slice's bounding ball fills the view."""
    cams = [("scene", PinholeCamera.from_spec(scene.camera, width, height))]
    r = scene.julia.slice_radius
    d = 1.02 * r / math.sin(math.radians(fov) / 2.0)
    for i, u in enumerate(orbit_directions(k)):
        up = (0.0, 0.0, 1.0) if abs(u[2]) < 0.99 else (0.0, 1.0, 0.0)
        cams.append((f"view{i:02d}", PinholeCamera.look_at(u * d, (0, 0, 0), up, fov, width, height)))
    return cams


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
            raise ValidationSetupError(
                f"pyrender offscreen rendering is unavailable ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}); "
                "install the EGL/Mesa stack (Debian: libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri) and "
                "pip install pyrender, and set PYOPENGL_PLATFORM=egl") from None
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


def _boundary(mask: np.ndarray) -> np.ndarray:
    from scipy.ndimage import binary_erosion
    return mask & ~binary_erosion(mask, border_value=0)


def compare_view(name: str, m_mask, m_t, s_mask, s_t, voxel: float) -> ViewMetrics:
    """Compare the march (m_) and mesh (s_) masks and depths of one view."""
    from scipy.ndimage import distance_transform_edt
    inter = m_mask & s_mask
    union = m_mask | s_mask
    iou = float(inter.sum() / union.sum()) if union.any() else 1.0
    mo = m_mask & ~s_mask
    so = s_mask & ~m_mask
    dists = []
    for wrong, other in ((mo, s_mask), (so, m_mask)):
        if wrong.any():
            b = _boundary(other)
            if b.any():
                dt = distance_transform_edt(~b)
                dists.append(dt[wrong])
            else:
                dists.append(np.full(int(wrong.sum()), float(max(m_mask.shape))))
    d = np.concatenate(dists) if dists else np.zeros(0)
    dz = np.abs(m_t[inter] - s_t[inter]) / voxel
    q = np.percentile(dz, [50, 95]) if dz.size else (0.0, 0.0)
    return ViewMetrics(name=name, iou=iou, march_pixels=int(m_mask.sum()), mesh_pixels=int(s_mask.sum()),
                       march_only=int(mo.sum()), mesh_only=int(so.sum()),
                       boundary_max_px=float(d.max()) if d.size else 0.0,
                       boundary_mean_px=float(d.mean()) if d.size else 0.0,
                       depth_median=float(q[0]), depth_p95=float(q[1]),
                       depth_max=float(dz.max()) if dz.size else 0.0)


def vertex_level_error(vertices: np.ndarray, julia: Julia, iterations: int, level: float, voxel: float) -> dict:
    """|DE(v) - level| at every vertex (scene units), in voxels: median and 95th percentile."""
    from . import _kernels as K
    P = pack_julia(julia, iterations)
    pts = np.ascontiguousarray(vertices, np.float64)
    de = np.empty(len(pts)); n = np.empty(len(pts), np.int64); tr = np.empty(len(pts))
    K.de_points(pts, P, de, n, tr)
    e = np.abs(de - level) / voxel
    return {"median": float(np.median(e)), "p95": float(np.percentile(e, 95)), "max": float(e.max()),
            "vertices": int(len(pts))}


def validate_mesh(scene: Scene, vertices: np.ndarray, faces: np.ndarray, *, level: float, voxel: float,
                  iterations: int, views: int = 14, size: tuple[int, int] = (512, 512),
                  min_iou: float = DEFAULT_MIN_IOU, max_depth_err: float = DEFAULT_MAX_DEPTH_ERR,
                  max_median_depth_err: float = DEFAULT_MAX_MEDIAN_DEPTH_ERR,
                  raw_vertices: np.ndarray | None = None, keep_images: bool = False):
    """Validate a mesh in scene units against the sphere tracer at eps = level.

    Returns (ValidationReport, images) where images maps view name to
    (march hits, mesh mask) when keep_images, else {}.
    """
    w, h = size
    rs = RenderSettings(width=w, height=h, epsilon=level, step_scale=1.0, max_steps=4096, normals="analytic")
    raster = MeshRasterizer(vertices, faces, w, h)
    out, images = [], {}
    try:
        for name, cam in orbit_cameras(scene, views, w, h):
            hits, _ = trace(cam, scene.julia, rs, iterations=iterations, refine=REFINE)
            s_mask, s_t = raster.render(cam)
            vm = compare_view(name, hits.hit, hits.t, s_mask, s_t, voxel)
            vm.passed = (vm.iou >= min_iou and vm.depth_p95 <= max_depth_err
                         and vm.depth_median <= max_median_depth_err)
            out.append(vm)
            if keep_images:
                images[name] = (hits, s_mask)
    finally:
        raster.close()
    vle = {"final": vertex_level_error(vertices, scene.julia, iterations, level, voxel)}
    if raw_vertices is not None:
        vle["before_simplification"] = vertex_level_error(raw_vertices, scene.julia, iterations, level, voxel)
    rep = ValidationReport(views=out, vertex_level_error=vle,
                           thresholds={"min_iou": min_iou, "max_depth_err_p95": max_depth_err,
                                       "max_depth_err_median": max_median_depth_err},
                           size=(w, h), voxel=voxel, level=level)
    rep.passed = all(v.passed for v in out)
    rep.summary = {"min_iou": min(v.iou for v in out), "max_depth_p95": max(v.depth_p95 for v in out),
                   "max_depth_median": max(v.depth_median for v in out),
                   "views_failed": [v.name for v in out if not v.passed], "passed": rep.passed}
    return rep, images


def diff_image(hits, mesh_mask) -> np.ndarray:
    """(H, W, 3) display image: grey shaded march render, march-only pixels red, mesh-only blue."""
    n = hits.normal
    lam = np.clip(n @ (np.array([-0.4, -0.8, 0.6]) / np.linalg.norm([-0.4, -0.8, 0.6])), 0, 1)
    g = np.where(hits.hit, 0.2 + 0.7 * lam, 0.05)
    img = np.repeat(g[..., None], 3, axis=-1)
    img[hits.hit & ~mesh_mask] = (1.0, 0.1, 0.1)
    img[mesh_mask & ~hits.hit] = (0.1, 0.4, 1.0)
    return img
