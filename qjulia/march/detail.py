"""Automatic detail: the smallest iteration count whose surface is within half a pixel
(render) or half a voxel (mesh) of the converged one, found with a cheap probe.

The probe traces a few small views at each candidate count and at a converged
count (REFERENCE_ITERATIONS) and compares hit masks and hit depths; the
tolerance is expressed in the units the final job resolves (the final image's
pixel footprint at each hit, or the mesh voxel).
"""
from __future__ import annotations

import time

import numpy as np

from ..fractal.params import pack_julia, trace_params
from ..scene import Scene
from .camera import PinholeCamera, orbit_cameras
from .tracer import trace_dirs

__all__ = ["CANDIDATES", "REFERENCE_ITERATIONS", "auto_iterations", "resolve_iterations"]


class _Probe:
    __slots__ = ("hit", "t")

    def __init__(self, hit, t):
        self.hit, self.t = hit, t

CANDIDATES = (4, 5, 6, 7, 8, 10, 12, 14, 16, 20, 24, 32, 48, 64, 96, 128)
REFERENCE_ITERATIONS = 256
#: a candidate passes when at most this share of probe rays changes hit/miss ...
MAX_MASK_CHANGE = 0.005
#: ... and the 95th percentile depth change is at most half a pixel / voxel
MAX_DEPTH_CHANGE = 0.5


def _probe_cameras(scene: Scene, purpose: str, size: int):
    if purpose == "render":
        rs = scene.render
        aspect = rs.width / rs.height
        w, h = (size, max(int(size / aspect), 8)) if aspect >= 1 else (max(int(size * aspect), 8), size)
        return [PinholeCamera.from_spec(scene.camera, w, h)]
    return [c for _, c in orbit_cameras(scene, 6, size, size)[1:]]


def auto_iterations(scene: Scene, purpose: str, *, voxel: float | None = None, level: float | None = None,
                    probe_size: int | None = None) -> tuple[int, dict]:
    """Pick iterations for purpose "render" or "mesh" (then voxel and level are required).

    Returns (iterations, info) where info records the probe: per candidate the
    mask change and the 95th percentile depth change in pixels or voxels.
    """
    t0 = time.perf_counter()
    if probe_size is None:  # 1600 rays for a render, 6 x 576 for a mesh
        probe_size = 40 if purpose == "render" else 24
    cams = _probe_cameras(scene, purpose, probe_size)
    if purpose == "render":
        final = PinholeCamera.from_spec(scene.camera, scene.render.width, scene.render.height)
        pix = final.pixel_angle
        if scene.render.epsilon == "pixel":
            e0, e1 = 0.0, scene.render.pixel_eps * pix
        else:
            e0, e1 = float(scene.render.epsilon), 0.0
        unit = lambda t: t * pix  # noqa: E731  one pixel footprint at distance t
    else:
        if voxel is None or level is None:
            raise ValueError("mesh auto iterations need voxel and level")
        e0, e1 = float(level), 0.0
        unit = lambda t: voxel  # noqa: E731
    # all probe rays in one batch per candidate; the kernel alone (no normals, no shading)
    eye_dirs = [(c.position, c.rays().reshape(-1, 3)) for c in cams]
    evals = [0]

    def run(n):
        P = pack_julia(scene.julia, n)
        out = []
        for eye, dirs in eye_dirs:
            T = trace_params(scene.julia, e0, e1, scene.render.step_scale, 0.0, 4096,
                             eye_distance=float(np.linalg.norm(eye)), refine=4)
            t, status, steps, _ = trace_dirs(eye, dirs, P, T)
            evals[0] += int(steps.sum())
            out.append(_Probe(status != 0, t))
        return out

    ref = run(REFERENCE_ITERATIONS)
    table = []
    chosen = REFERENCE_ITERATIONS
    for n in CANDIDATES:
        hs = run(n)
        changed = sum(int((a.hit != b.hit).sum()) for a, b in zip(hs, ref))
        rays = sum(a.hit.size for a in hs)
        dz = np.concatenate([np.abs(a.t[a.hit & b.hit] - b.t[a.hit & b.hit]) / unit(b.t[a.hit & b.hit])
                             for a, b in zip(hs, ref)])
        p95 = float(np.percentile(dz, 95)) if dz.size else 0.0
        table.append({"iterations": n, "mask_change": changed / rays, "depth_change_p95": p95})
        if changed / rays <= MAX_MASK_CHANGE and p95 <= MAX_DEPTH_CHANGE:
            chosen = n
            break
    info = {"chosen": chosen, "purpose": purpose, "probe": table, "reference_iterations": REFERENCE_ITERATIONS,
            "probe_rays": sum(c.width * c.height for c in cams), "probe_s": time.perf_counter() - t0,
            "probe_de_evals": evals[0],
            "unit": "pixel" if purpose == "render" else "voxel"}
    return chosen, info


def resolve_iterations(scene: Scene, purpose: str = "render", **kw) -> tuple[int, dict | None]:
    """The integer iteration count and, for "auto", the probe's record (see auto_iterations)."""
    it = scene.julia.iterations
    if it != "auto":
        return int(it), None
    return auto_iterations(scene, purpose, **kw)
