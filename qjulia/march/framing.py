"""Auto-framing: place the eye so the set fills the view with a margin.

``camera.distance = "auto"`` keeps the camera's view direction (from look_at
towards camera.position) and chooses how far from look_at the eye sits. The
distance comes from the set's measured extent, not from the escape radius R(c)
(which can be twice the set's size): a cheap probe traces a small view along
the camera direction and one from each of the six axis directions, all from
outside the bounding ball, and collects the hit points. The eye is then put at
the smallest distance at which every probe point projects inside the field of
view shrunk by :data:`MARGIN` on each side.

Render, validation and the mesh preview all call :func:`frame_scene`, so they
see the same camera.
"""
from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from ..fractal.params import MISS, pack_julia, trace_params
from ..scene import Scene
from .camera import PinholeCamera, orbit_directions
from .tracer import step_policy, trace_dirs

__all__ = ["MARGIN", "AUTO_ITERATIONS", "PROBE_EPS_PER_T", "probe_points", "fit_distance", "frame_scene"]

#: the set fills at most 1 - MARGIN of the half-width and half-height of the view
MARGIN = 0.1
#: iteration count of the probe when julia.iterations is "auto" (auto picks 10-16 on the
#: examples; fewer iterations give a larger set, so a low stand-in errs towards room)
AUTO_ITERATIONS = 12
#: probe resolution along the camera direction, and from each axis direction
VIEW_PROBE = 64
AXIS_PROBE = 24
_PROBE_FOV = 40.0
#: hit threshold per unit distance of the probe for epsilon = "pixel": half a pixel of a
#: 512-pixel-high image with a 40 degree field of view
PROBE_EPS_PER_T = 0.5 * math.tan(math.radians(20.0)) / 256.0


def probe_points(scene: Scene, direction: np.ndarray, *, iterations: int, eps_fixed: float,
                 eps_per_t: float, backend: str = "numba") -> tuple[np.ndarray, int, int]:
    """Surface points (N, 3) float64 scene units seen from outside the bounding ball:
    from the side of the unit vector direction (origin towards the probe eye, a
    VIEW_PROBE^2 view) and from each of the six axis directions (AXIS_PROBE^2 views). Returns
    (points, rays traced, their DE evaluations). Exhausted rays count as hits
    (their stopping points are inside the ball), as in the tracer."""
    julia = scene.julia
    rs, _ = step_policy(julia, scene.render)
    P = pack_julia(julia, iterations)
    r = julia.slice_radius
    dist = 1.02 * r / math.sin(math.radians(_PROBE_FOV) / 2.0)
    views = [(np.asarray(direction, np.float64), VIEW_PROBE)]
    views += [(u, AXIS_PROBE) for u in orbit_directions(14)[:6]]
    pts, rays, evals = [], 0, 0
    for u, n in views:
        up = (0.0, 0.0, 1.0) if abs(u[2]) < 0.99 else (0.0, 1.0, 0.0)
        cam = PinholeCamera.look_at(u * dist, (0.0, 0.0, 0.0), up, _PROBE_FOV, n, n)
        dirs = cam.rays().reshape(-1, 3)
        T = trace_params(julia, eps_fixed, eps_per_t, rs.step_scale, rs.max_step, rs.max_steps,
                         eye_distance=dist)
        t, status, steps, _ = trace_dirs(cam.position, dirs, P, T, backend=backend)
        evals += int(steps.sum())
        hit = status != MISS
        pts.append(cam.position + t[hit, None] * dirs[hit])
        rays += dirs.shape[0]
    return np.concatenate(pts), rays, evals


def fit_distance(points: np.ndarray, look_at, direction, up, *, fov: float, aspect: float,
                 margin: float = MARGIN, near: float = 0.0) -> float:
    """Smallest distance d from look_at along the unit direction (towards the eye) at which
    every point (N, 3) projects inside the view shrunk by margin on each side.

    fov: vertical field of view, degrees; aspect: width / height. With q = p - look_at,
    forward f = -direction and image axes r, u, a point is in view when
    |q.r| <= tx (q.f + d) and |q.u| <= ty (q.f + d), tx = (1 - margin) tan(fov/2) aspect,
    ty = (1 - margin) tan(fov/2); so d = max over points of max(|q.r|/tx, |q.u|/ty) - q.f,
    and at least near more than the nearest point's depth.
    """
    f = -np.asarray(direction, np.float64)
    f /= np.linalg.norm(f)
    r = np.cross(f, np.asarray(up, np.float64))
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    q = np.asarray(points, np.float64).reshape(-1, 3) - np.asarray(look_at, np.float64)
    ty = (1.0 - margin) * math.tan(math.radians(fov) / 2.0)
    tx = ty * aspect
    qf = q @ f
    need = np.maximum(np.abs(q @ r) / tx, np.abs(q @ u) / ty) - qf
    return float(max(need.max(), (-qf).max() + near))


def frame_scene(scene: Scene, width: int | None = None, height: int | None = None, *,
                iterations: int | None = None, backend: str = "numba") -> tuple[Scene, dict | None]:
    """Resolve camera.distance = "auto" for an image of width x height (default: the
    scene's render size). Returns (scene with a numeric camera.distance and
    camera.position at the eye, info) where info records the probe (distance,
    probe_rays, probe_points, probe_de_evals, probe_s); a scene whose distance is already a number
    comes back unchanged with info None.

    iterations: the count the render will use (default julia.iterations, or
    AUTO_ITERATIONS for "auto"). The probe's hit threshold is the scene's fixed
    epsilon, or for epsilon = "pixel" a fixed one: the footprint per unit distance
    (PROBE_EPS_PER_T or the final image's, whichever is coarser) times the largest
    distance the set can be seen from. So a scene frames the same at every size
    from 512 rows (times ssaa, at pixel_eps 0.5 and fov 40) up, where only the
    aspect ratio matters; smaller images, whose surface the coarse footprint
    fattens, back off a little so it still fits.
    """
    cam = scene.camera
    if cam.distance != "auto":
        return scene, None
    t0 = time.perf_counter()
    rs = scene.render
    w, h = int(width or rs.width), int(height or rs.height)   # only the aspect ratio matters
    if iterations is None:
        iterations = scene.julia.iterations if scene.julia.iterations != "auto" else AUTO_ITERATIONS
    r = scene.julia.slice_radius
    if rs.epsilon == "pixel":
        # the footprint grows with distance, and the final eye may sit farther than the
        # probe's: threshold at the farthest point of the set seen from the eye that frames
        # the whole bounding ball (an upper bound of the final distance)
        per_t = max(PROBE_EPS_PER_T, rs.pixel_eps * math.tan(math.radians(cam.view_fov) / 2.0) / (0.5 * h) / rs.ssaa)
        t_ball = (1.0 - MARGIN) * math.tan(math.radians(cam.fov) / 2.0) * min(w / h, 1.0)
        e0 = per_t * (r * math.sqrt(1.0 + 1.0 / t_ball ** 2) + np.linalg.norm(cam.look_at) + r)
    else:
        e0 = float(rs.epsilon)
    direction = cam.direction
    pts, rays, evals = probe_points(scene, direction, iterations=int(iterations), eps_fixed=e0, eps_per_t=0.0,
                             backend=backend)
    if pts.shape[0] == 0:  # nothing hit (an empty slice): frame the bounding ball
        pts = orbit_directions(256) * r
    d = fit_distance(pts, cam.look_at, direction, cam.up, fov=cam.fov, aspect=w / h, near=0.25 * r)
    eye = np.asarray(cam.look_at) + d * direction
    framed = dataclasses.replace(scene, camera=dataclasses.replace(
        cam, distance=d, position=tuple(float(x) for x in eye)))
    info = {"distance": d, "probe_rays": rays, "probe_points": int(pts.shape[0]), "probe_de_evals": evals,
            "probe_s": time.perf_counter() - t0, "margin": MARGIN}
    return framed, info
