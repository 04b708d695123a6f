"""Validation verdicts against constructed errors whose size is known: a silhouette that is
a superset of the march (IoU by set arithmetic) and a depth error with the silhouette kept
exactly (vertices moved along their rays from the eye project to the same pixels)."""
import dataclasses

import numpy as np
import pytest

from qjulia import Scene
from qjulia.march.camera import PinholeCamera
from qjulia.meshing.pipeline import mesh
from qjulia.validate.metrics import compare_view
from qjulia.validate.report import DEFAULT_MAX_DEPTH_ERR, DEFAULT_MAX_MEDIAN_DEPTH_ERR, validate_mesh
from conftest import EXAMPLES


def disc(r, n=64):
    y, x = np.mgrid[:n, :n] - n / 2 + 0.5
    return x * x + y * y <= r * r


def test_iou_of_a_superset_silhouette():
    """A mesh silhouette that contains the march's: IoU = |march| / |mesh|, whichever is which."""
    m, s = disc(20), disc(24)
    t = np.ones(m.shape)
    a = compare_view("v", m, t, s, t, 1.0)
    b = compare_view("v", s, t, m, t, 1.0)
    want = m.sum() / s.sum()
    assert abs(a.iou - want) < 1e-12 and abs(b.iou - want) < 1e-12 and want < 0.8
    assert a.mesh_only == s.sum() - m.sum() and a.march_only == 0


@pytest.fixture(scope="module")
def basilica():
    s = Scene.from_toml(EXAMPLES / "basilica.toml")
    s = dataclasses.replace(s, mesh=dataclasses.replace(s.mesh, resolution=96))
    return s, mesh(s, simplify=False)


def test_depth_error_with_an_exact_silhouette_fails(basilica):
    """A fifth of the vertices (the rightmost in the image) moved 3 voxels away from the eye
    along their rays: the silhouette is unchanged (IoU stays), the median depth error stays
    small, the 95th percentile goes over the bound, so the view must fail on depth alone."""
    s, res = basilica
    v = res.to_scene(res.vertices)
    rep0, _ = validate_mesh(s, v, res.faces, level=res.level, voxel=res.voxel, iterations=res.stats["iterations"],
                            views=0, size=(160, 160))
    assert rep0.passed
    cam = PinholeCamera.from_spec(s.camera, 160, 160)
    eye = np.asarray(cam.position, float)
    d = v - eye
    right = np.cross(np.asarray(s.camera.look_at, float) - eye, np.asarray(s.camera.up, float))
    x = (d / np.linalg.norm(d, axis=1, keepdims=True)) @ (right / np.linalg.norm(right))
    far = x > np.percentile(x, 80)
    v2 = v.copy()
    v2[far] += 3.0 * res.voxel * d[far] / np.linalg.norm(d[far], axis=1, keepdims=True)
    rep, _ = validate_mesh(s, v2, res.faces, level=res.level, voxel=res.voxel, iterations=res.stats["iterations"],
                           views=0, size=(160, 160))
    (view,) = rep.views
    assert view.iou >= 0.99 and view.depth_median <= DEFAULT_MAX_MEDIAN_DEPTH_ERR, view
    assert view.depth_p95 > DEFAULT_MAX_DEPTH_ERR, view
    assert not rep.passed
