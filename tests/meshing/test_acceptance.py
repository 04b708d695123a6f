"""The simplifier's acceptance of a candidate, adversarially: a candidate must have fewer faces,
stay within the bound BOTH ways (raw vertices to the candidate and the candidate's samples to
the raw surface) and pass the mesh predicate. Candidates built by hand on a unit cube, with
the one-sided distances known exactly:

* the plain 12-face cube against a raw cube with a tent of height 1 on one half-face: every
  candidate sample lies on the raw surface except the tented triangle's centroid (0.23 from
  the tent), while the raw apex is 1 from the candidate -- good one way, bad the other;
* the cube with the tent against a raw 2 x 2-subdivided cube (48 faces): every raw vertex
  lies on the candidate (ab = 0), the apex sample is 1 from the raw surface (ba = 1);
* the raw mesh itself (no fewer faces), and the 12-face cube with one face missing (within
  the bound both ways, but open).

Plausible bugs each test catches are named in its docstring (and planted by tools/mutate.py).
"""
import itertools

import numpy as np
import pytest

from qjulia.meshing import repair

H = 1.0


def cube(k):
    """The unit cube [0, 1]^3 with each face a k x k grid of cells, two triangles each, wound
    outward, vertices shared."""
    index, verts, faces = {}, [], []

    def vid(p):
        key = tuple(np.round(p, 9))
        if key not in index:
            index[key] = len(verts)
            verts.append(p)
        return index[key]
    for axis, side in itertools.product(range(3), (0, 1)):
        n = np.zeros(3)
        n[axis] = 1 if side else -1
        u = np.zeros(3)
        u[(axis + 1) % 3] = 1
        w = np.cross(n, u)                   # u x w = n
        base = np.full(3, 0.5) + 0.5 * n - 0.5 * u - 0.5 * w
        for i, j in itertools.product(range(k), range(k)):
            p = [vid(base + (i + a) / k * u + (j + b) / k * w) for a, b in ((0, 0), (1, 0), (1, 1), (0, 1))]
            faces += [(p[0], p[1], p[2]), (p[0], p[2], p[3])]
    return np.asarray(verts, float), np.asarray(faces, np.int64)


def top_face(v, f):
    """Index of a face of the cube lying in z = 1."""
    return int(np.flatnonzero(np.all(v[f][:, :, 2] == 1.0, axis=1))[0])


def tented(v, f, h=H):
    """Face top_face(v, f) replaced by a tent: three faces to an apex h above its centroid."""
    i = top_face(v, f)
    a, b, c = f[i]
    apex = v[f[i]].mean(axis=0) + [0.0, 0.0, h]
    p = len(v)
    f2 = np.concatenate([np.delete(f, i, axis=0), [[a, b, p], [b, c, p], [c, a, p]]])
    return np.concatenate([v, [apex]]), f2


def new_info():
    return {"engine": "qem", "passes": 0, "targets": [], "faces": [], "hausdorff": [], "simplified": False,
            "simplify_s": [], "measure_s": []}


def judge(v, f, vs, fs, bound):
    info = new_info()
    _, _, _, ab, ba = repair._judge(info, 0, v, f, vs, fs, [], 0.0, bound)
    return info, ab, ba


def test_the_hand_built_meshes_are_what_the_docs_say():
    for v, f in (cube(1), cube(2), tented(*cube(1)), tented(*cube(2))):
        assert repair.check_mesh(v, f).ok
    assert len(cube(1)[1]) == 12 and len(cube(2)[1]) == 48 and len(tented(*cube(1))[1]) == 14


def test_good_one_way_bad_the_other_raw_apex_off_the_candidate():
    """Raw: the cube with a tent (14 faces). Candidate: the plain cube (12): its samples are
    within 0.24 of the raw surface, the raw apex is 1 from it. At bound 0.5 it must be
    refused; at 1.5 it is accepted (the refusal is the raw -> candidate side). Catches:
    acceptance on the candidate -> raw distance alone."""
    v, f = tented(*cube(1))
    vs, fs = cube(1)
    info, ab, ba = judge(v, f, vs, fs, 0.5)
    # the apex is 1 above the face; the centroid of the tented triangle is d h / sqrt(d^2 + h^2)
    # from the tent face over its diagonal, d = 1 / (3 sqrt 2) its distance from the diagonal
    d = 1.0 / (3.0 * np.sqrt(2.0))
    assert ab == pytest.approx(H, abs=1e-12)
    assert ba == pytest.approx(d * H / np.hypot(d, H), rel=1e-9)
    assert info["hausdorff"] == [[ab, ba]] and info["faces"] == [12]
    assert not info["simplified"] and "check" not in info
    info, _, _ = judge(v, f, vs, fs, 1.5)
    assert info["simplified"] and info["check"].ok


def test_good_one_way_bad_the_other_candidate_apex_off_the_raw():
    """Raw: the 2 x 2 cube (48 faces). Candidate: the 12-face cube with a tent (14): every raw
    vertex lies on it (0), its apex is 1 from the raw surface. Refused at 0.5, accepted at 1.5.
    Catches: acceptance on the raw -> candidate distance alone."""
    v, f = cube(2)
    vs, fs = tented(*cube(1))
    info, ab, ba = judge(v, f, vs, fs, 0.5)
    assert ab == pytest.approx(0.0, abs=1e-12) and ba == pytest.approx(H, abs=1e-12)
    assert not info["simplified"]
    info, _, _ = judge(v, f, vs, fs, 1.5)
    assert info["simplified"]


def test_a_candidate_needs_fewer_faces_and_a_closed_mesh():
    """The raw mesh itself (0 both ways, the same face count) and the 12-face cube with one
    face missing (0 both ways against the 2 x 2 cube, fewer faces, open) are both refused.
    Catches: 'at most as many faces', the predicate skipped."""
    v, f = cube(2)
    info, ab, ba = judge(v, f, v, f.copy(), 0.5)
    assert ab == pytest.approx(0.0, abs=1e-12) and ba == pytest.approx(0.0, abs=1e-12)
    assert not info["simplified"]
    vs, fs = cube(1)
    fs = np.delete(fs, top_face(vs, fs), axis=0)
    info, ab, ba = judge(v, f, vs, fs, 0.5)
    assert ab == pytest.approx(0.0, abs=1e-12) and ba == pytest.approx(0.0, abs=1e-12)
    assert not info["simplified"]
    info, _, _ = judge(v, f, *cube(1), 0.5)                 # the control: closed, accepted
    assert info["simplified"]


@pytest.mark.parametrize("case", ["raw apex", "candidate apex"])
def test_simplify_to_error_returns_the_input_when_every_pass_is_one_sided(case, monkeypatch):
    """Through the public function: the quadric collapse replaced by one that always offers
    the one-sided candidate; both passes are measured, recorded and refused, and the input
    comes back unchanged."""
    if case == "raw apex":
        v, f = tented(*cube(2))
        vs, fs = cube(1)
        want = [H, None]
    else:
        v, f = cube(2)
        vs, fs = tented(*cube(1))
        want = [0.0, H]
    calls = []

    def offer(v_in, f_in, settings, locked=None):
        calls.append(locked)
        vmap = np.argmin(np.linalg.norm(v_in[:, None, :] - vs[None, :, :], axis=2), axis=1)
        return vs.copy(), fs.copy(), {"vertex_map": vmap}
    monkeypatch.setattr(repair, "simplify_qem", offer)
    out_v, out_f, info = repair.simplify_to_error(v, f, 0.5, min_faces=10)
    assert len(calls) == 2 and info["passes"] == 2 and not info["simplified"]
    assert out_v is v and out_f is f
    for ab, ba in info["hausdorff"]:
        assert ab == pytest.approx(want[0], abs=1e-12)
        if want[1] is not None:
            assert ba == pytest.approx(want[1], abs=1e-12)
        assert max(ab, ba) > 0.5
