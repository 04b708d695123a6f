"""The shading kernel: a shaded image's samples lit, composited and put on the display in
one pass (numba, ``nogil``, rows handed to threads by :func:`qjulia.fractal.packets._run`).
Per sample row, the transcendental parts of its hits' shading (the palette's cos and
pow(x, 2.2), the specular pow(n . h, shininess), the fog's exp) are computed first, in
loops that vectorise (:func:`_surface_powers`: branch-free polynomial _pcos and _pexp within
1 ulp of libm's, _ppow within about (1 + |y ln x|) ulp: ``tests/rendering/test_shade_math.py``); then the scalar
composite reads them, sample by sample.

Its numpy twin is the chain the numpy backend runs: :func:`qjulia.rendering.pipeline._shade`
(the backdrop, glow, albedo and palette, occlusion, Blinn-Phong, reflection, rim light and
fog of :mod:`qjulia.rendering.shade`), then :func:`~qjulia.rendering.shade.composite` and
:func:`~qjulia.rendering.shade.to_display`. The kernel does the same operations in the same
order, per sample; results agree to rounding (numpy's vector cos, exp and pow and the
kernel's polynomial ones differ by an ulp or so, pow by up to (1 + |y ln x|) ulp; the box filter sums the n x n samples in
another order):
``tests/rendering/test_shade_kernel.py``.

Everything that varies by scene, material or option is a value in the arguments (the
look vector Q, the lights, the mode numbers), never a compile-time constant, so one cached
build serves every scene. The inputs that cost DE evaluations (shadow visibility, DE
ambient occlusion) come from the packet kernels, computed before.

The render's camera rays come from here too (:func:`camera_rays`, loaded with the shading
kernel): :meth:`qjulia.march.camera.PinholeCamera.rays`' values bit for bit (its numpy twin;
``tests/march/test_camera.py``), on the kernel threads and without its full-size temporaries.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..fractal import packets

__all__ = ["look_vector", "shade_display", "camera_rays", "ensure_compiled", "NQ"]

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

#: pixel columns whose samples' transcendental parts the shading computes in one pass (its
#: scratch: ((4 + L) n + 12 + L) n SHADE_BLOCK float64 per task for L lights at ssaa n,
#: 3.6 MB at ssaa 16 with 2 lights)
SHADE_BLOCK = 256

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


@njit(**packets._OPTS_STRICT)
def _background(Q, dx, dy, dz):
    """The backdrop gradient (shade.background) along (dx, dy, dz), RGB."""
    e = 0.5 * (1.0 + (dx * Q[_UP] + dy * Q[_UP + 1] + dz * Q[_UP + 2]))
    e = min(max(e, 0.0), 1.0)
    return (1.0 - e) * Q[_BG0] + e * Q[_BG1], (1.0 - e) * Q[_BG0 + 1] + e * Q[_BG1 + 1], \
        (1.0 - e) * Q[_BG0 + 2] + e * Q[_BG1 + 2]


@njit(**packets._OPTS_STRICT)
def _hit_colour(Q, lights, vis, occ, h, steps, trap, pw, i, k, nx, ny, nz, dx, dy, dz, col):
    """The lit colour (linear RGB) of hit number h into col (3,) (pipeline._shade's surface),
    the k-th hit of the pixel row's sample row i: its palette colour pw[0:3, i, k] and each
    light's specular power pw[3 + l, i, k] from :func:`_surface_powers`."""
    vx = -dx
    vy = -dy
    vz = -dz
    # albedo
    pm = Q[_PALMODE]
    alb0 = Q[_BASE]
    alb1 = Q[_BASE + 1]
    alb2 = Q[_BASE + 2]
    if pm == 1.0:
        mix = Q[_PALMIX]
        alb0 = (1.0 - mix) * alb0 + mix * pw[0, i, k]
        alb1 = (1.0 - mix) * alb1 + mix * pw[1, i, k]
        alb2 = (1.0 - mix) * alb2 + mix * pw[2, i, k]
    elif pm == 2.0:
        alb0 = pw[0, i, k]
        alb1 = pw[1, i, k]
        alb2 = pw[2, i, k]
    # occlusion
    am = Q[_AOMODE]
    ao = 1.0
    if am == 1.0:
        lo = Q[_AOLO]
        x = (steps - lo) / max(Q[_AOHI] - lo, 1.0)
        ao = 1.0 - Q[_AOS] * min(max(x, 0.0), 1.0)
    elif am == 2.0:
        ao = 1.0 - Q[_AOS] * (1.0 - min(max(trap / Q[_ESCR], 0.0), 1.0))
    elif am == 3.0:
        ao = occ[h]
    m = Q[_METAL]
    sc0 = (1.0 - m) + m * alb0
    sc1 = (1.0 - m) + m * alb1
    sc2 = (1.0 - m) + m * alb2
    amb = Q[_AMB]
    c0 = alb0 * amb * ao
    c1 = alb1 * amb * ao
    c2 = alb2 * amb * ao
    diffuse = Q[_DIFF]
    specular = Q[_SPEC]
    for li in range(lights.shape[0]):
        diff = max(nx * lights[li, 0] + ny * lights[li, 1] + nz * lights[li, 2], 0.0)
        sp = pw[3 + li, i, k]
        v = vis[li, h] if Q[_VIS] != 0.0 else 1.0
        c0 += v * lights[li, 3] * (alb0 * diffuse * diff + specular * sc0 * sp)
        c1 += v * lights[li, 4] * (alb1 * diffuse * diff + specular * sc1 * sp)
        c2 += v * lights[li, 5] * (alb2 * diffuse * diff + specular * sc2 * sp)
    ndv = nx * vx + ny * vy + nz * vz
    refl = Q[_REFL]
    if refl > 0:   # shade.reflection: the backdrop seen in the mirror direction
        t2 = 2.0 * ndv
        rx = t2 * nx - vx
        ry = t2 * ny - vy
        rz = t2 * nz - vz
        ru = rx * Q[_UP] + ry * Q[_UP + 1] + rz * Q[_UP + 2]
        e = min(max(ru, -1.0), 1.0)
        e2 = min(max(e, 0.0), 1.0) ** 2
        g0, g1, g2 = _background(Q, rx, ry, rz)
        c0 += refl * sc0 * (g0 + e2 * (Q[_SKY] - g0)) * ao
        c1 += refl * sc1 * (g1 + e2 * (Q[_SKY + 1] - g1)) * ao
        c2 += refl * sc2 * (g2 + e2 * (Q[_SKY + 2] - g2)) * ao
    rim = Q[_RIM]
    if rim > 0:    # shade.rim_light
        w = rim * (1.0 - min(max(ndv, 0.0), 1.0)) ** 3
        c0 += w * Q[_BG1] * ao
        c1 += w * Q[_BG1 + 1] * ao
        c2 += w * Q[_BG1 + 2] * ao
    col[0] = c0
    col[1] = c1
    col[2] = c2


@njit(**packets._OPTS_STRICT)
def _surface_powers(Q, lights, hit, t, trap, escape, normal, dirs, i, sc, bs, pw, fog):
    """The transcendental parts of the shading of one sample row's hits, in loops that
    vectorise, for the pixel row's sample row i: pw[0:3, i, k] (pw (3 + L, n, W)) the palette
    colour of its k-th hit (shade.palette of the trap or the iteration count:
    (a + b cos(2 pi (c x + d)))^2.2, by :func:`_pcos` and :func:`_ppow`), pw[3 + l, i, k]
    light l's Blinn-Phong specular power (n . h to the shininess where n . l > 0, else 0) and
    fog[i, k] (n, W) the fog share (1 - exp(-density max(t - t0, 0) / scale)). hit, t, trap,
    escape (W,), normal and dirs (W, 3): the row's samples; sc (9, W) and bs (3 + L, W)
    float64: scratch (the hits' values packed, one contiguous row per value; the powers'
    bases). Only what the look uses is written."""
    W = t.shape[0]
    L = lights.shape[0]
    nxa, nya, nza, dxa, dya, dza = sc[0], sc[1], sc[2], sc[3], sc[4], sc[5]   # the packed normals and rays
    xs, es, ta = sc[6], sc[7], sc[8]   # trap (then the palette's x), escape count, distance
    m = 0
    for c in range(W):   # pack the hits
        if hit[c]:
            nxa[m] = normal[c, 0]
            nya[m] = normal[c, 1]
            nza[m] = normal[c, 2]
            dxa[m] = dirs[c, 0]
            dya[m] = dirs[c, 1]
            dza[m] = dirs[c, 2]
            xs[m] = trap[c]
            es[m] = escape[c]
            ta[m] = t[c]
            m += 1
    pm = Q[_PALMODE]
    if pm != 0.0:   # the palette's x: sqrt(trap / escape radius) or escape count / max iterations
        mi = max(float(int(Q[_MAXIT])), 1.0)
        if pm == 1.0:
            es = xs
            mi = max(Q[_ESCR], 1e-9)
        for k in range(m):
            x = es[k] / mi
            x = math.sqrt(x) if pm == 1.0 else x
            x = 0.0 if x != x else x
            xs[k] = min(max(x, 0.0), 1.0)
        for ch in range(3):
            a = Q[_PAL + ch]
            b = Q[_PAL + 3 + ch]
            cc = Q[_PAL + 6 + ch]
            d = Q[_PAL + 9 + ch]
            base = bs[ch]
            for k in range(m):
                v = a + b * _pcos(2.0 * math.pi * (cc * xs[k] + d))
                base[k] = max(v, 0.0)
    for li in range(L):   # the half vectors' n . h
        lx = lights[li, 0]
        ly = lights[li, 1]
        lz = lights[li, 2]
        base = bs[3 + li]
        for k in range(m):
            nx = nxa[k]
            ny = nya[k]
            nz = nza[k]
            ndl = nx * lx + ny * ly + nz * lz
            hx = lx - dxa[k]
            hy = ly - dya[k]
            hz = lz - dza[k]
            hn = max(math.sqrt(hx * hx + hy * hy + hz * hz), 1e-12)
            hx /= hn
            hy /= hn
            hz /= hn
            ndh = min(max(nx * hx + ny * hy + nz * hz, 0.0), 1.0)
            base[k] = ndh if ndl > 0 else -1.0   # -1: no specular light (the face turns away)
    shine = Q[_SHINE]
    for sg in range(0 if pm != 0.0 else 3, 3 + L):   # every power in one loop (a base < 0, or NaN: 0)
        ex = 2.2 if sg < 3 else shine
        base = bs[sg]
        out = pw[sg, i]
        for k in range(m):
            b = base[k]
            v = _ppow(b, ex)
            out[k] = 0.0 if b < 0.0 else v   # NaN stays NaN (the twin's)
    if Q[_FOG] > 0:
        f = Q[_FOG]
        t0 = Q[_FOGT0]
        fs = Q[_FOGS]
        out = fog[i]
        for k in range(m):
            y = -f * max(ta[k] - t0, 0.0) / fs
            e = _pexp(y)
            out[k] = 1.0 - (e if y == y else y)


# ---------------------------------------------------------------------------
# branch-free transcendental functions (a loop of them vectorises; libm's are a call per value)

# fdlibm's e_exp.c, without its branches
_INVLN2 = 1.44269504088896338700e+00
_P1, _P2, _P3 = 1.66666666666666019037e-01, -2.77777777770155933842e-03, 6.61375632143793436117e-05
_P4, _P5 = -1.65339022054652515390e-06, 4.13813679705723846039e-08


@njit(inline="always", **packets._OPTS_STRICT)
def _pexp(y):
    """exp(y) for a float64 y <= 709 (fdlibm's e_exp.c without its branches): within 1 ulp of
    math.exp where the result is a normal number (y >= -708); 0.0 for y < -708 (results under
    2^-1021) and for y = -inf. NaN gives a meaningless value: callers select it away.
    Measured against math.exp on 10^6 points of [-708, 709]: at most 1.0 ulp
    (tests/rendering/test_shade_math.py)."""
    yc = min(max(y, -708.0), 709.0)
    kf = np.floor(yc * _INVLN2 + 0.5)   # a float (math.floor is an int64: two scalarised conversions)
    hi = yc - kf * packets._LN2_HI
    lo = kf * packets._LN2_LO
    r = hi - lo
    t = r * r
    c = r - t * (_P1 + t * (_P2 + t * (_P3 + t * (_P4 + t * _P5))))
    e = 1.0 - ((lo - (r * c) / (2.0 - c)) - hi)
    v = e * packets._i2f((packets._small_f2i(kf) + 1023) << 52)   # np.int64(kf), vectorising on AVX2
    return v if y >= -708.0 else 0.0


@njit(inline="always", **packets._OPTS_STRICT)
def _ppow(x, y):
    """x^y (math.pow) for float64 x >= 0 (or NaN) and a finite y >= 0 with x^y <= 2^1020,
    branch-free: exp(y log x) with the packet kernels' polynomial log
    (:func:`qjulia.fractal.packets.plog`) and :func:`_pexp`. x^0 = 1 (0^0 and NaN^0 too),
    0^y = 0 for y > 0, NaN^y = NaN for y > 0, a result under 2^-1021 is 0. Its relative error
    against math.pow grows with |y log x| (the rounding of the product y log x): measured on
    10^6 points with x in (0, 2] (down to 1e-300) and y in [0, 200], at most
    1.08 (1 + |y log x|) 2^-52, and at most 2 ulp where |y log x| <= 1 (for the palette's
    x^2.2 on x in [0, 1.5]: 29 ulp near x = 1e-6, an absolute error under 1e-27)
    (tests/rendering/test_shade_math.py, which checks 1.25 (1 + |y log x|) 2^-52 and 2 ulp)."""
    lx = packets.plog(x if x > 0.0 else 1.0)
    v = _pexp(y * lx)
    v = v if x > 0.0 else 0.0
    v = v if x == x else x
    return v if y != 0.0 else 1.0


# fdlibm's k_sin.c / k_cos.c (musl's __sin, __cos) and the pi/2 splits of e_rem_pio2.c
_S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
_S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
_C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
_C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11
_INVPIO2 = 6.36619772367581382433e-01
_PIO2_1, _PIO2_2, _PIO2_2T = 1.57079632673412561417e+00, 6.07710050630396597660e-11, 2.02226624879595063154e-21


@njit(inline="always", **packets._OPTS_STRICT)
def _pcos(a):
    """cos(a) for a float64 |a| <= 2^20, branch-free: a - k pi/2 with pi/2 in three parts
    (fdlibm's e_rem_pio2.c, medium case, both rounds always), then fdlibm's sine or cosine
    polynomial on [-pi/4, pi/4] by k mod 4. Measured against math.cos on 10^6 points of
    [-2^20, 2^20], 10^6 of [-8 pi, 8 pi] and 10^5 within 1e-6 of multiples of pi/2: at most
    1.0 ulp of the result (tests/rendering/test_shade_math.py). Outside |a| <= 2^20 (or for inf, NaN) a meaningless value; the
    palette's arguments are 2 pi (c x + d) with x in [0, 1], a few radians."""
    kf = np.floor(a * _INVPIO2 + 0.5)   # a float (see _pexp)
    t = a - kf * _PIO2_1          # exact (k pi/2's first 33 bits)
    w = kf * _PIO2_2
    r = t - w
    w = kf * _PIO2_2T - ((t - r) - w)
    r = r - w
    z = r * r
    # cos(r) (musl's __cos without the tail)
    hz = 0.5 * z
    wc = 1.0 - hz
    rc = z * (_C1 + z * (_C2 + z * _C3)) + (z * z) * (z * z) * (_C4 + z * (_C5 + z * _C6))
    cr = wc + (((1.0 - wc) - hz) + z * rc)
    # sin(r) (musl's __sin without the tail)
    v = z * r
    rs = _S2 + z * (_S3 + z * _S4) + z * (z * z) * (_S5 + z * _S6)
    sr = r + v * (_S1 + z * rs)
    q = packets._small_f2i(kf) & 3   # np.int64(kf) & 3 (|kf| < 2^20 for |a| <= 2^20), vectorising on AVX2
    c = cr if (q & 1) == 0 else sr
    return c if ((q + 1) & 2) == 0 else -c


@njit(inline="always", **packets._OPTS_STRICT)
def _display(x, ig):
    """shade.to_display of one value, branch-free (a row of them vectorises): NaN to 0, +inf
    to 1, clamp to [0, 1], then x^ig (ig = 1 / gamma > 0) by :func:`_ppow` (libm's pow is a
    call per value, most of the shading's time); 0 and 1 exactly, a result under 2^-1021 as 0."""
    x = 0.0 if x != x else x
    return _ppow(min(max(x, 0.0), 1.0), ig)


@njit(nogil=True, **packets._OPTS_STRICT)
def _shade_rows(tk, ntasks, Q, lights, hit, t, steps, trap, escape, normal, dirs, row0, vis, occ, n, out):
    """Rows tk, tk + ntasks, ... of the display image out (H, W, C); row0 (H n,) int64: the
    hits before each sample row (row-major), so the hits are numbered as vis and occ are."""
    H = out.shape[0]
    Wd = out.shape[1]
    transp = Q[_TRANSP] != 0.0
    fogged_any = Q[_FOG] > 0
    fogged = fogged_any & (not transp)   # a hit's colour blends with the backdrop
    glow = Q[_GLOW]
    gtop = Q[_GLOWTOP]
    ig = 1.0 / Q[_GAMMA]
    nn = float(n * n)
    col = np.empty(3)
    hn = np.empty(n, np.int64)   # the next hit's number on each of the pixel row's n sample rows
    # the sample rows' transcendental parts (_surface_powers), a block of pixel columns at a
    # time: scratch of a few MB per task whatever the width and supersampling
    Wb = min(Wd, SHADE_BLOCK) * n
    pw = np.empty((3 + lights.shape[0], n, Wb))
    fogs = np.empty((n, Wb))
    sc = np.empty((9, Wb))
    bs = np.empty((3 + lights.shape[0], Wb))
    hb = np.empty(n, np.int64)   # hn at the block's first column
    alpha = np.empty(Wd)
    for y in range(tk, H, ntasks):
        for i in range(n):
            hn[i] = row0[y * n + i]
        for x in range(Wd):
            if x % SHADE_BLOCK == 0:
                c0 = x * n
                c1 = min(x + SHADE_BLOCK, Wd) * n
                for i in range(n):
                    r = y * n + i
                    hb[i] = hn[i]
                    _surface_powers(Q, lights, hit[r, c0:c1], t[r, c0:c1], trap[r, c0:c1], escape[r, c0:c1],
                                    normal[r, c0:c1], dirs[r, c0:c1], i, sc, bs, pw, fogs)
            p0 = 0.0
            p1 = 0.0
            p2 = 0.0
            pa = 0.0
            for i in range(n):
                r = y * n + i
                for j in range(n):
                    c = x * n + j
                    dx = dirs[r, c, 0]
                    dy = dirs[r, c, 1]
                    dz = dirs[r, c, 2]
                    if hit[r, c]:
                        k = hn[i] - hb[i]   # the hit's number in its sample row's block
                        _hit_colour(Q, lights, vis, occ, hn[i], steps[r, c], trap[r, c], pw, i, k,
                                    normal[r, c, 0], normal[r, c, 1], normal[r, c, 2], dx, dy, dz, col)
                        fog = fogs[i, k] if fogged_any else 0.0
                        hn[i] += 1
                        if transp:
                            s0 = col[0]
                            s1 = col[1]
                            s2 = col[2]
                            a = 1.0 - fog
                        elif not fogged:
                            s0 = col[0]
                            s1 = col[1]
                            s2 = col[2]
                            a = 1.0
                        else:
                            b0, b1, b2 = _background(Q, dx, dy, dz)
                            s0 = (1.0 - fog) * col[0] + fog * b0
                            s1 = (1.0 - fog) * col[1] + fog * b1
                            s2 = (1.0 - fog) * col[2] + fog * b2
                            a = 1.0
                    else:
                        b0, b1, b2 = _background(Q, dx, dy, dz)
                        halo = 0.0
                        if glow > 0:   # shade.glow (a ray never marched has steps 0: no halo)
                            g = min(max(steps[r, c] / gtop, 0.0), 1.0)
                            halo = glow * (g * g)
                        if transp:
                            s0 = Q[_GLOWC]
                            s1 = Q[_GLOWC + 1]
                            s2 = Q[_GLOWC + 2]
                            a = min(max(halo, 0.0), 1.0)
                        else:
                            s0 = b0 + halo * Q[_GLOWC]
                            s1 = b1 + halo * Q[_GLOWC + 1]
                            s2 = b2 + halo * Q[_GLOWC + 2]
                            a = 1.0
                    p0 += s0 * a
                    p1 += s1 * a
                    p2 += s2 * a
                    pa += a
            ad = pa / nn
            if ad > 0:
                d = max(ad, 1e-300)
                v0 = (p0 / nn) / d
                v1 = (p1 / nn) / d
                v2 = (p2 / nn) / d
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
        if transp:   # (alpha kept aside)
            for x in range(Wd):
                alpha[x] = out[y, x, 3]
        row = out[y].reshape(Wd * out.shape[2])
        for i in range(row.size):
            row[i] = _display(row[i], ig)
        if transp:
            for x in range(Wd):
                out[y, x, 3] = alpha[x]


@njit(nogil=True, **packets._OPTS_STRICT)
def _ray_rows(tk, ntasks, fwd, right, up, x, y, out):
    """Rows tk, tk + ntasks, ... of the unit rays out (R, C, 3): the operations of
    PinholeCamera.rays in its order, without contraction (the same bits)."""
    for r in range(tk, y.size, ntasks):
        u0 = y[r] * up[0]
        u1 = y[r] * up[1]
        u2 = y[r] * up[2]
        for c in range(x.size):
            d0 = (fwd[0] + x[c] * right[0]) + u0
            d1 = (fwd[1] + x[c] * right[1]) + u1
            d2 = (fwd[2] + x[c] * right[2]) + u2
            nrm = math.sqrt((d0 * d0 + d1 * d1) + d2 * d2)
            out[r, c, 0] = d0 / nrm
            out[r, c, 1] = d1 / nrm
            out[r, c, 2] = d2 / nrm


def camera_rays(cam, ssaa: int = 1, *, rows: np.ndarray | None = None,
                cols: np.ndarray | None = None) -> np.ndarray:
    """:meth:`qjulia.march.camera.PinholeCamera.rays` (its numpy twin; same arguments) on the
    kernel threads: unit rays (R, C, 3) float64, bit for bit the same, without the numpy
    version's (R, C, 3) temporaries."""
    ensure_compiled()
    x, y = cam.image_plane(ssaa, rows=rows, cols=cols)
    out = np.empty((y.size, x.size, 3))
    if out.size:
        nt = max(1, min(y.size, 4 * packets.get_num_threads()))
        v = [np.ascontiguousarray(a, np.float64) for a in (cam.forward, cam.right, cam.up, x, y)]
        packets._run(_ray_rows, nt, nt, *v, out)
    return out


def _prime() -> None:
    """One 1 x 1 image of no hits, and one ray, argument types as in production (numba loads or
    compiles)."""
    e = np.ones(3)
    _ray_rows(0, 1, e, e, e, np.ones(1), np.ones(1), np.zeros((1, 1, 3)))
    Q = np.zeros(NQ)
    Q[_GAMMA] = 1.0
    _shade_rows(0, 1, Q, np.zeros((1, 6)), np.zeros((1, 1), np.bool_), np.zeros((1, 1)), np.zeros((1, 1), np.int32),
                np.zeros((1, 1)), np.zeros((1, 1), np.int32), np.zeros((1, 1, 3)), np.ones((1, 1, 3)),
                np.zeros(1, np.int64), np.ones((1, 1)), np.ones(1), 1, np.zeros((1, 1, 3)))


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
    if vis is None and occ is None:   # no per-hit input: the hits need no numbers
        row0 = np.zeros(hn, np.int64)
    else:
        per_row = np.count_nonzero(hit, axis=1)
        row0 = np.cumsum(per_row) - per_row
    vis_a = np.ones((1, 1)) if vis is None else np.ascontiguousarray(vis, np.float64).reshape(len(lights), -1)
    occ_a = np.ones(1) if occ is None else np.ascontiguousarray(occ, np.float64)
    args = (Q, np.ascontiguousarray(lights, np.float64).reshape(-1, 6), hit,
            np.ascontiguousarray(hits.t, np.float64), np.ascontiguousarray(hits.steps, np.int32),
            np.ascontiguousarray(hits.trap, np.float64), np.ascontiguousarray(hits.escape, np.int32),
            np.ascontiguousarray(hits.normal, np.float64), np.ascontiguousarray(dirs, np.float64), row0, vis_a, occ_a,
            n, out)
    if out.shape[0]:
        nt = max(1, min(out.shape[0], 4 * packets.get_num_threads()))
        packets._run(_shade_rows, nt, nt, *args)
    return out
