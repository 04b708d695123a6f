"""Escape radius and the dust test: what kind of set a constant c gives.

The scalar tests are pure Python, cheap enough for scene validation and the CLI;
:func:`critical_escape` is the same test vectorised over a grid of c (the
connectedness map), :func:`random_c` draws c of a chosen kind.
"""
from __future__ import annotations

import functools
import math

import numpy as np

from ..scene import escape_radius_of

__all__ = ["escape_radius", "is_dust", "critical_escape", "random_c", "RANDOM_C_RANGE"]


def escape_radius(c) -> float:
    """R(c) = 1/2 + sqrt(1/4 + |c|): |q| > R(c) implies the orbit escapes."""
    return escape_radius_of(c)


def is_dust(c, max_iter: int = 4096) -> bool:
    """True when the Julia set of c is totally disconnected ("dust").

    The shape depends only on (Re c, |Im c|); it is connected exactly when the
    complex number z = Re c + i|Im c| lies in the Mandelbrot set, i.e. the
    critical orbit 0 -> z -> z^2 + z ... stays bounded. Points within ~1e-3 of
    the Mandelbrot boundary may be misclassified at the default max_iter.
    """
    return _is_dust(float(c[0]), math.sqrt(sum(float(x) ** 2 for x in c[1:])), int(max_iter))


@functools.lru_cache(maxsize=256)
def _is_dust(re: float, im: float, max_iter: int) -> bool:
    """:func:`is_dust` of z0 = re + i im, remembered (a render asks for it about ten times:
    the connected sets' 4096 iterations each)."""
    z0 = complex(re, im)
    z = 0j
    for _ in range(max_iter):
        z = z * z + z0
        if abs(z) > 2.0:
            return True
    return False


def critical_escape(re: np.ndarray, im: np.ndarray, max_iter: int = 256) -> np.ndarray:
    """Escape count of the critical orbit 0 -> z -> z^2 + z ... for z = re + i*im.

    re, im: broadcastable float arrays (im is |Im c| of a quaternion c). Returns
    int32 of the broadcast shape: the first n with |z_n| > 2, or max_iter where
    the orbit stayed bounded (the Julia set of c is connected). Same test as
    :func:`is_dust`, which uses 4096 iterations; near the Mandelbrot boundary a
    smaller max_iter calls more points connected.
    """
    z0 = (np.asarray(re, np.float64) + 1j * np.asarray(im, np.float64))
    shape = z0.shape
    z0 = z0.ravel()
    out = np.full(z0.shape, int(max_iter), np.int32)
    idx = np.arange(z0.size)
    z = np.zeros_like(z0)
    c = z0.copy()
    for n in range(1, int(max_iter) + 1):
        z = z * z + c
        esc = np.abs(z) > 2.0
        if esc.any():
            out[idx[esc]] = n
            keep = ~esc
            idx, z, c = idx[keep], z[keep], c[keep]
            if idx.size == 0:
                break
    return out.reshape(shape)


#: --c random draws each component of c uniformly from this interval
RANDOM_C_RANGE = (-1.0, 1.0)


def random_c(seed: int, *, dust: bool = False, max_draws: int = 100_000) -> tuple[float, float, float, float]:
    """A reproducible random quaternion c (rounded to 6 decimals) whose Julia set is
    connected (dust=False) or dust (dust=True), by rejection: components are drawn
    uniformly from RANDOM_C_RANGE until :func:`is_dust` agrees (about 1 draw in 10 is
    connected)."""
    rng = np.random.default_rng(seed)
    for _ in range(max_draws):
        c = tuple(float(x) for x in np.round(rng.uniform(*RANDOM_C_RANGE, 4), 6))
        if is_dust(c) == dust:
            return c
    raise RuntimeError(f"no {'dust' if dust else 'connected'} c in {max_draws} draws")
