"""Mesh-vs-march validation: the sphere tracer and a pyrender rasterisation of the mesh,
seen through the same cameras, compared pixel by pixel.

March side: the tracer with fixed eps = the mesh's level, same iterations and
bailout; for a mesh cut by a flat base (cut_z), the solid {DE <= level} clipped to
z >= cut_z (:func:`clip_hits`). Mesh side:
:class:`~qjulia.validate.raster.MeshRasterizer`. Depth errors are in voxels of the
mesh grid. Reports are dataclasses; nothing here asserts or prints.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

import numpy as np

from ..march.camera import PinholeCamera, orbit_cameras
from ..march.tracer import Hits, point_values, trace
from ..scene import RenderSettings, Scene
from .metrics import compare_view, vertex_level_error
from .raster import MeshRasterizer

__all__ = ["ValidationReport", "validate_mesh", "clip_hits", "surfaces", "DEFAULT_MIN_IOU", "DEFAULT_MAX_DEPTH_ERR",
           "DEFAULT_MAX_MEDIAN_DEPTH_ERR", "REFINE", "CLIP_MAX_STEPS"]

#: defaults from measurements on the example scenes (see the issue #4 note)
DEFAULT_MIN_IOU = 0.99
DEFAULT_MAX_DEPTH_ERR = 1.5   # 95th percentile of |t_march - t_mesh| in voxels
DEFAULT_MAX_MEDIAN_DEPTH_ERR = 0.5
#: bisection steps refining each march hit towards DE = level
REFINE = 8
#: sphere-tracing steps of a ray re-marched from the cut plane (validation's max_steps)
CLIP_MAX_STEPS = 4096


def _march_from(o: np.ndarray, d: np.ndarray, P: np.ndarray, level: float, radius: float,
                step_scale: float) -> np.ndarray:
    """Sphere-trace rays o + t d (M, 3) from t = 0 to the first point with DE <= level (a
    non-finite DE is a hit), stopping when the ray leaves the ball |p| <= radius outwards;
    the hit refined by REFINE bisections between the last two points. Returns t (M,)
    float64, inf for a miss; a ray out of steps counts as a hit, like the tracer's."""
    m = o.shape[0]
    t = np.zeros(m)
    prev = np.zeros(m)
    out = np.full(m, np.inf)
    act = np.arange(m)
    for _ in range(CLIP_MAX_STEPS):
        if act.size == 0:
            break
        p = o[act] + t[act, None] * d[act]
        de, _, _ = point_values(p, P)
        hit = ~(de > level) | ~np.isfinite(de)
        out[act[hit]] = t[act[hit]]
        gone = ~hit & (np.einsum("ij,ij->i", p, d[act]) > 0) & (np.einsum("ij,ij->i", p, p) > radius * radius)
        keep = ~hit & ~gone
        act = act[keep]
        prev[act] = t[act]
        t[act] += step_scale * de[keep]
    else:
        out[act] = t[act]
    hi = np.flatnonzero(np.isfinite(out) & (out > prev))
    a, b = prev[hi], out[hi]
    for _ in range(REFINE):   # DE(a) > level >= DE(b)
        mid = 0.5 * (a + b)
        de, _, _ = point_values(o[hi] + mid[:, None] * d[hi], P)
        inside = ~(de > level) | ~np.isfinite(de)
        b = np.where(inside, mid, b)
        a = np.where(inside, a, mid)
    out[hi] = b
    return out


def clip_hits(cam: PinholeCamera, hits: Hits, P: np.ndarray, *, level: float, cut_z: float, radius: float,
              step_scale: float = 1.0) -> Hits:
    """The march side of a flat-base mesh: hits (the tracer's, on the full solid {DE <= level})
    clipped to the half-space z >= cut_z (scene units).

    A ray whose first hit lies in the half-space keeps it. A ray from an eye above the
    plane whose hit lies below it misses (it left the half-space first). A ray from below
    enters the half-space at the plane: a point there inside the solid is a hit on the
    cut face (normal -z); otherwise the ray is sphere-traced on from the plane
    (:func:`_march_from`). Returns new Hits (hit, t, position, normal updated; the other
    fields as the tracer left them)."""
    d = cam.rays().reshape(-1, 3)
    eye = np.asarray(cam.position, np.float64)
    hit, t = hits.hit.reshape(-1).copy(), hits.t.reshape(-1).copy()
    nrm = hits.normal.reshape(-1, 3).copy()
    dz = d[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        tp = np.where(dz != 0, (cut_z - eye[2]) / dz, np.inf)
    if eye[2] >= cut_z:
        out = hit & (dz < 0) & (t > tp)
        hit[out], t[out] = False, np.inf
    else:
        enters = (dz > 0) & np.isfinite(tp)
        hit[~enters], t[~enters] = False, np.inf      # never reaches the half-space
        below = np.flatnonzero(enters & hit & (t < tp))
        o = eye + tp[below, None] * d[below]
        de, _, _ = point_values(o, P)
        face = ~(de > level) | ~np.isfinite(de)
        t[below[face]] = tp[below[face]]
        nrm[below[face]] = (0.0, 0.0, -1.0)
        again = below[~face]
        if again.size:
            ta = _march_from(o[~face], d[again], P, level, radius, step_scale)
            t[again] = tp[again] + ta
            hit[again] = np.isfinite(ta)
            nrm[again[~np.isfinite(ta)]] = 0.0
    t[~hit] = np.inf
    pos = np.where(hit[:, None], eye + np.where(hit, t, 0.0)[:, None] * d, np.nan)
    shape = hits.hit.shape
    return replace(hits, hit=hit.reshape(shape), t=t.reshape(shape),
                               position=pos.reshape(shape + (3,)), normal=nrm.reshape(shape + (3,)))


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


def surfaces(scene: Scene, level: float, voxel: float, iterations: int, boundary: dict | None = None) -> dict:
    """Which surface each validation figure is against, as figures and words: "views" (IoU,
    depths: the march at the mesh's own level DE = level), "vertex_level_error" (the mesh's
    own level set), "image" (the surface qjulia render shows: DE <= eps(t) = pixel_eps * t
    * pixel_angle / ssaa, at the distance t of the set's centre from the eye, in scene
    units and as a multiple of the level: the views do not measure it) and "set_boundary"
    (the set's boundary at iterations, escape test: boundary is a mesh --tolerance
    measurement, stats["budget"]["measured"], else None: not measured). scene: camera
    distance resolved; level and voxel in scene units."""
    rs = scene.render
    cam = PinholeCamera.from_spec(scene.camera, rs.width, rs.height)
    t0 = float(np.linalg.norm(np.asarray(cam.position, np.float64)))
    if rs.epsilon == "pixel":
        eps, how = rs.pixel_eps * t0 * cam.pixel_angle / rs.ssaa, f"pixel_eps {rs.pixel_eps:g} at {rs.width}x{rs.height}"
    else:
        eps, how = float(rs.epsilon), "a fixed epsilon"
    lv = f"DE = {level:.4g} ({level / voxel:.3g} voxel) at {iterations} iterations"
    out = {"views": f"the ray-marched surface at the mesh's own level, {lv}",
           "vertex_level_error": f"the mesh's own level set, {lv}",
           "image": {"epsilon": eps, "per_level": eps / level,
                     "text": f"the image qjulia render shows is DE <= {eps:.3g} ({how}, ssaa {rs.ssaa}, at the set's "
                             f"centre; {eps / level:.2g} x the mesh's level): a different surface, not compared here"},
           "set_boundary": None}
    if boundary is not None:
        out["set_boundary"] = {
            "max_mm": boundary["max_mm"], "surface_to_mesh_max_mm": boundary["surface_to_mesh_max_mm"],
            "mesh_to_surface_max_mm": boundary["mesh_to_surface_max_mm"],
            "text": f"the set's boundary at {boundary['iterations']} iterations (escape test), measured by mesh "
                    f"--tolerance: max {boundary['max_mm']:.3g} mm (surface to mesh {boundary['surface_to_mesh_max_mm']:.3g}"
                    f" mm, mesh to surface at most {boundary['mesh_to_surface_max_mm']:.3g} mm)"}
    return out


def validate_mesh(scene: Scene, vertices: np.ndarray, faces: np.ndarray, *, level: float, voxel: float,
                  iterations: int, views: int = 14, size: tuple[int, int] = (512, 512),
                  min_iou: float = DEFAULT_MIN_IOU, max_depth_err: float = DEFAULT_MAX_DEPTH_ERR,
                  max_median_depth_err: float = DEFAULT_MAX_MEDIAN_DEPTH_ERR,
                  raw_vertices: np.ndarray | None = None, keep_images: bool = False,
                  cut_z: float | None = None, boundary: dict | None = None):
    """Validate a mesh in scene units against the sphere tracer at eps = level.
    summary["against"] says which surface each figure is against (:func:`surfaces`;
    boundary: a mesh --tolerance measurement against the set's boundary, if any).

    cut_z: the flat base's cut plane (scene z; the sidecar's stats["cut_plane"]
    ["z_scene"]): the march side is then the solid clipped to z >= cut_z
    (:func:`clip_hits`), and vertices on the cut face are left out of the vertex level
    error. Returns (ValidationReport, images) where images maps view name to
    (march hits, mesh mask) when keep_images, else {}.
    """
    w, h = size
    rs = RenderSettings(width=w, height=h, epsilon=level, step_scale=1.0, max_steps=4096, normals="analytic")
    raster = MeshRasterizer(vertices, faces, w, h)
    out, images = [], {}
    try:
        for name, cam in orbit_cameras(scene, views, w, h):
            hits, P = trace(cam, scene.julia, rs, iterations=iterations, refine=REFINE)
            if cut_z is not None:
                hits = clip_hits(cam, hits, P, level=level, cut_z=cut_z, radius=scene.julia.slice_radius,
                                 step_scale=rs.step_scale)
            s_mask, s_t = raster.render(cam)
            vm = compare_view(name, hits.hit, hits.t, s_mask, s_t, voxel)
            vm.passed = (vm.iou >= min_iou and vm.depth_p95 <= max_depth_err
                         and vm.depth_median <= max_median_depth_err)
            out.append(vm)
            if keep_images:
                images[name] = (hits, s_mask)
    finally:
        raster.close()
    surf = vertices if cut_z is None else vertices[vertices[:, 2] > cut_z + 1e-6 * voxel]
    vle = {"final": vertex_level_error(surf, scene.julia, iterations, level, voxel)}
    if raw_vertices is not None:
        vle["before_simplification"] = vertex_level_error(raw_vertices, scene.julia, iterations, level, voxel)
    rep = ValidationReport(views=out, vertex_level_error=vle,
                           thresholds={"min_iou": min_iou, "max_depth_err_p95": max_depth_err,
                                       "max_depth_err_median": max_median_depth_err},
                           size=(w, h), voxel=voxel, level=level)
    rep.passed = all(v.passed for v in out)
    rep.summary = {"min_iou": min(v.iou for v in out), "max_depth_p95": max(v.depth_p95 for v in out),
                   "max_depth_median": max(v.depth_median for v in out),
                   "views_failed": [v.name for v in out if not v.passed], "passed": rep.passed,
                   "against": surfaces(scene, level, voxel, iterations, boundary)}
    return rep, images
