"""Mesh-vs-march validation: the sphere tracer and a pyrender rasterisation of the mesh,
seen through the same cameras, compared pixel by pixel.

March side: the tracer with fixed eps = the mesh's level, same iterations and
bailout. Mesh side: :class:`~qjulia.validate.raster.MeshRasterizer`. Depth
errors are in voxels of the mesh grid. Reports are dataclasses; nothing here
asserts or prints.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from ..march.camera import orbit_cameras
from ..march.tracer import trace
from ..scene import RenderSettings, Scene
from .metrics import compare_view, vertex_level_error
from .raster import MeshRasterizer

__all__ = ["ValidationReport", "validate_mesh", "DEFAULT_MIN_IOU", "DEFAULT_MAX_DEPTH_ERR",
           "DEFAULT_MAX_MEDIAN_DEPTH_ERR", "REFINE"]

#: defaults from measurements on the example scenes (see the issue #4 note)
DEFAULT_MIN_IOU = 0.99
DEFAULT_MAX_DEPTH_ERR = 1.5   # 95th percentile of |t_march - t_mesh| in voxels
DEFAULT_MAX_MEDIAN_DEPTH_ERR = 0.5
#: bisection steps refining each march hit towards DE = level
REFINE = 8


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
