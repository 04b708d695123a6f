"""Render references with a convergence certificate.

A render's error is measured against a reference that is itself shown to have converged.
The references come from one refinement ladder (:func:`ladder_level`): level k halves the
hit threshold (pixel_eps = 0.5 / 2**k), shortens the step (step_scale = 0.7**k, at least
MIN_STEP), raises the supersampling (:data:`LADDER_SSAA`, then one more per level: no two
successive levels share a sample) and doubles the iterations (12 * 2**k, at most
MAX_ITERATIONS). Level 0 is the plain default. A setting (ssaa, pixel_eps, step_scale,
iterations) sits at :func:`level_of`: the first level at least as fine in all four. The
references take the ladder's supersampling raised once for every render of a scene, view
and size (:func:`reference_ssaa`: one chain, so that every render of a view is measured
against the same references and a certificate does not depend on the render's ssaa), where
it would share sample positions with the level below or much of them with a candidate's grid.

:func:`measure` renders references at levels m + 1, m + 2, ... (m: the measured setting's
level) and measures the render against each (over the finest one's pixels). It stops, with
a certificate, at the first level K >= m + 3 where the last two references agree to at
least ``measured PSNR + 10 dB`` (the reference's own step is under a tenth of the measured
error in MSE) and the measured figure moved by at most FIGURE_TOL_DB at each of the last
FIGURE_STEPS (2) refinements (:func:`figure_settled`: one step that dips under the tolerance
while the figure keeps drifting does not certify it); or at max_level, when the result says
the certificate is missing. Every level's settings,
the PSNR between successive levels and the figure measured against each go into the stats.

The error bar: the figure's largest change over the last FIGURE_STEPS refinements (the moves
the certificate checks: a last move that dips does not shrink it) times max(TAIL_MIN,
q / (1 - q)), q the ratio of its last two changes (capped at Q_MAX): a geometric tail, never
under TAIL_MIN such changes (the refinements do not converge geometrically, and the figure drifts one way:
finer references see more of the render's error). When the image is large, the references
are rendered on a proxy of tiles (every pixel of a random subset of TILE x TILE tiles, the
same subset's first tiles at a finer level, at the final pixel scale, shaded with the whole
image's statistics, so that each tile equals that part of the full reference exactly): the
MSE is then a sample mean, and its 95 % sampling interval widens the bar.

A level past ssaa 8 (:data:`RENDER_MAX_SSAA`) is rendered at m times the size with ssaa n / m (the
same sample grid), shaded with the statistics of the image at its own size at the same
per-sample hit threshold, and its linear colour averaged over each m x m block (exact but
where a sample's colour was clamped at 1).

References are cached (npz per scene, view, size, level and tiles: a SHA-256 of those)
in ``cache_dir`` (default: $QJULIA_REFERENCE_CACHE, else ~/.cache/qjulia/references; None:
no cache).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._version import __version__
from ..march.camera import PinholeCamera
from ..scene import Scene
from .accuracy import display8, per_pixel_hits, psnr

__all__ = ["LADDER_SSAA", "MIN_STEP", "MAX_ITERATIONS", "MARGIN_DB", "TILE", "ladder_level", "level_of", "reference_ssaa",
           "shared_fraction", "CANDIDATE_GRIDS", "SHARE_MAX", "FIGURE_TOL_DB", "FIGURE_STEPS", "figure_settled", "error_tail",
           "Reference", "reference_level", "default_cache_dir", "measure", "choose_tiles", "Measurement"]

#: supersampling per ladder level (grid n x n per pixel); past the last, one more per level
#: (17, 18, ...: :func:`ladder_level`), so that no two successive references share a sample
#: (a grid of n and one of n + 1 have no sample position in common) and their step sees their
#: own sampling error. With 16 at every level past 7 they shared their sample grid and the
#: certificate could not see it: on classic's surface at 256x256 an ssaa 8 render was 33.3 dB
#: from ssaa 16 and 34.5 dB from ssaa 32 at one per-sample threshold (sampling MSE about
#: n^-1.14, errors adding: against a finite ssaa the figure errs low); a level past 7 has
#: (9 + k)^2 samples per pixel (level 8: 1.13 x, level 10: 1.41 x the ssaa 16 one; its DE
#: evaluations rise about 1.2 x per level, as pixel_eps halves too)
LADDER_SSAA = (1, 2, 3, 4, 6, 8, 12, 16)
#: the step scale's floor along the ladder (classic at 96x96: 0.25 and 0.125 gave images 52.6 dB
#: apart; spiral at 64x64 past ssaa 8: 0.17, 0.085 and 0.04 moved a measured figure by 0.01 dB)
MIN_STEP = 0.25
#: the iterations' ceiling along the ladder (classic at 96x96, ssaa 4: 48 and 96 iterations gave
#: images 146 dB apart, 96 and 192 174 dB; 512 and 1024 the same: issue 23)
MAX_ITERATIONS = 96
#: the certificate: the last two references agree to the measured PSNR plus this (dB)
MARGIN_DB = 10.0
#: the largest ratio of successive reference steps the limit estimate assumes
Q_MAX = 0.9
#: the certificate also wants the figure itself settled: it moved by at most this (dB) at
#: each of the last FIGURE_STEPS refinements
FIGURE_TOL_DB = 0.25
#: how many successive refinements the figure must have moved by at most FIGURE_TOL_DB
#: (:func:`figure_settled`). With 1, classic@own at 96x96, ssaa 3 at 1/32 px, was certified at
#: level 8 (33.74 dB) by one step of 0.23 dB between steps of 0.34 and 0.27: over levels 5-12 it
#: falls 34.72 -> 32.74 dB, 0.20-0.41 dB a level, and the exhaustive search called it the
#: cheapest setting meeting 32.5 dB
FIGURE_STEPS = 2
#: the error bar is at least this many times the figure's largest change over the last
#: FIGURE_STEPS refinements (:func:`error_tail`). With the last change alone one dip made the bar
#: tiny: crane@orbit60 at 96x96, ssaa 1 at 1/4 px, read 22.157 dB at level 4, bounds
#: 22.064-22.250, and 21.830 at level 10; on the oracle checks (tests/validate/test_reference.py)
#: two more levels moved the figure by 3 to 4.5 times its last change
TAIL_MIN = 4.0
#: the proxy's tile edge, pixels
TILE = 32
#: a reference level over this many samples (pixels x ssaa^2) is rendered on a proxy of tiles
PROXY_SAMPLES = 1 << 22
#: the fewest tiles of a proxy
PROXY_MIN_TILES = 12


def ladder_level(k: int) -> dict:
    """Settings of refinement level k >= 0: {"ssaa", "pixel_eps", "step_scale", "iterations"}."""
    k = int(k)
    if k < 0:
        raise ValueError(f"ladder level must be >= 0, got {k}")
    n = LADDER_SSAA[k] if k < len(LADDER_SSAA) else LADDER_SSAA[-1] + k - len(LADDER_SSAA) + 1
    return {"ssaa": n, "pixel_eps": 0.5 / 2 ** k, "step_scale": max(0.7 ** k, MIN_STEP),
            "iterations": min(12 * 2 ** k, MAX_ITERATIONS)}


def _twos(n: int) -> int:
    """The exponent of 2 in n > 0. Grids of n and m samples per side at (k + 0.5) / n share a
    sample position exactly when the two exponents are equal (then (g / m)^2 of the m grid's
    samples, g = gcd(n, m), are the n grid's)."""
    return (n & -n).bit_length() - 1


def shared_fraction(n: int, r: int) -> float:
    """The fraction of an n x n grid's sample positions (k + 0.5) / n per pixel that are also
    positions of an r x r grid: (gcd(n, r) / n)^2 when n and r hold the same power of 2
    (:func:`_twos`), else 0."""
    n, r = int(n), int(r)
    return (math.gcd(n, r) / n) ** 2 if _twos(n) == _twos(r) else 0.0


#: the supersampling grids of the budget's candidates (budget.RENDER_CANDIDATES: ssaa 1 to 4,
#: the report's sweep and a budget's first tries), which no reference level may share
#: SHARE_MAX of its samples with
CANDIDATE_GRIDS = (1, 2, 3, 4)
#: a reference level shares less than this fraction of its sample positions with a candidate
#: grid measured against it. A ninth is the share that made figures read high: ssaa 2
#: against 6 and 4 against 12 (classic at 64x64: 1.2 dB where the sampling error dominates;
#: classic at 96x96: ssaa 1 at 1/4 px against ssaa 3 at level 2: +0.28 dB over ssaa 4; ssaa 2
#: at 1/16 against 6 at level 4: +0.13 dB over 7)
SHARE_MAX = 1.0 / 9.0
#: the view chain's supersampling per level (:func:`reference_ssaa`), memoised per value of the
#: rules it follows (CANDIDATE_GRIDS, SHARE_MAX, LADDER_SSAA, RENDER_MAX_SSAA): a change to any of
#: them (a test's monkeypatch, a tool's experiment) gives its own chain, never a stale one
_CHAINS: dict = {}


def reference_ssaa(k: int) -> int:
    """The supersampling of reference level k: one chain for every render of a scene, view
    and size (every try of a budget, every row of the report's exhaustive search and
    --measure-error are measured against the same references, so that a figure's
    certificate is a property of the references and the figure, not of the render's ssaa:
    with one chain per render ssaa, classic at 96x96 certified ssaa 3 at 1/32 px and not the
    finer ssaa 4). Level 0 is 1; level k takes the smallest n at least the ladder's
    (:func:`ladder_level`) and above level k - 1's that shares no sample position with level
    k - 1 (their step sees their own sampling error), shares under SHARE_MAX of its samples
    with every candidate grid (CANDIDATE_GRIDS) at most level k - 1's ladder supersampling
    (the renders measured against level k), and renders at no more than ceil(n /
    RENDER_MAX_SSAA) + 1 times the image's size (:func:`_renderable`: a prime such as 13
    would render at 13 times the width with ssaa 1, past MAX_IMAGE_SIDE for an image 2,600
    pixels wide). Levels 0-13: 1, 2, 4, 5, 8, 10, 15, 16, 18, 20, 21, 24, 25, 28. The
    finer grids a budget escalates to (6, 8, 12, 16) can share up to a ninth (6 against 18 at
    level 8, 8 against 24 at level 11; classic at 96x96: ssaa 6 at 1/32 px read 36.65 dB
    against 18 and 36.57 against 20, ssaa 8 at 1/64 px 37.80 against 24 and 37.75 against 21:
    +0.08 and +0.05 dB, under FIGURE_TOL_DB)."""
    k = int(k)
    if k < 0:
        raise ValueError(f"ladder level must be >= 0, got {k}")
    chain = _CHAINS.setdefault((tuple(CANDIDATE_GRIDS), float(SHARE_MAX), tuple(LADDER_SSAA), int(RENDER_MAX_SSAA)), [])
    while len(chain) <= k:
        j = len(chain)
        if j == 0:
            chain.append(ladder_level(0)["ssaa"])
            continue
        prev = chain[-1]
        below = ladder_level(j - 1)["ssaa"]
        grids = [r for r in CANDIDATE_GRIDS if r <= below]
        n = max(ladder_level(j)["ssaa"], prev + 1)
        while (shared_fraction(n, prev) > 0 or any(shared_fraction(n, r) >= SHARE_MAX for r in grids)
               or not _renderable(n)):
            n += 1
        chain.append(n)
    return chain[k]


def _checked_moves(p: list) -> list:
    """|moves| (dB) of the figures p at the last FIGURE_STEPS refinements (fewer when p is short)."""
    return [abs(b - a) for a, b in zip(p[-FIGURE_STEPS - 1:-1], p[-FIGURE_STEPS:])]


def figure_settled(psnr_db) -> bool:
    """Whether a measured figure has settled: psnr_db, the figure (dB) against each reference
    level in rising order, moved by at most FIGURE_TOL_DB at each of its last FIGURE_STEPS
    refinements (False with fewer than FIGURE_STEPS + 1 figures, or where a move is NaN).

    Why two moves and not a fit of the trend: the figure's moves along the ladder are not
    geometric and are noisy (classic@own ssaa 3 at 1/32 px: 0.41, 0.34, 0.23, 0.27, 0.28, 0.20,
    0.25 dB), so a ratio of two successive moves, the only trend three levels give, swings from
    0.7 to 1.2 and an extrapolated limit from it is mostly that noise (the error bar takes the
    same ratio, floored at TAIL_MIN moves, and says so). Two moves under the tolerance in a row
    is the plain test that one dip cannot pass; a figure that drifts under the tolerance at every
    level is still certified, and its error bar (:func:`error_tail`: at least TAIL_MIN times the
    larger of the moves checked) carries the drift."""
    p = [float(x) for x in psnr_db]
    if len(p) < FIGURE_STEPS + 1:
        return False
    return all(d <= FIGURE_TOL_DB for d in _checked_moves(p))   # (NaN fails <=: not settled)


def error_tail(psnr_db) -> tuple[float, float]:
    """The half-width (dB) of a measured figure's error bar from its moves, and q: psnr_db, the
    figure (dB) against each reference level in rising order (at least 3). The largest move
    over the last FIGURE_STEPS refinements (the moves :func:`figure_settled` checks, so that a
    last move that dips does not shrink the bar: 0.2 then 0.02 dB gives at least TAIL_MIN x 0.2)
    times max(TAIL_MIN, q / (1 - q)), q = |last move| / |move before| capped at Q_MAX (Q_MAX
    when the move before is 0): a geometric tail of the trend, floored. NaN moves give NaN."""
    p = [float(x) for x in psnr_db]
    moves = _checked_moves(p)
    d, dp = abs(p[-1] - p[-2]), abs(p[-2] - p[-3])
    q = min(d / dp, Q_MAX) if dp > 0 else Q_MAX
    big = math.nan if any(math.isnan(x) for x in moves) else max(moves)
    return big * max(TAIL_MIN, q / (1.0 - q)), q


def level_of(ssaa: int, pixel_eps: float, step_scale: float, iterations: int) -> int:
    """The first ladder level at least as fine as the setting in all four (the hit threshold
    compared in scene units: pixel_eps / ssaa of a pixel's footprint, as the tracer takes it;
    a tiny tolerance on the floats)."""
    k = 0
    while True:
        L = ladder_level(k)
        if (L["ssaa"] >= ssaa and L["pixel_eps"] / L["ssaa"] <= pixel_eps / ssaa * (1 + 1e-9) and L["step_scale"] <= step_scale * (1 + 1e-9)
                and (L["iterations"] >= iterations or L["iterations"] == MAX_ITERATIONS)):
            return k
        k += 1
        if k > 64:
            raise ValueError("setting finer than the ladder reaches")


def default_cache_dir() -> Path:
    env = os.environ.get("QJULIA_REFERENCE_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "qjulia" / "references"


@dataclass
class Reference:
    """One reference level, over the pixels of ``tiles`` (a list of (row0, row1, col0, col1);
    None: the whole image). image (H, W, 3) float64 display values in [0, 1] (NaN outside the
    tiles); hit (H, W) bool; t (H, W) float64 depth per pixel (inf: miss or outside);
    mask (H, W) bool: the pixels rendered; settings: the level's; seconds, de_evals."""
    level: int
    image: np.ndarray
    hit: np.ndarray
    t: np.ndarray
    mask: np.ndarray
    settings: dict
    seconds: float
    de_evals: int
    tiles: list | None = None

    @property
    def image8(self) -> np.ndarray:
        return display8(self.image)


#: the largest supersampling a reference renders at directly (the renderer goes to
#: scene.MAX_SSAA, but a reference past this renders in bands, so that its memory stays that
#: of this ssaa); a level beyond it renders at an m-times larger size (m the smallest factor
#: of its ssaa that brings ssaa / m under it) and box-filters the linear colour back, which is
#: the same sample grid
RENDER_MAX_SSAA = 8


def _split_ssaa(n: int) -> tuple[int, int]:
    """(m, s): render at m times the size with ssaa s, m * s == n, s <= RENDER_MAX_SSAA."""
    m = 1
    while n % m or n // m > RENDER_MAX_SSAA:
        m += 1
    return m, n // m


def _renderable(n: int) -> bool:
    """Whether ssaa n renders at no more than ceil(n / RENDER_MAX_SSAA) + 1 times the image's
    size (:func:`_split_ssaa`): 12 (2 x 6), 14 (2 x 7), 18 (3 x 6) and 20 (4 x 5) do; 13, 17,
    19 and 22 (11 x 2) do not."""
    return _split_ssaa(n)[0] <= -(-n // RENDER_MAX_SSAA) + 1


def _setting_scene(scene: Scene, setting: tuple) -> tuple[Scene, int]:
    """(the scene at setting (ssaa, pixel_eps, step_scale, iterations) at m times the size
    with ssaa / m samples per pixel (the same sample grid), m) — m = 1 up to RENDER_MAX_SSAA."""
    n, e, k, it = setting
    m, s = _split_ssaa(int(n))
    rs = dataclasses.replace(scene.render, epsilon="pixel", pixel_eps=float(e), ssaa=s, step_scale=float(k),
                             max_steps=max(scene.render.max_steps, 40000),
                             width=scene.render.width * m, height=scene.render.height * m)
    js = dataclasses.replace(scene.julia, iterations=int(it))
    return dataclasses.replace(scene, render=rs, julia=js), m


def _level_settings(k: int) -> dict:
    """Level k's settings (:func:`ladder_level`) with the view chain's ssaa (:func:`reference_ssaa`)."""
    return {**ladder_level(k), "ssaa": reference_ssaa(k)}


def _level_setting(k: int) -> tuple:
    L = _level_settings(k)
    return (L["ssaa"], L["pixel_eps"], L["step_scale"], L["iterations"])


def _level_scene(scene: Scene, k: int) -> tuple[Scene, int]:
    """(the scene at level k's settings at m times the size, its julia at the level's
    iterations (not the measured setting's: every setting of a view shares the view's
    references), m)."""
    return _setting_scene(scene, _level_setting(k))


def _down(img: np.ndarray, m: int, gamma: float) -> np.ndarray:
    """Display values (H*m, W*m, 3) -> (H, W, 3): the mean of the linear colour of each m x m
    block, back to display (exact where no sample's colour was clamped at 1)."""
    if m == 1:
        return img
    lin = np.asarray(img, np.float64) ** gamma
    H, W = lin.shape[0] // m, lin.shape[1] // m
    return lin.reshape(H, m, W, m, -1).mean(axis=(1, 3)) ** (1.0 / gamma)


def render_setting(scene: Scene, setting: tuple, *, tiles=None, backend: str = "numba", progress=None):
    """Render a framed scene at setting (ssaa, pixel_eps, step_scale, iterations), any ssaa:
    past RENDER_MAX_SSAA at m times the size with ssaa / m (the same sample grid), shaded with
    the statistics of the image at its own size at the same per-sample hit threshold, the
    linear colour averaged over each m x m block (:func:`_down`), always in windows of the
    image (the tiles; the whole image when tiles is None) so that memory stays that of ssaa
    RENDER_MAX_SSAA. Returns (image (H, W, 3) float64 display values, NaN outside the tiles;
    hit (H, W) bool; t (H, W) float64 per pixel, inf where missed or outside; mask (H, W) bool,
    the pixels rendered; DE evaluations, all of them: the renders' and the stats pass's)."""
    from ..rendering.pipeline import image_stats, render
    H, W = scene.render.height, scene.render.width
    s, m = _setting_scene(scene, setting)
    it = s.julia.iterations
    gamma = s.render.gamma if s.render.mode == "shaded" else 1.0
    n = int(setting[0])
    image = np.full((H, W, 3), np.nan)
    hit = np.zeros((H, W), bool)
    t = np.full((H, W), np.inf)
    mask = np.zeros((H, W), bool)
    ev = 0
    if m > 1:   # shade as the image at its own size would: its stats at the same per-sample threshold
        s1 = dataclasses.replace(s, render=dataclasses.replace(
            s.render, width=W, height=H, ssaa=RENDER_MAX_SSAA, pixel_eps=s.render.pixel_eps * RENDER_MAX_SSAA / n))
        st = image_stats(s1, iterations=it, backend=backend)
        ev += st.de_evals
    windows = tiles if tiles is not None or m == 1 else _bands(H, W, m)
    if windows is None:
        r = render(s, iterations=it, backend=backend, progress=progress)
        image[:] = r.image[..., :3]
        hit[:], t[:] = per_pixel_hits(r.hits.hit, r.hits.t, n)
        mask[:] = True
        return image, hit, t, mask, int(r.stats["de_evals"])
    if m == 1:
        st = image_stats(s, iterations=it, backend=backend)
        ev += st.de_evals
    for (r0, r1, c0, c1) in windows:
        r = render(s, iterations=it, backend=backend, window=(r0 * m, r1 * m, c0 * m, c1 * m), stats=st,
                   progress=progress)
        image[r0:r1, c0:c1] = _down(r.image[..., :3], m, gamma)
        hit[r0:r1, c0:c1], t[r0:r1, c0:c1] = per_pixel_hits(r.hits.hit, r.hits.t, n)
        mask[r0:r1, c0:c1] = True
        ev += int(r.stats["de_evals"])
    return image, hit, t, mask, ev


def _bands(H: int, W: int, m: int) -> list:
    """Row bands of the image whose renders at m times the size hold about as many samples as
    the whole image at RENDER_MAX_SSAA (memory bounded past RENDER_MAX_SSAA)."""
    rows = max(1, H // (m * m))
    return [(r, min(r + rows, H), 0, W) for r in range(0, H, rows)]


def _key(scene: Scene, k: int, tiles) -> str:
    """The cache key of level k of a scene over tiles: the level's scene (its julia at the
    iterations the level renders at), its supersampling and the image's size (a level scene
    at m times the size is another image's at its own)."""
    s, _ = _level_scene(scene, k)
    blob = json.dumps({"scene": s.to_dict(), "iterations": s.julia.iterations, "tiles": tiles, "version": __version__,
                       "ssaa": reference_ssaa(k), "size": [scene.render.width, scene.render.height],
                       "format": 2}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:32]


def reference_level(scene: Scene, k: int, *, tiles=None, cache_dir: str | Path | None = None,
                    backend: str = "numba", progress=None, memo: dict | None = None) -> Reference:
    """The level-k reference of a framed scene (camera.distance a number), over the given
    tiles (None: the whole image), from the cache when it holds it. progress: the renders'
    phases (a qjulia.io.progress Reporter, or None). memo: a dict that keeps references in
    memory between calls (keyed as the cache)."""
    if scene.camera.distance == "auto":
        raise ValueError("a reference needs the framed scene (camera.distance a number)")
    path = None
    key = _key(scene, k, tiles) if memo is not None or cache_dir is not None else None
    if memo is not None and key in memo:
        return memo[key]
    if cache_dir is not None:
        path = Path(cache_dir) / f"ref-{key}.npz"
        if path.exists():
            try:
                z = np.load(path)
                ref = Reference(k, z["image"].astype(np.float64), z["hit"], z["t"], z["mask"],
                                 json.loads(str(z["settings"])), float(z["seconds"]), int(z["de_evals"]), tiles)
                if memo is not None:
                    memo[key] = ref
                return ref
            except (OSError, ValueError, KeyError):
                pass
    L = _level_settings(k)
    t0 = time.perf_counter()
    image, hit, t, mask, ev = render_setting(scene, _level_setting(k), tiles=tiles, backend=backend,
                                             progress=progress)
    ref = Reference(k, image, hit, t, mask, L, time.perf_counter() - t0, ev, tiles)
    if memo is not None:
        memo[key] = ref
    if path is not None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(".tmp.npz")
            np.savez_compressed(tmp, image=image.astype(np.float32), hit=hit, t=t, mask=mask,
                                settings=json.dumps(L), seconds=ref.seconds, de_evals=ev)
            os.replace(tmp, path)
        except OSError:
            pass
    return ref


def choose_tiles(width: int, height: int, samples_per_pixel: int, *, budget: int = PROXY_SAMPLES,
                 tile: int = TILE, seed: int = 0) -> list | None:
    """The proxy's tiles for an image of width x height at samples_per_pixel (ssaa^2): None
    (the whole image) when it fits the sample budget, else the first k tiles (at least PROXY_MIN_TILES,
    about budget samples in all) of a random permutation of the TILE x TILE tile grid, so
    that a finer level's tiles are a subset of a coarser level's. Deterministic for a seed."""
    if width * height * samples_per_pixel <= budget:
        return None
    grid = [(r, min(r + tile, height), c, min(c + tile, width))
            for r in range(0, height, tile) for c in range(0, width, tile)]
    k = max(PROXY_MIN_TILES, budget // (tile * tile * samples_per_pixel))
    if k >= len(grid):
        return None
    order = np.random.default_rng(seed).permutation(len(grid))
    return [grid[int(i)] for i in order[:k]]


def _rms_step(a: Reference, b: Reference, mask: np.ndarray) -> float:
    """RMS difference (8-bit units) of the unrounded display values of two references over mask."""
    d = (a.image[mask] - b.image[mask]) * 255.0
    return float(np.sqrt(np.mean(d ** 2))) if d.size else 0.0


def _db(rms: float) -> float:
    return float("inf") if rms <= 0 else float(20.0 * math.log10(255.0 / rms))


@dataclass
class Measurement:
    """The measured errors of one render and the certificate of the reference they are against
    (see the module docs); as_dict() is what the stats record. psnr_db: against the finest
    reference; delta_db: its change at the last refinement; why_not: None when certified,
    "step" when the last two references are under MARGIN_DB closer than the figure, "figure"
    when the figure moved by more than FIGURE_TOL_DB at one of the last FIGURE_STEPS
    refinements (:func:`figure_settled`); delta_prev_db: its change at the refinement before."""
    psnr_db: float
    psnr_low_db: float
    psnr_high_db: float
    delta_db: float
    ratio: float
    ssim: float | None
    iou: float
    depth_mean_px: float
    certified: bool
    why_not: str | None
    levels: list = field(default_factory=list)
    reference_level: int = 0
    setting_level: int = 0
    proxy: dict | None = None
    seconds: float = 0.0
    delta_prev_db: float = math.nan

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def _tile_mse(err2: np.ndarray, tiles, mask, n_grid: int) -> tuple[float, float]:
    """(mean squared error over the proxy's pixels, the half-width of its 95 % interval as an
    estimate of the whole image's: a simple random sample of k of the n_grid tiles, the
    between-tile spread with the finite-population correction)."""
    if tiles is None:
        return float(err2[mask].mean()), 0.0
    per = np.array([float(err2[r0:r1, c0:c1].mean()) for (r0, r1, c0, c1) in tiles])
    k = len(per)
    fpc = max(0.0, 1.0 - k / n_grid)
    se = float(per.std(ddof=1) / math.sqrt(k) * math.sqrt(fpc)) if k > 1 else float(per.mean())
    return float(err2[mask].mean()), 1.96 * se


def _figures(a8: np.ndarray, refs: list, n_grid: int) -> dict:
    """The candidate's MSE against each reference, all over the finest one's pixels (mse, a
    list), the sampling half-width of the last (mse_half_width_95), and the change of the
    figure (dB) at the last two refinements (delta_db, delta_prev_db; NaN when missing)."""
    mask = refs[-1].mask
    e = [((a8 - r.image8.astype(np.float64)) ** 2).mean(axis=-1) for r in refs]
    mse = [max(float(x[mask].mean()), 1e-12) for x in e]
    _, half = _tile_mse(e[-1], refs[-1].tiles, mask, n_grid)
    p = [_db(math.sqrt(x)) for x in mse]
    return {"mse": mse, "psnr_db": p, "mse_half_width_95": half,
            "delta_db": p[-1] - p[-2] if len(p) > 1 else math.nan,
            "delta_prev_db": p[-2] - p[-3] if len(p) > 2 else math.nan}


def measure(image: np.ndarray, hit: np.ndarray, t: np.ndarray, scene: Scene, setting: tuple, *,
            max_level: int | None = None, cache_dir: str | Path | None = None, backend: str = "numba",
            proxy_samples: int = PROXY_SAMPLES, progress=None, say=None, memo: dict | None = None) -> Measurement:
    """The errors of a render against a certified reference.

    image (H, W, 3) display values in [0, 1] (or uint8) as the user sees them; hit, t (H, W)
    per pixel (:func:`qjulia.validate.accuracy.per_pixel_hits`); scene: the framed scene it was
    rendered from; setting (ssaa, pixel_eps, step_scale, iterations) it was rendered at.
    max_level: the finest reference level tried (default: the setting's level + 6).
    progress: a function of the level k giving the Reporter its renders report to (or None);
    say: called with a line (str) per reference level, or None; memo: as for reference_level."""
    from .accuracy import ssim as _ssim
    t0 = time.perf_counter()
    a8 = image if image.dtype == np.uint8 else display8(image)
    a8 = a8[..., :3].astype(np.float64)
    m = level_of(*setting)
    top = m + 6 if max_level is None else int(max_level)
    rs = scene.render
    refs, levels = [], []
    certified = False
    why_not = None
    k = m + 1
    n_grid = (-(-rs.width // TILE)) * (-(-rs.height // TILE))
    while k <= top:
        n = reference_ssaa(k)
        tiles = choose_tiles(rs.width, rs.height, n * n, budget=proxy_samples)
        # a finer level's tiles are a subset of the coarser one's: successive levels compare
        # over the finer one's pixels
        ref = reference_level(scene, k, tiles=tiles, cache_dir=cache_dir, backend=backend,
                              progress=None if progress is None else progress(k), memo=memo)
        refs.append(ref)
        mask = ref.mask & refs[-2].mask if len(refs) > 1 else ref.mask
        row = {"level": k, **ref.settings, "seconds": ref.seconds, "de_evals": ref.de_evals,
               "proxy_tiles": None if tiles is None else len(tiles)}
        if len(refs) > 1:
            d = _rms_step(refs[-2], ref, mask)
            row["step_rms"] = d
            row["step_psnr_db"] = _db(d)
        levels.append(row)
        if say is not None:
            say(f"reference level {k}: ssaa {ref.settings['ssaa']}, pixel_eps {ref.settings['pixel_eps']:g}, "
                     f"step {ref.settings['step_scale']:.3g}, {ref.settings['iterations']} iterations"
                     + (f", {row['step_psnr_db']:.1f} dB from the last" if "step_psnr_db" in row else ""))
        if len(refs) >= 3:
            f = _figures(a8, refs, n_grid)
            if row["step_psnr_db"] < f["psnr_db"][-1] + MARGIN_DB:
                why_not = "step"
            elif not figure_settled(f["psnr_db"]):
                why_not = "figure"
            else:
                certified, why_not = True, None
                break
        k += 1
    ref = refs[-1]
    if len(refs) < 3:
        raise ValueError(f"max_level {top}: a measurement needs three reference levels beyond the setting's ({m})")
    f = _figures(a8, refs, n_grid)
    mse, half = f["mse"][-1], f["mse_half_width_95"]
    tail, q = error_tail(f["psnr_db"])
    p = f["psnr_db"][-1]
    lo = min(p - tail, _db(math.sqrt(mse + half)) - tail)
    hi = max(p + tail, (_db(math.sqrt(mse - half)) if mse > half else math.inf) + tail)
    for row, x in zip(levels, f["psnr_db"]):
        row["measured_psnr_db"] = x
    mask = ref.mask
    both = hit & ref.hit & mask
    union = (hit | ref.hit) & mask
    pa = PinholeCamera.from_spec(scene.camera, rs.width, rs.height).pixel_angle
    depth = float((np.abs(t[both] - ref.t[both]) / (ref.t[both] * pa)).mean()) if both.any() else 0.0
    ss = None
    if ref.tiles is None:
        ss = _ssim(a8.astype(np.uint8), ref.image8)
    proxy = None
    if ref.tiles is not None:
        px = int(mask.sum())
        proxy = {"tiles": len(ref.tiles), "tile": TILE, "pixels": px, "fraction": px / (rs.width * rs.height),
                 "mse_half_width_95": half}
    return Measurement(psnr_db=p, psnr_low_db=lo, psnr_high_db=hi, delta_db=f["delta_db"], ratio=q, ssim=ss,
                       iou=float(both.sum() / max(int(union.sum()), 1)), depth_mean_px=depth, certified=certified,
                       why_not=why_not,
                       levels=levels, reference_level=ref.level, setting_level=m,
                       proxy=proxy, seconds=time.perf_counter() - t0, delta_prev_db=f["delta_prev_db"])
