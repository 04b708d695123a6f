"""The shading kernel: a shaded image's samples lit, composited and put on the display in
one pass (numba, ``nogil``, rows handed to threads by :func:`qjulia.fractal.packets._run`).

Its numpy twin is the chain the numpy backend runs: :func:`qjulia.rendering.pipeline._shade`
(the backdrop, glow, albedo and palette, occlusion, Blinn-Phong, reflection, rim light and
fog of :mod:`qjulia.rendering.shade`), then :func:`~qjulia.rendering.shade.composite` and
:func:`~qjulia.rendering.shade.to_display`. The kernel does the same operations in the same
order, per sample; results agree to rounding (numpy's vector cos, exp and pow differ from
libm's by an ulp or so; the box filter sums the n x n samples in another order):
``tests/rendering/test_shade_kernel.py``.

Everything that varies by scene, material or option is a value in the arguments (the
look vector Q, the lights, the mode numbers), never a compile-time constant, so one cached
build serves every scene. The inputs that cost DE evaluations (shadow visibility, DE
ambient occlusion) come from the packet kernels, computed before.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..fractal import packets

__all__ = ["look_vector", "shade_display", "ensure_compiled", "NQ"]

# the look vector Q (float64): colours (RGB triples) and numbers
_UP, _BG0, _BG1, _GLOWC, _BASE, _SKY = 0, 3, 6, 9, 12, 15   # camera up, backdrop bottom/top, glow colour, ...
_PAL = 18            # 12 values: the cosine palette's a, b, c, d (RGB each)
_GLOW = 30           # glow strength (0: none)
_GLOWTOP = 31        # glow normalisation (the 99th percentile of the missed rays' steps)
_TRANSP = 32         # 1: the backdrop is alpha
_PALMODE = 33        # albedo: 0 base colour, 1 orbit trap palette, 2 iteration palette
_PALMIX = 34
_ESCR = 35           # the escape radius (trap palette and ao "trap")
_MAXIT = 36          # max iterations (the iteration palette)
_AMB, _DIFF, _SPEC, _SHINE, _METAL, _REFL, _RIM = 37, 38, 39, 40, 41, 42, 43   # _DIFF: diffuse * (1 - metal)
_FOG, _FOGS, _FOGT0 = 44, 45, 46    # fog density (0: none), scale (slice radius), nearest distance
_GAMMA = 47
_AOMODE = 48         # 0 none, 1 "steps", 2 "trap", 3 the occlusion array (ao "de")
_AOS, _AOLO, _AOHI = 49, 50, 51     # min(strength, 1); the step bounds of ao "steps"
_VIS = 52            # 1: per-light visibility arrays given (shadows), 0: every light visible
NQ = 53

#: ao modes and albedo modes, as Q holds them
AO_MODES = {"none": 0, "steps": 1, "trap": 2, "de": 3}
PALETTE_MODES = {"none": 0, "trap": 1, "iterations": 2}


def look_vector(rs, look, cam_up, *, escape_radius: float, max_iterations: float, R: float, stats,
                occlusion_given: bool, visibility_given: bool) -> np.ndarray:
    """Q (NQ,) float64 for :func:`shade_display`: render settings rs, material look, camera
    up (3,), the scene's escape radius and max iterations, the slice radius R (fog scale), the
    whole image's ImageStats, and which per-hit arrays are given."""
    Q = np.zeros(NQ)
    Q[_UP:_UP + 3] = np.asarray(cam_up, np.float64)
    Q[_BG0:_BG0 + 3] = look.background
    Q[_BG1:_BG1 + 3] = look.background_top
    Q[_GLOWC:_GLOWC + 3] = look.glow_color
    Q[_BASE:_BASE + 3] = look.base_color
    Q[_SKY:_SKY + 3] = look.sky
    Q[_PAL:_PAL + 12] = np.asarray(look.palette, np.float64).reshape(12)
    Q[_GLOW] = rs.glow
    Q[_GLOWTOP] = stats.glow_top if stats.glow_top is not None else 1.0
    Q[_TRANSP] = 1.0 if rs.transparent else 0.0
    Q[_PALMODE] = PALETTE_MODES[rs.palette]
    Q[_PALMIX] = look.palette_mix
    Q[_ESCR] = escape_radius
    Q[_MAXIT] = max_iterations
    m = look.metal
    Q[_AMB], Q[_DIFF], Q[_SPEC], Q[_SHINE] = look.ambient, look.diffuse * (1.0 - m), look.specular, look.shininess
    Q[_METAL], Q[_REFL], Q[_RIM] = m, look.reflect, look.rim
    Q[_FOG], Q[_FOGS] = rs.fog, R
    Q[_FOGT0] = stats.fog_t0 if stats.fog_t0 is not None else 0.0
    Q[_GAMMA] = rs.gamma
    ao = AO_MODES[rs.ao]
    if ao == 1 and rs.ao_strength <= 0:   # shade.ambient_occlusion: all ones
        ao = 0
    if ao == 3 and not occlusion_given:   # no hit in this image (a tile): nothing reads it
        ao = 0
    Q[_AOMODE] = ao
    Q[_AOS] = min(rs.ao_strength, 1.0)
    if ao == 1:
        Q[_AOLO], Q[_AOHI] = stats.ao_bounds
    Q[_VIS] = 1.0 if visibility_given else 0.0
    return Q


# fdlibm's e_exp.c, without its branches (the arguments here are <= 0)
_INVLN2 = 1.44269504088896338700e+00
_P1, _P2, _P3 = 1.66666666666666019037e-01, -2.77777777770155933842e-03, 6.61375632143793436117e-05
_P4, _P5 = -1.65339022054652515390e-06, 4.13813679705723846039e-08


@njit(inline="always", **packets._OPTS_STRICT)
def _powf(x, y):
    """x ** y for finite x >= 0 and y >= 0, branch-free (a loop of them vectorises; libm's pow
    is a call per value): exp(y log x) with the polynomial log of the packet kernels
    (:func:`qjulia.fractal.packets.plog`) and fdlibm's exp, within a few ulps of y log x; 1 for
    x = 1 or y = 0 and 0 for x = 0 < y exactly, a result under 2^-1022 as 0, over 2^1023 as inf."""
    v = y * packets.plog(x if x > 0.0 else 1.0)
    yc = min(max(v, -708.0), 709.0)
    kf = math.floor(yc * _INVLN2 + 0.5)
    hi = yc - kf * packets._LN2_HI
    lo = kf * packets._LN2_LO
    r = hi - lo
    t = r * r
    c = r - t * (_P1 + t * (_P2 + t * (_P3 + t * (_P4 + t * _P5))))
    e = 1.0 - ((lo - (r * c) / (2.0 - c)) - hi)
    p = e * packets._i2f((np.int64(kf) + 1023) << 52)
    p = p if (x > 0.0) & (v >= -708.0) else 0.0
    p = p if v <= 709.0 else math.inf
    return 1.0 if y == 0.0 else p


@njit(inline="always", **packets._OPTS_STRICT)
def _display(x, ig):
    """shade.to_display of one value, branch-free: NaN to 0, +inf to 1, clamp to [0, 1], then
    x^ig (ig = 1 / gamma > 0) by :func:`_powf`; 0 and 1 exactly."""
    x = 0.0 if x != x else x
    return _powf(min(max(x, 0.0), 1.0), ig)


# fdlibm's k_sin.c, k_cos.c and the medium case of e_rem_pio2.c, without their branches (for
# the palette's arguments, |x| < 2^19)
_S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
_S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
_C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
_C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11
_INVPIO2, _PIO2_1, _PIO2_1T = 6.36619772367581382433e-01, 1.57079632673412561417e+00, 6.07710050650619224932e-11


@njit(inline="always", **packets._OPTS_STRICT)
def _cos(x):
    """cos(x) for |x| < 2^19, branch-free (a loop of them vectorises; libm's cos is a call):
    x reduced by pi/2 (n, and y0 + y1 = x - n pi/2), then fdlibm's sine or cosine kernel
    by n mod 4; within about an ulp of libm's."""
    fn = math.floor(x * _INVPIO2 + 0.5)
    r = x - fn * _PIO2_1
    w = fn * _PIO2_1T
    y0 = r - w
    y1 = (r - y0) - w
    z = y0 * y0
    # cosine kernel
    rc = z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
    hz = 0.5 * z
    wc = 1.0 - hz
    kc = wc + (((1.0 - wc) - hz) + (z * rc - y0 * y1))
    # sine kernel
    v = z * y0
    rs = _S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))
    ks = y0 - ((z * (0.5 * y1 - v * rs) - y1) - v * _S1)
    q = int(fn) & 3
    c = kc if (q & 1) == 0 else ks
    return c if (q == 0) | (q == 3) else -c


@njit(inline="always", **packets._OPTS_STRICT)
def _ramp(pa, pb, pc, pd, x):
    """A channel (a, b, c, d) of the cosine palette at x (clamped): (a + b cos(2 pi (c x + d)))^2.2."""
    x = 0.0 if x != x else x
    x = min(max(x, 0.0), 1.0)
    v = pa + pb * _cos(2.0 * math.pi * (pc * x + pd))
    return _powf(max(v, 0.0), 2.2)


@njit(nogil=True, **packets._OPTS_STRICT)
def _shade_rows(tk, ntasks, Q, lights, hit, t, steps, trap, escape, normal, dirs, hidx, vis, occ, n, out):
    """Rows tk, tk + ntasks, ... of the display image out (H, W, C).

    Each row of samples is shaded in passes over the row (backdrop, albedo, occlusion, one
    per light, reflection, rim, fog, composite), each a loop without calls or per-sample
    branches, so that it vectorises (every sample is shaded; the misses' results are
    dropped by the composite): the per-sample scalar code spent most of its time waiting on
    libm's cos and pow and on each other's divisions."""
    H = out.shape[0]
    Wd = out.shape[1]
    Ws = Wd * n
    transp = Q[_TRANSP] != 0.0
    glow = Q[_GLOW]
    gtop = Q[_GLOWTOP]
    ig = 1.0 / Q[_GAMMA]
    nn = float(n * n)
    pm = Q[_PALMODE]
    am = Q[_AOMODE]
    escr = Q[_ESCR]
    m = Q[_METAL]
    amb = Q[_AMB]
    diffuse = Q[_DIFF]
    specular = Q[_SPEC]
    shine = Q[_SHINE]
    refl = Q[_REFL]
    rim = Q[_RIM]
    fogd = Q[_FOG]
    ux = Q[_UP]
    uy = Q[_UP + 1]
    uz = Q[_UP + 2]
    nl = lights.shape[0]
    visg = Q[_VIS] != 0.0
    g00, g01, g02, g10, g11, g12 = Q[_BG0], Q[_BG0 + 1], Q[_BG0 + 2], Q[_BG1], Q[_BG1 + 1], Q[_BG1 + 2]
    aos = Q[_AOS]
    w0, w1, w2 = Q[_GLOWC], Q[_GLOWC + 1], Q[_GLOWC + 2]
    bg0 = (g00, g01, g02)
    bg1 = (g10, g11, g12)
    sky = (Q[_SKY], Q[_SKY + 1], Q[_SKY + 2])
    b = np.empty((3, Ws))      # backdrop
    alb = np.empty((3, Ws))    # albedo
    col = np.empty((3, Ws))    # lit colour
    ao = np.empty(Ws)
    fog = np.empty(Ws)
    vr = np.empty(Ws)          # a light's visibility
    ndv = np.empty(Ws)
    acc = np.empty((4, Wd))
    for y in range(tk, H, ntasks):
        for k in range(4):
            for x in range(Wd):
                acc[k, x] = 0.0
        for i in range(n):
            r = y * n + i
            d = dirs[r]
            nr = normal[r]
            hr = hit[r]
            for c in range(Ws):   # the backdrop (shade.background)
                e = 0.5 * (1.0 + (d[c, 0] * ux + d[c, 1] * uy + d[c, 2] * uz))
                e = min(max(e, 0.0), 1.0)
                b[0, c] = (1.0 - e) * g00 + e * g10
                b[1, c] = (1.0 - e) * g01 + e * g11
                b[2, c] = (1.0 - e) * g02 + e * g12
            # albedo
            if pm == 1.0:
                mix = Q[_PALMIX]
                tr = trap[r]
                for k in range(3):
                    pa, pb, pc, pd, base = Q[_PAL + k], Q[_PAL + 3 + k], Q[_PAL + 6 + k], Q[_PAL + 9 + k], Q[_BASE + k]
                    ak = alb[k]
                    for c in range(Ws):
                        x = math.sqrt(tr[c] / max(escr, 1e-9))
                        ak[c] = (1.0 - mix) * base + mix * _ramp(pa, pb, pc, pd, x)
            elif pm == 2.0:
                es = escape[r]
                mi = max(float(int(Q[_MAXIT])), 1.0)
                for k in range(3):
                    pa, pb, pc, pd = Q[_PAL + k], Q[_PAL + 3 + k], Q[_PAL + 6 + k], Q[_PAL + 9 + k]
                    ak = alb[k]
                    for c in range(Ws):
                        ak[c] = _ramp(pa, pb, pc, pd, es[c] / mi)
            else:
                for k in range(3):
                    for c in range(Ws):
                        alb[k, c] = Q[_BASE + k]
            # occlusion
            if am == 1.0:
                lo = Q[_AOLO]
                span = max(Q[_AOHI] - lo, 1.0)
                st = steps[r]
                for c in range(Ws):
                    x = (st[c] - lo) / span
                    ao[c] = 1.0 - aos * min(max(x, 0.0), 1.0)
            elif am == 2.0:
                tr = trap[r]
                for c in range(Ws):
                    ao[c] = 1.0 - Q[_AOS] * (1.0 - min(max(tr[c] / escr, 0.0), 1.0))
            elif am == 3.0:
                for c in range(Ws):
                    ao[c] = occ[hidx[r, c]] if hr[c] else 1.0
            else:
                for c in range(Ws):
                    ao[c] = 1.0
            for k in range(3):
                for c in range(Ws):
                    col[k, c] = alb[k, c] * amb * ao[c]
            for li in range(nl):
                lx = lights[li, 0]
                ly = lights[li, 1]
                lz = lights[li, 2]
                if visg:
                    for c in range(Ws):
                        vr[c] = vis[li, hidx[r, c]] if hr[c] else 1.0
                else:
                    for c in range(Ws):
                        vr[c] = 1.0
                l0 = lights[li, 3]
                l1 = lights[li, 4]
                l2 = lights[li, 5]
                a0, a1, a2, c0, c1, c2 = alb[0], alb[1], alb[2], col[0], col[1], col[2]
                for c in range(Ws):   # shade.blinn_phong, one light
                    nx = nr[c, 0]
                    ny = nr[c, 1]
                    nz = nr[c, 2]
                    vx = -d[c, 0]
                    vy = -d[c, 1]
                    vz = -d[c, 2]
                    ndl = nx * lx + ny * ly + nz * lz
                    diff = max(ndl, 0.0)
                    hx = vx + lx
                    hy = vy + ly
                    hz = vz + lz
                    hn = max(math.sqrt(hx * hx + hy * hy + hz * hz), 1e-12)
                    hx /= hn
                    hy /= hn
                    hz /= hn
                    ndh = max(nx * hx + ny * hy + nz * hz, 0.0)
                    spec = _powf(ndh, shine) if ndl > 0 else 0.0
                    v = vr[c]
                    c0[c] += v * l0 * (a0[c] * diffuse * diff + specular * ((1.0 - m) + m * a0[c]) * spec)
                    c1[c] += v * l1 * (a1[c] * diffuse * diff + specular * ((1.0 - m) + m * a1[c]) * spec)
                    c2[c] += v * l2 * (a2[c] * diffuse * diff + specular * ((1.0 - m) + m * a2[c]) * spec)
            if refl > 0 or rim > 0:
                for c in range(Ws):
                    ndv[c] = -(nr[c, 0] * d[c, 0] + nr[c, 1] * d[c, 1] + nr[c, 2] * d[c, 2])
            if refl > 0:   # shade.reflection: the backdrop seen in the mirror direction
                for c in range(Ws):
                    t2 = 2.0 * ndv[c]
                    rx = t2 * nr[c, 0] + d[c, 0]
                    ry = t2 * nr[c, 1] + d[c, 1]
                    rz = t2 * nr[c, 2] + d[c, 2]
                    ru = rx * ux + ry * uy + rz * uz
                    e = min(max(ru, -1.0), 1.0)
                    e2 = min(max(e, 0.0), 1.0) ** 2
                    g = 0.5 * (1.0 + ru)
                    g = min(max(g, 0.0), 1.0)
                    for k in range(3):
                        gk = (1.0 - g) * bg0[k] + g * bg1[k]
                        col[k, c] += refl * ((1.0 - m) + m * alb[k, c]) * (gk + e2 * (sky[k] - gk)) * ao[c]
            if rim > 0:    # shade.rim_light
                for c in range(Ws):
                    w = rim * (1.0 - min(max(ndv[c], 0.0), 1.0)) ** 3
                    for k in range(3):
                        col[k, c] += w * bg1[k] * ao[c]
            if fogd > 0:
                tt = t[r]
                for c in range(Ws):
                    fog[c] = 1.0 - math.exp(-fogd * max(tt[c] - Q[_FOGT0], 0.0) / Q[_FOGS]) if hr[c] else 0.0
            else:
                for c in range(Ws):
                    fog[c] = 0.0
            st = steps[r]
            for x in range(Wd):   # composite: the lit surface or the backdrop and glow
                for j in range(n):
                    c = x * n + j
                    halo = 0.0
                    if glow > 0:   # shade.glow (a ray never marched has steps 0: no halo)
                        g = min(max(st[c] / gtop, 0.0), 1.0)
                        halo = glow * (g * g)
                    f = fog[c]
                    if transp:
                        h = hr[c]
                        s0 = col[0, c] if h else w0
                        s1 = col[1, c] if h else w1
                        s2 = col[2, c] if h else w2
                        a = (1.0 - f) if h else min(max(halo, 0.0), 1.0)
                    else:
                        h = hr[c]
                        s0 = ((1.0 - f) * col[0, c] + f * b[0, c]) if h else b[0, c] + halo * w0
                        s1 = ((1.0 - f) * col[1, c] + f * b[1, c]) if h else b[1, c] + halo * w1
                        s2 = ((1.0 - f) * col[2, c] + f * b[2, c]) if h else b[2, c] + halo * w2
                        a = 1.0
                    acc[0, x] += s0 * a
                    acc[1, x] += s1 * a
                    acc[2, x] += s2 * a
                    acc[3, x] += a
        for x in range(Wd):
            ad = acc[3, x] / nn
            if ad > 0:
                dd = max(ad, 1e-300)
                v0 = (acc[0, x] / nn) / dd
                v1 = (acc[1, x] / nn) / dd
                v2 = (acc[2, x] / nn) / dd
            else:
                v0 = 0.0
                v1 = 0.0
                v2 = 0.0
            out[y, x, 0] = v0
            out[y, x, 1] = v1
            out[y, x, 2] = v2
            if transp:
                out[y, x, 3] = ad
        # the row to the display (gamma), in a loop of its own that vectorises
        if transp:
            for x in range(Wd):
                for k in range(3):
                    out[y, x, k] = _display(out[y, x, k], ig)
        else:
            row = out[y].reshape(Wd * 3)
            for i in range(Wd * 3):
                row[i] = _display(row[i], ig)


def _prime() -> None:
    """One 1 x 1 image of no hits, argument types as in production (numba loads or compiles)."""
    Q = np.zeros(NQ)
    Q[_GAMMA] = 1.0
    _shade_rows(0, 1, Q, np.zeros((1, 6)), np.zeros((1, 1), np.bool_), np.zeros((1, 1)), np.zeros((1, 1), np.int32),
                np.zeros((1, 1)), np.zeros((1, 1), np.int32), np.zeros((1, 1, 3)), np.ones((1, 1, 3)),
                np.zeros((1, 1), np.int64), np.ones((1, 1)), np.ones(1), 1, np.zeros((1, 1, 3)))


packets.register_kernel("shade", _prime)


def ensure_compiled() -> float:
    """Load (or compile, the first run) the shading kernel; see packets.ensure_compiled."""
    return packets.ensure_compiled(("shade",))


def shade_display(Q: np.ndarray, lights: np.ndarray, hits, dirs: np.ndarray, vis: np.ndarray | None,
                  occ: np.ndarray | None, ssaa: int, channels: int) -> np.ndarray:
    """The display image (H, W, channels) float64 in [0, 1] of a shaded render: its samples
    (hits: Hits of shape (H*ssaa, W*ssaa); dirs (H*ssaa, W*ssaa, 3) their unit rays) lit,
    fogged, composited over the backdrop (or over alpha, channels 4: straight alpha in the 4th
    channel), box-filtered to pixels and gamma-encoded.

    Q: :func:`look_vector`; lights (L, 6) float64: unit direction towards the light and colour;
    vis (L, M) float64: each light's visibility at the M hits in row-major order (None: all
    visible); occ (M,) float64: the occlusion factor of ao "de" (None otherwise)."""
    ensure_compiled()
    hit = np.ascontiguousarray(hits.hit, np.bool_)
    hn, wn = hit.shape
    n = int(ssaa)
    out = np.empty((hn // n, wn // n, channels))
    hidx = np.cumsum(hit.reshape(-1), dtype=np.int64).reshape(hit.shape) - 1
    vis_a = np.ones((1, 1)) if vis is None else np.ascontiguousarray(vis, np.float64).reshape(len(lights), -1)
    occ_a = np.ones(1) if occ is None else np.ascontiguousarray(occ, np.float64)
    args = (Q, np.ascontiguousarray(lights, np.float64).reshape(-1, 6), hit,
            np.ascontiguousarray(hits.t, np.float64), np.ascontiguousarray(hits.steps, np.int32),
            np.ascontiguousarray(hits.trap, np.float64), np.ascontiguousarray(hits.escape, np.int32),
            np.ascontiguousarray(hits.normal, np.float64), np.ascontiguousarray(dirs, np.float64), hidx, vis_a, occ_a,
            n, out)
    if out.shape[0]:
        nt = max(1, min(out.shape[0], 4 * packets.get_num_threads()))
        packets._run(_shade_rows, nt, nt, *args)
    return out
