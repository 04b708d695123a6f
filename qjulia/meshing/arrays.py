"""Column-wise reductions of (N, D) arrays (vertices, normals): numpy's axis-0 reduction of an
(N, 3) array walks it with a stride of 3 and costs about ten times as much as three column
reductions (62 vs 4.5 ms for a million rows). A leaf module (numpy only), so that any stage
can use it without visiting a meshing module for it (tests/meshing/test_stages.py)."""
from __future__ import annotations

import numpy as np

__all__ = ["bounds", "extent", "row_norms"]


def bounds(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi): the per-column minima and maxima (D,) of a (N, D) array, N > 0, column by
    column (numpy's axis-0 reduction of an (N, 3) array walks it with a stride of 3 and
    costs about ten times as much); the same numbers as a.min(axis=0), a.max(axis=0)."""
    a = np.asarray(a)
    return (np.array([a[:, k].min() for k in range(a.shape[1])]),
            np.array([a[:, k].max() for k in range(a.shape[1])]))


def extent(a: np.ndarray) -> np.ndarray:
    """(D,) hi - lo of :func:`bounds` (np.ptp(a, axis=0))."""
    lo, hi = bounds(a)
    return hi - lo


def row_norms(a: np.ndarray) -> np.ndarray:
    """(N,) Euclidean lengths of the rows of a (N, 3) float array: sqrt(x^2 + y^2 + z^2),
    column by column (the numbers of np.sqrt((a * a).sum(axis=1)), not always of
    np.linalg.norm's last bit)."""
    a = np.asarray(a)
    x, y, z = a[:, 0], a[:, 1], a[:, 2]
    return np.sqrt(x * x + y * y + z * z)
