"""Shading: Blinn-Phong and the paper's value maps. Pure array-in, array-out.

All colours are linear RGB float64 in [0, inf) until :func:`to_display`
applies clamping and gamma. Shapes: S is the ray grid (H, W); vectors are
(S, 3). Light directions point from the surface towards the light.
"""
from __future__ import annotations


import numpy as np

from ..march.palette import palette

__all__ = ["blinn_phong", "palette", "ambient_occlusion", "background", "value_map",
           "downsample", "to_display"]


def ambient_occlusion(steps: np.ndarray, hit: np.ndarray, strength: float) -> np.ndarray:
    """Occlusion factor (S,) in [1 - strength, 1] from step counts: many steps = crevice.

    Step counts are normalised between their 5th and 95th percentiles over hit
    pixels, so the result does not depend on max_steps.
    """
    out = np.ones(steps.shape)
    if not hit.any() or strength <= 0:
        return out
    s = steps[hit].astype(np.float64)
    lo, hi = np.percentile(s, [5, 95])
    x = np.clip((steps - lo) / max(hi - lo, 1.0), 0.0, 1.0)
    out[hit] = 1.0 - min(strength, 1.0) * x[hit]
    return out


def blinn_phong(normal: np.ndarray, view: np.ndarray, albedo: np.ndarray, lights, visibility,
                *, ambient: float, diffuse: float, specular: float, shininess: float,
                occlusion: np.ndarray | None = None) -> np.ndarray:
    """Blinn-Phong: albedo*(ambient*ao + sum_l vis_l*col_l*kd*max(n.l, 0)) + sum_l vis_l*col_l*ks*max(n.h, 0)^α.

    normal, view (S, 3) unit (view points from the surface to the eye);
    albedo (S, 3); lights: sequence of (direction (3,), color (3,));
    visibility: sequence of (S,) in [0, 1], one per light. Terms are clamped
    at 0 and the specular term is zero where the light is below the surface.
    """
    ao = 1.0 if occlusion is None else occlusion[..., None]
    out = albedo * ambient * ao
    for (ld, col), vis in zip(lights, visibility):
        l = np.asarray(ld, dtype=np.float64)
        l = l / np.linalg.norm(l)
        ndl = np.einsum("...k,k->...", normal, l)
        diff = np.clip(ndl, 0.0, None)
        hv = view + l
        hv /= np.maximum(np.linalg.norm(hv, axis=-1, keepdims=True), 1e-12)
        ndh = np.clip(np.einsum("...k,...k->...", normal, hv), 0.0, None)
        spec = np.where(ndl > 0, ndh ** shininess, 0.0)
        w = np.asarray(vis)[..., None] * np.asarray(col, dtype=np.float64)
        out = out + w * (albedo * diffuse * diff[..., None] + specular * spec[..., None])
    return out


def background(dirs: np.ndarray, up: np.ndarray, bottom, top) -> np.ndarray:
    """Vertical gradient (S, 3) from bottom to top colour by the ray's elevation."""
    e = np.clip(0.5 * (1.0 + dirs @ np.asarray(up, dtype=np.float64)), 0.0, 1.0)[..., None]
    return (1 - e) * np.asarray(bottom, float) + e * np.asarray(top, float)


def value_map(mode: str, hits, *, max_steps: int, max_iterations: int, t_range: tuple[float, float],
              exposure: bool) -> np.ndarray:
    """The paper's value maps as (S, 3) linear RGB in [0, 1].

    mode: "steps" (DE evaluations), "depth" (near = bright), "normals"
    (0.5 * (n + 1)), "iterations" (escape count at the hit). exposure=True
    stretches the range of the values over hit pixels to [0, 1].
    """
    hit = hits.hit
    if mode == "normals":
        img = 0.5 * (hits.normal + 1.0)
        img[~hit] = 0.0
        return img
    if mode == "steps":
        v, lo, hi, mask = hits.steps.astype(float), 0.0, float(max_steps), np.ones_like(hit)
    elif mode == "depth":
        t = np.where(hit, hits.t, np.nan)
        v, (lo, hi), mask = t, t_range, hit
    elif mode == "iterations":
        v, lo, hi, mask = hits.escape.astype(float), 0.0, float(max_iterations), hit
    else:
        raise ValueError(f"unknown value map {mode!r}")
    if exposure and hit.any():
        lo, hi = float(np.nanmin(v[hit])), float(np.nanmax(v[hit]))
    x = np.clip((v - lo) / max(hi - lo, 1e-12), 0.0, 1.0)
    if mode == "depth":
        x = 1.0 - x
    x = np.where(mask, np.nan_to_num(x), 0.0)
    return np.repeat(x[..., None], 3, axis=-1)


def downsample(img: np.ndarray, n: int) -> np.ndarray:
    """Box-filter (H*n, W*n, C) -> (H, W, C)."""
    if n == 1:
        return img
    h, w, c = img.shape[0] // n, img.shape[1] // n, img.shape[2]
    return img.reshape(h, n, w, n, c).mean(axis=(1, 3))


def to_display(img: np.ndarray, gamma: float) -> np.ndarray:
    """Linear RGB -> display values in [0, 1]: NaN to 0, clamp, then x^(1/gamma)."""
    x = np.clip(np.nan_to_num(img, nan=0.0, posinf=1.0, neginf=0.0), 0.0, 1.0)
    return x ** (1.0 / gamma)
