"""Animations: smooth paths of the camera and of c, one task per frame, MP4 / GIF / PNG folder.

:func:`animation_frames` turns a scene into the frame scenes of a path:

* a turntable: the camera turned about the world z axis through camera.look_at by
  ``orbit`` degrees in all (its elevation and distance kept; a whole number of turns loops:
  the last frame stops one step short of the first);
* a c path: c through the keys ``c_path`` on a uniform Catmull-Rom spline (the first and
  last key repeated at the ends), first key on the first frame, last on the last; the
  bailout is the largest of the scene's and every frame's R(c) (one bailout for the whole
  path, so the distance estimate does not change its character between frames);
* the framing once for the path: with camera.distance = "auto", every frame gets the largest
  distance that :func:`qjulia.march.framing.frame_scene` fits for up to PROBE_FRAMES of its
  frames (so the set does not pulse as it turns or changes), and the iterations are
  resolved once (iterations = "auto": for the first frame).

Each frame is a task (:func:`frame_task`: the PNG bytes of :func:`qjulia.rendering.pipeline.render`
of that frame scene), so a frame rendered through the engine is the frame rendered alone.
:func:`animate` writes MP4 (H.264 through imageio-ffmpeg's own ffmpeg), GIF (Pillow) or a
folder of PNG frames, through one output set.
"""
from __future__ import annotations

import dataclasses
import io
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from ..io.files import OutputError, OutputSet, check_output_path, json_bytes
from ..io.progress import Reporter, reporter
from ..march.camera import orbit_spec
from ..march.detail import resolve_iterations
from ..march.framing import frame_scene
from ..rendering.image import encode_png
from ..rendering.pipeline import render
from ..scene import Scene, escape_radius_of
from .cache import TaskCache, digest
from .engine import Engine, InProcess

__all__ = ["animation_frames", "catmull_rom", "frame_task", "animate", "animate_memory_gb", "output_kind", "PROBE_FRAMES",
           "VIDEO_FORMATS"]

#: frames whose framing is probed (evenly spaced, first and last included)
PROBE_FRAMES = 24
VIDEO_FORMATS = (".mp4", ".gif")


def catmull_rom(keys: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Uniform Catmull-Rom spline through keys (K, D) at parameters t (N,) in [0, 1]
    (t = 0 the first key, 1 the last; the end keys are repeated as outer control points):
    (N, D) float64. One key: constant; two: the straight line between them."""
    P = np.asarray(keys, np.float64)
    t = np.clip(np.asarray(t, np.float64), 0.0, 1.0)
    k = P.shape[0]
    if k == 1:
        return np.repeat(P, t.size, axis=0)
    u = t * (k - 1)
    i = np.minimum(np.floor(u).astype(np.int64), k - 2)
    s = (u - i)[:, None]
    ext = np.concatenate([P[:1], P, P[-1:]])
    p0, p1, p2, p3 = ext[i], ext[i + 1], ext[i + 2], ext[i + 3]
    return 0.5 * (2 * p1 + (p2 - p0) * s + (2 * p0 - 5 * p1 + 4 * p2 - p3) * s * s
                  + (3 * p1 - p0 - 3 * p2 + p3) * s * s * s)


def _az_el(direction: np.ndarray) -> tuple[float, float]:
    """Azimuth and elevation (degrees) of the unit direction from look_at towards the eye,
    in the convention of :func:`qjulia.march.camera.orbit_spec`."""
    d = np.asarray(direction, np.float64)
    return math.degrees(math.atan2(d[0], -d[1])), math.degrees(math.asin(float(np.clip(d[2], -1.0, 1.0))))


def animation_frames(scene: Scene, frames: int, *, orbit: float = 0.0, c_path=None, iterations: int | None = None,
                     backend: str = "numba") -> tuple[list[Scene], dict]:
    """The frame scenes of the path (module docs) and info: iterations (resolved once),
    distance (the path's), bailout, probed frames. c_path: None or a sequence of c (4,)
    keys. Raises qjulia.scene.SceneError for a frame the scene format rejects (e.g. a slice
    outside a c's escape ball)."""
    if frames < 1:
        raise ValueError(f"frames must be >= 1, got {frames}")
    loop = orbit != 0 and abs(orbit) % 360.0 == 0
    t = np.arange(frames) / (frames if loop else max(frames - 1, 1))
    cam = scene.camera
    az0, el0 = _az_el(cam.direction)
    if abs(el0) > 89.999 and orbit:
        el0 = math.copysign(89.999, el0)   # a turntable seen from a pole would only spin the image
    cs = catmull_rom(np.asarray(c_path, np.float64), np.arange(frames) / max(frames - 1, 1)) if c_path is not None else None
    jl = scene.julia
    bailout = jl.bailout
    if cs is not None:
        bailout = max([bailout] + [escape_radius_of(c) + 1e-9 for c in cs])
    out = []
    for f in range(frames):
        c = cam if not orbit else orbit_spec(cam, az0 + orbit * t[f], el0)
        j = dataclasses.replace(jl, c=tuple(float(x) for x in cs[f]), bailout=bailout) if cs is not None else jl
        out.append(dataclasses.replace(scene, camera=c, julia=j))
    if iterations is None and jl.iterations == "auto":
        it, _ = resolve_iterations(out[0], "render")
    else:
        it = int(iterations if iterations is not None else jl.iterations)
    info = {"iterations": it, "bailout": bailout, "frames": frames, "orbit": orbit, "loop": loop}
    if cam.distance == "auto":
        probe = np.unique(np.linspace(0, frames - 1, min(frames, PROBE_FRAMES)).round().astype(int))
        d = max(float(frame_scene(out[i], iterations=it, backend=backend)[0].camera.distance) for i in probe)
        out = [dataclasses.replace(s, camera=dataclasses.replace(s.camera, distance=d,
                                                                  position=tuple(float(x) for x in
                                                                                 np.asarray(s.camera.look_at)
                                                                                 + d * s.camera.direction)))
               for s in out]
        info.update(distance=d, probed_frames=int(probe.size))
    else:
        info["distance"] = float(cam.distance)
    return out, info


def frame_task(scene: Scene, iterations: int, backend: str) -> bytes:
    """One frame: the PNG bytes of the render of a frame scene (framed: camera.distance a number)."""
    res = render(scene, iterations=iterations, backend=backend)
    return encode_png(res.image, scene.render.bit_depth)


def output_kind(output: str | Path) -> str:
    """"mp4", "gif" or "dir" (a path ending in a separator, or an existing folder); OutputError
    (one line) for anything else, or a folder whose parent does not exist."""
    text = str(output)
    p = Path(output)
    if text.endswith(("/", "\\")) or p.is_dir():
        if not p.parent.is_dir():
            raise OutputError(f"{output}: its parent folder '{p.parent}' does not exist")
        if p.exists() and not p.is_dir():
            raise OutputError(f"{output}: is a file, not a folder")
        return "dir"
    check_output_path(p, VIDEO_FORMATS)
    return p.suffix.lower()[1:]


def _rgb(png: bytes) -> np.ndarray:
    """(H, W, 3) uint8 of PNG bytes (alpha dropped, 16 bits reduced to 8)."""
    from PIL import Image
    im = Image.open(io.BytesIO(png))
    a = np.asarray(im)
    if a.dtype != np.uint8:
        a = (a >> 8).astype(np.uint8) if a.dtype == np.uint16 else a.astype(np.uint8)
    if a.ndim == 2:
        a = np.repeat(a[..., None], 3, axis=-1)
    return np.ascontiguousarray(a[..., :3])


def encode_gif(pngs: list[bytes], fps: float) -> bytes:
    """An endlessly looping GIF of the frames (Pillow; frame time rounded to milliseconds)."""
    from PIL import Image
    ims = [Image.fromarray(_rgb(b)) for b in pngs]
    bio = io.BytesIO()
    ims[0].save(bio, format="GIF", save_all=True, append_images=ims[1:], duration=max(1, round(1000.0 / fps)),
                loop=0, optimize=False)
    return bio.getvalue()


def encode_mp4(pngs: list[bytes], fps: float) -> bytes:
    """H.264 MP4 of the frames (imageio-ffmpeg's ffmpeg, yuv420p, one encoder thread and
    bit-exact flags so the same frames give the same bytes); width and height must be even."""
    import imageio_ffmpeg
    first = _rgb(pngs[0])
    h, w = first.shape[:2]
    if w % 2 or h % 2:
        raise OutputError(f"MP4 (yuv420p) needs an even width and height, got {w}x{h}")
    with tempfile.TemporaryDirectory(prefix="qjulia-mp4-") as d:
        path = str(Path(d) / "out.mp4")
        gen = imageio_ffmpeg.write_frames(path, (w, h), fps=fps, codec="libx264", macro_block_size=1,
                                          ffmpeg_log_level="error", quality=None,
                                          output_params=["-crf", "18", "-threads", "1", "-fflags", "+bitexact",
                                                         "-flags:v", "+bitexact", "-map_metadata", "-1"])
        gen.send(None)
        for b in pngs:
            gen.send(_rgb(b))
        gen.close()
        return Path(path).read_bytes()


def animate_memory_gb(frames: int, width: int, height: int, ssaa: int, channels: int = 3,
                      bit_depth: int = 8) -> float:
    """Peak memory estimate (GB) of :func:`animate`'s driver: every frame's PNG is held until
    the output set is encoded and committed (a PNG is at most its raw pixel bytes), plus
    one frame's rays (tiles.BYTES_PER_RAY each) in the task that renders it."""
    from .tiles import BYTES_PER_RAY
    px = channels * bit_depth // 8
    return (frames * width * height * px + width * height * ssaa * ssaa * BYTES_PER_RAY) / 1e9 + 0.2


def animate(scene: Scene, output: str | Path, *, frames: int, fps: float = 24.0, orbit: float | None = None,
            c_path=None, engine: Engine | None = None, cache=None, progress: Reporter | None = None,
            backend: str = "numba", iterations: int | None = None, json: str | Path | None = None) -> dict:
    """Render the path's frames as tasks and write output (.mp4, .gif, or a folder: PNG
    files frame_00000.png ...) as one output set (with json, the record of the job too).
    orbit: degrees of turntable over the whole animation (default 360 without a c path,
    else 0). Returns the stats (frames, fps, kind, iterations, distance, engine, computed /
    cached frames, seconds per frame, elapsed_s). progress: phases plan, frame (frames),
    encode, write."""
    engine = engine or InProcess()
    kind = output_kind(output)
    if fps <= 0 or not math.isfinite(fps):
        raise ValueError(f"fps must be > 0, got {fps}")
    if orbit is None:
        orbit = 0.0 if c_path is not None else 360.0
    rep = reporter(progress)
    tic = time.perf_counter()
    rep.phase("plan", unit=None)
    scenes, info = animation_frames(scene, frames, orbit=orbit, c_path=c_path, iterations=iterations, backend=backend)
    it = info["iterations"]
    if kind == "mp4":
        w, h = scenes[0].render.width, scenes[0].render.height
        if w % 2 or h % 2:
            raise OutputError(f"{output}: MP4 (yuv420p) needs an even width and height, got {w}x{h}")
    tc = cache if isinstance(cache, TaskCache) else TaskCache(cache, "animate", {"iterations": it, "backend": backend})
    names = [f"frame-{i:05d}-{digest(s.to_dict())[:16]}.png" for i, s in enumerate(scenes)]
    pngs: list[bytes | None] = [tc.load(nm) for nm in names]
    todo = [i for i, b in enumerate(pngs) if b is None]
    ph = rep.phase("frame", total=frames, unit="frame")
    ph(frames - len(todo))
    t_frames = time.perf_counter()
    for j, b in engine.run(frame_task, [(scenes[i], it, backend) for i in todo],
                           names=[f"frame-{i:05d}" for i in todo]):
        i = todo[j]
        tc.store(names[i], b)
        pngs[i] = b
        ph.advance()
    frame_s = time.perf_counter() - t_frames
    rep.phase("encode", total=1, unit="file")
    tx = OutputSet()
    if kind == "dir":
        d = Path(output)
        d.mkdir(exist_ok=True)
        digits = max(5, len(str(frames - 1)))
        for i, b in enumerate(pngs):
            tx.add(d / f"frame_{i:0{digits}d}.png", b, allowed=(".png",))
    else:
        data = encode_mp4(pngs, fps) if kind == "mp4" else encode_gif(pngs, fps)
        tx.add(output, data, allowed=VIDEO_FORMATS)
    stats = {"elapsed_s": None, "frames": frames, "fps": fps, "kind": kind, "width": scenes[0].render.width,
             "height": scenes[0].render.height, **info, "engine": engine.describe, "workers": engine.workers,
             "computed_frames": len(todo), "cached_frames": frames - len(todo), "frames_s": frame_s}
    rep.phase("write", total=1, unit="set")
    stats["elapsed_s"] = time.perf_counter() - tic
    if json is not None:
        tx.add(json, json_bytes({**stats, "output": str(output), "scene": scene.to_dict()}), allowed=(".json",))
    tx.commit()
    rep.end()
    return stats
