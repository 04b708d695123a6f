"""Big renders: the image split into tiles as tasks, streamed into one PNG.

The driver frames the scene once for the whole image (:func:`qjulia.march.framing.frame_scene`
at the full size), resolves the iterations once, and takes the image-wide shading statistics
from the whole image's stats samples (:func:`qjulia.rendering.pipeline.image_stats`, one
task). Each tile task renders its window of pixels with those (supersampling inside the
tile: tiles are whole pixels) and returns them quantized to the PNG's bit depth, so the
assembled image equals the image rendered in one piece, pixel for pixel. The driver writes
the PNG row band by row band (:func:`qjulia.rendering.image.encode_png_rows`): it holds one
band of finished tiles and the compressed file, never a full-size float buffer.
"""
from __future__ import annotations

import dataclasses
import json as jsonlib
import time
from pathlib import Path

import numpy as np

from ..io.files import OutputSet, check_outputs, json_bytes
from ..io.progress import Reporter, reporter
from ..march.detail import resolve_iterations
from ..march.framing import frame_scene
from ..rendering.image import encode_png_rows, quantize
from ..rendering.pipeline import ImageStats, image_stats, render
from ..scene import Scene
from .cache import TaskCache, pack_arrays
from .engine import Engine, InProcess

__all__ = ["render_tiled", "tile_windows", "tile_task", "stats_task", "DEFAULT_TILE", "tiled_memory_gb"]

#: default tile edge, pixels
DEFAULT_TILE = 512
#: the parts of a tile's DE evaluations (its render's stats; a tile shades with given stats,
#: so it has no stats pass of its own: the whole image's is counted once)
PARTS = ("de_evals_primary", "de_evals_shadow", "de_evals_ao")
#: bytes held per traced ray (as the single-process estimate of the CLI)
BYTES_PER_RAY = 200


def tiled_memory_gb(width: int, height: int, ssaa: int, tile: int, channels: int = 3, bit_depth: int = 8) -> float:
    """Peak memory estimate (GB) of the largest process of a tiled render: a tile task's rays,
    the stats samples' rays, or the driver's band of tiles plus the compressed PNG (at most
    the raw pixel bytes)."""
    from ..rendering.pipeline import STATS_SAMPLES
    px = channels * bit_depth // 8
    task = min(tile, height) * min(tile, width) * ssaa * ssaa * BYTES_PER_RAY
    stats = min(width * height * ssaa * ssaa, 2 * STATS_SAMPLES) * BYTES_PER_RAY
    driver = width * height * px + width * min(tile, height) * px * 2
    return max(task, stats, driver) / 1e9 + 0.2


def tile_windows(width: int, height: int, tile: int) -> list[tuple[int, int, int, int]]:
    """(row0, row1, col0, col1) of the tiles, row band by row band, left to right."""
    return [(r, min(r + tile, height), c, min(c + tile, width))
            for r in range(0, height, tile) for c in range(0, width, tile)]


def stats_task(scene: Scene, iterations: int, backend: str) -> dict:
    """The whole image's ImageStats of a framed scene, as a plain dict (see image_stats)."""
    return dataclasses.asdict(image_stats(scene, iterations=iterations, backend=backend))


def _stats(d: dict) -> ImageStats:
    return ImageStats(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()})


def tile_task(scene: Scene, window: tuple, stats: dict, iterations: int, backend: str) -> dict:
    """Render one window of a framed scene with the whole image's stats: {pixels (h, w, C)
    uint8 or uint16 at render.bit_depth, rays, hits, exhausted, de_evals (all of the tile's:
    camera rays, shadow rays, ao "de" samples) and its parts (PARTS), seconds}."""
    t0 = time.perf_counter()
    res = render(scene, window=tuple(int(x) for x in window), stats=_stats(stats), iterations=iterations,
                 backend=backend)
    st = res.stats
    return {"pixels": quantize(res.image, scene.render.bit_depth), "rays": np.int64(st["rays"]),
            "hits": np.int64(res.hits.hit.sum()),
            "exhausted": np.int64(st["exhausted_rays"]),
            **{k: np.int64(res.stats[k]) for k in ("de_evals",) + PARTS},
            "seconds": np.float64(time.perf_counter() - t0)}


def render_tiled(scene: Scene, output: str | Path, *, engine: Engine | None = None, tile: int = DEFAULT_TILE,
                 json: str | Path | None = None, cache=None, progress: Reporter | None = None,
                 backend: str = "numba", iterations: int | None = None) -> dict:
    """Render the scene in tiles of tile x tile pixels and write the PNG (and the JSON record
    with json) as one output set. Returns the stats (width, height, tiles, rays, de_evals (the
    tiles' and the stats pass's), its parts (PARTS and de_evals_stats),
    hit_fraction, iterations, camera, framing, engine, computed / cached tiles, elapsed_s).
    cache: a folder that keeps finished tiles (an interrupted render resumes).
    progress: phases (frame), (detail), stats, tile (tiles), write."""
    engine = engine or InProcess()
    out, *_ = check_outputs((output, (".png",)), (json, (".json",)))
    if tile < 1:
        raise ValueError(f"tile must be >= 1 pixel, got {tile}")
    rep = reporter(progress)
    tic = time.perf_counter()
    if scene.camera.distance == "auto":
        rep.phase("frame", unit=None)
    framed, framing = frame_scene(scene, iterations=iterations, backend=backend)   # once, the whole image
    auto = None
    if iterations is None and framed.julia.iterations == "auto":
        rep.phase("detail", unit=None)
    if iterations is None:
        it, auto = resolve_iterations(framed, "render")
    else:
        it = int(iterations)
    rs = framed.render
    key = {"scene": framed.to_dict(), "iterations": it, "tile": int(tile), "backend": backend}
    tc = cache if isinstance(cache, TaskCache) else TaskCache(cache, "render", key)
    rep.phase("stats", total=1, unit="task")
    st = tc.load("stats.json")
    if st is not None:
        st = jsonlib.loads(st)
    else:
        st = next(iter(engine.run(stats_task, [(framed, it, backend)], names=["stats"])))[1]
        tc.store("stats.json", json_bytes(st))
    windows = tile_windows(rs.width, rs.height, tile)
    names = [f"tile-{r0:06d}-{c0:06d}.npz" for r0, _, c0, _ in windows]
    have = {i for i, nm in enumerate(names) if tc.enabled and (tc.dir / nm).exists()}
    todo = [i for i in range(len(windows)) if i not in have]
    ph = rep.phase("tile", total=len(windows), unit="tile")
    counts = {"rays": 0, "hits": 0, "exhausted": 0, "de_evals": 0, **{k: 0 for k in PARTS}}
    computed = [0]
    done: dict[int, dict] = {}
    results = engine.run(tile_task, [(framed, windows[i], st, it, backend) for i in todo],
                         names=[names[i].split(".")[0] for i in todo])

    def take(i: int) -> dict:
        """Tile i: from the cache, or wait for it (keeping the others that finish meanwhile)."""
        if i in have:
            r = tc.load_arrays(names[i])
            if r is not None:
                return r
            r = tile_task(framed, windows[i], st, it, backend)   # unreadable cache file: redo it here
            tc.store(names[i], pack_arrays(r))
            return r
        while i not in done:
            j, r = next(results)
            k = todo[j]
            tc.store(names[k], pack_arrays(r))
            computed[0] += 1
            done[k] = r
        return done.pop(i)

    def bands():
        i = 0
        while i < len(windows):
            r0 = windows[i][0]
            row = []
            while i < len(windows) and windows[i][0] == r0:
                r = take(i)
                for k in counts:
                    counts[k] += int(r[k])
                row.append(r["pixels"])
                ph.advance()
                i += 1
            yield np.concatenate(row, axis=1)

    channels = 4 if rs.transparent else 3
    png = encode_png_rows(bands(), rs.width, rs.height, channels, rs.bit_depth)
    counts["de_evals_stats"] = int(st["de_evals"])   # the whole image's stats pass, once
    counts["de_evals"] += counts["de_evals_stats"]
    rep.phase("write", total=1 + (json is not None), unit="file")
    from ..march.camera import PinholeCamera
    cam = PinholeCamera.from_spec(framed.camera, rs.width, rs.height)
    stats = {"elapsed_s": time.perf_counter() - tic, "width": rs.width, "height": rs.height, "ssaa": rs.ssaa,
             "tile": int(tile), "tiles": len(windows), **{k: v for k, v in counts.items()},
             "hit_fraction": counts["hits"] / max(counts["rays"], 1), "iterations": it, "backend": backend,
             "camera": {"position": [float(x) for x in cam.position],
                        "distance": float(np.linalg.norm(cam.position - np.asarray(framed.camera.look_at))),
                        "fov": cam.fov},
             "engine": engine.describe, "workers": engine.workers, "computed_tiles": computed[0],
             "cached_tiles": len(windows) - len(todo), "image_stats": st}
    if framing is not None:
        stats["framing"] = framing
    if auto is not None:
        stats["iterations_auto"] = auto
    tx = OutputSet()
    tx.add(out, png, allowed=(".png",))
    if json is not None:
        tx.add(json, json_bytes({**stats, "output": str(out), "scene": framed.to_dict()}), allowed=(".json",))
    tx.commit()
    rep.end()
    return stats
