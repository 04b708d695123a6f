"""What a page may ask for, and how its requests become scenes: the limits, the view
message, the coarse frame's scene, the scene file text and the output folder's paths.

Nothing here touches the network; :mod:`qjulia.explore.server` calls these with the
decoded JSON of a request.
"""
from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass
from pathlib import Path

from ..march.camera import orbit_spec
from ..scene import MAX_IMAGE_SIDE, Camera, PrintSettings, Scene, SceneError

__all__ = ["Limits", "RequestError", "view_scene", "coarse_scene", "orbit_of", "scene_toml", "safe_name",
           "inside", "print_scene", "scene_state"]


class RequestError(ValueError):
    """A request the explorer refuses (one line, sent back to the page as the error)."""


@dataclass(frozen=True)
class Limits:
    """The bounds every request is held to (the CLI's scene limits, and the explorer's own
    tighter ones given on its command line).

    max_side: the largest full frame width or height, pixels (at most the CLI's
    MAX_IMAGE_SIDE); max_rays: the largest width * height * ssaa^2 of a frame; coarse_side:
    the longest side of the frames drawn while the view moves, pixels; max_fps: frames per
    second a client gets at most; max_resolution: the largest mesh grid of an export
    (cells along the longest side; the CLI allows up to 8192); max_message: the largest
    request body or WebSocket message, bytes; max_clients: WebSocket connections at once;
    max_jobs: export jobs running at once."""
    max_side: int = 2048
    max_rays: int = 2048 * 2048
    coarse_side: int = 128
    max_fps: float = 30.0
    max_resolution: int = 384
    max_message: int = 64 * 1024
    max_clients: int = 16
    max_jobs: int = 1

    def __post_init__(self):
        if not 16 <= self.max_side <= MAX_IMAGE_SIDE:
            raise ValueError(f"max_side must be in [16, {MAX_IMAGE_SIDE}], got {self.max_side}")
        if not 16 <= self.coarse_side <= self.max_side:
            raise ValueError(f"coarse_side must be in [16, max_side], got {self.coarse_side}")
        if not 0 < self.max_fps <= 240:
            raise ValueError(f"max_fps must be in (0, 240], got {self.max_fps}")
        if not 8 <= self.max_resolution <= 8192:
            raise ValueError(f"max_resolution must be in [8, 8192], got {self.max_resolution}")


def _dict(x, what: str) -> dict:
    if not isinstance(x, dict):
        raise RequestError(f"{what}: expected an object, got {type(x).__name__}")
    return x


def _number(x, what: str, lo: float, hi: float) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        raise RequestError(f"{what}: expected a number, got {x!r}"[:200])
    if not lo <= x <= hi:
        raise RequestError(f"{what}: must be in [{lo:g}, {hi:g}], got {x:g}")
    return float(x)


def _scene(data, limits: Limits) -> Scene:
    try:
        scene = Scene.from_dict(_dict(data, "scene"))
    except SceneError as e:
        raise RequestError(str(e)) from None
    except (TypeError, ValueError, RecursionError) as e:   # a value of a shape no scene key takes
        raise RequestError(f"scene: {type(e).__name__}: {e}"[:300]) from None
    rs = scene.render
    if max(rs.width, rs.height) > limits.max_side:
        raise RequestError(f"render.width, render.height: the explorer draws at most {limits.max_side} pixels "
                           f"a side (qjulia explore --max-size), got {rs.width}x{rs.height}")
    if rs.width * rs.height * rs.ssaa ** 2 > limits.max_rays:
        raise RequestError(f"render: {rs.width}x{rs.height} at ssaa {rs.ssaa} is "
                           f"{rs.width * rs.height * rs.ssaa ** 2} rays, over the explorer's {limits.max_rays}")
    return scene


def view_scene(msg: dict, limits: Limits) -> Scene:
    """The scene a view request asks for: msg["scene"] (the plain-data form of
    :meth:`Scene.to_dict`, validated by :meth:`Scene.from_dict`) with msg["orbit"] = [az, el]
    (degrees, :func:`qjulia.march.camera.orbit_spec`) applied when given. RequestError (one
    line) for anything the CLI would refuse or that is over the limits."""
    msg = _dict(msg, "request")
    scene = _scene(msg.get("scene"), limits)
    orbit = msg.get("orbit")
    if orbit is not None:
        if not isinstance(orbit, list) or len(orbit) != 2:
            raise RequestError("orbit: expected [azimuth, elevation] in degrees")
        az = _number(orbit[0], "orbit azimuth", -1e6, 1e6)
        el = _number(orbit[1], "orbit elevation", -90.0, 90.0)
        try:
            scene = dataclasses.replace(scene, camera=orbit_spec(scene.camera, az, el))
        except SceneError as e:
            raise RequestError(str(e)) from None
    return scene


def coarse_scene(scene: Scene, side: int) -> Scene:
    """The scene of the frame drawn while the view moves: the longest side at most side
    pixels (the aspect ratio kept), one sample per pixel; the looks as they are."""
    rs = scene.render
    k = min(1.0, side / max(rs.width, rs.height))
    w, h = max(1, round(rs.width * k)), max(1, round(rs.height * k))
    return dataclasses.replace(scene, render=dataclasses.replace(rs, width=w, height=h, ssaa=1))


def orbit_of(camera: Camera) -> tuple[float, float]:
    """(azimuth, elevation) in degrees of the camera's direction from look_at to the eye,
    the inverse of :func:`qjulia.march.camera.orbit_spec`'s direction."""
    d = camera.direction
    el = math.degrees(math.asin(max(-1.0, min(1.0, float(d[2])))))
    az = math.degrees(math.atan2(float(d[0]), -float(d[1])))
    return az, el


def scene_state(scene: Scene) -> dict:
    """What the page holds of a scene: its plain-data form and its orbit angles."""
    az, el = orbit_of(scene.camera)
    return {"scene": scene.to_dict(), "orbit": [az, el]}


def scene_toml(scene: Scene, comment: str = "saved by qjulia explore") -> str:
    """The scene as a TOML file that :meth:`Scene.from_toml` reads back to an equal scene
    (every setting written, colours from the material left out as the scene leaves them)."""
    import tomli_w
    head = "".join(f"# {line}\n" for line in comment.splitlines())
    return head + tomli_w.dumps(scene.to_dict())


#: file names the explorer writes or serves: a plain name, no folders, no leading dot
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")


def safe_name(name, suffix: str = "") -> str:
    """name (a string from the page) as a file name in the output folder, with suffix
    appended when it does not end with it; RequestError unless it is a plain name of
    letters, digits, '_', '-' and '.' (no folder, no '..', at most 64 characters)."""
    if not isinstance(name, str) or not _NAME.fullmatch(name) or ".." in name:
        raise RequestError(f"name: expected a plain file name (letters, digits, _ - .), got {name!r}"[:200])
    if suffix and not name.lower().endswith(suffix):
        name += suffix
    return name


def inside(root: Path, rel: str) -> Path:
    """The file root / rel, resolved, when it lies inside root (links resolved too); else
    RequestError. root must be resolved already."""
    if not isinstance(rel, str) or "\x00" in rel or "\\" in rel or rel.startswith("/"):
        raise RequestError("path: not inside the output folder")
    p = (root / rel).resolve()
    if p != root and root not in p.parents:
        raise RequestError("path: not inside the output folder")
    return p


def print_scene(scene: Scene, msg: dict, limits: Limits) -> Scene:
    """The scene of an export: msg's print settings (size_mm, tolerance_mm, min_thickness_mm,
    flat_base, hollow_mm, drain_mm, keep_voids) and mesh resolution applied to scene, each
    validated as the scene file's are, the resolution at most limits.max_resolution."""
    msg = _dict(msg, "export")
    pkeys = {f.name for f in dataclasses.fields(PrintSettings)}
    pkw = {k: v for k, v in _dict(msg.get("print", {}), "print").items()}
    bad = set(pkw) - pkeys
    if bad:
        raise RequestError(f"print.{sorted(bad)[0]}: unknown key")
    mkw = {}
    if "resolution" in msg:
        res = msg["resolution"]
        if isinstance(res, bool) or not isinstance(res, int) or not 8 <= res <= limits.max_resolution:
            raise RequestError(f"resolution: must be an integer in [8, {limits.max_resolution}] "
                               f"(qjulia explore --max-resolution), got {res!r}"[:200])
        mkw["resolution"] = res
    try:
        pr = dataclasses.replace(scene.print, **pkw)
        ms = dataclasses.replace(scene.mesh, **mkw) if mkw else scene.mesh
    except SceneError as e:
        raise RequestError(str(e)) from None
    except (TypeError, ValueError) as e:
        raise RequestError(f"print: {e}"[:300]) from None
    if ms.resolution > limits.max_resolution:
        ms = dataclasses.replace(ms, resolution=limits.max_resolution)
    return dataclasses.replace(scene, print=pr, mesh=ms)

