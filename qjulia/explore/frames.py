"""The explorer's frames: a scene rendered by the library's pipeline
(:func:`qjulia.rendering.pipeline.render`, the packet kernels), as PNG bytes, with the
work the page repeats on every frame done once: the framing of an "auto" camera distance
and the "auto" iteration count are kept per fractal and view.

A frame can be abandoned while it renders: the render's progress callbacks (once per
phase and per chunk of rays) ask ``stale()`` and raise :class:`Stale` when a newer
request has come, so a full frame the page no longer wants stops within a chunk.
"""
from __future__ import annotations

import dataclasses
import threading
import time
from collections import OrderedDict
from typing import Callable

import numpy as np

from ..io.progress import Reporter
from ..scene import Scene

__all__ = ["Stale", "FrameCache", "Frame", "render_frame"]


class Stale(Exception):
    """The frame was abandoned: a newer request superseded it."""


class _Cancel(Reporter):
    """A progress reporter that raises Stale at the next phase or chunk once stale() is true."""

    def __init__(self, stale: Callable[[], bool]):
        super().__init__()
        self._stale = stale

    def on_start(self, ph) -> None:
        if self._stale():
            raise Stale()

    def on_update(self, ph) -> None:
        if self._stale():
            raise Stale()


class FrameCache:
    """Resolved framings and iteration counts, least recently used first out (thread-safe).

    framed(scene): the scene with camera.distance "auto" resolved
    (:func:`qjulia.march.framing.frame_scene`), kept per (fractal, camera, aspect);
    iterations(scene): julia.iterations, or for "auto" the probe's choice
    (:func:`qjulia.march.detail.resolve_iterations`), kept per (fractal, camera)."""

    def __init__(self, size: int = 64):
        self._frames: OrderedDict = OrderedDict()
        self._iters: OrderedDict = OrderedDict()
        self._size = size
        self._lock = threading.Lock()

    def _get(self, table, key, make):
        with self._lock:
            if key in table:
                table.move_to_end(key)
                return table[key]
        val = make()
        with self._lock:
            table[key] = val
            while len(table) > self._size:
                table.popitem(last=False)
        return val

    def framed(self, scene: Scene, iterations: int) -> Scene:
        if scene.camera.distance != "auto":
            return scene
        from ..march.framing import frame_scene
        rs = scene.render
        key = (scene.julia, scene.camera, round(rs.width / rs.height, 6), rs.epsilon, rs.pixel_eps, iterations)
        cam = self._get(self._frames, key, lambda: frame_scene(scene, iterations=iterations)[0].camera)
        return dataclasses.replace(scene, camera=cam)

    def iterations(self, scene: Scene, *, exact: bool = True) -> int:
        """julia.iterations, or for "auto" the probe's choice for this view (exact), or, not
        exact (the coarse frames of a moving view), the choice of the last view of this
        fractal that was probed (a probe per frame would cost more than the frame)."""
        it = scene.julia.iterations
        if it != "auto":
            return int(it)
        from ..march.detail import resolve_iterations
        if not exact:
            with self._lock:
                near = self._iters.get(scene.julia)
            if near is not None:
                return near
        val = self._get(self._iters, (scene.julia, scene.camera), lambda: resolve_iterations(scene, "render")[0])
        with self._lock:
            self._iters[scene.julia] = val
        return val


@dataclasses.dataclass
class Frame:
    """png: the frame's PNG bytes; width, height: pixels; scene: the scene as rendered
    (camera distance resolved); iterations: the count used; ms: render time, milliseconds
    (numba compilation included on a first run); hit_fraction: share of samples on the set;
    quality: what --quality chose (None: the scene's settings); warnings: the render's
    one-line warnings (e.g. no pixel hits the set)."""
    png: bytes
    width: int
    height: int
    scene: Scene
    iterations: int
    ms: float
    hit_fraction: float
    quality: dict | None = None
    warnings: list = dataclasses.field(default_factory=list)


def fast_png(img: np.ndarray) -> bytes:
    """Display values (H, W, 3 or 4) in [0, 1] as 8-bit PNG bytes at zlib level 1 (the coarse
    frames: a few times faster to encode than :func:`qjulia.rendering.image.encode_png`'s
    level 6, the same pixels)."""
    import io

    from PIL import Image

    from ..rendering.image import quantize
    px = quantize(img, 8)
    bio = io.BytesIO()
    Image.fromarray(px, mode="RGBA" if px.shape[2] == 4 else "RGB").save(bio, format="PNG", compress_level=1)
    return bio.getvalue()


def render_frame(scene: Scene, cache: FrameCache, *, stale: Callable[[], bool] = lambda: False,
                 quality: str | None = None, fast: bool = False) -> Frame:
    """Render scene to a PNG frame (8 bits), the camera framed and the iterations resolved
    through cache. quality: a named render budget (qjulia.validate.budget.QUALITY_DB:
    draft, good, high, best) chosen by the budget's probe, as ``qjulia render --quality``;
    None renders the scene's settings. fast: a frame of a moving view, whose "auto"
    iterations are those of the fractal's last probed view. The PNG is :func:`fast_png`'s. Raises
    Stale when stale() turns true while it renders."""
    from ..rendering.pipeline import render
    t0 = time.perf_counter()
    if stale():
        raise Stale()
    it = cache.iterations(scene, exact=not fast)
    scene = cache.framed(scene, it)
    info = None
    if quality is not None:
        from ..validate.budget import QUALITY_DB, choose_render
        scene, info = choose_render(scene, QUALITY_DB[quality])
        it = info["iterations"]
    if scene.render.bit_depth != 8:
        scene = dataclasses.replace(scene, render=dataclasses.replace(scene.render, bit_depth=8))
    res = render(scene, iterations=it, progress=_Cancel(stale))
    if stale():
        raise Stale()
    img = np.ascontiguousarray(res.image)
    png = fast_png(img)   # (all frames: the same pixels as encode_png, a few times faster)
    return Frame(png=png, width=img.shape[1], height=img.shape[0], scene=res.scene, iterations=it,
                 ms=1000.0 * (time.perf_counter() - t0), hit_fraction=float(res.stats["hit_fraction"]),
                 quality=info, warnings=list(res.warnings))
