"""Colour palettes shared by the renderer (albedo) and the mesher (vertex colours).

Pure array-in, array-out; colours are linear RGB float64 in [0, 1].
"""
from __future__ import annotations

import math

import numpy as np

from ..scene import MATERIALS

__all__ = ["DEFAULT_PALETTE", "palette", "orbit_colors"]


#: the default cosine palette (a, b, c, d): deep blue through teal to gold (the classic material's)
DEFAULT_PALETTE = MATERIALS["classic"].palette


def palette(x: np.ndarray, coeffs=DEFAULT_PALETTE) -> np.ndarray:
    """Cosine palette (S,) in [0, 1] -> (S, 3) linear RGB: (a + b cos(2 pi (c x + d)))^2.2,
    coeffs = (a, b, c, d), each an RGB triple (default: deep blue through teal to gold)."""
    x = np.clip(np.nan_to_num(np.asarray(x, dtype=np.float64)), 0.0, 1.0)[..., None]
    a, b, c, d = (np.asarray(v, dtype=np.float64) for v in coeffs)
    return np.clip(a + b * np.cos(2 * math.pi * (c * x + d)), 0.0, None) ** 2.2


def orbit_colors(escape: np.ndarray, trap: np.ndarray, *, by: str, escape_radius: float,
                 max_iterations: int) -> np.ndarray:
    """RGBA uint8 (M, 4) display colours (gamma 2.2) from orbit values at M points: by
    "trap" (sqrt(min |q| / R(c))) or "iterations" (escape count / max iterations)."""
    if by not in ("trap", "iterations"):
        raise ValueError(f"colours by 'trap' or 'iterations', not {by!r}")
    if by == "trap":
        x = np.sqrt(np.asarray(trap, np.float64) / escape_radius)
    else:
        x = np.asarray(escape, np.float64) / max(int(max_iterations), 1)
    rgb = palette(x) ** (1 / 2.2)
    out = np.full((rgb.shape[0], 4), 255, np.uint8)
    out[:, :3] = np.clip(np.rint(rgb * 255), 0, 255).astype(np.uint8)
    return out
