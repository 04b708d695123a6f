"""Validation metrics: silhouette IoU, boundary distance and depth error of one view, the
level error of mesh vertices, and the diff image. Pure array-in, array-out.

Pixel counts are of the validation image; distances in pixels; depths in voxels.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..fractal.params import pack_julia
from ..march.tracer import point_values
from ..scene import Julia

__all__ = ["ViewMetrics", "compare_view", "vertex_level_error", "diff_image"]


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
    pts = np.ascontiguousarray(vertices, np.float64)
    de, _, _ = point_values(pts, pack_julia(julia, iterations))
    e = np.abs(de - level) / voxel
    return {"median": float(np.median(e)), "p95": float(np.percentile(e, 95)), "max": float(e.max()),
            "vertices": int(len(pts))}


def diff_image(hits, mesh_mask) -> np.ndarray:
    """(H, W, 3) display image: grey shaded march render, march-only pixels red, mesh-only blue."""
    n = hits.normal
    lam = np.clip(n @ (np.array([-0.4, -0.8, 0.6]) / np.linalg.norm([-0.4, -0.8, 0.6])), 0, 1)
    g = np.where(hits.hit, 0.2 + 0.7 * lam, 0.05)
    img = np.repeat(g[..., None], 3, axis=-1)
    img[hits.hit & ~mesh_mask] = (1.0, 0.1, 0.1)
    img[mesh_mask & ~hits.hit] = (0.1, 0.4, 1.0)
    return img
