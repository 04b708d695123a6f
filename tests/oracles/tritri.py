"""An exact triangle-triangle intersection test (closed triangles: touching counts), in
rational arithmetic on the float coordinates, for judging what a floating-point checker
reports (Open3D's is_self_intersecting: Moller's test with a 1e-6 coplanarity epsilon
misjudges triangles coplanar up to float32 rounding, isl-org/Open3D#6462).

Method: each triangle's corners against the other's plane (signs of exact determinants);
coplanar triangles by separating axes in the projection that drops the normal's largest
component; otherwise the two segments where each triangle meets the other's plane,
compared along the planes' common line.
"""
from __future__ import annotations

from fractions import Fraction

import numpy as np


def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _separated_2d(P, Q) -> bool:
    """Two closed triangles in the plane (3 points each) are disjoint: some edge normal
    of either separates them strictly."""
    for T in (P, Q):
        for k in range(3):
            p0, p1 = T[k], T[(k + 1) % 3]
            nx, ny = p1[1] - p0[1], p0[0] - p1[0]
            if nx == 0 and ny == 0:
                continue
            sp = [nx * x + ny * y for x, y in P]
            sq = [nx * x + ny * y for x, y in Q]
            if max(sp) < min(sq) or max(sq) < min(sp):
                return True
    return False


def _span(T, s, D):
    """The interval along D of where triangle T (signed distances s of its corners to the
    other plane, not all of one strict sign) meets that plane."""
    pts = []
    for i in range(3):
        j = (i + 1) % 3
        if s[i] == 0:
            pts.append(_dot(T[i], D))
        if (s[i] < 0 < s[j]) or (s[j] < 0 < s[i]):
            t = s[i] / (s[i] - s[j])
            pts.append(_dot(tuple(T[i][k] + t * (T[j][k] - T[i][k]) for k in range(3)), D))
    return min(pts), max(pts)


def triangles_intersect(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether the closed triangles a and b ((3, 3) float arrays) share a point, exactly."""
    A = [tuple(Fraction(float(c)) for c in p) for p in a]
    B = [tuple(Fraction(float(c)) for c in p) for p in b]
    nA = _cross(_sub(A[1], A[0]), _sub(A[2], A[0]))
    nB = _cross(_sub(B[1], B[0]), _sub(B[2], B[0]))
    sB = [_dot(nA, _sub(p, A[0])) for p in B]
    if all(x > 0 for x in sB) or all(x < 0 for x in sB):
        return False
    sA = [_dot(nB, _sub(p, B[0])) for p in A]
    if all(x > 0 for x in sA) or all(x < 0 for x in sA):
        return False
    if all(x == 0 for x in sB):
        drop = max(range(3), key=lambda k: abs(nA[k]))
        keep = [k for k in range(3) if k != drop]
        return not _separated_2d([(p[keep[0]], p[keep[1]]) for p in A], [(p[keep[0]], p[keep[1]]) for p in B])
    D = _cross(nA, nB)
    a0, a1 = _span(A, sA, D)
    b0, b1 = _span(B, sB, D)
    return not (a1 < b0 or b1 < a0)
