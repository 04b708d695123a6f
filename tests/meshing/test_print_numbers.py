"""The print's placement and bed numbers against hand-worked answers on asymmetric shapes:
the scale and centring of :func:`qjulia.meshing.pipeline.to_print_mm` on a box that is off
centre, longest along y and unevenly sampled; the bed contact of
:func:`qjulia.meshing.printprep.bed_contact` on an L-shaped prism lifted off z = 0 (area 16
of a 6 x 4 footprint), a wedge whose section shrinks through the first layer, and two feet.

Plausible bugs each test catches are named in its docstring (and planted by tools/mutate.py).
"""
import numpy as np
import pytest

from qjulia.meshing import printprep, repair
from qjulia.meshing.pipeline import to_print_mm

L_POLY = [(0, 0), (6, 0), (6, 2), (2, 2), (2, 4), (0, 4), (0, 2)]      # CCW, area 12 + 4 = 16
L_TRIS = [(0, 1, 2), (0, 2, 3), (0, 3, 6), (6, 3, 4), (6, 4, 5)]


def prism(poly, tris, z0, z1, shift=(0.0, 0.0)):
    """A closed prism over a CCW polygon (with its triangulation), wound outward."""
    k = len(poly)
    xy = np.asarray(poly, float) + shift
    v = np.concatenate([np.c_[xy, np.full(k, z0)], np.c_[xy, np.full(k, z1)]])
    f = [(a, c, b) for a, b, c in tris] + [(a + k, b + k, c + k) for a, b, c in tris]
    for i in range(k):
        j = (i + 1) % k
        f += [(i, j, j + k), (i, j + k, i + k)]
    return v, np.asarray(f, np.int64)


def join(*meshes):
    vs, fs, n = [], [], 0
    for v, f in meshes:
        vs.append(v)
        fs.append(f + n)
        n += len(v)
    return np.concatenate(vs), np.concatenate(fs)


def closed(v, f):
    c = repair.check_mesh(v, f)
    return c.watertight and c.winding_consistent and c.volume > 0


# ----------------------------------------------------------------------------
# scale and centring

@pytest.mark.parametrize("size_mm", [20.0, 80.0, 200.0])
def test_to_print_mm_scales_the_longest_side_and_centres_the_box(size_mm):
    """A box from (2, -7, 3) of sides (3, 5, 1.5) with most of its points bunched at one
    corner: the longest side (y, 5 units) becomes size_mm, the bounding box is centred in x
    and y (not the points' mean), its bottom is at z = 0, and mm = scene * scale + offset.
    Catches: the scale from the x side or the diagonal, centring on the mean, z centred
    instead of on the bed, the offset not in mm."""
    rng = np.random.default_rng(5)
    lo, ext = np.array([2.0, -7.0, 3.0]), np.array([3.0, 5.0, 1.5])
    corners = lo + ext * np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], float)
    bunch = lo + ext * rng.uniform(0.0, 0.2, (50, 3))
    v = np.concatenate([bunch[:25], corners, bunch[25:]])
    vm, scale, offset = to_print_mm(v, size_mm)
    assert scale == pytest.approx(size_mm / 5.0, rel=1e-12)
    want_lo = np.array([-1.5, -2.5, 0.0]) * scale
    want_hi = np.array([1.5, 2.5, 1.5]) * scale
    assert np.allclose(vm.min(axis=0), want_lo, rtol=0, atol=1e-9 * size_mm)
    assert np.allclose(vm.max(axis=0), want_hi, rtol=0, atol=1e-9 * size_mm)
    assert np.allclose(offset, [-3.5 * scale, 4.5 * scale, -3.0 * scale], rtol=1e-12)
    assert np.allclose(vm, v * scale + offset, rtol=0, atol=1e-9 * size_mm)


# ----------------------------------------------------------------------------
# bed contact

def test_l_shaped_prism_lifted_off_the_bed():
    """The L (area 16, bounding box 6 x 4 = 24) extruded from z = 5 to 9: contact area 16, one
    island, footprint 24, measured half a first layer above the lowest point. Catches: the
    section taken at z = half a layer above 0 instead of above the lowest point (nothing
    there), a square footprint of the x side (36) or of the y side (16)."""
    v, f = prism(L_POLY, L_TRIS, 5.0, 9.0)
    assert closed(v, f)
    c = printprep.bed_contact(v, f)
    assert c["area_mm2"] == pytest.approx(16.0, rel=1e-12)
    assert c["islands"] == 1
    assert c["footprint_mm2"] == pytest.approx(24.0, rel=1e-12)
    assert c["at_z_mm"] == pytest.approx(0.5 * printprep.FIRST_LAYER_MM)


@pytest.mark.parametrize("layer", [0.2, 0.3])
def test_wedge_contact_is_the_section_half_a_layer_up(layer):
    """A wedge: the triangle (0, 0), (10, 0), (0, 10) of the xz plane extruded 3 along y and
    lifted to z = 2; its section at height z over the bottom is 3 (10 - z) wide, so the contact
    half a layer up is 3 (10 - layer / 2). Catches: the section a whole layer up, or at the
    lowest point itself."""
    v = np.array([[0, 0, 0], [10, 0, 0], [0, 0, 10], [0, 3, 0], [10, 3, 0], [0, 3, 10]], float)
    v[:, 2] += 2.0
    f = np.array([[0, 1, 2], [3, 5, 4],                      # the triangular ends (y = 0 and 3)
                  [0, 4, 1], [0, 3, 4],                      # bottom
                  [1, 4, 5], [1, 5, 2],                      # the slope
                  [0, 2, 3], [2, 5, 3]])                     # the back (x = 0)
    assert closed(v, f)
    c = printprep.bed_contact(v, f, layer=layer)
    assert c["area_mm2"] == pytest.approx(3.0 * (10.0 - 0.5 * layer), rel=1e-12)
    assert c["islands"] == 1 and c["at_z_mm"] == pytest.approx(0.5 * layer)
    assert c["footprint_mm2"] == pytest.approx(30.0, rel=1e-12)


def test_two_feet_and_a_body_that_does_not_reach_the_bed():
    """Two L feet on the bed (one shifted by (10, 7)) and a bar floating 1 mm above, beside
    them: 2 islands of 32 mm^2 in all; the footprint is the box around everything, 19 x 14
    (the bar spans x -3..16, y -3..-2). Catches: islands from the loop count, an area that
    counts the body above the first layer, a footprint of the contact only."""
    a = prism(L_POLY, L_TRIS, 0.0, 2.0)
    b = prism(L_POLY, L_TRIS, 0.0, 3.0, shift=(10.0, 7.0))
    box = prism([(-3, -3), (16, -3), (16, -2), (-3, -2)], [(0, 1, 2), (0, 2, 3)], 1.0, 1.5)
    v, f = join(a, b, box)
    assert closed(v, f)
    c = printprep.bed_contact(v, f)
    assert c["islands"] == 2
    assert c["area_mm2"] == pytest.approx(32.0, rel=1e-12)
    assert c["footprint_mm2"] == pytest.approx(19.0 * 14.0, rel=1e-12)
