"""Errors in the user's units, against references shown to converge.

Renders are compared as the user sees them: the displayed 8-bit image (PSNR in dB and SSIM,
both over RGB at data range 255), the silhouette (IoU of the per-pixel hit masks) and the
depth, in pixel footprints at the reference surface (``|t - t_ref| / (t_ref * pixel_angle)``,
over pixels both hit). A supersampled render's hit mask and depth are per pixel: a pixel hits
when at least half of its samples do, and its depth is the mean over the samples that hit.

References with a convergence certificate are :mod:`qjulia.validate.reference`'s (the
refinement ladder and :func:`~qjulia.validate.reference.measure`); :func:`render_errors`
compares an image with any reference given as a :class:`RenderReference`.

Meshes are compared as printed: exact point-to-surface distances in mm at the print size
(:func:`mesh_distances`: one-sided both ways and symmetric Hausdorff, mean distances).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


__all__ = ["display8", "psnr", "ssim", "per_pixel_hits", "render_errors", "RenderReference",
           "mesh_distances", "surface_points"]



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


def surface_points(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Deterministic samples of a triangle surface ((V + F, 3) float64): every vertex and
    every face's centroid."""
    v = np.asarray(v, np.float64)
    f = np.asarray(f, np.int64)
    return np.concatenate([v, (v[f[:, 0]] + v[f[:, 1]] + v[f[:, 2]]) / 3.0])


def mesh_distances(va: np.ndarray, fa: np.ndarray, vb: np.ndarray, fb: np.ndarray, *, mm_per_unit: float = 1.0,
                   max_samples: int = 400_000, index_b=None) -> dict:
    """Exact point-to-surface distances between two triangle meshes (vertices (V, 3) float,
    faces (F, 3) int, scene units) in mm (mm_per_unit: the print scale): each surface's
    deterministic samples (every vertex and face centroid, :func:`surface_points`; every k-th
    of them when there are more than max_samples) and their exact distance to the other
    surface (:class:`qjulia.meshing.distance.TriangleGrid`, exact point-to-triangle: no
    sample-to-sample floor). Returns hausdorff_ab_mm
    (max over a of the distance to b), hausdorff_ba_mm, hausdorff_mm (the larger),
    mean_ab_mm, mean_ba_mm, mean_mm (their average), p99_mm (the larger one-sided 99th
    percentile). index_b: b's TriangleGrid when already built (b is a reference measured
    against more than once)."""
    from ..meshing.distance import TriangleGrid
    out = {}
    for tag, (v0, f0, v1, f1) in (("ab", (va, fa, vb, fb)), ("ba", (vb, fb, va, fa))):
        p = surface_points(v0, f0)
        if len(p) > max_samples:
            p = p[:: -(-len(p) // max_samples)]
        grid = index_b if (tag == "ab" and index_b is not None) else TriangleGrid(v1, f1)
        d = grid.distances(p) * mm_per_unit
        out[f"hausdorff_{tag}_mm"] = float(d.max())
        out[f"mean_{tag}_mm"] = float(d.mean())
        out[f"p99_{tag}_mm"] = float(np.percentile(d, 99))
    out["hausdorff_mm"] = max(out["hausdorff_ab_mm"], out["hausdorff_ba_mm"])
    out["mean_mm"] = 0.5 * (out["mean_ab_mm"] + out["mean_ba_mm"])
    out["p99_mm"] = max(out["p99_ab_mm"], out["p99_ba_mm"])
    return out
