"""The render pipeline: Scene -> framing -> camera rays -> trace -> shade -> display image."""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..io.files import OutputSet, check_outputs, json_bytes
from ..io.progress import Reporter, reporter
from ..march.camera import PinholeCamera
from ..march.detail import resolve_iterations
from ..march.framing import frame_scene
from ..march.tracer import Hits, point_values, prepare, shadow_visibility, step_policy, trace
from ..scene import Scene
from . import shade
from .image import encode_buffers, encode_png

__all__ = ["RenderResult", "render"]

log = logging.getLogger(__name__)


@dataclass
class RenderResult:
    """image: (H, W, 3) float64 display values in [0, 1] (gamma applied), or (H, W, 4)
    with straight alpha when render.transparent.
    hits: Hits at the supersampled resolution (H*ssaa, W*ssaa).
    stats: JSON-ready dict (elapsed_s, rays, de_evals, julia_iterations, camera, ...).
    scene: the scene as rendered (camera distance resolved).
    warnings: one-line messages (e.g. no pixel hits the set), also logged.
    """
    image: np.ndarray
    hits: Hits
    stats: dict = field(default_factory=dict)
    scene: Scene | None = None
    warnings: list = field(default_factory=list)

    def record(self, output: str | Path | None = None) -> dict:
        """The JSON record of this render (what ``qjulia render --json`` writes): the stats,
        the output path and the scene as rendered."""
        rec = dict(self.stats)
        if output is not None:
            rec["output"] = str(output)
        if self.scene is not None:
            rec["scene"] = self.scene.to_dict()
        return rec

    def save(self, path: str | Path, *, json: str | Path | None = None,
             buffers: str | Path | None = None, progress: Reporter | None = None) -> Path:
        """Write the image as PNG (8 or 16 bits per render.bit_depth; RGBA when transparent),
        optionally the raw buffers (.npz: mask, depth (inf for misses), normals, steps, escape
        at the traced resolution) and the JSON record (see :meth:`record`), as one output set
        (:class:`qjulia.io.files.OutputSet`: all written or none; the record renamed last).
        Raises qjulia.io.files.OutputError for a bad path before writing anything.
        progress: a phase "write" over the files."""
        out, *_ = check_outputs((path, (".png",)), (buffers, (".npz",)), (json, (".json",)))
        rep = reporter(progress)
        ph = rep.phase("write", total=1 + (buffers is not None) + (json is not None), unit="file")
        bits = self.scene.render.bit_depth if self.scene is not None else 8
        tx = OutputSet()
        tx.add(out, encode_png(self.image, bits), allowed=(".png",))
        ph.advance()
        if buffers is not None:
            h = self.hits
            tx.add(buffers, encode_buffers(mask=h.hit, depth=np.where(h.hit, h.t, np.inf), normals=h.normal,
                                           steps=h.steps, escape=h.escape), allowed=(".npz",))
            ph.advance()
        if json is not None:
            tx.add(json, json_bytes(self.record(out)), allowed=(".json",))
        tx.commit()
        rep.end()
        return out


def render(scene: Scene, *, backend: str = "numba", progress: Reporter | None = None,
           iterations: int | None = None) -> RenderResult:
    """Render the scene. Returns image, hits, stats and the scene as rendered (timing
    excludes loading or, the first run, compiling the numba kernels: stats["kernel_load_s"];
    the framing and auto-detail probes are recorded in stats).
    progress: phases (frame), (detail), trace (rays), shade (samples) (qjulia.io.progress)."""
    rep = reporter(progress)
    t_load = prepare(scene.julia, scene.render, backend=backend)
    if scene.camera.distance == "auto":
        rep.phase("frame", unit=None)
    scene, framing = frame_scene(scene, iterations=iterations, backend=backend)
    rs = scene.render
    auto = None
    if iterations is None and scene.julia.iterations == "auto":
        rep.phase("detail", unit=None)
    if iterations is None:
        it, auto = resolve_iterations(scene, "render")
    else:
        it = int(iterations)
    rs, dust = step_policy(scene.julia, rs)
    cam = PinholeCamera.from_spec(scene.camera, rs.width, rs.height)
    t0 = time.perf_counter()
    dirs = cam.rays(rs.ssaa)
    hits, P = trace(cam, scene.julia, rs, ssaa=rs.ssaa, backend=backend, iterations=it, dirs=dirs,
                    progress=rep.phase("trace", total=dirs.shape[0] * dirs.shape[1], unit="ray"))
    rep.phase("shade", total=hits.hit.size, unit="sample")
    R = scene.julia.slice_radius
    if rs.mode == "shaded":
        img, alpha = _shade(scene, rs, cam, hits, dirs, P, R, backend)
    else:
        d = float(np.linalg.norm(cam.position))
        img = shade.value_map(rs.mode, hits, max_steps=rs.max_steps, max_iterations=it,
                              t_range=(max(d - R, 0.0), d + R), exposure=rs.exposure)
        alpha = (hits.steps > 0) if rs.mode == "steps" else hits.hit
    if not rs.transparent:
        alpha = np.ones(hits.hit.shape)
    img, alpha = shade.composite(img, alpha, rs.ssaa)
    img = shade.to_display(img, rs.gamma if rs.mode == "shaded" else 1.0)
    if rs.transparent:
        img = np.concatenate([img, alpha[..., None]], axis=-1)
    rep.end()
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
        "camera": {"position": [float(x) for x in cam.position], "distance": float(np.linalg.norm(cam.position - np.asarray(scene.camera.look_at))),
                   "fov": cam.fov},
        "kernel_load_s": t_load,
    }
    if framing is not None:
        stats["framing"] = framing
    if auto is not None:
        stats["iterations_auto"] = auto
    warnings = [] if hits.hit.any() else [f"no pixel hits the set: {_miss_reason(cam, R)}"]
    for w in warnings:
        log.warning(w)
    return RenderResult(image=img, hits=hits, stats=stats, scene=scene, warnings=warnings)


def _miss_reason(cam: PinholeCamera, R: float) -> str:
    """Why an image holds no hit: the set's bounding ball (radius R at the origin) is out of
    the view, or in it but missed."""
    eye = np.asarray(cam.position, float)
    d = float(np.linalg.norm(eye))
    if d <= R:
        return "the eye is inside the set's bounding ball, in empty space; move the camera out"
    off = math.degrees(math.acos(float(np.clip(np.dot(cam.forward, -eye / d), -1.0, 1.0))))
    half_diag = math.degrees(math.atan(math.tan(math.radians(cam.fov) / 2) * math.hypot(cam.width, cam.height)
                                       / cam.height))
    ball = math.degrees(math.asin(R / d))
    if off > half_diag + ball:
        return (f"the camera looks {off:.0f} degrees away from it (the set is outside the view); "
                "point camera.look_at at it (0, 0, 0) or use --orbit")
    return (f"the set (radius {R:.3g}) is in the view, {d:.3g} from the eye, but every ray missed it; "
            "move closer (--distance auto) or zoom in")


def _albedo(rs, look, hits, hit, escape_radius, max_iterations) -> np.ndarray:
    base = np.asarray(look.base_color, float)
    if rs.palette == "trap":
        x = hits.trap[hit] / max(escape_radius, 1e-9)
        return (1.0 - look.palette_mix) * base + look.palette_mix * shade.palette(np.sqrt(x), look.palette)
    if rs.palette == "iterations":
        return shade.palette(hits.escape[hit] / max(int(max_iterations), 1), look.palette)
    return np.broadcast_to(base, (int(hit.sum()), 3))


def _occlusion(rs, hits, hit, pos, n, P, R, escape_radius, backend):
    if rs.ao == "steps":
        return shade.ambient_occlusion(hits.steps, hit, rs.ao_strength)[hit]
    if rs.ao == "trap":
        return 1.0 - min(rs.ao_strength, 1.0) * (1.0 - np.clip(hits.trap[hit] / escape_radius, 0, 1))
    if rs.ao == "de":
        h = rs.ao_radius * R * np.asarray(shade.AO_OFFSETS)
        samples = pos[:, None, :] + h[None, :, None] * n[:, None, :]
        de, _, _ = point_values(samples.reshape(-1, 3), P, backend=backend)
        return shade.de_occlusion(de.reshape(-1, h.size), h, rs.ao_strength)
    return None


def _shade(scene, rs, cam, hits, dirs, P, R, backend="numba") -> tuple[np.ndarray, np.ndarray]:
    """(linear colour (S, 3), straight alpha (S,)): the lit surface over the backdrop, with
    fog towards the backdrop and a glow around the silhouette. Alpha is what
    render.transparent keeps: coverage, less fog, plus glow."""
    look = rs.look()
    hit = hits.hit
    bg = shade.background(dirs, cam.up, look.background, look.background_top)
    halo = shade.glow(hits.steps, ~hit, rs.glow)
    out = bg + halo[..., None] * np.asarray(look.glow_color, float)
    alpha = np.clip(halo, 0.0, 1.0)
    if rs.transparent:   # the backdrop is transparent: only the glow shows there
        out = np.broadcast_to(np.asarray(look.glow_color, float), bg.shape).copy()
    if not hit.any():
        return out, alpha
    n = hits.normal[hit]
    pos = hits.position[hit]
    view = -dirs[hit]
    albedo = _albedo(rs, look, hits, hit, scene.julia.escape_radius, P[20])
    occ = _occlusion(rs, hits, hit, pos, n, P, R, scene.julia.escape_radius, backend)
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
    m = look.metal
    col = shade.blinn_phong(n, view, albedo, lights, vis, ambient=look.ambient, diffuse=look.diffuse * (1.0 - m),
                            specular=look.specular, shininess=look.shininess, occlusion=occ,
                            specular_color=(1.0 - m) + m * albedo)
    ao = 1.0 if occ is None else occ[:, None]
    if look.reflect > 0:
        env = shade.reflection(n, view, cam.up, look.background, look.background_top, look.sky)
        col = col + look.reflect * ((1.0 - m) + m * albedo) * env * ao
    if look.rim > 0:
        col = col + shade.rim_light(n, view, look.background_top, look.rim) * ao
    fog = shade.fog_factor(hits.t[hit], rs.fog, R)
    if rs.transparent:
        out[hit] = col
        alpha[hit] = 1.0 - fog
    else:
        out[hit] = (1.0 - fog)[:, None] * col + fog[:, None] * bg[hit]
        alpha[hit] = 1.0
    return out, alpha
