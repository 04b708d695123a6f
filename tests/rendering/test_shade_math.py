"""The shading kernel's branch-free exp, pow and cos (qjulia.rendering.kernels: _pexp,
_ppow, _pcos) against libm's (Python's math module) over their whole stated domains, on
10^6 points each: the error bounds their docstrings state."""
import math

import numpy as np
from numba import njit

from qjulia.rendering import kernels as K

N = 1_000_000


@njit(cache=False)
def _apply(x, y, out, which):
    for i in range(x.size):
        if which == 0:
            out[i] = K._pexp(x[i])
        elif which == 1:
            out[i] = K._ppow(x[i], y[i])
        else:
            out[i] = K._pcos(x[i])


def _run(which, x, y=None):
    out = np.empty(x.size)
    _apply(x, x if y is None else y, out, which)
    return out


def _ulps(got, ref):
    """|got - ref| in units of the last place of ref."""
    return np.abs(got - ref) / np.spacing(np.abs(ref))


def test_polynomial_exp_pow_cos_against_libm():
    rng = np.random.default_rng(21)
    # exp on [-708, 709] (normal results), and below: 0
    y = rng.uniform(-708.0, 709.0, N)
    ref = np.array([math.exp(v) for v in y])
    assert _ulps(_run(0, y), ref).max() <= 1.0
    assert np.all(_run(0, np.array([-708.5, -745.0, -1e300, -np.inf])) == 0.0)
    # pow: x in (0, 2] (log-uniform down to 1e-300), y in [0, 200]
    x = np.concatenate([rng.uniform(0.0, 2.0, N // 2), 10.0 ** rng.uniform(-300.0, 0.3, N // 2)])
    x[x == 0.0] = 0.5
    e = np.concatenate([rng.uniform(0.0, 200.0, N // 2), rng.uniform(0.0, 3.0, N // 2)])
    ylx = np.abs(e * np.log(x))
    keep = e * np.log(x) > -700.0   # results above 2^-1010
    x, e, ylx = x[keep], e[keep], ylx[keep]
    ref = np.array([math.pow(a, b) for a, b in zip(x, e)])
    got = _run(1, x, e)
    rel = np.abs(got - ref) / ref
    small = ylx <= 1.0
    assert small.sum() > 10 ** 4
    assert _ulps(got, ref)[small].max() <= 2.0
    assert np.all(rel <= 1.25 * 2.0 ** -52 * (1.0 + ylx))
    # pow's special cases: x^0 = 1, 0^y = 0, NaN^y = NaN (y > 0), 1^y = 1, x^2.2 at 0
    sx = np.array([0.0, 0.0, np.nan, np.nan, 1.0, 0.0, 0.3])
    sy = np.array([0.0, 2.2, 0.0, 40.0, 123.0, 1e-300, 1.0])
    got = _run(1, sx, sy)
    assert got[0] == 1.0 and got[1] == 0.0 and got[2] == 1.0 and np.isnan(got[3]) and got[4] == 1.0
    assert got[5] == 0.0 and abs(got[6] - 0.3) <= np.spacing(0.3)
    # cos on [-2^20, 2^20], on the palette's few radians, and next to multiples of pi/2
    k = rng.integers(-(2 ** 20) // 2, 2 ** 20 // 2, N // 10).astype(np.float64)
    a = np.concatenate([rng.uniform(-2.0 ** 20, 2.0 ** 20, N), rng.uniform(-8 * math.pi, 8 * math.pi, N),
                        k * (math.pi / 2) + rng.uniform(-1e-6, 1e-6, k.size)])
    a = a[np.abs(a) <= 2.0 ** 20]
    ref = np.array([math.cos(v) for v in a])
    assert _ulps(_run(2, a), ref).max() <= 1.0
