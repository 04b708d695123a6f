"""The stitch's labels, on brick results built by hand: an octahedron cut at its equator into
two bricks (its four equator vertices locked, with shared grid-edge keys), and in the first
brick a separate small tetrahedron listed as that brick's piece 0.

The upper half's faces are rotated so that one seam vertex is only ever the FIRST corner of
its faces, one only the SECOND and one only the THIRD: the piece of a locked vertex must come
from whichever corner it is. A seam vertex labelled with the default piece 0 would join the
lower half to the tetrahedron, making one component of two (and "largest" would keep both).

Plausible bugs each test catches are named in its docstring (and planted by tools/mutate.py).
"""
import numpy as np
import pytest

from qjulia.distributed.bricks import stitch
from qjulia.meshing import repair

TOP, BOTTOM = (0.0, 0.0, 1.0), (0.0, 0.0, -1.0)
EQ = [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (-1.0, 0.0, 0.0), (0.0, -1.0, 0.0)]
KEYS = [1001, 1002, 1003, 1004]     # grid-edge keys of the equator vertices, shared by both bricks


def _piece_sums(v, f, piece, n):
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    area2 = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    vol6 = np.einsum("ij,ij->i", a, np.cross(b, c))
    return (np.bincount(piece, minlength=n).astype(np.int64), np.bincount(piece, weights=area2, minlength=n),
            np.bincount(piece, weights=vol6, minlength=n))


def _part(v, f, piece, locked, keys):
    v, f, piece = np.asarray(v, float), np.asarray(f, np.int32), np.asarray(piece, np.int32)
    n = int(piece.max()) + 1
    pf, pa2, pv6 = _piece_sums(v, f, piece, n)
    return {"vertices": v, "faces": f, "face_piece": piece, "piece_faces": pf, "piece_area2": pa2,
            "piece_vol6": pv6, "locked": np.asarray(locked, np.int32), "keys": np.asarray(keys, np.int64),
            "degenerate": np.int64(0)}


def bricks():
    """(upper brick, lower brick). Upper: vertices 0-3 a tetrahedron at x = 10 (piece 0), 4 the
    top, 5-8 the equator (piece 1). Faces (top, e_i, e_i+1) rotated: e0 only first, e1 only
    second, e2 only third corner."""
    tet = [(10, 0, 0), (11, 0, 0), (10, 1, 0), (10, 0, 1)]
    up_v = tet + [TOP] + EQ
    tet_f = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]
    t, e = 4, [5, 6, 7, 8]
    up_f = tet_f + [(e[0], e[1], t),      # (top, e0, e1) rotated: e0 first, e1 second
                    (t, e[1], e[2]),      # e1 second, e2 third
                    (e[3], t, e[2]),      # (top, e2, e3) rotated: e2 third
                    (e[0], t, e[3])]      # (top, e3, e0) rotated: e0 first
    up = _part(up_v, up_f, [0] * 4 + [1] * 4, e, KEYS)
    lo_v = EQ + [BOTTOM]
    b = 4
    lo_f = [(b, (i + 1) % 4, i) for i in range(4)]
    lo = _part(lo_v, lo_f, [0] * 4, [0, 1, 2, 3], KEYS)
    return up, lo


def test_the_hand_built_bricks_are_an_octahedron_and_a_tetrahedron():
    up, lo = bricks()
    corner = {i: {k for f in up["faces"][4:] for k in range(3) if f[k] == i} for i in (5, 6, 7)}
    assert corner == {5: {0}, 6: {1}, 7: {2}}
    assert repair.check_mesh(up["vertices"][:4], up["faces"][:4]).ok
    assert up["piece_vol6"][0] == pytest.approx(1.0)                         # the tetrahedron: 1/6
    assert up["piece_vol6"][1] + lo["piece_vol6"][0] == pytest.approx(8.0)   # the octahedron: 4/3


@pytest.mark.parametrize("order", ["upper first", "lower first"])
def test_stitch_keeps_the_tetrahedron_apart_whatever_corner_the_seam_is(order):
    """keep all: two components (8 and 4 raw faces), 4 seam vertices merged, 10 vertices, a
    closed mesh of the octahedron's and the tetrahedron's volumes. Catches: a locked vertex's
    piece taken from its faces' first (or first two) corners only."""
    up, lo = bricks()
    parts = [up, lo] if order == "upper first" else [lo, up]
    s = stitch(parts)
    assert s.kept == 2 and s.dropped == 0 and s.sizes == [8, 4]
    assert s.seam_vertices == 4 and s.vertices.shape == (10, 3) and s.faces.shape == (12, 3)
    assert s.bodies == 2 and s.voids == 0 and s.raw_faces == 12
    assert s.volume == pytest.approx(4.0 / 3.0 + 1.0 / 6.0, rel=1e-12)
    c = repair.check_mesh(s.vertices, s.faces)
    assert c.ok and c.components == 2


@pytest.mark.parametrize("order", ["upper first", "lower first"])
def test_stitch_largest_keeps_only_the_octahedron(order):
    """keep largest: the octahedron alone (8 faces, 6 vertices, closed), the tetrahedron
    dropped; min_faces 5 the same. Catches: the seam joining the tetrahedron to the
    octahedron through a mislabelled corner (then it would be kept as part of the largest)."""
    up, lo = bricks()
    parts = [up, lo] if order == "upper first" else [lo, up]
    for kw in ({"keep": "largest"}, {"keep": "all", "min_faces": 5}):
        s = stitch(parts, **kw)
        assert s.kept == 1 and s.dropped == 1 and s.sizes == [8], kw
        assert s.faces.shape == (8, 3) and s.vertices.shape == (6, 3)
        assert np.all(np.abs(s.vertices[:, 0]) <= 1.0)            # nothing of the tetrahedron at x >= 10
        c = repair.check_mesh(s.vertices, s.faces)
        assert c.ok and c.components == 1 and c.volume == pytest.approx(4.0 / 3.0, rel=1e-12)
