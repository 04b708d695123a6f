"""The render pipeline: Scene -> framing -> camera rays -> trace -> shade -> display image."""
from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..io.files import OutputSet, check_outputs, json_bytes
from ..io.progress import Reporter, compile_tally, reporter
from ..march.camera import PinholeCamera
from ..march.detail import resolve_iterations
from ..march.framing import frame_scene
from ..march.tracer import Hits, _unit, hit_shadow_visibility, point_values, prepare, step_policy, trace
from ..scene import Scene
from . import shade
from .image import encode_buffers, encode_png

__all__ = ["RenderResult", "render", "ImageStats", "image_stats", "stats_stride", "STATS_SAMPLES"]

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


#: the image-wide statistics of the shading (see :class:`ImageStats`) come from at most about
#: this many samples: every stride-th row and column of the supersampled image
STATS_SAMPLES = 1 << 22
#: the floor of ImageStats.shadow_eps (scene units)
SHADOW_EPS_MIN = 1e-5


@dataclass(frozen=True)
class ImageStats:
    """Image-wide numbers that the shading of every pixel depends on, so that a tile of an
    image shades exactly as the whole image does. They come from the samples at every
    stride-th row and column of the supersampled image (:func:`stats_stride`: all samples
    up to STATS_SAMPLES). None where the scene does not use them.

    shadow_eps: the shadow rays' offset scale (median hit distance times the pixel angle,
    scene units); normal_h: the central-difference step of the normals; ao_bounds: the
    step-count range of ao "steps"; ao_top (K,): the DE ratios' 95th percentiles of ao "de";
    fog_t0: the nearest hit distance; glow_top: the glow's step normalisation; vrange: a
    value map's exposure range; any_hit: a stats sample hit the set. de_evals: the DE
    evaluations these stats took beyond the image's own trace (:func:`image_stats`: its
    traces and ao "de" samples; stats from the image's hits: their ao "de" samples); not
    compared (stats of equal content are equal whatever they cost)."""
    stride: int
    any_hit: bool
    shadow_eps: float | None = None
    normal_h: float | None = None
    ao_bounds: tuple | None = None
    ao_top: tuple | None = None
    fog_t0: float | None = None
    glow_top: float | None = None
    vrange: tuple | None = None
    de_evals: int = field(default=0, compare=False)


def stats_stride(width: int, height: int, ssaa: int, limit: int = STATS_SAMPLES) -> int:
    """Row and column stride of the samples that :class:`ImageStats` are taken from."""
    return max(1, math.ceil(math.sqrt(width * height * ssaa * ssaa / limit)))


def _stats_of(scene: Scene, rs, cam: PinholeCamera, hits: Hits, P: np.ndarray, it: int, stride: int,
              backend: str, whole: bool = False) -> ImageStats:
    """ImageStats from the Hits of the stats samples (see there). whole: those samples are
    all the samples the image shades (the ao "de" normalisation is then left to the shading,
    which computes it from the same DE samples, once). Without a hit among the samples the
    numbers fall back to fixed ones (the floor of the shadow offset, the bounding ball's
    near distance)."""
    hit = hits.hit
    R = scene.julia.slice_radius
    t_range = _t_range(cam, R)
    kw = {"de_evals": 0}
    if rs.normals == "central":
        kw["normal_h"] = _normal_h(rs, cam, hits)
    if rs.mode != "shaded":
        kw["vrange"] = shade.value_range(rs.mode, hits, max_steps=rs.max_steps, max_iterations=it, t_range=t_range,
                                         exposure=rs.exposure)
        return ImageStats(stride=stride, any_hit=bool(hit.any()), **kw)
    t = hits.t[hit]
    kw["shadow_eps"] = max(float(np.median(t)) * cam.pixel_angle, SHADOW_EPS_MIN) if t.size else SHADOW_EPS_MIN
    if rs.fog > 0:
        kw["fog_t0"] = float(t.min()) if t.size else t_range[0]
    if rs.ao == "steps":
        kw["ao_bounds"] = shade.step_bounds(hits.steps, hit)
    elif rs.ao == "de" and not whole:
        if t.size:
            de, h = _ao_samples(rs, hits.position[hit], hits.normal[hit], P, R, backend)
            kw["ao_top"] = tuple(float(x) for x in shade.de_top(de, h))
            kw["de_evals"] = int(de.size)
        else:
            kw["ao_top"] = (1.0,) * len(shade.AO_OFFSETS)
    if rs.glow > 0:
        kw["glow_top"] = shade.glow_top(hits.steps, ~hit) or 1.0
    return ImageStats(stride=stride, any_hit=bool(hit.any()), **kw)


def _normal_h(rs, cam: PinholeCamera, hits: Hits) -> float:
    """The central-difference normals' step (scene units): half the median hit threshold of
    the hits (1e-7 at least)."""
    hit = hits.hit
    e0, e1 = (0.0, rs.pixel_eps * cam.pixel_angle / rs.ssaa) if rs.epsilon == "pixel" else (float(rs.epsilon), 0.0)
    eps = float(np.median(e0 + e1 * hits.t[hit])) if hit.any() else 0.0
    return 0.5 * max(eps, 1e-7)


def _t_range(cam: PinholeCamera, R: float) -> tuple[float, float]:
    d = float(np.linalg.norm(cam.position))
    return max(d - R, 0.0), d + R


def _every(hits: Hits, s: int) -> Hits:
    return Hits(**{f.name: getattr(hits, f.name)[::s, ::s] for f in dataclasses.fields(Hits)})


def image_stats(scene: Scene, *, iterations: int, backend: str = "numba") -> ImageStats:
    """The :class:`ImageStats` of the whole image of a framed scene (camera.distance a number)
    at the given iterations, from a trace of the stats samples alone: what every tile of a
    tiled render shades with."""
    rs, _ = step_policy(scene.julia, scene.render)
    cam = PinholeCamera.from_spec(scene.camera, rs.width, rs.height)
    s = stats_stride(rs.width, rs.height, rs.ssaa)
    dirs = cam.rays(rs.ssaa, rows=np.arange(0, rs.height * rs.ssaa, s), cols=np.arange(0, rs.width * rs.ssaa, s))
    hits, P = trace(cam, scene.julia, rs, ssaa=rs.ssaa, backend=backend, iterations=iterations, dirs=dirs)
    ev = hits.de_evals
    if rs.normals == "central":   # the normals' step from these hits, as every tile's
        hits, P = trace(cam, scene.julia, rs, ssaa=rs.ssaa, backend=backend, iterations=iterations, dirs=dirs,
                        normal_h=_normal_h(rs, cam, hits))
        ev += hits.de_evals
    st = _stats_of(scene, rs, cam, hits, P, iterations, s, backend)
    return dataclasses.replace(st, de_evals=ev + st.de_evals)


def render(scene: Scene, *, backend: str = "numba", progress: Reporter | None = None,
           iterations: int | None = None, window: tuple[int, int, int, int] | None = None,
           stats: ImageStats | None = None, restats=None) -> RenderResult:
    """Render the scene. Returns image, hits, stats and the scene as rendered (timing
    excludes loading or, the first run, compiling the numba kernels: stats["kernel_load_s"]
    for the load before the trace, stats["compile_s"] for every compilation numba did in the
    call; the framing and auto-detail probes are recorded in stats). stats["de_evals"] is every
    DE evaluation of the render, the sum of its parts: de_evals_primary (the camera rays),
    de_evals_shadow (the shadow rays), de_evals_ao (the ao "de" samples) and de_evals_stats
    (the :class:`ImageStats` pass when this call computes the stats; given stats are the
    caller's cost); the framing and auto-detail probes count their own
    (stats["framing"]["probe_de_evals"], stats["iterations_auto"]["probe_de_evals"]). Not a
    march step and not in de_evals: the surface pass at the hits (normal, escape count, orbit
    trap), stats["surface_orbits"], the orbits it runs: 2 per hit with analytic normals (the
    Jacobian orbit and the DE orbit), 7 with central ones (6 potentials and the DE orbit).
    progress: phases (frame), (detail), trace (rays), shade (samples) (qjulia.io.progress).

    window (row0, row1, col0, col1): render only those pixels of the image (a tile), with
    stats, the whole image's :class:`ImageStats` (:func:`image_stats`), so the tile equals
    that part of the whole image exactly; the scene must be framed already (a numeric
    camera.distance: the framing is the whole image's). Without a window the stats come
    from this image (given stats are used as they are). restats: None, or a function
    ImageStats -> ImageStats that turns those stats into the ones it shades with (the render
    budget's probe, a lattice of an image's rays at s times its pixel angle, shades with that
    image's shadow offset: :func:`qjulia.validate.budget.render_probe`)."""
    rep = reporter(progress)
    tally = compile_tally()
    c_start = tally.seconds
    t_load = prepare(scene.julia, scene.render, backend=backend)
    if backend == "numba" and scene.render.mode == "shaded":
        from . import kernels
        t_load += kernels.ensure_compiled()
    if window is not None and (stats is None or scene.camera.distance == "auto"):
        raise ValueError("a window of an image needs the framed scene and the whole image's ImageStats")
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
    n = rs.ssaa
    r0, r1, c0, c1 = window if window is not None else (0, rs.height, 0, rs.width)
    s = stats_stride(rs.width, rs.height, n)
    ev_stats = 0
    t0, compile0 = time.perf_counter(), tally.seconds   # the stats pass is the render's work too
    if stats is None and s > 1 and rs.normals == "central":   # the normals' step first
        stats = image_stats(scene, iterations=it, backend=backend)
        ev_stats = stats.de_evals
    sub = {} if window is None else dict(rows=np.arange(r0 * n, r1 * n), cols=np.arange(c0 * n, c1 * n))
    if backend == "numba" and rs.mode == "shaded":   # on the kernel threads (loaded with the shading kernel)
        from . import kernels
        dirs = kernels.camera_rays(cam, n, **sub)
    else:
        dirs = cam.rays(n, **sub)
    hits, P = trace(cam, scene.julia, rs, ssaa=n, backend=backend, iterations=it, dirs=dirs,
                    progress=rep.phase("trace", total=dirs.shape[0] * dirs.shape[1], unit="ray"),
                    normal_h=None if stats is None else stats.normal_h)
    if stats is None:
        stats = _stats_of(scene, rs, cam, _every(hits, s) if s > 1 else hits, P, it, s, backend, whole=s == 1)
        ev_stats = stats.de_evals
    if restats is not None:
        stats = restats(stats)
    rep.phase("shade", total=hits.hit.size, unit="sample")
    R = scene.julia.slice_radius
    evals = {"shadow": 0, "ao": 0}
    if rs.mode == "shaded":
        img = shaded_image(scene, rs, cam, hits, dirs, P, R, backend, stats, evals=evals)
    else:
        img = shade.value_map(rs.mode, hits, max_steps=rs.max_steps, max_iterations=it, t_range=_t_range(cam, R),
                              exposure=rs.exposure, vrange=stats.vrange)
        alpha = (hits.steps > 0) if rs.mode == "steps" else hits.hit
        img = _display(img, alpha, rs, 1.0)
    rep.end()
    elapsed = max(0.0, time.perf_counter() - t0 - (tally.seconds - compile0))   # work, not compilation
    ev_primary, n_hits = hits.de_evals, int(hits.hit.sum())   # each one pass over the samples
    stats_out = {
        "elapsed_s": elapsed,
        "width": rs.width,
        "height": rs.height,
        "ssaa": rs.ssaa,
        "rays": int(hits.hit.size),
        "de_evals": ev_primary + evals["shadow"] + evals["ao"] + ev_stats,
        "de_evals_primary": ev_primary,
        "de_evals_shadow": evals["shadow"],
        "de_evals_ao": evals["ao"],
        "de_evals_stats": ev_stats,
        "surface_orbits": n_hits * (2 if rs.normals != "central" else 7),
        "julia_iterations": hits.julia_iterations,
        "hit_fraction": n_hits / max(hits.hit.size, 1),
        "exhausted_rays": int((hits.status == 2).sum()),
        "iterations": it,
        "step_scale": rs.step_scale,
        "dust": dust,
        "backend": backend,
        "camera": {"position": [float(x) for x in cam.position], "distance": float(np.linalg.norm(cam.position - np.asarray(scene.camera.look_at))),
                   "fov": cam.fov},
        "kernel_load_s": t_load,
        "compile_s": tally.seconds - c_start,
    }
    if window is not None:
        stats_out["window"] = [int(x) for x in (r0, r1, c0, c1)]
    if framing is not None:
        stats_out["framing"] = framing
    if auto is not None:
        stats_out["iterations_auto"] = auto
    warnings = [] if window is not None else hit_warnings(cam, hits, R, dust)
    for w in warnings:
        log.warning(w)
    return RenderResult(image=img, hits=hits, stats=stats_out, scene=scene, warnings=warnings)


#: a hit fraction below this (and above 0) is worth a word: the set is a speck in the image;
#: a dust set framed whole covers far less than a connected one (examples/dust.toml: 22 %)
FEW_HITS, FEW_HITS_DUST = 0.01, 0.05


def hit_warnings(cam: PinholeCamera, hits: Hits, R: float, dust: bool) -> list[str]:
    """One-line warnings for an image no user would have meant: no pixel hits the set (and
    why: :func:`_miss_reason`), every pixel hits it (from inside the set the image is flat),
    or under FEW_HITS (FEW_HITS_DUST for a dust c) of the samples hit (a cloud of specks, or
    a set too small in the view).
    R: the slice's escape radius (scene units); dust: c is a dust set."""
    hit = hits.hit
    if not hit.any():
        return [f"no pixel hits the set: {_miss_reason(cam, R)}"]
    if hit.all():
        eye = np.asarray(cam.position, float)
        if float(np.max(hits.t)) <= 1e-6 * max(float(np.linalg.norm(eye)), R):
            return [f"every pixel hits the set at the eye: the camera at ({', '.join(f'{x:.3g}' for x in eye)}) is "
                    "inside the set, so the image is flat; move it out (--distance auto frames the set)"]
        if min(cam.width, cam.height) < 16:   # a thumbnail of the set's middle is no surprise
            return []
        return ["every pixel hits the set: it fills the whole view; move the camera back or zoom out "
                "(--distance auto frames the set)"]
    frac = float(hit.mean())
    if frac < (FEW_HITS_DUST if dust else FEW_HITS):
        why = ("c is dust (a totally disconnected set): a cloud of isolated points, most far smaller than a "
               "pixel here; zoom in on a piece, or pick a c near the edge of the connected region (qjulia cmap)"
               if dust else "the set is a speck in the view; --distance auto frames it, --zoom magnifies")
        return [f"only {100 * frac:.2g} % of the pixels hit the set: {why}"]
    return []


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


def _display(img, alpha, rs, gamma) -> np.ndarray:
    """Linear samples (H*n, W*n, 3) with straight alpha to the display image (H, W, 3|4):
    composited (alpha only when transparent), gamma-encoded, alpha appended when transparent."""
    if not rs.transparent:
        alpha = np.ones(alpha.shape)
    img, alpha = shade.composite(img, alpha, rs.ssaa)
    img = shade.to_display(img, gamma)
    if rs.transparent:
        img = np.concatenate([img, alpha[..., None]], axis=-1)
    return img


def shaded_image(scene, rs, cam, hits, dirs, P, R, backend, stats: ImageStats, *, shading: str | None = None,
                 evals: dict | None = None) -> np.ndarray:
    """The display image (H, W, 3|4) of a shaded render from its samples' Hits (H*n, W*n) and
    rays dirs (H*n, W*n, 3): the DE-costly inputs (shadow rays, ao "de") from the backend's
    kernels, then the shading: numba's shading kernel (:mod:`qjulia.rendering.kernels`) for
    the numba backend, its numpy twin (:func:`_shade`, composite, display) otherwise.
    shading: "numba" or "numpy" to choose the shading alone (the equivalence tests).
    evals: None, or a dict whose "shadow" and "ao" counts grow by the DE evaluations of the
    shadow rays and of the ao "de" samples."""
    hit = hits.hit
    occ, vis = _surface_inputs(scene, rs, hits, P, R, backend, stats, evals)
    shading = shading or ("numba" if backend == "numba" else "numpy")
    if shading == "numba":
        from . import kernels
        look = rs.look()
        Q = kernels.look_vector(rs, look, cam.up, escape_radius=scene.julia.escape_radius, max_iterations=P[20],
                                R=R, stats=stats, occlusion_given=occ is not None, visibility_given=vis is not None)
        lights = np.array([[*_unit(li.direction), *li.color] for li in scene.lights], np.float64).reshape(-1, 6)
        return kernels.shade_display(Q, lights, hits, dirs, vis, occ, rs.ssaa, 4 if rs.transparent else 3)
    if vis is None:
        vis = [np.ones(int(hit.sum())) for _ in scene.lights]
    img, alpha = _shade(scene, rs, cam, hits, dirs, P, R, backend, stats, occ, vis)
    return _display(img, alpha, rs, rs.gamma)


def _surface_inputs(scene, rs, hits, P, R, backend, stats: ImageStats, evals: dict | None = None):
    """(ao "de" occlusion (M,) or None, shadow visibility (L, M), one row per light, or None
    (no shadows)) at the M hits in row-major order, from the backend's kernels; their DE
    evaluations added to evals["ao"] and evals["shadow"] (evals a dict, or None). A light's
    shadow rays start 4 shadow_eps off the surface along the normal and are marched only
    from the hits whose face it reaches (n . l > 0: :func:`qjulia.march.tracer.hit_shadow_visibility`,
    with the numba backend all lights in one kernel call that reads the hits in place);
    elsewhere its visibility is 1, which the shading multiplies by zero (no diffuse and no
    specular term where n . l <= 0), so the image is the one with every ray marched, bit for
    bit."""
    hit = hits.hit
    if (rs.ao != "de" and rs.shadows == "none") or not hit.any():
        return None, None
    at = np.flatnonzero(hit)    # the hits' rows of the (S, 3) arrays (np.take: faster than the mask)
    occ = None
    evals = {"shadow": 0, "ao": 0} if evals is None else evals
    if rs.ao == "de":
        pos = np.take(hits.position.reshape(-1, 3), at, axis=0)
        n = np.take(hits.normal.reshape(-1, 3), at, axis=0)
        de, h = _ao_samples(rs, pos, n, P, R, backend)
        evals["ao"] += int(de.size)
        top = None if stats.ao_top is None else np.asarray(stats.ao_top)
        occ = shade.de_occlusion(de, h, rs.ao_strength, top=top)
    if rs.shadows == "none":
        return occ, None
    eps = stats.shadow_eps
    vis, k = hit_shadow_visibility(hits.position.reshape(-1, 3), hits.normal.reshape(-1, 3), at,
                                   [light.direction for light in scene.lights], P, R, offset=4.0 * eps, eps=eps,
                                   soft=rs.shadows == "soft", softness=rs.shadow_softness, step_scale=0.9,
                                   backend=backend, with_steps=True)
    evals["shadow"] += k
    return occ, vis


def _ao_samples(rs, pos, n, P, R, backend):
    """DE (M, K) at the ao "de" offsets h (K,) along the normals n (M, 3) of points pos (M, 3)."""
    h = rs.ao_radius * R * np.asarray(shade.AO_OFFSETS)
    samples = pos[:, None, :] + h[None, :, None] * n[:, None, :]
    if backend == "numba" and rs.normals != "central":   # on the kernel of the hits' normals (no points kernel)
        from ..fractal import packets
        m = samples.shape[0] * h.size
        de, esc, trap = np.empty(m), np.empty(m, np.int32), np.empty(m)
        packets.surface_values(samples.reshape(-1, 3), P, de, esc, trap)
    else:
        de, _, _ = point_values(samples.reshape(-1, 3), P, backend=backend)
    return de.reshape(-1, h.size), h


def _occlusion(rs, hits, hit, escape_radius, stats: ImageStats, occ_de):
    if rs.ao == "steps":
        return shade.ambient_occlusion(hits.steps, hit, rs.ao_strength, bounds=stats.ao_bounds)[hit]
    if rs.ao == "trap":
        return 1.0 - min(rs.ao_strength, 1.0) * (1.0 - np.clip(hits.trap[hit] / escape_radius, 0, 1))
    if rs.ao == "de":
        return occ_de
    return None


def _shade(scene, rs, cam, hits, dirs, P, R, backend, stats: ImageStats, occ_de, vis) -> tuple[np.ndarray, np.ndarray]:
    """(linear colour (S, 3), straight alpha (S,)): the lit surface over the backdrop, with
    fog towards the backdrop and a glow around the silhouette. Alpha is what
    render.transparent keeps: coverage, less fog, plus glow. stats: the whole image's;
    occ_de, vis: :func:`_surface_inputs` (the numpy twin of the shading kernel)."""
    look = rs.look()
    hit = hits.hit
    bg = shade.background(dirs, cam.up, look.background, look.background_top)
    halo = shade.glow(hits.steps, ~hit, rs.glow, top=stats.glow_top)
    out = bg + halo[..., None] * np.asarray(look.glow_color, float)
    alpha = np.clip(halo, 0.0, 1.0)
    if rs.transparent:   # the backdrop is transparent: only the glow shows there
        out = np.broadcast_to(np.asarray(look.glow_color, float), bg.shape).copy()
    if not hit.any():
        return out, alpha
    n = hits.normal[hit]
    view = -dirs[hit]
    albedo = _albedo(rs, look, hits, hit, scene.julia.escape_radius, P[20])
    occ = _occlusion(rs, hits, hit, scene.julia.escape_radius, stats, occ_de)
    lights = [(light.direction, light.color) for light in scene.lights]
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
    fog = shade.fog_factor(hits.t[hit], rs.fog, R, t0=stats.fog_t0)
    if rs.transparent:
        out[hit] = col
        alpha[hit] = 1.0 - fog
    else:
        out[hit] = (1.0 - fog)[:, None] * col + fog[:, None] * bg[hit]
        alpha[hit] = 1.0
    return out, alpha
