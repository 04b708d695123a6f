"""The validity predicate and the manifold gate on hand-built broken meshes, one defect
kind at a time: the defect is known by construction, so these tests do not trust the
predicate to say what is broken.

What manifold3d (the gate) accepts, measured with manifold3d 3.5: a mesh with every face
flipped (NoError, negative volume), an edge shared by four faces (two tetrahedra joined
along an edge: NoError), a face with a repeated vertex index and a zero-area face
(NoError: it drops them). For each of those the pipeline's own predicate
(:func:`check_mesh`) must reject the mesh, which these tests assert; the gate is asserted
as it behaves, so a manifold3d that grows stricter shows up here.
"""
import numpy as np
import pytest

from qjulia.meshing.repair import MeshError, check_mesh, manifold_gate
from oracles.solid import edge_defects

# octahedron, faces counter-clockwise seen from outside
OCTA_V = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
OCTA_F = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
TET_V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0, -1, 0], [0, 0, -1]], float)
TET_A = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
TET_B = np.array([[0, 4, 1], [0, 1, 5], [0, 5, 4], [1, 4, 5]])     # shares the edge 0-1 with TET_A


def icosphere():
    import trimesh
    m = trimesh.creation.icosphere(subdivisions=3)
    return np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)


def flipped(v, f):
    f = f.copy()
    f[0] = f[0, ::-1]
    return v, f


def hole(v, f):
    return v, f[1:]


def duplicated(v, f):
    return v, np.vstack([f, f[:1]])


def inverted(v, f):
    return v, f[:, ::-1].copy()


def repeated_index(v, f):
    return v, np.vstack([f, [[f[0, 0], f[0, 0], f[0, 1]]]])


def zero_area(v, f):
    """Split the edge (a, b) of face 0 at its midpoint m and close the slit with the
    zero-area face (a, b, m): still closed and consistently wound, one degenerate face."""
    a, b, c = f[0]
    m = v.shape[0]
    v = np.vstack([v, 0.5 * (v[a] + v[b])])
    f = np.vstack([[[a, m, c], [m, b, c]], f[1:], [[a, b, m]]])
    return v, f


# defect -> (builder, the counters check_mesh must report, does manifold3d reject it)
DEFECTS = {
    "flipped-face": (flipped, {"misoriented_edges": 3}, True),
    "hole": (hole, {"boundary_edges": 3}, True),
    "duplicated-face": (duplicated, {"nonmanifold_edges": 3, "misoriented_edges": 3}, True),
    "inverted": (inverted, {"negative_volume": True}, False),
    "repeated-index-face": (repeated_index, {"degenerate_faces": 1}, False),
    "zero-area-face": (zero_area, {"degenerate_faces": 1}, False),
}
COUNTERS = ("boundary_edges", "nonmanifold_edges", "misoriented_edges", "degenerate_faces")


@pytest.mark.parametrize("base", ["octahedron", "icosphere"])
def test_good_meshes_pass(base):
    v, f = (OCTA_V, OCTA_F) if base == "octahedron" else icosphere()
    chk = check_mesh(v, f)
    assert chk.ok and chk.watertight and chk.winding_consistent
    assert all(getattr(chk, k) == 0 for k in COUNTERS)
    assert chk.faces == len(f) and chk.vertices == len(v) and chk.volume > 0
    assert manifold_gate(v, f)["manifold_status"] == "NoError"


# the zero-area face only on the octahedron: its midpoint is exact there, while on the
# icosphere's irrational coordinates the "zero-area" face keeps a rounding-level area
CASES = [(d, b) for d in sorted(DEFECTS) for b in ("octahedron", "icosphere")
         if not (d == "zero-area-face" and b == "icosphere")]


@pytest.mark.parametrize("defect,base", CASES)
def test_each_defect_is_rejected(base, defect):
    build, expect, gate_rejects = DEFECTS[defect]
    v, f = build(*((OCTA_V, OCTA_F) if base == "octahedron" else icosphere()))
    chk = check_mesh(v, f)
    assert not chk.ok, f"check_mesh accepted a mesh with a {defect}: {chk}"
    expect = dict(expect)
    if expect.pop("negative_volume", False):
        assert chk.volume < 0
    else:
        assert chk.volume > 0
    if defect == "repeated-index-face":   # a repeated index also makes a self-loop edge
        assert chk.degenerate_faces == 1
    else:
        for k in COUNTERS:
            assert getattr(chk, k) == expect.get(k, 0), (k, chk)
    if gate_rejects:
        with pytest.raises(MeshError, match="NotManifold"):
            manifold_gate(v, f)
    else:
        assert manifold_gate(v, f)["manifold_status"] == "NoError"   # see the module docstring


def test_non_manifold_edge_is_rejected():
    """Two closed tetrahedra joined along an edge: that edge has four faces. manifold3d accepts
    it (NoError); the predicate must not."""
    for part in (TET_A, TET_B):
        assert check_mesh(TET_V, part).ok
    f = np.vstack([TET_A, TET_B])
    chk = check_mesh(TET_V, f)
    assert not chk.ok and not chk.watertight
    assert chk.nonmanifold_edges == 1 and chk.boundary_edges == 0 and chk.degenerate_faces == 0
    assert manifold_gate(TET_V, f)["manifold_status"] == "NoError"


@pytest.mark.parametrize("defect", sorted(DEFECTS))
def test_independent_edge_count_agrees(defect):
    """The tests' own edge counter (used on written files) sees the same defects."""
    build, _, _ = DEFECTS[defect]
    v, f = build(OCTA_V, OCTA_F)
    e = edge_defects(f)
    if defect in ("inverted", "zero-area-face"):
        assert e == {"boundary": 0, "repeated": 0, "self_loops": 0}
    else:
        assert e["boundary"] + e["repeated"] + e["self_loops"] > 0
    assert edge_defects(OCTA_F) == {"boundary": 0, "repeated": 0, "self_loops": 0}


# ----------------------------------------------------------------------------
# the predicate implies manifold3d's NoError (so manifold3d can be an opt-in second gate)

def _valid_bases(rng):
    import trimesh
    out = [("octahedron", OCTA_V, OCTA_F), ("tetrahedron", TET_V[:4].copy(), TET_A.copy())]
    ico = trimesh.creation.icosphere(subdivisions=2)
    out.append(("icosphere", np.asarray(ico.vertices) + rng.normal(scale=0.01, size=ico.vertices.shape),
                np.asarray(ico.faces)))
    for k in range(3):   # random convex hulls (outward winding)
        h = trimesh.convex.convex_hull(rng.normal(size=(30 + 20 * k, 3)))
        out.append((f"hull{k}", np.asarray(h.vertices), np.asarray(h.faces)))
    tor = trimesh.creation.torus(major_radius=1.0, minor_radius=0.3, major_sections=16, minor_sections=8)
    out.append(("torus", np.asarray(tor.vertices), np.asarray(tor.faces)))
    out.append(("two-pieces", np.concatenate([OCTA_V, np.asarray(tor.vertices) + 5.0]),
                np.concatenate([OCTA_F, np.asarray(tor.faces) + len(OCTA_V)])))
    return out


def _perturb(v, f, op, rng):
    v, f = v.copy(), f.copy()
    nf, nv = len(f), len(v)
    i = int(rng.integers(nf))
    if op == "flip":
        f[i] = f[i, ::-1]
    elif op == "drop":
        f = np.delete(f, i, axis=0)
    elif op == "duplicate":
        f = np.vstack([f, f[i:i + 1]])
    elif op == "duplicate-reversed":
        f = np.vstack([f, f[i:i + 1, ::-1]])
    elif op == "merge-edge":   # the two ends of an edge become one vertex (degenerate faces)
        a, b = f[i, 0], f[i, 1]
        f[f == b] = a
    elif op == "merge-far":    # two unrelated vertices become one (a pinch, or worse)
        a, b = rng.choice(nv, 2, replace=False)
        f[f == b] = a
    elif op == "nan":
        v[int(rng.integers(nv)), int(rng.integers(3))] = np.nan
    elif op == "inf":
        v[int(rng.integers(nv)), int(rng.integers(3))] = -np.inf
    elif op == "out-of-range":
        f[i, int(rng.integers(3))] = nv + int(rng.integers(3))
    elif op == "negative":
        f[i, int(rng.integers(3))] = -1
    elif op == "collapse-face":   # a face squashed to a line: zero area
        v[f[i, 2]] = 0.5 * (v[f[i, 0]] + v[f[i, 1]])
    elif op == "jitter":
        v = v + rng.normal(scale=1e-3, size=v.shape)
    elif op == "inverted":
        f = f[:, ::-1].copy()
    return v, f


OPS = ("flip", "drop", "duplicate", "duplicate-reversed", "merge-edge", "merge-far", "nan", "inf", "out-of-range",
       "negative", "collapse-face", "jitter", "inverted")


def test_predicate_implies_manifold3d_no_error():
    """Random valid meshes and 0-3 random perturbations of each (flipped, dropped,
    duplicated faces, merged vertices, NaN/inf vertices, out-of-range and negative indices,
    zero-area faces, inversion): whenever check_mesh accepts the float32 mesh, manifold3d
    says NoError. Both outcomes occur many times (the implication is not vacuous), and the
    finite-vertex and index checks reject what they must."""
    import manifold3d
    rng = np.random.default_rng(20240611)
    bases = _valid_bases(rng)
    accepted = rejected = 0
    for trial in range(600):
        name, v, f = bases[trial % len(bases)]
        ops = rng.choice(OPS, size=int(rng.integers(0, 4)))
        for op in ops:
            v, f = _perturb(v, f, str(op), rng)
        v32 = np.ascontiguousarray(v, np.float32)
        f32 = np.ascontiguousarray(f, np.int32)
        chk = check_mesh(v32, f32)
        if "nan" in ops or "inf" in ops:
            assert chk.nonfinite_vertices >= 1 and not chk.ok
        if ("out-of-range" in ops or "negative" in ops) and ((f32 < 0) | (f32 >= len(v32))).any():
            assert chk.bad_indices >= 1 and not chk.ok
        if chk.ok:
            accepted += 1
            m = manifold3d.Manifold(manifold3d.Mesh(vert_properties=v32, tri_verts=f32.view(np.uint32)))
            assert m.status() == manifold3d.Error.NoError, (name, list(ops), m.status())
        else:
            rejected += 1
    assert accepted > 100 and rejected > 200, (accepted, rejected)


def test_gate_reports_which_gate_ran():
    from qjulia.meshing.repair import export_gate
    v32 = OCTA_V.astype(np.float32)
    f = OCTA_F.astype(np.int32)
    chk, g = export_gate(v32, f)
    assert chk.ok and g == {"gate": "check_mesh", "manifold_status": None}
    chk, g = export_gate(v32, f, manifold=True)
    assert g == {"gate": "check_mesh+manifold3d", "manifold_status": "NoError"}
    bad = v32.copy()
    bad[2, 1] = np.nan
    with pytest.raises(MeshError, match="nonfinite_vertices=1"):
        export_gate(bad, f)
    with pytest.raises(MeshError, match="bad_indices=1"):
        export_gate(v32, np.vstack([f[:-1], [[0, 3, 6]]]).astype(np.int32))
