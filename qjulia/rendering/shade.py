"""Shading: Blinn-Phong and the paper's value maps. Pure array-in, array-out.

All colours are linear RGB float64 in [0, inf) until :func:`to_display`
applies clamping and gamma. Shapes: S is the ray grid (H, W); vectors are
(S, 3). Light directions point from the surface towards the light.
"""
from __future__ import annotations


import numpy as np

from ..march.palette import palette

__all__ = ["blinn_phong", "palette", "ambient_occlusion", "count_percentiles", "step_bounds", "de_occlusion", "de_top", "AO_OFFSETS",
           "rim_light", "reflection", "fog_factor", "glow", "glow_top", "background", "value_map", "value_range",
           "downsample", "composite", "to_display", "AUTO_EXPOSURE"]


def count_percentiles(counts: np.ndarray, q) -> list[float]:
    """np.percentile(counts.astype(float64), q) (its default, linear interpolation), the same
    floats, of counts (N,) > 0 non-negative integers (step counts): from their histogram, in
    a fraction of the time of a partition of the N values, where both order statistics that
    each percentile interpolates between are the same count (for counts, nearly always); else
    by np.percentile itself."""
    q = np.true_divide(np.asarray(q, np.float64), 100)
    n = counts.size
    if counts.min() >= 0:
        cum = np.cumsum(np.bincount(counts))
        below = np.floor((n - 1) * q).astype(np.int64)       # numpy's virtual index, its floor
        a = np.searchsorted(cum, below, side="right")        # the order statistics below[i] and below[i] + 1
        b = np.searchsorted(cum, np.minimum(below + 1, n - 1), side="right")
        if np.array_equal(a, b):                             # lerp(a, a, g) is a
            return [float(x) for x in a]
    return [float(x) for x in np.percentile(counts.astype(np.float64), 100 * q)]


def step_bounds(steps: np.ndarray, hit: np.ndarray) -> tuple[float, float]:
    """(5th, 95th percentile) of the step counts of hit pixels: the range
    :func:`ambient_occlusion` normalises by ((0, 0) when nothing is hit)."""
    if not hit.any():
        return 0.0, 0.0
    lo, hi = count_percentiles(steps[hit], [5, 95])
    return lo, hi


def ambient_occlusion(steps: np.ndarray, hit: np.ndarray, strength: float, *,
                      bounds: tuple[float, float] | None = None) -> np.ndarray:
    """Occlusion factor (S,) in [1 - strength, 1] from step counts: many steps = crevice.

    Step counts are normalised between their 5th and 95th percentiles over hit
    pixels (:func:`step_bounds`; bounds: given, e.g. of the whole image for a tile), so
    the result does not depend on max_steps.
    """
    out = np.ones(steps.shape)
    if not hit.any() or strength <= 0:
        return out
    lo, hi = step_bounds(steps, hit) if bounds is None else bounds
    x = np.clip((steps - lo) / max(hi - lo, 1.0), 0.0, 1.0)
    out[hit] = 1.0 - min(strength, 1.0) * x[hit]
    return out


#: DE ambient occlusion samples along the normal, as fractions of the AO radius
AO_OFFSETS = (0.0625, 0.125, 0.25, 0.5, 1.0)


def _de_ratio(de: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    ratio = np.where(np.isfinite(de), de, 0.0) / np.asarray(offsets, np.float64)[None, :]
    return np.clip(ratio, 0.0, None)


def de_top(de: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(K,) the 95th percentile over the M points of each column of de / h (at least 1e-12):
    what :func:`de_occlusion` divides by. de (M, K) float64, M > 0."""
    return np.maximum(np.percentile(_de_ratio(np.asarray(de, np.float64), offsets), 95, axis=0), 1e-12)


def de_occlusion(de: np.ndarray, offsets: np.ndarray, strength: float, *, top: np.ndarray | None = None) -> np.ndarray:
    """Occlusion factor (M,) in [1 - strength, 1] from the DE sampled along the normal.

    de: (M, K) float64 DE at p + h_k n for K offsets h (K,) > 0 (scene units).
    The ratio de/h is 1 in open space for an exact distance; the Julia DE
    underestimates by a factor of 1 to 4, so each column's ratio is divided by
    its 95th percentile over the M points (the openest points read 1; :func:`de_top`;
    top: given, e.g. of the whole image for a tile).
    Occlusion is the mean deficit 1 - ratio over the samples. A non-finite or
    negative DE counts as inside (ratio 0, fully occluded), never as open.
    """
    de = np.asarray(de, dtype=np.float64)
    out = np.ones(de.shape[0])
    if de.shape[0] == 0 or strength <= 0:
        return out
    ratio = _de_ratio(de, offsets)
    if top is None:
        top = de_top(de, offsets)
    occ = np.clip(1.0 - ratio / top[None, :], 0.0, 1.0).mean(axis=1)
    return 1.0 - min(strength, 1.0) * occ


def rim_light(normal: np.ndarray, view: np.ndarray, color, strength: float) -> np.ndarray:
    """Fresnel-like rim (S, 3): strength * (1 - max(n.v, 0))^3 * color; normal, view (S, 3) unit."""
    ndv = np.clip(np.einsum("...k,...k->...", normal, view), 0.0, 1.0)
    return strength * ((1.0 - ndv) ** 3)[..., None] * np.asarray(color, np.float64)


def reflection(normal: np.ndarray, view: np.ndarray, up: np.ndarray, bottom, top, sky) -> np.ndarray:
    """Environment seen in the mirror direction (S, 3): the backdrop gradient from bottom to
    top colour, brightening to sky overhead, looked up at r = 2 (n.v) n - v; normal, view
    (S, 3) unit, up (3,) unit."""
    ndv = np.einsum("...k,...k->...", normal, view)[..., None]
    r = 2.0 * ndv * normal - view
    e = np.clip(r @ np.asarray(up, np.float64), -1.0, 1.0)[..., None]
    grad = background(r, up, bottom, top)
    return grad + np.clip(e, 0.0, 1.0) ** 2 * (np.asarray(sky, np.float64) - grad)


def fog_factor(t: np.ndarray, density: float, scale: float, *, t0: float | None = None) -> np.ndarray:
    """Fog amount (M,) in [0, 1): 1 - exp(-density * (t - t0) / scale) for hit distances t (M,),
    t0 = min t unless given (e.g. of the whole image for a tile); density per scale (the
    slice radius), so fog does not depend on the camera distance."""
    t = np.asarray(t, dtype=np.float64)
    if t.size == 0 or density <= 0:
        return np.zeros(t.shape)
    return 1.0 - np.exp(-density * np.clip(t - (t.min() if t0 is None else t0), 0.0, None) / scale)


def glow_top(steps: np.ndarray, miss: np.ndarray) -> float | None:
    """The 99th percentile (at least 1) of the step counts of missed rays that were marched
    (None when there are none): what :func:`glow` normalises by."""
    s = steps[miss & (steps > 0)]
    return max(count_percentiles(s, [99])[0], 1.0) if s.size else None


def glow(steps: np.ndarray, miss: np.ndarray, strength: float, *, top: float | None = None) -> np.ndarray:
    """Halo (S,) in [0, strength] on missed rays: rays that pass close to the surface take
    many steps. steps (S,) int; miss (S,) bool. Normalised by the 99th percentile of the
    missed rays' step counts (:func:`glow_top`; top: given, e.g. of the whole image for a
    tile), squared so only near-grazing rays glow."""
    out = np.zeros(steps.shape)
    if strength <= 0 or not (miss & (steps > 0)).any():
        return out
    if top is None:
        top = glow_top(steps, miss)
    x = np.clip(steps / top, 0.0, 1.0) ** 2
    out[miss] = strength * x[miss]
    return out


def blinn_phong(normal: np.ndarray, view: np.ndarray, albedo: np.ndarray, lights, visibility,
                *, ambient: float, diffuse: float, specular: float, shininess: float,
                occlusion: np.ndarray | None = None, specular_color=1.0) -> np.ndarray:
    """Blinn-Phong: albedo*(ambient*ao + sum_l vis_l*col_l*kd*max(n.l, 0)) + sum_l vis_l*col_l*ks*sc*max(n.h, 0)^α.

    normal, view (S, 3) unit (view points from the surface to the eye);
    albedo (S, 3); lights: sequence of (direction (3,), color (3,));
    visibility: sequence of (S,) in [0, 1], one per light; specular_color sc:
    a scalar, (3,) or (S, 3) (the albedo, for metals). Terms are clamped at 0
    and the specular term is zero where the light is below the surface.
    """
    ao = 1.0 if occlusion is None else occlusion[..., None]
    sc = np.asarray(specular_color, dtype=np.float64)
    out = albedo * ambient * ao
    for (ld, col), vis in zip(lights, visibility):
        l = np.asarray(ld, dtype=np.float64)
        l = l / np.linalg.norm(l)
        ndl = np.einsum("...k,k->...", normal, l)
        diff = np.clip(ndl, 0.0, None)
        hv = view + l
        hv /= np.maximum(np.linalg.norm(hv, axis=-1, keepdims=True), 1e-12)
        ndh = np.clip(np.einsum("...k,...k->...", normal, hv), 0.0, 1.0)
        spec = np.where(ndl > 0, ndh ** shininess, 0.0)
        w = np.asarray(vis)[..., None] * np.asarray(col, dtype=np.float64)
        out = out + w * (albedo * diffuse * diff[..., None] + specular * sc * spec[..., None])
    return out


def background(dirs: np.ndarray, up: np.ndarray, bottom, top) -> np.ndarray:
    """Vertical gradient (S, 3) from bottom to top colour by the ray's elevation."""
    e = np.clip(0.5 * (1.0 + dirs @ np.asarray(up, dtype=np.float64)), 0.0, 1.0)[..., None]
    return (1 - e) * np.asarray(bottom, float) + e * np.asarray(top, float)


#: percentiles that exposure = "auto" stretches to [0, 1]
AUTO_EXPOSURE = (1.0, 99.0)


def _values(mode: str, hits, max_steps: int, max_iterations: int, t_range: tuple[float, float]):
    """(values (S,), fixed lo, fixed hi, mask (S,) of the pixels that show them) of a value map."""
    hit = hits.hit
    if mode == "steps":
        return hits.steps.astype(float), 0.0, float(max_steps), np.ones_like(hit)
    if mode == "depth":
        return np.where(hit, hits.t, np.nan), float(t_range[0]), float(t_range[1]), hit
    if mode == "iterations":
        return hits.escape.astype(float), 0.0, float(max_iterations), hit
    raise ValueError(f"unknown value map {mode!r}")


def value_range(mode: str, hits, *, max_steps: int, max_iterations: int, t_range: tuple[float, float],
                exposure: bool | str) -> tuple[float, float]:
    """The (lo, hi) of the values that :func:`value_map` stretches to [0, 1] (see there)."""
    if mode == "normals":
        return 0.0, 1.0
    hit = hits.hit
    v, lo, hi, _ = _values(mode, hits, max_steps, max_iterations, t_range)
    if exposure == "auto":
        sel = v[(hits.steps > 0) if mode == "steps" else hit]
        if sel.size:
            lo, hi = (float(x) for x in np.percentile(sel, AUTO_EXPOSURE))
    elif exposure and hit.any():
        lo, hi = float(np.nanmin(v[hit])), float(np.nanmax(v[hit]))
    return lo, hi


def value_map(mode: str, hits, *, max_steps: int, max_iterations: int, t_range: tuple[float, float],
              exposure: bool | str, vrange: tuple[float, float] | None = None) -> np.ndarray:
    """The paper's value maps as (S, 3) linear RGB in [0, 1].

    mode: "steps" (DE evaluations), "depth" (near = bright), "normals"
    (0.5 * (n + 1)), "iterations" (escape count at the hit). exposure:
    "auto" stretches the AUTO_EXPOSURE percentiles of the values (over hit
    pixels; for steps over the rays that were marched) to [0, 1]; True
    stretches their min..max; False keeps the fixed range (0..max_steps,
    0..max_iterations, t_range). vrange: the (lo, hi) to stretch, given (e.g. of the
    whole image for a tile; :func:`value_range` computes it).
    """
    hit = hits.hit
    if mode == "normals":
        img = 0.5 * (hits.normal + 1.0)
        img[~hit] = 0.0
        return img
    v, _, _, mask = _values(mode, hits, max_steps, max_iterations, t_range)
    lo, hi = vrange if vrange is not None else value_range(mode, hits, max_steps=max_steps,
                                                           max_iterations=max_iterations, t_range=t_range,
                                                           exposure=exposure)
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


def composite(color: np.ndarray, alpha: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Box-filter colour (H*n, W*n, 3) with straight alpha (H*n, W*n) to (H, W, 3) straight
    colour and (H, W) alpha, averaging in premultiplied space (so an edge pixel's colour
    is the covered samples' colour, not darkened by the transparent ones)."""
    a = np.asarray(alpha, dtype=np.float64)[..., None]
    pm = downsample(color * a, n)
    ad = downsample(a, n)
    straight = np.where(ad > 0, pm / np.maximum(ad, 1e-300), 0.0)
    return straight, ad[..., 0]


def to_display(img: np.ndarray, gamma: float) -> np.ndarray:
    """Linear RGB -> display values in [0, 1]: NaN to 0, clamp, then x^(1/gamma)."""
    x = np.clip(np.nan_to_num(img, nan=0.0, posinf=1.0, neginf=0.0), 0.0, 1.0)
    return x ** (1.0 / gamma)
