"""Camera rays: unit directions through the sub-pixel centres, the same values, bit for bit, as
the plain broadcast expression and np.linalg.norm they are computed without (the hit mask of a
render depends on the last bit of a ray)."""
import numpy as np
import pytest

from qjulia.march.camera import PinholeCamera


def plain_rays(cam, n):
    f = cam.focal_px
    cols = (np.arange(cam.width * n) + 0.5) / n - 0.5 * cam.width
    rows = (np.arange(cam.height * n) + 0.5) / n - 0.5 * cam.height
    x = cols[None, :] / f
    y = -rows[:, None] / f
    d = cam.forward[None, None, :] + x[..., None] * cam.right[None, None, :] + y[..., None] * cam.up[None, None, :]
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


@pytest.mark.parametrize("pos,up,fov,w,h,n", [((0.0, -3.2, 0.6), (0, 0, 1), 40.0, 97, 64, 1),
                                             ((1.3, 0.4, -2.2), (0, 1, 0), 75.0, 40, 51, 3),
                                             ((0.0, 0.0, 5.0), (0, 1, 0), 10.0, 16, 16, 2)])
def test_rays_are_the_plain_expression_bit_for_bit(pos, up, fov, w, h, n):
    cam = PinholeCamera.look_at(pos, (0.1, -0.2, 0.05), up, fov, w, h)
    d = cam.rays(n)
    assert d.shape == (h * n, w * n, 3) and d.dtype == np.float64
    assert np.array_equal(d, plain_rays(cam, n))
    assert np.allclose(np.linalg.norm(d, axis=-1), 1.0, rtol=0, atol=1e-15)
    rows, cols = np.array([0, 5, h * n - 1]), np.arange(1, w * n, 7)
    assert np.array_equal(cam.rays(n, rows=rows, cols=cols), d[rows][:, cols])


@pytest.mark.parametrize("pos,up,fov,w,h,n", [((0.0, -3.2, 0.6), (0, 0, 1), 40.0, 97, 64, 1),
                                             ((1.3, 0.4, -2.2), (0, 1, 0), 75.0, 40, 51, 3)])
def test_the_ray_kernel_is_its_numpy_twin_bit_for_bit(pos, up, fov, w, h, n):
    """The render's rays (qjulia.rendering.kernels.camera_rays, numba, on the kernel threads)
    are PinholeCamera.rays' to the last bit, a window of them too."""
    from qjulia.rendering.kernels import camera_rays
    cam = PinholeCamera.look_at(pos, (0.1, -0.2, 0.05), up, fov, w, h)
    d = camera_rays(cam, n)
    assert d.shape == (h * n, w * n, 3) and d.dtype == np.float64
    assert np.array_equal(d, cam.rays(n))
    rows, cols = np.arange(3, h * n - 2), np.arange(1, w * n, 7)
    assert np.array_equal(camera_rays(cam, n, rows=rows, cols=cols), d[rows][:, cols])
