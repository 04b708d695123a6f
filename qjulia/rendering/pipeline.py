"""The render pipeline: Scene -> camera rays -> trace -> shade -> display image."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..march.camera import PinholeCamera
from ..march.detail import resolve_iterations
from ..march.tracer import Hits, prepare, shadow_visibility, step_policy, trace
from ..scene import Scene
from . import shade

__all__ = ["RenderResult", "render"]


@dataclass
class RenderResult:
    """image: (H, W, 3) float64 display values in [0, 1] (gamma applied).
    hits: Hits at the supersampled resolution (H*ssaa, W*ssaa).
    stats: JSON-ready dict (elapsed_s, rays, de_evals, julia_iterations, ...).
    """
    image: np.ndarray
    hits: Hits
    stats: dict = field(default_factory=dict)


def render(scene: Scene, *, backend: str = "numba", progress: Callable[[int, int], None] | None = None,
           iterations: int | None = None) -> RenderResult:
    """Render the scene. Returns image, hits and stats (timing excludes loading or, the
    first run, compiling the numba kernels: stats["kernel_load_s"])."""
    t_load = prepare(scene.julia, scene.render, backend=backend)
    rs = scene.render
    auto = None
    if iterations is None:
        it, auto = resolve_iterations(scene, "render")
    else:
        it = int(iterations)
    rs, dust = step_policy(scene.julia, rs)
    cam = PinholeCamera.from_spec(scene.camera, rs.width, rs.height)
    t0 = time.perf_counter()
    dirs = cam.rays(rs.ssaa)
    hits, P = trace(cam, scene.julia, rs, ssaa=rs.ssaa, backend=backend, iterations=it, dirs=dirs,
                    progress=progress)
    R = scene.julia.slice_radius
    if rs.mode == "shaded":
        img = _shade(scene, rs, cam, hits, dirs, P, R, backend)
    else:
        d = float(np.linalg.norm(cam.position))
        img = shade.value_map(rs.mode, hits, max_steps=rs.max_steps, max_iterations=it,
                              t_range=(max(d - R, 0.0), d + R), exposure=rs.exposure)
    img = shade.to_display(shade.downsample(img, rs.ssaa), rs.gamma if rs.mode == "shaded" else 1.0)
    elapsed = time.perf_counter() - t0
    stats = {
        "elapsed_s": elapsed,
        "width": rs.width,
        "height": rs.height,
        "ssaa": rs.ssaa,
        "rays": int(hits.hit.size),
        "de_evals": hits.de_evals,
        "julia_iterations": hits.julia_iterations,
        "hit_fraction": float(hits.hit.mean()),
        "exhausted_rays": int((hits.status == 2).sum()),
        "iterations": it,
        "step_scale": rs.step_scale,
        "dust": dust,
        "backend": backend,
        "kernel_load_s": t_load,
    }
    if auto is not None:
        stats["iterations_auto"] = auto
    return RenderResult(image=img, hits=hits, stats=stats)


def _shade(scene, rs, cam, hits, dirs, P, R, backend) -> np.ndarray:
    hit = hits.hit
    bg = shade.background(dirs, cam.up, rs.background, rs.background_top)
    if not hit.any():
        return bg
    n = hits.normal[hit]
    pos = hits.position[hit]
    view = -dirs[hit]
    if rs.palette == "trap":
        x = hits.trap[hit] / max(scene.julia.escape_radius, 1e-9)
        albedo = 0.35 * np.asarray(rs.base_color) + 0.65 * shade.palette(np.sqrt(x))
    elif rs.palette == "iterations":
        albedo = shade.palette(hits.escape[hit] / max(int(P[20]), 1))
    else:
        albedo = np.broadcast_to(np.asarray(rs.base_color, float), n.shape)
    occ = None
    if rs.ao == "steps":
        occ = shade.ambient_occlusion(hits.steps, hit, rs.ao_strength)[hit]
    elif rs.ao == "trap":
        occ = 1.0 - min(rs.ao_strength, 1.0) * (1.0 - np.clip(hits.trap[hit] / scene.julia.escape_radius, 0, 1))
    eps = max(float(np.median(hits.t[hit])) * cam.pixel_angle, 1e-5)
    lights, vis = [], []
    for light in scene.lights:
        lights.append((light.direction, light.color))
        if rs.shadows == "none":
            vis.append(np.ones(n.shape[0]))
        else:
            start = pos + n * (4.0 * eps)
            vis.append(shadow_visibility(start, light.direction, P, R, eps=eps, soft=rs.shadows == "soft",
                                         softness=rs.shadow_softness, step_scale=0.9, backend=backend))
    col = shade.blinn_phong(n, view, albedo, lights, vis, ambient=rs.ambient, diffuse=rs.diffuse,
                            specular=rs.specular, shininess=rs.shininess, occlusion=occ)
    out = bg.copy()
    out[hit] = col
    return out
