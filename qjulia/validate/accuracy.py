"""Errors in the user's units, against references shown to converge.

Renders are compared as the user sees them: the displayed 8-bit image (PSNR in dB and SSIM,
both over RGB at data range 255), the silhouette (IoU of the per-pixel hit masks) and the
depth, in pixel footprints at the reference surface (``|t - t_ref| / (t_ref * pixel_angle)``,
over pixels both hit). A supersampled render's hit mask and depth are per pixel: a pixel hits
when at least half of its samples do, and its depth is the mean over the samples that hit.

References come in a sequence whose level k halves the hit threshold, doubles the iterations
and raises the supersampling (:data:`RENDER_REFERENCE_LEVELS`); :func:`render_reference_sequence`
returns each level with its difference to the level before, so a report can print the
sequence and show that the last step is below a tenth of the smallest error it quotes
(a tenth in MSE is +10 dB of PSNR).

Meshes are compared as printed: exact point-to-surface distances in mm at the print size
(:func:`mesh_distances`: one-sided both ways and symmetric Hausdorff, mean distances).
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from ..march.camera import PinholeCamera
from ..rendering.pipeline import render
from ..scene import Scene

__all__ = ["display8", "psnr", "ssim", "per_pixel_hits", "render_errors", "RenderReference",
           "RENDER_REFERENCE_LEVELS", "render_reference", "render_reference_sequence", "reference_step",
           "mesh_distances", "SurfaceIndex", "point_mesh_distance", "point_triangle_distance", "surface_points"]

#: (pixel_eps, iterations, ssaa, step_scale) per reference level: eps halves, iterations double
RENDER_REFERENCE_LEVELS = ((0.25, 64, 2, 0.5), (0.125, 128, 4, 0.5), (0.0625, 256, 8, 0.5), (0.03125, 512, 8, 0.5))


def display8(img: np.ndarray) -> np.ndarray:
    """The 8-bit image the PNG writer stores: (H, W, C) uint8 from display values in [0, 1]
    (clamped, NaN to 0, rounded), exactly as :func:`qjulia.rendering.image.encode_png`."""
    return np.rint(np.clip(np.nan_to_num(np.asarray(img, np.float64)), 0.0, 1.0) * 255).astype(np.uint8)


def psnr(a8: np.ndarray, b8: np.ndarray) -> float:
    """Peak signal-to-noise ratio in dB of two uint8 images of the same shape (inf when equal)."""
    mse = float(np.mean((a8.astype(np.float64) - b8.astype(np.float64)) ** 2))
    return float("inf") if mse == 0 else float(10.0 * np.log10(255.0 ** 2 / mse))


def ssim(a8: np.ndarray, b8: np.ndarray) -> float:
    """Mean structural similarity (Wang et al. 2004, scikit-image, 7x7 window, smaller for
    images under 7 pixels a side; NaN under 3) of two uint8 (H, W, 3) images, 1 = identical."""
    from skimage.metrics import structural_similarity
    side = min(a8.shape[:2])
    win = min(7, side if side % 2 else side - 1)
    if win < 3:
        return float("nan")
    return float(structural_similarity(a8, b8, channel_axis=-1, data_range=255, win_size=win))


def per_pixel_hits(hit: np.ndarray, t: np.ndarray, ssaa: int) -> tuple[np.ndarray, np.ndarray]:
    """(H*n, W*n) sample hits and depths -> (H, W) pixel hit (at least half the samples hit)
    and depth (mean over the samples that hit; inf where the pixel misses)."""
    n = int(ssaa)
    if n == 1:
        return hit, np.where(hit, t, np.inf)
    H, W = hit.shape[0] // n, hit.shape[1] // n
    hh = hit.reshape(H, n, W, n)
    cnt = hh.sum(axis=(1, 3))
    tt = np.where(hh, t.reshape(H, n, W, n), 0.0).sum(axis=(1, 3))
    ph = cnt * 2 >= n * n
    return ph, np.where(ph, tt / np.maximum(cnt, 1), np.inf)


@dataclass
class RenderReference:
    """One reference render: image8 (H, W, 3) uint8 as displayed; hit (H, W) bool and t (H, W)
    float64 per pixel (scene units along the unit ray; inf = miss); pixel_angle radians;
    settings (pixel_eps, iterations, ssaa, step_scale); seconds and de_evals it took."""
    image8: np.ndarray
    hit: np.ndarray
    t: np.ndarray
    pixel_angle: float
    settings: dict
    seconds: float
    de_evals: int


def render_errors(image: np.ndarray, hit: np.ndarray, t: np.ndarray, ref: RenderReference) -> dict:
    """Errors of one render (display image (H, W, 3) float in [0, 1] or uint8; per-pixel hit
    and depth as from :func:`per_pixel_hits`) against a reference: psnr_db, ssim, iou, and
    depth error in pixel footprints at the reference surface (depth_mean_px, depth_p95_px)
    over pixels both hit."""
    a8 = image if image.dtype == np.uint8 else display8(image)
    a8 = a8[..., :3]
    both = hit & ref.hit
    union = hit | ref.hit
    if both.any():
        d = np.abs(t[both] - ref.t[both]) / (ref.t[both] * ref.pixel_angle)
        mean, p95 = float(d.mean()), float(np.percentile(d, 95))
    else:
        mean = p95 = 0.0
    return {"psnr_db": psnr(a8, ref.image8), "ssim": ssim(a8, ref.image8),
            "iou": float(both.sum() / max(int(union.sum()), 1)), "depth_mean_px": mean, "depth_p95_px": p95}


def _with_render(scene: Scene, **kw) -> Scene:
    return dataclasses.replace(scene, render=dataclasses.replace(scene.render, **kw))


def render_reference(scene: Scene, level: int) -> RenderReference:
    """The level-k reference of the scene (its camera distance must be resolved, not "auto",
    so that every level sees the same view). Shadows, materials and size are the scene's."""
    eps, it, n, k = RENDER_REFERENCE_LEVELS[level]
    s = _with_render(scene, epsilon="pixel", pixel_eps=eps, ssaa=n, step_scale=k, max_steps=max(scene.render.max_steps, 20000))
    t0 = time.perf_counter()
    res = render(s, iterations=it)
    hit, t = per_pixel_hits(res.hits.hit, res.hits.t, n)
    cam = PinholeCamera.from_spec(s.camera, s.render.width, s.render.height)
    return RenderReference(display8(res.image)[..., :3], hit, t, cam.pixel_angle,
                           {"pixel_eps": eps, "iterations": it, "ssaa": n, "step_scale": k},
                           time.perf_counter() - t0, int(res.stats["de_evals"]))


def reference_step(a: RenderReference, b: RenderReference) -> dict:
    """How far reference a is from the finer reference b (the errors of :func:`render_errors`)."""
    return render_errors(a.image8, a.hit, a.t, b)


def render_reference_sequence(scene: Scene, levels: int = len(RENDER_REFERENCE_LEVELS)) -> tuple[list, list]:
    """References at levels 0..levels-1 and the step between successive ones:
    (refs, steps) with steps[i] = :func:`reference_step` (refs[i], refs[i + 1])."""
    refs = [render_reference(scene, k) for k in range(levels)]
    return refs, [reference_step(refs[i], refs[i + 1]) for i in range(levels - 1)]


def _seg_d2(p, a, b):
    ab = b - a
    t = np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300)
    q = a + np.clip(t, 0.0, 1.0)[:, None] * ab
    return np.einsum("ij,ij->i", p - q, p - q)


def point_triangle_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Exact Euclidean distance (N,) from points p (N, 3) to triangles (a, b, c) (N, 3 each):
    the distance to the plane where p projects inside the triangle, else to the nearest
    edge (degenerate triangles: their edges)."""
    n = np.cross(b - a, c - a)
    nn = np.einsum("ij,ij->i", n, n)
    ok = nn > 0
    w = p - a
    s = np.where(ok, np.einsum("ij,ij->i", w, n) / np.where(ok, nn, 1.0), 0.0)
    q = p - s[:, None] * n                      # projection onto the plane
    inside = ok.copy()
    for u, v in ((a, b), (b, c), (c, a)):     # q on the inner side of every edge
        inside &= np.einsum("ij,ij->i", np.cross(v - u, q - u), n) >= 0
    d2 = np.minimum(np.minimum(_seg_d2(p, a, b), _seg_d2(p, b, c)), _seg_d2(p, c, a))
    plane = s * s * nn
    return np.sqrt(np.where(inside, np.minimum(plane, d2), d2))


class SurfaceIndex:
    """A triangle surface (v (V, 3), f (F, 3)) ready for exact distance queries: its corner
    arrays, a k-d tree over the face centroids and the largest centroid-to-corner distance."""

    def __init__(self, v: np.ndarray, f: np.ndarray):
        from scipy.spatial import cKDTree
        v = np.asarray(v, np.float64)
        f = np.asarray(f, np.int64)
        self.a, self.b, self.c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        cen = (self.a + self.b + self.c) / 3.0
        self.rmax = float(np.sqrt(max(((X - cen) ** 2).sum(1).max() for X in (self.a, self.b, self.c))))
        self.tree = cKDTree(cen)
        self.n = len(f)


def point_mesh_distance(points: np.ndarray, v, f=None, *, k: int = 8, chunk: int = 400_000) -> np.ndarray:
    """Exact distance (P,) float64 from each point (P, 3) to the triangle surface (v (V, 3),
    f (F, 3)) or a :class:`SurfaceIndex` of it (v, with f None), in the units of the vertices.

    A k-d tree over the triangles' centroids gives each point its k nearest triangles and an
    upper bound d (the nearest of them). Any triangle nearer than d has its centroid within
    d + r_max of the point (r_max: the largest centroid-to-corner distance), so where the
    k-th centroid is farther than that the answer is exact; every other point is tested
    against all the triangles whose centroid lies in that ball."""
    ix = v if isinstance(v, SurfaceIndex) else SurfaceIndex(v, f)
    A, Bv, C, rmax, tree = ix.a, ix.b, ix.c, ix.rmax, ix.tree
    p = np.asarray(points, np.float64)
    out = np.empty(len(p))
    kk = min(k, ix.n)
    step = max(chunk // kk, 1)
    for lo in range(0, len(p), step):
        q = p[lo:lo + step]
        dc, ti = tree.query(q, k=kk, workers=-1)
        dc = dc.reshape(len(q), kk)
        t = ti.reshape(-1)
        d = point_triangle_distance(np.repeat(q, kk, axis=0), A[t], Bv[t], C[t]).reshape(len(q), kk).min(axis=1)
        open_ = np.flatnonzero(dc[:, -1] <= d + rmax) if kk < ix.n else np.empty(0, np.int64)
        for lo2 in range(0, open_.size, 20_000):
            idx = open_[lo2:lo2 + 20_000]
            balls = tree.query_ball_point(q[idx], d[idx] + rmax, workers=-1)
            cnt = np.fromiter((len(b) for b in balls), np.int64, len(balls))
            tt = np.fromiter((j for b in balls for j in b), np.int64, int(cnt.sum()))
            pp = np.repeat(q[idx], cnt, axis=0)
            dd = point_triangle_distance(pp, A[tt], Bv[tt], C[tt])
            starts = np.concatenate([[0], np.cumsum(cnt)[:-1]])
            d[idx] = np.minimum(d[idx], np.minimum.reduceat(dd, starts))
        out[lo:lo + len(q)] = d
    return out


def surface_points(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Deterministic samples of a triangle surface ((V + F, 3) float64): every vertex and
    every face's centroid."""
    v = np.asarray(v, np.float64)
    f = np.asarray(f, np.int64)
    return np.concatenate([v, (v[f[:, 0]] + v[f[:, 1]] + v[f[:, 2]]) / 3.0])


def mesh_distances(va: np.ndarray, fa: np.ndarray, vb: np.ndarray, fb: np.ndarray, *, mm_per_unit: float = 1.0,
                   max_samples: int = 400_000, index_b: SurfaceIndex | None = None) -> dict:
    """Exact point-to-surface distances between two triangle meshes (vertices (V, 3) float,
    faces (F, 3) int, scene units) in mm (mm_per_unit: the print scale): each surface's
    deterministic samples (every vertex and face centroid, :func:`surface_points`; every k-th
    of them when there are more than max_samples) and their exact distance to the other
    surface (:func:`point_mesh_distance`: no sample-to-sample floor). Returns hausdorff_ab_mm
    (max over a of the distance to b), hausdorff_ba_mm, hausdorff_mm (the larger),
    mean_ab_mm, mean_ba_mm, mean_mm (their average), p99_mm (the larger one-sided 99th
    percentile). index_b: b's :class:`SurfaceIndex` when already built (b is a reference
    measured against more than once)."""
    out = {}
    for tag, (v0, f0, v1, f1) in (("ab", (va, fa, vb, fb)), ("ba", (vb, fb, va, fa))):
        p = surface_points(v0, f0)
        if len(p) > max_samples:
            p = p[:: -(-len(p) // max_samples)]
        target = index_b if (tag == "ab" and index_b is not None) else SurfaceIndex(v1, f1)
        d = point_mesh_distance(p, target) * mm_per_unit
        out[f"hausdorff_{tag}_mm"] = float(d.max())
        out[f"mean_{tag}_mm"] = float(d.mean())
        out[f"p99_{tag}_mm"] = float(np.percentile(d, 99))
    out["hausdorff_mm"] = max(out["hausdorff_ab_mm"], out["hausdorff_ba_mm"])
    out["mean_mm"] = 0.5 * (out["mean_ab_mm"] + out["mean_ba_mm"])
    out["p99_mm"] = max(out["p99_ab_mm"], out["p99_ba_mm"])
    return out
