"""Escape radius and the dust test: what kind of set a constant c gives.

Pure Python (no arrays): cheap enough for scene validation and the CLI.
"""
from __future__ import annotations

import math

from ..scene import escape_radius_of

__all__ = ["escape_radius", "is_dust"]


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
    z0 = complex(float(c[0]), math.sqrt(sum(float(x) ** 2 for x in c[1:])))
    z = 0j
    for _ in range(max_iter):
        z = z * z + z0
        if abs(z) > 2.0:
            return True
    return False
