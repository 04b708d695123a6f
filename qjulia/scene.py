"""Scene model: frozen dataclasses, TOML loading, defaults and validation.

Every value is validated once, here, at the boundary (``__post_init__``), so
``dataclasses.replace`` overrides (CLI flags) are validated by the same code.
Every problem raises :class:`SceneError` with a one-line message that names the
offending key, e.g. ``camera.fov: must be in (0, 180), got 190``.

Conventions: world space is right-handed, lengths are in scene units (the
Julia set lies in the ball of radius R(c) around the origin), angles are in
degrees, colours are linear RGB in [0, inf).
"""
from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "SceneError", "Julia", "Camera", "Light", "Material", "MATERIALS", "RenderSettings", "MeshSettings",
    "PrintSettings", "Scene",
]


class SceneError(ValueError):
    """A scene value is missing, malformed or out of range (one-line message)."""


# ----------------------------------------------------------------------------
# small validators (each raises SceneError naming the key)

def _finite(key: str, x: Any) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float, np.floating, np.integer)):
        raise SceneError(f"{key}: expected a number, got {type(x).__name__} {x!r}")
    x = float(x)
    if not math.isfinite(x):
        raise SceneError(f"{key}: must be finite, got {x}")
    return x


def _int(key: str, x: Any, lo: int | None = None, hi: int | None = None) -> int:
    if isinstance(x, bool) or not isinstance(x, (int, np.integer)):
        if isinstance(x, float) and math.isfinite(x) and x == int(x):
            x = int(x)
        else:
            raise SceneError(f"{key}: expected an integer, got {type(x).__name__} {x!r}")
    x = int(x)
    if lo is not None and x < lo:
        raise SceneError(f"{key}: must be >= {lo}, got {x}")
    if hi is not None and x > hi:
        raise SceneError(f"{key}: must be <= {hi}, got {x}")
    return x


#: bound on the components of camera and light vectors and on camera.distance, scene units:
#: the set lies within R(c) <= 32 of the origin, and the bound keeps norms and products finite
MAX_COORD = 1e6
#: the narrowest field of view (degrees) and the largest magnification (and 1 / the widest):
#: beyond them the pixel footprint and the framing's tangents leave float range
MIN_FOV = 1e-3
MAX_ZOOM = 1e6
#: the largest image width or height (pixels)
MAX_IMAGE_SIDE = 32768
#: the largest supersampling (samples per pixel side); the CLI renders in tiles where a
#: render would not fit its memory budget
MAX_SSAA = 16


def _vec(key: str, x: Any, n: int, *, nonzero: bool = False, bound: float | None = None) -> tuple[float, ...]:
    if isinstance(x, (str, bytes)) or not hasattr(x, "__len__"):
        raise SceneError(f"{key}: expected a list of {n} numbers, got {x!r}")
    if len(x) != n:
        raise SceneError(f"{key}: expected {n} numbers, got {len(x)}")
    v = tuple(_finite(f"{key}[{i}]", xi) for i, xi in enumerate(x))
    if bound is not None and max(abs(a) for a in v) > bound:
        raise SceneError(f"{key}: components must be within +-{bound:g}, got {v}")
    if nonzero and math.sqrt(sum(a * a for a in v)) < 1e-12:
        raise SceneError(f"{key}: must not be the zero vector")
    return v


def _choice(key: str, x: Any, options: tuple[str, ...]) -> str:
    if not isinstance(x, str) or x not in options:
        raise SceneError(f"{key}: must be one of {', '.join(options)}; got {x!r}")
    return x


#: julia.bailout's ceiling: an orbit's last step reaches |q|^2 up to about bailout^4, and the DE
#: 0.5 |q| ln|q| / |q'| must stay finite there (past about 1e70 more and more points read DE 0,
#: "on the surface": 3 % at 1e75, 99 % at 1e150, 20 000 points, 50 iterations); a bailout over
#: about 1.34e154 had made packing's bailout^2 raise OverflowError, a traceback
MAX_BAILOUT = 1e60

#: render.gamma's range: a display encoding x^(1/gamma) (2.2 is sRGB's, 1 linear); far outside it
#: no display means the image, and below about 5.6e-309 1 / gamma is inf
GAMMA_RANGE = (0.1, 10.0)


def _positive(key: str, x: Any, *, allow_zero: bool = False) -> float:
    v = _finite(key, x)
    if v < 0 or (v == 0 and not allow_zero):
        raise SceneError(f"{key}: must be {'>= 0' if allow_zero else '> 0'}, got {v}")
    return v


def _setattr(obj: Any, name: str, value: Any) -> None:
    object.__setattr__(obj, name, value)


# ----------------------------------------------------------------------------
# sections

@dataclass(frozen=True)
class Julia:
    """The fractal: q <- q^2 + c on the 3D slice {origin + x*e0 + y*e1 + z*e2}.

    c: quaternion (r, i, j, k). slice: offset w0 of the slice along the unit
    4-vector orthogonal to the basis (the k-axis, i.e. the 4th coordinate, by
    default). basis: three orthonormal 4-vectors mapping scene x, y, z into
    quaternion space; None means (1,0,0,0), (0,1,0,0), (0,0,1,0).
    iterations: maximum iterations (more = finer detail, slower) or "auto".
    bailout: escape radius |q| for the DE (larger = more accurate DE).
    """
    c: tuple[float, float, float, float] = (-0.2, 0.8, 0.0, 0.0)
    slice: float = 0.0
    basis: tuple[tuple[float, ...], ...] | None = None
    iterations: int | str = 12
    bailout: float = 16.0

    def __post_init__(self) -> None:
        _setattr(self, "c", _vec("julia.c", self.c, 4))
        if math.hypot(*self.c) > MAX_C:
            raise SceneError(f"julia.c: |c| must be <= {MAX_C:g} (every set of interest has |c| <= 2), "
                             f"got {math.hypot(*self.c):.4g}")
        _setattr(self, "slice", _finite("julia.slice", self.slice))
        if self.iterations == "auto":
            pass
        elif isinstance(self.iterations, str):
            raise SceneError(f"julia.iterations: expected an integer or \"auto\", got {self.iterations!r}")
        else:
            _setattr(self, "iterations", _int("julia.iterations", self.iterations, 1, 100000))
        b = _finite("julia.bailout", self.bailout)
        r = escape_radius_of(self.c)
        if b < max(2.0, r):
            raise SceneError(f"julia.bailout: must be >= max(2, R(c)) = {max(2.0, r):.4g}, got {b}")
        if b > MAX_BAILOUT:   # its square (the kernels' escape test) must be a finite float64
            raise SceneError(f"julia.bailout: must be <= {MAX_BAILOUT:g} (past that the distance "
                             f"estimate overflows: |q|^2 reaches bailout^4), got {b:g}")
        _setattr(self, "bailout", b)
        if self.basis is not None:
            if isinstance(self.basis, (str, bytes)) or len(self.basis) != 3:
                raise SceneError("julia.basis: expected three 4-vectors")
            rows = [_vec(f"julia.basis[{i}]", v, 4, nonzero=True) for i, v in enumerate(self.basis)]
            _setattr(self, "basis", tuple(tuple(float(x) for x in r) for r in _orthonormalize(rows)))
        if abs(self.slice) >= r:
            raise SceneError(f"julia.slice: |slice| must be < R(c) = {r:.4g} or the slice is empty, got {self.slice}")

    @property
    def frame(self) -> tuple[np.ndarray, np.ndarray]:
        """(origin (4,), basis (3, 4)) float64: scene point p maps to origin + p @ basis."""
        if self.basis is None:
            basis = np.eye(4)[:3].copy()
        else:
            basis = np.array(self.basis, dtype=np.float64)
        normal = _complement(basis)
        return self.slice * normal, basis

    @property
    def escape_radius(self) -> float:
        return escape_radius_of(self.c)

    @property
    def slice_radius(self) -> float:
        """Radius of the bounding ball of the 3D slice: sqrt(R^2 - w0^2)."""
        r = self.escape_radius
        return math.sqrt(max(r * r - self.slice * self.slice, 0.0))


#: the largest |c| a scene may have: beyond |c| = 2 every set is dust, and the bound keeps
#: q^2 + c and the bailout within float range
MAX_C = 1000.0


def escape_radius_of(c) -> float:
    """R(c) = 1/2 + sqrt(1/4 + |c|): |q| > R(c) implies the orbit escapes."""
    a = math.hypot(*(float(x) for x in c))
    return 0.5 + math.sqrt(0.25 + a)


def _orthonormalize(rows) -> np.ndarray:
    b = np.array(rows, dtype=np.float64)
    out = []
    for v in b:
        for u in out:
            v = v - np.dot(v, u) * u
        n = np.linalg.norm(v)
        if n < 1e-9:
            raise SceneError("julia.basis: vectors are linearly dependent")
        out.append(v / n)
    return np.array(out)


def _complement(basis: np.ndarray) -> np.ndarray:
    """Unit 4-vector orthogonal to the three rows of basis (3, 4)."""
    u, s, vt = np.linalg.svd(basis)
    n = vt[-1]
    k = int(np.argmax(np.abs(n)))
    return n if n[k] > 0 else -n


@dataclass(frozen=True)
class Camera:
    """Pinhole camera. position/look_at/up in scene units; fov vertical, degrees.

    distance: "auto" = the eye sits on the line from look_at through position,
    as far from look_at as it takes for the set's measured extent to fill the
    view with a margin (resolved by :func:`qjulia.march.framing.frame_scene`);
    a number = the eye at that distance from look_at along the same line.
    position then gives only the direction the set is seen from. A scene file
    that gives a position and no distance keeps its eye exactly at position.
    zoom: magnification (> 1 narrows the field of view by that factor, the eye
    stays where it is): the effective vertical fov is 2 atan(tan(fov / 2) / zoom).
    """
    position: tuple[float, float, float] = (0.0, -3.2, 0.0)
    look_at: tuple[float, float, float] = (0.0, 0.0, 0.0)
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    fov: float = 40.0
    distance: str | float = "auto"
    zoom: float = 1.0

    def __post_init__(self) -> None:
        p = _vec("camera.position", self.position, 3, bound=MAX_COORD)
        la = _vec("camera.look_at", self.look_at, 3, bound=MAX_COORD)
        up = _vec("camera.up", self.up, 3, nonzero=True, bound=MAX_COORD)
        f = np.subtract(la, p)
        if np.linalg.norm(f) < 1e-12:
            raise SceneError("camera.look_at: must differ from camera.position")
        fn = f / np.linalg.norm(f)
        un = np.asarray(up) / np.linalg.norm(up)
        if np.linalg.norm(np.cross(fn, un)) < 1e-6:
            raise SceneError("camera.up: must not be parallel to the view direction")
        fov = _finite("camera.fov", self.fov)
        if not MIN_FOV <= fov < 180.0:
            raise SceneError(f"camera.fov: must be in (0, 180) and at least {MIN_FOV:g}, got {fov}")
        if isinstance(self.distance, str):
            if self.distance != "auto":
                raise SceneError(f"camera.distance: expected \"auto\" or a number > 0, got {self.distance!r}")
        else:
            _setattr(self, "distance", _positive("camera.distance", self.distance))
            if self.distance > MAX_COORD:
                raise SceneError(f"camera.distance: must be <= {MAX_COORD:g}, got {self.distance:g}")
        _setattr(self, "zoom", _positive("camera.zoom", self.zoom))
        if not 1.0 / MAX_ZOOM <= self.zoom <= MAX_ZOOM:
            raise SceneError(f"camera.zoom: must be in [{1.0 / MAX_ZOOM:g}, {MAX_ZOOM:g}], got {self.zoom:g}")
        _setattr(self, "position", p)
        _setattr(self, "look_at", la)
        _setattr(self, "up", up)
        _setattr(self, "fov", fov)

    @property
    def direction(self) -> np.ndarray:
        """(3,) float64 unit vector from look_at towards the eye."""
        v = np.subtract(self.position, self.look_at)
        return v / np.linalg.norm(v)

    @property
    def eye(self) -> np.ndarray:
        """(3,) float64 eye position: look_at + distance * direction; for an unresolved
        "auto" distance, position itself."""
        if self.distance == "auto":
            return np.asarray(self.position, dtype=np.float64)
        return np.asarray(self.look_at, dtype=np.float64) + float(self.distance) * self.direction

    @property
    def view_fov(self) -> float:
        """Effective vertical field of view in degrees, zoom applied."""
        return math.degrees(2.0 * math.atan(math.tan(math.radians(self.fov) / 2.0) / self.zoom))


@dataclass(frozen=True)
class Light:
    """Directional light. direction points from the surface towards the light."""
    direction: tuple[float, float, float] = (-0.5, -1.0, 0.8)
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        _setattr(self, "direction", _vec("light.direction", self.direction, 3, nonzero=True, bound=MAX_COORD))
        col = _vec("light.color", self.color, 3, bound=MAX_COORD)
        if min(col) < 0:
            raise SceneError(f"light.color: components must be >= 0, got {col}")
        _setattr(self, "color", col)


RENDER_MODES = ("shaded", "steps", "depth", "normals", "iterations")


@dataclass(frozen=True)
class Material:
    """A named look: surface colour and shading coefficients, and the backdrop.

    base_color: linear RGB albedo; palette: cosine palette (a, b, c, d), each an
    RGB triple, colour(x) = (a + b cos(2 pi (c x + d)))^2.2 for x in [0, 1];
    palette_mix: share of the palette in the albedo (the rest is base_color).
    ambient/diffuse/specular: Blinn-Phong weights; shininess: the specular
    exponent. metal in [0, 1]: 1 tints highlights and reflections with the
    albedo and drops the diffuse term. reflect: strength of the reflected
    environment (the backdrop gradient, brightening to sky overhead). rim:
    strength of a rim light (1 - n.v)^3 in the background_top colour.
    background/background_top: vertical backdrop gradient (linear RGB);
    glow_color: colour of render.glow.
    """
    base_color: tuple[float, float, float]
    palette: tuple[tuple[float, float, float], ...]
    palette_mix: float
    ambient: float
    diffuse: float
    specular: float
    shininess: float
    metal: float
    reflect: float
    rim: float
    background: tuple[float, float, float]
    background_top: tuple[float, float, float]
    sky: tuple[float, float, float]
    glow_color: tuple[float, float, float]


#: the built-in looks; "classic" is the original grey-blue plastic and the default
MATERIALS: dict[str, Material] = {
    "classic": Material(
        base_color=(0.8, 0.75, 0.7),
        palette=((0.55, 0.45, 0.40), (0.45, 0.40, 0.35), (1.0, 1.0, 1.0), (0.0, 0.12, 0.25)),
        palette_mix=0.65, ambient=0.15, diffuse=0.8, specular=0.4, shininess=40.0, metal=0.0, reflect=0.0,
        rim=0.0, background=(0.06, 0.07, 0.1), background_top=(0.22, 0.26, 0.34), sky=(0.22, 0.26, 0.34),
        glow_color=(0.4, 0.6, 1.0)),
    "porcelain": Material(
        base_color=(0.9, 0.88, 0.84),
        palette=((0.82, 0.8, 0.78), (0.12, 0.12, 0.14), (1.5, 1.5, 1.5), (0.0, 0.05, 0.15)),
        palette_mix=0.5, ambient=0.2, diffuse=0.85, specular=0.8, shininess=120.0, metal=0.0, reflect=0.12,
        rim=0.15, background=(0.1, 0.09, 0.085), background_top=(0.5, 0.48, 0.45), sky=(1.0, 1.0, 1.0),
        glow_color=(1.0, 0.95, 0.85)),
    "gold": Material(
        base_color=(1.0, 0.72, 0.3),
        palette=((0.85, 0.62, 0.35), (0.15, 0.15, 0.12), (2.0, 2.0, 2.0), (0.0, 0.05, 0.12)),
        palette_mix=0.35, ambient=0.1, diffuse=0.4, specular=1.5, shininess=40.0, metal=0.8, reflect=0.7,
        rim=0.1, background=(0.004, 0.004, 0.006), background_top=(0.03, 0.026, 0.024), sky=(1.0, 0.95, 0.85),
        glow_color=(1.0, 0.7, 0.3)),
    "jade": Material(
        base_color=(0.3, 0.65, 0.45),
        palette=((0.35, 0.62, 0.48), (0.18, 0.22, 0.18), (1.8, 1.8, 1.8), (0.2, 0.25, 0.3)),
        palette_mix=0.8, ambient=0.22, diffuse=0.75, specular=0.6, shininess=70.0, metal=0.0, reflect=0.1,
        rim=0.5, background=(0.006, 0.012, 0.01), background_top=(0.05, 0.09, 0.08), sky=(0.7, 0.9, 0.85),
        glow_color=(0.4, 1.0, 0.7)),
    "candy": Material(
        base_color=(0.9, 0.5, 0.6),
        palette=((0.6, 0.45, 0.55), (0.4, 0.35, 0.35), (2.0, 2.0, 2.0), (0.05, 0.35, 0.55)),
        palette_mix=0.9, ambient=0.18, diffuse=0.85, specular=0.6, shininess=60.0, metal=0.0, reflect=0.08,
        rim=0.35, background=(0.008, 0.004, 0.02), background_top=(0.07, 0.035, 0.12), sky=(0.9, 0.8, 1.0),
        glow_color=(1.0, 0.4, 0.9)),
    "chalk": Material(
        base_color=(0.8, 0.79, 0.77),
        palette=((0.8, 0.79, 0.77), (0.0, 0.0, 0.0), (1.0, 1.0, 1.0), (0.0, 0.0, 0.0)),
        palette_mix=0.0, ambient=0.3, diffuse=0.8, specular=0.05, shininess=8.0, metal=0.0, reflect=0.0,
        rim=0.0, background=(0.5, 0.5, 0.5), background_top=(0.85, 0.85, 0.85), sky=(1.0, 1.0, 1.0),
        glow_color=(1.0, 1.0, 1.0)),
}

#: render keys that a material provides unless the scene sets them
_LOOK_KEYS = ("base_color", "background", "background_top", "ambient", "diffuse", "specular", "shininess")


@dataclass(frozen=True)
class RenderSettings:
    """How to trace and shade one image.

    epsilon: "pixel" = hit threshold grows with distance as the pixel footprint
    (eps(t) = pixel_eps * t * pixel_angle), or a number = fixed DE level.
    step_scale: k in step = k * DE (smaller = safer, slower).
    max_step: cap on one step in scene units (0 = no cap).
    exposure (value maps): "auto" = stretch the 1st..99th percentile of the
    values to [0, 1]; true = stretch min..max; false = the fixed range
    (0..max_steps, 0..max_iterations, the bounding ball's depth range).
    material: a name in MATERIALS; base_color, background, background_top,
    ambient, diffuse, specular, shininess default to the material's (None) and
    override it when set. ao: "de" samples the DE along the normal (ao_radius
    is the farthest sample, a fraction of the slice radius); "steps" and
    "trap" are cheaper stand-ins. fog: density per slice radius of depth
    behind the nearest hit (0 = none); glow: strength of a halo from the
    tracer's step counts (0 = none). transparent: the backdrop becomes alpha
    (RGBA PNG, straight alpha).
    """
    width: int = 512
    height: int = 512
    epsilon: str | float = "pixel"
    pixel_eps: float = 0.5
    step_scale: float = 1.0
    max_step: float = 0.0
    max_steps: int = 512
    ssaa: int = 1
    mode: str = "shaded"
    exposure: bool | str = "auto"
    normals: str = "analytic"
    shadows: str = "soft"
    shadow_softness: float = 16.0
    ao: str = "steps"
    ao_strength: float = 0.6
    ao_radius: float = 0.1
    palette: str = "trap"
    material: str = "classic"
    base_color: tuple[float, float, float] | None = None
    background: tuple[float, float, float] | None = None
    background_top: tuple[float, float, float] | None = None
    ambient: float | None = None
    diffuse: float | None = None
    specular: float | None = None
    shininess: float | None = None
    fog: float = 0.0
    glow: float = 0.0
    transparent: bool = False
    gamma: float = 2.2
    bit_depth: int = 8

    def look(self) -> Material:
        """The material with this scene's explicit colour and shading keys applied."""
        over = {k: getattr(self, k) for k in _LOOK_KEYS if getattr(self, k) is not None}
        return dataclasses.replace(MATERIALS[self.material], **over)

    def __post_init__(self) -> None:
        _setattr(self, "width", _int("render.width", self.width, 1, MAX_IMAGE_SIDE))
        _setattr(self, "height", _int("render.height", self.height, 1, MAX_IMAGE_SIDE))
        if isinstance(self.epsilon, str):
            if self.epsilon != "pixel":
                raise SceneError(f"render.epsilon: expected \"pixel\" or a number > 0, got {self.epsilon!r}")
        else:
            _setattr(self, "epsilon", _positive("render.epsilon", self.epsilon))
        _setattr(self, "pixel_eps", _positive("render.pixel_eps", self.pixel_eps))
        s = _positive("render.step_scale", self.step_scale)
        if s > 2.0:
            raise SceneError(f"render.step_scale: must be in (0, 2], got {s}")
        _setattr(self, "step_scale", s)
        _setattr(self, "max_step", _positive("render.max_step", self.max_step, allow_zero=True))
        _setattr(self, "max_steps", _int("render.max_steps", self.max_steps, 1, 1_000_000))
        _setattr(self, "ssaa", _int("render.ssaa", self.ssaa, 1, MAX_SSAA))
        _choice("render.mode", self.mode, RENDER_MODES)
        if not isinstance(self.exposure, bool) and self.exposure != "auto":
            raise SceneError(f"render.exposure: expected true, false or \"auto\", got {self.exposure!r}")
        _choice("render.normals", self.normals, ("analytic", "central"))
        _choice("render.shadows", self.shadows, ("none", "hard", "soft"))
        _setattr(self, "shadow_softness", _positive("render.shadow_softness", self.shadow_softness))
        _choice("render.ao", self.ao, ("none", "steps", "trap", "de"))
        _setattr(self, "ao_strength", _positive("render.ao_strength", self.ao_strength, allow_zero=True))
        _setattr(self, "ao_radius", _positive("render.ao_radius", self.ao_radius))
        _choice("render.palette", self.palette, ("none", "trap", "iterations"))
        _choice("render.material", self.material, tuple(MATERIALS))
        for k in ("base_color", "background", "background_top"):
            if getattr(self, k) is not None:
                v = _vec(f"render.{k}", getattr(self, k), 3)
                if min(v) < 0:
                    raise SceneError(f"render.{k}: components must be >= 0, got {v}")
                _setattr(self, k, v)
        for k in ("ambient", "diffuse", "specular"):
            if getattr(self, k) is not None:
                _setattr(self, k, _positive(f"render.{k}", getattr(self, k), allow_zero=True))
        if self.shininess is not None:
            _setattr(self, "shininess", _positive("render.shininess", self.shininess))
        _setattr(self, "fog", _positive("render.fog", self.fog, allow_zero=True))
        _setattr(self, "glow", _positive("render.glow", self.glow, allow_zero=True))
        if not isinstance(self.transparent, bool):
            raise SceneError(f"render.transparent: expected true or false, got {self.transparent!r}")
        g = _positive("render.gamma", self.gamma)
        if not GAMMA_RANGE[0] <= g <= GAMMA_RANGE[1]:   # 1 / gamma overflows past about 5.6e-309
            raise SceneError(f"render.gamma: must be within [{GAMMA_RANGE[0]:g}, {GAMMA_RANGE[1]:g}] (a display "
                             f"gamma: 2.2 is sRGB's, 1 linear), got {g:g}")
        _setattr(self, "gamma", g)
        if self.bit_depth not in (8, 16) or isinstance(self.bit_depth, bool):
            raise SceneError(f"render.bit_depth: must be 8 or 16, got {self.bit_depth!r}")


#: the mesh simplifiers (see qjulia.meshing.repair.simplify_to_error)
SIMPLIFIERS = ("qem", "pymeshlab")

#: the largest mesh.bounds half-size (scene units): every set lies within R(c) <= 32.1 of
#: the origin (|c| <= MAX_C), so a larger cube only coarsens the voxel
MAX_BOUNDS = 1000.0
#: the print sizes (mm, longest side) a printer can make: a micro-print to a 10 m sculpture
MIN_PRINT_MM, MAX_PRINT_MM = 0.1, 10_000.0


@dataclass(frozen=True)
class MeshSettings:
    """How to mesh the iso-surface DE = level.

    resolution: grid cells along the longest side of the bounds.
    level: DE iso-level in scene units, or "auto" (half a voxel; print.min_thickness_mm
    thickens the thin parts only, see PrintSettings). bounds: "auto" (the slice's escape ball, padded) or
    the half-size of a cube around the origin in scene units (a cube that cuts
    the set is capped, so the mesh still closes). block: cells per block side
    of the sparse sampler.
    keep: "largest" body, or "all" bodies with at least min_component_faces faces (a
    closed cavity goes with the body around it, whatever its size: see
    print.keep_voids). target_faces / max_error (voxels): simplification
    goal; 0 for both means the print tolerance (print.tolerance_mm). simplifier: "qem"
    (qjulia's own manifold-safe quadric collapse) or "pymeshlab" (the reference engine,
    for comparison). manifold_gate: also check the exported mesh with manifold3d (the
    validity predicate, which implies manifold3d's NoError, always runs). certify_error:
    accept a simplification (print.tolerance_mm / max_error) only when a certified upper
    bound of its distance from the raw mesh, both ways, over every point of both surfaces
    (qjulia.meshing.bound), is within the tolerance; false (the default) judges it at
    sampled points (the raw vertices; the simplified vertices, face centroids and edge
    midpoints), cheaper, and points inside the faces can lie farther. One process only (the
    bricked job measures at samples).
    """
    resolution: int = 256
    level: str | float = "auto"
    bounds: str | float = "auto"
    block: int = 8
    keep: str = "all"
    min_component_faces: int = 64
    target_faces: int = 0
    max_error: float = 0.0
    simplifier: str = "qem"
    manifold_gate: bool = False
    certify_error: bool = False

    def __post_init__(self) -> None:
        _setattr(self, "resolution", _int("mesh.resolution", self.resolution, 8, 8192))
        if isinstance(self.level, str):
            if self.level != "auto":
                raise SceneError(f"mesh.level: expected \"auto\" or a number > 0, got {self.level!r}")
        else:
            _setattr(self, "level", _positive("mesh.level", self.level))
        if isinstance(self.bounds, str):
            if self.bounds != "auto":
                raise SceneError(f"mesh.bounds: expected \"auto\" or a half-size > 0, got {self.bounds!r}")
        else:
            _setattr(self, "bounds", _positive("mesh.bounds", self.bounds))
            if self.bounds > MAX_BOUNDS:
                raise SceneError(f"mesh.bounds: must be <= {MAX_BOUNDS:g} (every set lies within 32.1 of the "
                                 f"origin; \"auto\" fits the set), got {self.bounds:g}")
        _setattr(self, "block", _int("mesh.block", self.block, 4, 64))
        _choice("mesh.keep", self.keep, ("largest", "all"))
        _setattr(self, "min_component_faces", _int("mesh.min_component_faces", self.min_component_faces, 0))
        _setattr(self, "target_faces", _int("mesh.target_faces", self.target_faces, 0))
        _setattr(self, "max_error", _positive("mesh.max_error", self.max_error, allow_zero=True))
        _choice("mesh.simplifier", self.simplifier, SIMPLIFIERS)
        if not isinstance(self.manifold_gate, bool):
            raise SceneError(f"mesh.manifold_gate: expected true or false, got {self.manifold_gate!r}")
        if not isinstance(self.certify_error, bool):
            raise SceneError(f"mesh.certify_error: expected true or false, got {self.certify_error!r}")


@dataclass(frozen=True)
class PrintSettings:
    """Physical output: longest side in mm, minimum wall thickness in mm, flat base, the
    simplification tolerance, cavities and hollowing.

    min_thickness_mm: > 0 thickens only the parts whose wall thickness (the chord along
    the inward normal, see qjulia.meshing.printprep) is below it, to it; the rest keeps
    its shape. 0 leaves the solid as the level makes it.

    tolerance_mm: the default mesh is simplified as far as its measured deviation from
    the raw marching-cubes mesh stays within this many millimetres at size_mm, both ways
    (one-sided Hausdorff distances); 0 keeps the raw mesh. The default, 0.025 mm, is half
    the XY pixel of a 50 um resin (MSLA) printer, the finest common consumer process (FDM
    resolves about 0.1 mm in z and a 0.4 mm nozzle in XY; resin layers are 0.025-0.05 mm):
    a deviation of half a pixel cannot move an edge by a pixel, so the print cannot tell
    the simplified mesh from the raw one. Measured on examples/classic.toml at 80 mm: the
    quadric collapse keeps 99.9 % of the raw vertices within 0.021 mm at half the faces at
    resolution 192 (0.0059 mm at 512) but its farthest vertex at 0.092 mm, so at the
    examples' resolutions (0.05 voxel of tolerance) the raw mesh is kept, and raw meshes
    over a million faces are not simplified by default (see qjulia.meshing.pipeline and
    qjulia.meshing.repair.simplify_to_error for the cost and the error model).

    keep_voids: closed cavities inside the solid (trapped resin, or an unprintable hollow
    for FDM) are removed by default, leaving solid material; true keeps them, however
    small (mesh.min_component_faces selects bodies, not cavities).
    hollow_mm: > 0 hollows the thick cores for resin printing, leaving walls at least this
    thick, with square drain holes drain_mm wide from each cavity's lowest points where
    the drill keeps that wall down through the bottom (qjulia.meshing.printprep.hollow);
    0 (the default) prints solid.
    """
    size_mm: float = 80.0
    min_thickness_mm: float = 0.0
    flat_base: bool = False
    tolerance_mm: float = 0.025
    keep_voids: bool = False
    hollow_mm: float = 0.0
    drain_mm: float = 3.0

    def __post_init__(self) -> None:
        _setattr(self, "size_mm", _positive("print.size_mm", self.size_mm))
        _setattr(self, "min_thickness_mm", _positive("print.min_thickness_mm", self.min_thickness_mm, allow_zero=True))
        for key in ("flat_base", "keep_voids"):
            if not isinstance(getattr(self, key), bool):
                raise SceneError(f"print.{key}: expected true or false, got {getattr(self, key)!r}")
        _setattr(self, "tolerance_mm", _positive("print.tolerance_mm", self.tolerance_mm, allow_zero=True))
        _setattr(self, "hollow_mm", _positive("print.hollow_mm", self.hollow_mm, allow_zero=True))
        _setattr(self, "drain_mm", _positive("print.drain_mm", self.drain_mm))
        size = self.size_mm
        if not MIN_PRINT_MM <= size <= MAX_PRINT_MM:
            raise SceneError(f"print.size_mm: must be in [{MIN_PRINT_MM:g}, {MAX_PRINT_MM:g}] mm, got {size:g}")
        # lengths no print of this size could mean: each fills or erases the whole model
        for key, frac, what in (("min_thickness_mm", 0.25, "a wall that thick fills the model's shape"),
                                ("hollow_mm", 0.5, "a wall that thick leaves nothing to hollow"),
                                ("drain_mm", 0.5, "a hole that wide cuts the model apart"),
                                ("tolerance_mm", 0.1, "an error that large erases the model's shape")):
            val = getattr(self, key)
            if val > frac * size:
                raise SceneError(f"print.{key}: {val:g} mm is more than {frac:g} of the print size {size:g} mm "
                                 f"({what}); use at most {frac * size:g} mm or a larger print.size_mm")


@dataclass(frozen=True)
class Scene:
    julia: Julia = field(default_factory=Julia)
    camera: Camera = field(default_factory=Camera)
    lights: tuple[Light, ...] = (Light(),)
    render: RenderSettings = field(default_factory=RenderSettings)
    mesh: MeshSettings = field(default_factory=MeshSettings)
    print: PrintSettings = field(default_factory=PrintSettings)

    @classmethod
    def from_toml(cls, path: str | Path) -> "Scene":
        """Load and validate a scene file; raises SceneError (one line) on any problem."""
        p = Path(path)
        try:
            text = p.read_bytes()
        except FileNotFoundError:
            raise SceneError(f"{path}: no such scene file") from None
        except OSError as e:
            raise SceneError(f"{path}: cannot read ({e.strerror})") from None
        try:
            data = tomllib.loads(text.decode("utf-8"))
        except UnicodeDecodeError:
            raise SceneError(f"{path}: not a UTF-8 text file") from None
        except tomllib.TOMLDecodeError as e:
            raise SceneError(f"{path}: malformed TOML: {e}") from None
        except RecursionError:   # tomllib parses nested arrays and tables recursively
            raise SceneError(f"{path}: cannot read: arrays or tables nested too deeply") from None
        try:
            return cls.from_dict(data)
        except RecursionError:   # repr of a deeply nested value in a message
            raise SceneError(f"{path}: a value is nested too deeply to be a scene setting") from None

    @classmethod
    def from_dict(cls, data: dict) -> "Scene":
        _check_keys("", data, ("julia", "camera", "light", "render", "mesh", "print"))
        kw: dict[str, Any] = {}
        for key, typ in (("julia", Julia), ("camera", Camera), ("render", RenderSettings),
                         ("mesh", MeshSettings), ("print", PrintSettings)):
            if key in data:
                kw[key] = _section(key, data[key], typ)
        cam = data.get("camera")
        if isinstance(cam, dict) and "position" in cam and "distance" not in cam:
            # a file that places the eye and says nothing of distance keeps its eye there
            c = kw["camera"]
            kw["camera"] = dataclasses.replace(
                c, distance=float(np.linalg.norm(np.subtract(c.position, c.look_at))))
        if "light" in data:
            lights = data["light"]
            if isinstance(lights, dict):
                lights = [lights]
            if not isinstance(lights, list) or not lights:
                raise SceneError("light: expected one or more [[light]] tables")
            kw["lights"] = tuple(_section("light", d, Light) for d in lights)
        return cls(**kw)

    def to_dict(self) -> dict:
        """Plain-data form (JSON/TOML friendly) of every setting; keys left unset (None,
        e.g. colours that come from the material) are left out. from_dict(to_dict()) == self."""
        d = dataclasses.asdict(self)
        d["light"] = list(d.pop("lights"))
        return {k: {kk: vv for kk, vv in v.items() if vv is not None} if isinstance(v, dict) else v
                for k, v in d.items()}


def _check_keys(prefix: str, data: dict, valid) -> None:
    for k in data:
        if k not in valid:
            import difflib   # (only for the message: not at import)
            near = difflib.get_close_matches(k, list(valid), n=1, cutoff=0.5)
            hint = f"; did you mean '{near[0]}'?" if near else f"; valid keys: {', '.join(valid)}"
            shown = k if k.isprintable() and k.strip() == k and k else repr(k)   # a key may hold a newline
            raise SceneError(f"{prefix}{shown}: unknown key{hint}")


def _section(name: str, data: Any, typ):
    if not isinstance(data, dict):
        raise SceneError(f"{name}: expected a table, got {type(data).__name__}")
    names = [f.name for f in dataclasses.fields(typ)]
    _check_keys(f"{name}.", data, names)
    return typ(**data)
