"""Pinhole camera: rays for the tracer and intrinsics/pose for pyrender.

One class serves both sides of validation, so a mismatch there comes from
geometry, never from two camera conventions.

Conventions: image row 0 is the top, column 0 the left; pixel (row, col) has
its centre at (col + 0.5, row + 0.5) in pixel units; the vertical field of view
spans the full image height. Camera frame: x right, y up, looking along -z
(OpenGL / pyrender), i.e. forward = -z.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..scene import Camera as CameraSpec, Scene

__all__ = ["PinholeCamera", "orbit_directions", "orbit_cameras", "orbit_spec"]


@dataclass(frozen=True)
class PinholeCamera:
    """A validated camera at a given resolution (width x height pixels)."""
    position: np.ndarray   # (3,) float64 eye, scene units
    forward: np.ndarray    # (3,) unit view direction
    right: np.ndarray      # (3,) unit, image +x
    up: np.ndarray         # (3,) unit, image +y (towards row 0)
    fov: float             # vertical field of view, degrees
    width: int
    height: int

    @classmethod
    def from_spec(cls, spec: CameraSpec, width: int, height: int) -> "PinholeCamera":
        """The scene camera: eye at spec.eye, fov with spec.zoom applied. A distance of
        "auto" must be resolved first (:func:`qjulia.march.framing.frame_scene`);
        unresolved, the eye sits at spec.position."""
        return cls.look_at(spec.eye, spec.look_at, spec.up, spec.view_fov, width, height)

    @classmethod
    def look_at(cls, position, target, up, fov, width, height) -> "PinholeCamera":
        p = np.asarray(position, dtype=np.float64)
        f = np.asarray(target, dtype=np.float64) - p
        f /= np.linalg.norm(f)
        r = np.cross(f, np.asarray(up, dtype=np.float64))
        r /= np.linalg.norm(r)
        u = np.cross(r, f)
        return cls(p, f, r, u, float(fov), int(width), int(height))

    @property
    def focal_px(self) -> float:
        """Focal length in pixels: (height / 2) / tan(fov / 2)."""
        return 0.5 * self.height / math.tan(math.radians(self.fov) / 2.0)

    @property
    def pixel_angle(self) -> float:
        """Angle subtended by one pixel at the image centre, radians (the ε footprint per unit t)."""
        return 1.0 / self.focal_px

    def rays(self, ssaa: int = 1, *, rows: np.ndarray | None = None, cols: np.ndarray | None = None) -> np.ndarray:
        """Unit ray directions (height*ssaa, width*ssaa, 3) float64 through sub-pixel centres.

        With ssaa = n, each pixel holds an n x n grid of samples at offsets
        (k + 0.5) / n; reshaping to (H, n, W, n, 3) groups them per pixel.
        rows, cols: int sample indices (of the height*ssaa rows, width*ssaa columns) to
        make only those rays, (len(rows), len(cols), 3): the same values, bit for bit, as
        the full array at those indices (a tile of a big image).
        (:func:`qjulia.rendering.kernels.camera_rays` makes the same array, bit for bit, in a
        numba kernel; this is its numpy twin.)
        """
        x, y = self.image_plane(ssaa, rows=rows, cols=cols)
        # (forward + x right) + y up, then over its norm sqrt((d0^2 + d1^2) + d2^2): the values of
        # the broadcast expression and np.linalg.norm bit for bit, in one (H, W, 3) array
        a = self.forward[None, :] + x[:, None] * self.right[None, :]
        d = np.empty((y.size, x.size, 3))
        np.add(a[None, :, :], (y[:, None] * self.up[None, :])[:, None, :], out=d)
        sq = d * d
        nrm = sq[..., 0] + sq[..., 1]
        nrm += sq[..., 2]
        np.sqrt(nrm, out=nrm)
        d /= nrm[..., None]
        return d

    def image_plane(self, ssaa: int = 1, *, rows: np.ndarray | None = None,
                    cols: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(x (C,), y (R,)) float64: the sample columns' and rows' coordinates on the image
        plane at distance 1 (x along right, y along up) of :meth:`rays` (same arguments); the
        ray of sample (r, c) is forward + x[c] right + y[r] up, normalised."""
        n = int(ssaa)
        f = self.focal_px
        ci = np.arange(self.width * n) if cols is None else np.asarray(cols)
        ri = np.arange(self.height * n) if rows is None else np.asarray(rows)
        cols = (ci + 0.5) / n - 0.5 * self.width
        rows = (ri + 0.5) / n - 0.5 * self.height
        return cols / f, -rows / f

    def intrinsics(self) -> tuple[float, float, float, float]:
        """(fx, fy, cx, cy) in pixels for pyrender.IntrinsicsCamera (same convention)."""
        f = self.focal_px
        return f, f, 0.5 * self.width, 0.5 * self.height

    def pose(self) -> np.ndarray:
        """(4, 4) camera-to-world matrix: columns right, up, -forward, position."""
        m = np.eye(4)
        m[:3, 0] = self.right
        m[:3, 1] = self.up
        m[:3, 2] = -self.forward
        m[:3, 3] = self.position
        return m

    def zdepth_to_t(self, z: np.ndarray, ssaa: int = 1) -> np.ndarray:
        """Convert z-depth (along forward) (H, W) to distance t along each pixel's ray."""
        cosang = self.rays(ssaa) @ self.forward
        return np.asarray(z, dtype=np.float64) / cosang

    def project(self, points: np.ndarray) -> np.ndarray:
        """World points (..., 3) to (..., 2) pixel coordinates (col, row), continuous."""
        v = np.asarray(points, dtype=np.float64) - self.position
        z = v @ self.forward
        x = v @ self.right / z * self.focal_px + 0.5 * self.width
        y = -(v @ self.up) / z * self.focal_px + 0.5 * self.height
        return np.stack([x, y], axis=-1)


def orbit_directions(k: int) -> np.ndarray:
    """K unit view directions (K, 3): K = 14 gives the 6 axes and 8 cube diagonals,
    any other K a Fibonacci sphere."""
    if k == 14:
        axes = np.concatenate([np.eye(3), -np.eye(3)])
        diag = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
        d = np.concatenate([axes, diag / math.sqrt(3.0)])
        return d
    i = np.arange(k) + 0.5
    phi = np.arccos(1 - 2 * i / k)
    theta = math.pi * (1 + 5 ** 0.5) * i
    return np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], axis=-1)


def orbit_cameras(scene: Scene, k: int, width: int, height: int, fov: float = 40.0) -> list:
    """[(name, PinholeCamera)]: the scene camera, then k orbit views looking at the origin
    from a distance at which the slice's bounding ball fills the view (validation, and the
    auto-detail probe of a mesh)."""
    cams = [("scene", PinholeCamera.from_spec(scene.camera, width, height))]
    r = scene.julia.slice_radius
    d = 1.02 * r / math.sin(math.radians(fov) / 2.0)
    for i, u in enumerate(orbit_directions(k)):
        up = (0.0, 0.0, 1.0) if abs(u[2]) < 0.99 else (0.0, 1.0, 0.0)
        cams.append((f"view{i:02d}", PinholeCamera.look_at(u * d, (0, 0, 0), up, fov, width, height)))
    return cams


def orbit_spec(spec: CameraSpec, azimuth: float, elevation: float) -> CameraSpec:
    """The camera moved to azimuth/elevation (degrees) around its look_at, keeping its
    distance ("auto" stays "auto") and fov.

    Azimuth turns about the world +z axis, 0 = looking from -y towards +y, 90 =
    from +x; elevation 90 looks straight down. The eye direction from look_at is
    (sin az cos el, -cos az cos el, sin el) and up is its derivative in el, so the
    view is defined at the poles too.
    """
    az, el = math.radians(float(azimuth)), math.radians(float(elevation))
    d = np.array([math.sin(az) * math.cos(el), -math.cos(az) * math.cos(el), math.sin(el)])
    up = np.array([-math.sin(az) * math.sin(el), math.cos(az) * math.sin(el), math.cos(el)])
    r = float(np.linalg.norm(np.subtract(spec.position, spec.look_at)))
    pos = np.asarray(spec.look_at) + r * d
    return dataclasses.replace(spec, position=tuple(float(x) for x in pos), up=tuple(float(x) for x in up))
