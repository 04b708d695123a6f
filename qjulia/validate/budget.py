"""Error budgets: the user names the error, this module picks the cheapest settings.

Render budget (``qjulia render --target-psnr DB`` or ``--quality NAME``): the PSNR in dB of
the displayed 8-bit image against the converged reference (:mod:`qjulia.validate.accuracy`).
The candidates are combinations of supersampling, hit threshold (pixel_eps) and iterations
(:data:`RENDER_CANDIDATES`). A probe (:func:`render_probe`) renders a lattice of the
image's rays (every s-th in each direction, about PROBE_PIXELS of them, at the image's pixel
scale, shaded as the image) with two plain settings and measures two features: how much the
shading moves between them (eps_mse, with its sampling error bar) and the high-frequency
content at the image's pixel scale (grad_mse). The cost
model (``budget_model.json``, written by ``tools/speed_vs_error.py`` from the report's
measured sweeps) holds, per candidate, non-negative coefficients fitted so that coef .
features predicts the candidate's MSE against a certified reference, a calibration factor
(the median measured / fitted ratio in training) and the candidate's cost relative to
the plain default (DE evaluations). The choice is the cheapest candidate whose predicted
PSNR meets the budget with RENDER_MARGIN_DB to spare. That is a prediction: :func:`meet_render`
(what ``--target-psnr`` runs) renders it, MEASURES it against the reference ladder
(:mod:`qjulia.validate.reference`) and goes on to finer settings until a try MEETS the
target: its measured figure is at least the target AND its reference is certified
(:func:`meets`). A figure at or above the target whose reference is not shown converged is
measured against up to EXTRA_LEVELS more reference levels (:func:`judged`), and when that
still certifies nothing it is not met: the ladder goes on. :func:`budget_message` reports
the measured figures, never the prediction: met, or NOT met with the best certified figure,
the best measured one and why the latter is not certified. The stats (``render --json``,
"budget") record met (a try met the target, certified), the written render's figures and
certificate (psnr_db, its bounds, certified, why_not: the best measured try's when none met
it), best_measured and best_certified (try records, the latter None when no try was
certified) and every try's record (:func:`meet_render`).

Mesh budget (``qjulia mesh --tolerance MM``): the distance in mm at the print size between
the printed mesh and the converged surface, the set's boundary at the scene's iterations
(:mod:`qjulia.validate.surface`), both ways. :func:`probe_mesh` meshes the scene at a coarse
grid (PROBE_RESOLUTION) at a tenth of a voxel (BUDGET_LEVEL_VOXELS: the default half-voxel
level of the distance estimate sits up to several voxels outside the boundary) and measures
it; :func:`choose_mesh` with that probe takes the coarsest resolution whose predicted raw
error (the probe's, scaled with the voxel, times PROBE_SAFETY) leaves PROBE_SIMPLIFY_SHARE of
the tolerance, and gives the simplifier the rest (its bound is measured, both ways, against
the raw mesh), so that the two add up to the tolerance, not past it; :func:`meet_mesh` meshes,
measures the result against the boundary and meshes again on a finer grid while the measured
max is over the tolerance. Without a probe, choose_mesh uses the model's table (the largest
error measured at each swept resolution against the finest reference mesh, at the default
level).
"""
from __future__ import annotations

import dataclasses
import json
import logging
import math
import time
from pathlib import Path

import numpy as np

from ..march.camera import PinholeCamera
from ..rendering.pipeline import render
from ..scene import MAX_SSAA as SCENE_MAX_SSAA
from ..scene import Scene

__all__ = ["RENDER_CANDIDATES", "RENDER_MARGIN_DB", "QUALITY_DB", "PROBE_SETTINGS", "MODEL_PATH", "BudgetError", "load_model",
           "render_probe", "predict_render", "choose_render", "apply_render", "choose_mesh", "EXTRA_LEVELS", "meets",
           "judged", "EXTENDED_TRIES_MAX", "meet_render", "budget_message", "figure_moves_text",
           "figure_moves"]

MODEL_PATH = Path(__file__).with_name("budget_model.json")

#: predictions must clear the budget by this much (dB). None: the model is calibrated (its
#: safety factor the median measured / fitted ratio) and meet_render measures every choice and
#: goes finer on a miss, which costs less than a margin (docs/speed_vs_error.md: the median
#: cost against the cheapest setting that meets the budget was 1.95x with the largest ratio as
#: the safety factor and 1 dB of margin, 1.55x calibrated with none)
RENDER_MARGIN_DB = 0.0

#: named render qualities -> target PSNR, dB
QUALITY_DB = {"draft": 20.0, "good": 25.0, "high": 30.0, "best": 35.0}

#: the candidates' iterations past the plain default's 12
RENDER_CANDIDATE_ITERATIONS = (24, 48)
#: the candidates (ssaa, pixel_eps, iterations): the plain default, then supersampling x
#: hit threshold x iterations (beyond 12 iterations the shading near the surface still
#: changes at small eps; beyond 48 it does not, measured in docs/speed_vs_error.md)
RENDER_CANDIDATES = ((1, 0.5, 12),) + tuple((n, e, it) for n in (1, 2, 3, 4)
                                           for e in (0.5, 0.25, 0.125, 0.0625, 0.03125)
                                           for it in RENDER_CANDIDATE_ITERATIONS)

#: the probe's two settings (ssaa, pixel_eps, iterations), rendered on a lattice of the
#: image's rays (:func:`probe_stride`)
PROBE_SETTINGS = ((1, 0.5, 12), (1, 0.0625, 24))
#: the probe renders every s-th ray of the image in each direction (s odd, the largest that
#: keeps at least PROBE_PIXELS rays): a uniform sample of the whole image at its pixel scale,
#: so that its cost is a small, size-independent share of a render (about PROBE_PIXELS rays
#: at two settings) and its figure an unbiased sample of the image-wide one
PROBE_PIXELS = 1024
#: the probe's error bar comes from the spread of its BLOCK x BLOCK blocks of lattice rays
PROBE_BLOCK = 4
#: grad_mse is the lattice's neighbour difference (rays s pixels apart) over s ** this, so
#: that it follows the image's own per-pixel figure at any size: on these fractal surfaces
#: the mean squared difference of rays d pixels apart grows about as d ** (1/3). Fitted on the
#: report's views (classic, crane, basilica, two views each, at 96, 160 and 256 pixels: s = 3,
#: 5, 7): the raw lattice figure was 1.7, 2.1 and 2.3 x the whole image's per-pixel one (mean of
#: the six; dividing by s gave 0.58, 0.42, 0.33 x), the slope of its log against log s 0.34.
#: Over s ** (1/3) on views it was not fitted on (rotated, dendrite, spiral, two views each,
#: 96 to 384 pixels, s = 3 to 11, spiral to 256): 1.0 to 1.8 x, a view's figure moving by
#: 0.85 to 1.27 x from the smallest size to the largest (the raw figure: 1.3 to 2.0 x)
GRAD_PITCH_EXPONENT = 1.0 / 3.0


class BudgetError(ValueError):
    """A budget that cannot be asked for (not positive, unknown quality, no cost model)."""


def load_model(path: str | Path | None = None) -> dict:
    """The cost model written by tools/speed_vs_error.py (see the module docs)."""
    p = Path(path) if path is not None else MODEL_PATH
    try:
        return json.loads(p.read_text())
    except (OSError, ValueError) as e:
        raise BudgetError(f"cost model {p}: {e}") from None


def apply_render(scene: Scene, cand) -> Scene:
    """The scene with candidate (ssaa, pixel_eps, iterations) applied (epsilon per pixel)."""
    n, e, it = cand
    return dataclasses.replace(scene, render=dataclasses.replace(scene.render, ssaa=int(n), pixel_eps=float(e),
                                                                 epsilon="pixel"),
                               julia=dataclasses.replace(scene.julia, iterations=int(it)))


def probe_stride(width: int, height: int, pixels: int = PROBE_PIXELS) -> int:
    """The probe's lattice stride: the largest odd s >= 1 whose lattice (:func:`_lattice_side`
    on each side) holds at least pixels rays (1 when the image itself holds fewer)."""
    s = 1
    while _lattice_side(width, s + 2) * _lattice_side(height, s + 2) >= max(int(pixels), 1):
        s += 2
    return s


def _lattice_side(n: int, s: int) -> int:
    """Lattice rays along an image side of n pixels at the odd stride s: n // s, one fewer
    where that leaves an odd number of pixels over (the lattice is centred on the image, so
    an odd remainder would put every lattice ray half a pixel between two of the image's)."""
    k = n // s
    return k - 1 if (n - s * k) % 2 and k > 1 else k


def _lattice_scene(scene: Scene, s: int) -> Scene:
    """The scene's every s-th ray in each direction, as an image of :func:`_lattice_side`
    (width, s) x (height, s) pixels at s times the pixel angle (the same eye, direction and
    focal length over s, so that its rays are the image's at a pitch of s pixels about the
    centre), the hit threshold pixel_eps / s so that it is the image's per ray; the
    candidates' pixel_eps are scaled by :func:`_lattice_candidate`. The lattice camera keeps
    the scene's zoom and narrows its fov (a vertical span of h s pixels of the image's H);
    where that fov would fall under the validator's MIN_FOV (a scene fov within H / (h s) of
    it), the lattice gets one more row of rays on each side (on the image's outermost rows or
    past its edge), so that its fov is wider than the scene's (:func:`render_probe` drops
    those rows, :func:`_lattice_pad`)."""
    if s == 1:
        return scene
    from ..scene import MIN_FOV
    rs = scene.render
    full = PinholeCamera.from_spec(scene.camera, rs.width, rs.height)
    w, h = _lattice_side(rs.width, s), _lattice_side(rs.height, s)
    zoom = float(scene.camera.zoom)
    fov = math.degrees(2.0 * math.atan(0.5 * h * s / full.focal_px * zoom))
    if fov < MIN_FOV:
        h += 2
        fov = math.degrees(2.0 * math.atan(0.5 * h * s / full.focal_px * zoom))
    spec = dataclasses.replace(scene.camera, position=tuple(float(x) for x in full.position),
                               look_at=tuple(float(x) for x in full.position + full.forward),
                               up=tuple(float(x) for x in full.up), fov=fov, zoom=zoom, distance=1.0)
    return dataclasses.replace(scene, camera=spec, render=dataclasses.replace(rs, width=w, height=h))


def _lattice_pad(scene: Scene, lattice: Scene, s: int) -> int:
    """The rows of rays the lattice holds beyond its own lattice on each side (0 or 1:
    :func:`_lattice_scene`)."""
    return (lattice.render.height - _lattice_side(scene.render.height, s)) // 2 if s > 1 else 0


def _lattice_candidate(cand, s: int) -> tuple:
    n, e, it = cand
    return (n, e / s, it)


def _half_width(d2: np.ndarray, block: int = PROBE_BLOCK) -> float:
    """The 95 % half-width of the mean of d2 (h, w) as an estimate of its population mean:
    1.96 x the standard error of the means of its block x block blocks."""
    h, w = (d2.shape[0] // block) * block, (d2.shape[1] // block) * block
    if h == 0 or w == 0:
        return float(d2.mean())
    per = d2[:h, :w].reshape(h // block, block, w // block, block).mean(axis=(1, 3)).ravel()
    return float(1.96 * per.std(ddof=1) / math.sqrt(per.size)) if per.size > 1 else float(per.mean())


def render_probe(scene: Scene) -> dict:
    """The scene's probe features from a lattice of the image's rays (every
    :func:`probe_stride`-th in each direction, at the image's per-ray hit threshold, shaded
    with the image's shadow offset: its own median hit distance times the image's pixel
    angle, not the lattice's s times wider one): eps_mse, the mean squared difference (8-bit
    units^2) between the two PROBE_SETTINGS renders (how much the hit threshold and
    iterations move the shading; an unbiased sample of the whole image's), its 95 %
    half-width eps_mse_half_width_95 (the spread of blocks of PROBE_BLOCK x PROBE_BLOCK
    rays), and grad_mse, the finer render's high-frequency content at the image's pixel
    scale: the mean squared difference between neighbouring lattice rays (s pixels apart)
    over s ** GRAD_PITCH_EXPONENT. scene: camera distance resolved. Returns {"eps_mse",
    "eps_mse_half_width_95", "grad_mse", "stride", "seconds", "de_evals", "pixels"}."""
    from ..rendering.pipeline import SHADOW_EPS_MIN
    from .accuracy import display8
    t0 = time.perf_counter()
    rs = scene.render
    st = probe_stride(rs.width, rs.height)
    lat = _lattice_scene(scene, st)
    pad = _lattice_pad(scene, lat, st)
    rows = slice(pad, lat.render.height - pad)

    def as_image(stats):   # the shadow offset of the image, whose pixel angle is the lattice's / st
        if stats.shadow_eps is None or st == 1:
            return stats
        return dataclasses.replace(stats, shadow_eps=max(stats.shadow_eps / st, SHADOW_EPS_MIN))
    quiet = logging.getLogger("qjulia.rendering.pipeline")
    level = quiet.level
    quiet.setLevel(logging.ERROR)   # a lattice that misses the set is no news to the user
    ims, ev = [], 0
    try:
        for cand in PROBE_SETTINGS:
            r = render(apply_render(lat, _lattice_candidate(cand, st)), restats=as_image)
            ev += int(r.stats["de_evals"])
            ims.append(display8(r.image)[rows, :, :3].astype(np.float64))
    finally:
        quiet.setLevel(level)
    d2 = ((ims[0] - ims[1]) ** 2).mean(axis=-1)
    fine = ims[1]
    dx, dy = np.diff(fine, axis=1), np.diff(fine, axis=0)
    gn = dx.size + dy.size
    grad = float((dx ** 2).sum() + (dy ** 2).sum()) / max(gn, 1) / st ** GRAD_PITCH_EXPONENT
    return {"eps_mse": float(d2.mean()), "eps_mse_half_width_95": _half_width(d2), "grad_mse": grad,
            "stride": st, "seconds": time.perf_counter() - t0, "de_evals": ev, "pixels": int(d2.size)}


def features(probe: dict) -> np.ndarray:
    """The model's features of a probe: (eps_mse, grad_mse), float64 (2,)."""
    return np.array([probe["eps_mse"], probe["grad_mse"]], np.float64)


def predict_render(probe: dict, model: dict) -> list[dict]:
    """Per candidate of the model: predicted MSE (8-bit units^2) and PSNR (dB) for a scene
    with these probe features (coef . features, times the candidate's "safety" factor: the
    median measured / fitted ratio in training), and the candidate's relative cost."""
    x = features(probe)
    out = []
    for c in model["render"]["candidates"]:
        mse = max(float(np.dot(c["coef"], x)), 1e-12) * c["safety"]
        out.append({"candidate": tuple(c["candidate"]), "predicted_mse": mse,
                    "predicted_psnr_db": 10.0 * math.log10(255.0 ** 2 / mse), "cost": c["cost"]})
    return out


def choose_render(scene: Scene, target_psnr: float, *, model: dict | None = None,
                  max_ssaa: int | None = None) -> tuple[Scene, dict]:
    """The cheapest candidate predicted to meet target_psnr (dB) for this scene (camera
    distance resolved), among those at most max_ssaa (None: all). Returns (scene with the
    choice applied, info: target, choice, its predicted PSNR, the probe's seconds and DE
    evaluations, met_prediction False when no candidate is predicted to meet the budget: then
    the most accurate one is chosen; predictions: every candidate's, the cap's or not)."""
    if not (target_psnr > 0 and math.isfinite(target_psnr)):
        raise BudgetError(f"target PSNR must be a positive number of dB, got {target_psnr}")
    model = load_model() if model is None else model
    probe = render_probe(scene)
    preds = predict_render(probe, model)
    pool = [p for p in preds if max_ssaa is None or p["candidate"][0] <= max_ssaa] or preds
    ok = [p for p in pool if p["predicted_psnr_db"] >= target_psnr + RENDER_MARGIN_DB]
    best = min(ok, key=lambda p: p["cost"]) if ok else max(pool, key=lambda p: p["predicted_psnr_db"])
    n, e, it = best["candidate"]
    info = {"target_psnr_db": float(target_psnr), "ssaa": int(n), "pixel_eps": float(e), "iterations": int(it),
            "predicted_psnr_db": best["predicted_psnr_db"], "predicted_cost": best["cost"],
            "met_prediction": bool(ok), "probe_s": probe["seconds"], "probe_de_evals": probe["de_evals"],
            "probe_eps_mse": probe["eps_mse"], "probe_grad_mse": probe["grad_mse"], "predictions": preds}
    return apply_render(scene, best["candidate"]), info


#: the iso-level (in voxels) of a --tolerance mesh. The default level (half a voxel) is a level
#: set of the distance estimate, and the DE underestimates the distance to the set's boundary
#: by a factor of 1 to 9 (median 1.8 at the vertices of basilica at 128; a brute-force dense
#: sampling of the boundary): such a mesh sits up to 4.6 voxels outside the boundary, and the
#: error falls slowly with the grid. At a tenth of a voxel the mesh follows the boundary within
#: about a voxel (basilica 128 at 60 mm: 0.43 / 0.55 mm both ways, against 1.34 / 1.24 at half
#: a voxel); below it thin parts fall between the samples (1.5 mm at 0.05, 2.9 mm at 0.02).
BUDGET_LEVEL_VOXELS = 0.1
#: the probe's resolution: a raw mesh at BUDGET_LEVEL_VOXELS measured against the converged
#: surface (:mod:`qjulia.validate.surface`), its error scaled with the voxel (error ~ 1 / n)
PROBE_RESOLUTION = 96
PROBE_RAYS = 6000
#: the probe's prediction is multiplied by this (the largest measured / predicted ratio on
#: the three bundled scenes at T = 1.1 and 0.5 mm was under it)
PROBE_SAFETY = 1.3
#: the share of the tolerance a probed budget leaves to the simplifier
PROBE_SIMPLIFY_SHARE = 0.2


def with_budget_level(scene: Scene, resolution: int) -> Scene:
    """The scene at resolution with its mesh level BUDGET_LEVEL_VOXELS of that grid's voxel."""
    from ..meshing.pipeline import mesh_grid
    ms = dataclasses.replace(scene.mesh, resolution=int(resolution), level="auto")
    h = mesh_grid(dataclasses.replace(scene, mesh=ms), int(resolution)).h
    return dataclasses.replace(scene, mesh=dataclasses.replace(ms, level=BUDGET_LEVEL_VOXELS * h))


def probe_mesh(scene: Scene, *, resolution: int = PROBE_RESOLUTION, rays: int = PROBE_RAYS) -> dict:
    """The mesh budget's probe: a raw mesh of the scene at resolution (level
    BUDGET_LEVEL_VOXELS voxels) measured against the converged surface both ways
    (:func:`qjulia.validate.surface.surface_errors`), in mm at scene.print.size_mm. Returns
    {"resolution", "raw_max_mm" (the larger of the two measured maxima), "measured" (the
    figures), "seconds"}."""
    from ..meshing.pipeline import mesh
    from .surface import surface_errors
    t0 = time.perf_counter()
    quiet = logging.getLogger("qjulia.meshing.pipeline")
    level = quiet.level
    quiet.setLevel(logging.ERROR)   # the probe's warnings are the final mesh's to give
    try:
        res = mesh(with_budget_level(scene, resolution), simplify=False)
    finally:
        quiet.setLevel(level)
    m = surface_errors(res, scene.julia, rays=rays)
    return {"resolution": int(resolution), "raw_max_mm": float(m["max_mm"]), "measured": m,
            "seconds": time.perf_counter() - t0}


def choose_mesh(scene: Scene, tolerance_mm: float, *, model: dict | None = None,
                probe: dict | None = None) -> tuple[Scene, dict]:
    """Resolution and simplification tolerance for a mesh whose symmetric Hausdorff distance
    to the converged surface is predicted to be at most tolerance_mm at the print size
    (scene.print.size_mm). The model's table gives the largest error measured in training at
    each resolution for an 80 mm print (errors scale with the print size; between the swept
    resolutions the table is interpolated log-log, beyond the finest extrapolated with its
    last slope, below the coarsest with its first: never flat). The coarsest resolution (a multiple of 16) whose predicted error leaves
    simplify_share of the budget to the simplifier is chosen; the simplifier gets the rest,
    so that the predicted raw error plus the simplification bound is at most tolerance_mm (0,
    meaning no simplification, when even the finest grid is predicted over it). Returns
    (scene with mesh.resolution set, info).

    With probe (:func:`probe_mesh` of this scene) the prediction is the scene's own: its
    measured raw error scaled with the voxel (raw(n) = PROBE_SAFETY * raw_max_mm *
    probe resolution / n); the coarsest resolution with raw(n) at most (1 -
    PROBE_SIMPLIFY_SHARE) of the tolerance is chosen, meshed at BUDGET_LEVEL_VOXELS voxels
    (:func:`with_budget_level`), and the simplifier gets the tolerance less raw(n)."""
    if not (tolerance_mm > 0 and math.isfinite(tolerance_mm)):
        raise BudgetError(f"tolerance must be a positive number of mm, got {tolerance_mm}")
    if probe is not None:
        return _choose_probed(scene, float(tolerance_mm), probe)
    model = load_model() if model is None else model
    mm = model["mesh"]
    scale = float(scene.print.size_mm) / 80.0
    ln = np.log(np.asarray(mm["resolutions"], np.float64))
    lh = np.log(np.asarray(mm["hausdorff_mm_at_80"], np.float64) * scale)
    slope = (lh[-1] - lh[-2]) / (ln[-1] - ln[-2]) if len(ln) > 1 else -1.0
    slope = min(slope, -0.25)   # never predict that a finer grid stops helping
    first = (lh[1] - lh[0]) / (ln[1] - ln[0]) if len(ln) > 1 else -1.0
    first = min(first, -0.25)   # nor that a coarser one is as good as the coarsest measured

    def predict(n: int) -> float:
        x = math.log(n)
        if x < ln[0]:
            return float(math.exp(lh[0] + first * (x - ln[0])))
        return float(math.exp(np.interp(x, ln, lh) if x <= ln[-1] else lh[-1] + slope * (x - ln[-1])))
    room = (1.0 - mm["simplify_share"]) * tolerance_mm
    chosen = next((n for n in range(16, 4097, 16) if predict(n) <= room), None)
    met = chosen is not None
    n = chosen if met else 4096
    raw = predict(n)
    # by construction raw + simplification <= tolerance: the simplifier gets what is left, and
    # none of it (no simplification) when the raw mesh alone is predicted over the budget
    simp = max(tolerance_mm - raw, 0.0)
    info = {"tolerance_mm": float(tolerance_mm), "resolution": int(n), "predicted_raw_mm": raw,
            "simplify_tolerance_mm": simp, "met_prediction": met}
    return dataclasses.replace(scene, mesh=dataclasses.replace(scene.mesh, resolution=int(n))), info


def _choose_probed(scene: Scene, tol: float, probe: dict) -> tuple[Scene, dict]:
    """choose_mesh from the scene's probe (see there)."""
    e0, n0 = float(probe["raw_max_mm"]), int(probe["resolution"])

    def predict(n: int) -> float:
        return PROBE_SAFETY * e0 * n0 / n
    room = (1.0 - PROBE_SIMPLIFY_SHARE) * tol
    chosen = next((n for n in range(16, 4097, 16) if predict(n) <= room), None)
    met = chosen is not None
    n = chosen if met else 4096
    raw = predict(n)
    info = {"tolerance_mm": tol, "resolution": int(n), "predicted_raw_mm": raw,
            "simplify_tolerance_mm": max(tol - raw, 0.0), "met_prediction": met,
            "level_voxels": BUDGET_LEVEL_VOXELS, "probe": {k: probe[k] for k in ("resolution", "raw_max_mm", "seconds")}}
    return with_budget_level(scene, n), info


#: a measured miss re-meshes at a finer grid at most this many times
MESH_RETRIES = 2


def meet_mesh(scene: Scene, tolerance_mm: float, make, *, chosen: tuple | None = None, say=None,
              retries: int = MESH_RETRIES):
    """Mesh the scene so that its distance to the converged surface, MEASURED both ways
    (:func:`qjulia.validate.surface.surface_errors`), is at most tolerance_mm at
    scene.print.size_mm. The probe (:func:`probe_mesh`) gives the split (:func:`choose_mesh`);
    make(scene, simplify_tolerance_mm or None) meshes it (a MeshResult). When the measured max
    is over the tolerance, the grid is refined as if the whole measured error were the raw
    mesh's (raw(n') = measured * n / n', at most 1 - PROBE_SIMPLIFY_SHARE of the tolerance)
    and meshed again, up to retries times. Returns (result, budget): the choice's info plus
    measured (the last figures), met (measured max <= tolerance) and tries (resolution,
    simplify tolerance, measured max of each). chosen: (scene, info) of choose_mesh with the
    probe when the caller has it already. say(str): progress lines."""
    from .surface import surface_errors
    sc, info = chosen if chosen is not None else choose_mesh(scene, tolerance_mm, probe=probe_mesh(scene))
    tries = []
    while True:
        res = make(sc, info["simplify_tolerance_mm"] or None)
        meas = surface_errors(res, scene.julia, reach_mm=2.5 * tolerance_mm, tolerance_mm=tolerance_mm)
        tries.append({"resolution": info["resolution"], "simplify_tolerance_mm": info["simplify_tolerance_mm"],
                      "max_mm": meas["max_mm"]})
        if say is not None:
            say(f"mesh budget try {len(tries)}: resolution {info['resolution']}, simplified within "
                f"{info['simplify_tolerance_mm']:.3g} mm: measured max {meas['max_mm']:.3g} mm")
        if meas["max_mm"] <= tolerance_mm or len(tries) > retries or info["resolution"] >= 4096:
            break
        room = (1.0 - PROBE_SIMPLIFY_SHARE) * tolerance_mm
        n0 = info["resolution"]
        n = min(4096, max(n0 + 16, 16 * math.ceil(meas["max_mm"] * n0 / room / 16)))
        raw = meas["max_mm"] * n0 / n
        info = {**info, "resolution": n, "predicted_raw_mm": raw, "simplify_tolerance_mm": max(tolerance_mm - raw, 0.0)}
        sc = with_budget_level(scene, n)
    return res, {**info, "measured": meas, "met": bool(meas["max_mm"] <= tolerance_mm), "tries": tries}


#: the escalation's candidates never exceed these: the renderer's largest supersampling (or
#: meet_render's max_ssaa, the memory budget's) and
#: the finest hit threshold tried (a pixel footprint / 256); iterations past 48 change nothing
#: (docs/speed_vs_error.md). What limits a budget there (classic at 256x256, six 32x32 tiles on
#: the surface): the error of ssaa 8 at 1/256 is interior shading, not the silhouette (edge
#: pixels, 29 % of them, hold 25-34 % of the squared error); about half of it goes with ssaa 8
#: -> 16 at the same per-sample threshold, half with a 16x finer threshold at ssaa 8. A finer
#: threshold alone does not converge: at ssaa 4 each halving (per sample 1/1024 ... 1/32768 of
#: a pixel) changed the image by 31.7, 32.0, 32.1, 32.1, 32.5 dB (sub-pixel detail of the
#: fractal surface appears at every scale; the step falls with the samples, 43.8 dB at ssaa
#: 16); more samples converge slowly (ssaa 8 / 16 against 32 at one per-sample threshold:
#: 34.5 / 37.1 dB, a sampling MSE falling as about n^-1.14). Measured on the ladder whose
#: levels past 7 are ssaa 17, 18, 19, 20 (classic at 256x256 as the CLI renders it, the
#: references' 12-tile proxy): ssaa 8 at 1/256, step 0.25, 48 iterations 38.0 dB, ssaa 16 (by
#: reference.render_setting) 41.9 dB, neither certified: the references' steps were 43.0,
#: 44.1, 44.9 dB where the certificate asks for the figure + 10 dB, and the proxy's MSE
#: half-width was as large as the MSE (bounds 31 / 33 dB to inf). So the escalation goes on to
#: ssaa 16 (the renderer's largest, scene.MAX_SSAA) where memory allows it (meet_render's max_ssaa).
#: On the per-render chains of a174c6f (references apart from the render's grid; today one chain
#: per view whose levels share no sample with the level below, under a ninth of their samples
#: with ssaa 1-4 and up to a ninth with ssaa 5-16: reference.reference_ssaa), `--target-psnr 40` at 256x256
#: tried ssaa 4, 6, 8, 12 and 16 (31.9, 33.5, 35.4, 38.6 dB, the first four certified) and
#: measured the ssaa-16 try (1/256, step 0.25, 48 iterations) at 40.68, 40.75, 40.92, 40.98,
#: 40.71, 40.53 dB against levels 8-13 (ssaa 18-28; uncertified: the last step 49.4 dB) and,
#: two levels past measure's default, 40.30 and 40.04 dB against levels 14 and 15 (ssaa 30, 32;
#: steps 49.9, 50.9 dB): the figure falls about 0.25 dB a level as finer thresholds show
#: finer detail: a figure over the target, not certified, so that budget is NOT met (:func:`meets`)
MAX_SSAA = SCENE_MAX_SSAA
MIN_PIXEL_EPS = 1.0 / 256
MAX_CANDIDATE_ITERATIONS = 48
#: the escalation stops when two successive settings improve the measured figure by less
#: than this (dB): the limit this renderer reaches on the scene
STALL_DB = 0.2


def _escalation(first: tuple, step: float, max_ssaa: int = MAX_SSAA):
    """The settings (ssaa, pixel_eps, step_scale, iterations) tried after first (ssaa,
    pixel_eps, iterations at the scene's step): each the next refinement level at least as
    fine as the last in every setting, supersampling capped at max_ssaa (at most MAX_SSAA) and
    iterations at MAX_CANDIDATE_ITERATIONS, until the hit threshold passes MIN_PIXEL_EPS."""
    from .reference import ladder_level, level_of
    n, e, it = first
    cur = (int(n), float(e), float(step), int(it))
    k = level_of(*cur)
    while True:
        L = ladder_level(k)
        nxt = (max(cur[0], min(L["ssaa"], max_ssaa, MAX_SSAA)), min(cur[1], L["pixel_eps"]), min(cur[2], L["step_scale"]),
               max(cur[3], min(L["iterations"], MAX_CANDIDATE_ITERATIONS)))
        if nxt[1] < MIN_PIXEL_EPS:
            return
        if nxt != cur:
            yield nxt
            cur = nxt
        k += 1


def _with(scene: Scene, s: tuple) -> Scene:
    n, e, k, it = s
    return dataclasses.replace(scene, render=dataclasses.replace(scene.render, ssaa=int(n), pixel_eps=float(e),
                                                                 epsilon="pixel", step_scale=float(k)),
                               julia=dataclasses.replace(scene.julia, iterations=int(it)))


def _recalibrated(preds: dict, s: tuple, measured_db: float, target: float, tried: list,
                  max_ssaa: int = MAX_SSAA):
    """After a try s (ssaa, pixel_eps, step, iterations: a model candidate at the scene's step)
    measured short of the target: the model's predictions shifted by what that measurement
    showed (every candidate's predicted PSNR moved by measured - predicted of s) and the
    cheapest candidate dearer than s, at least as fine in every setting and at most max_ssaa,
    that then meets the target with RENDER_MARGIN_DB to spare, as a setting at s's step; None
    when there is none (the ladder's escalation follows)."""
    own = preds.get((s[0], s[1], s[3]))
    if own is None:
        return None
    shift = measured_db - own["predicted_psnr_db"]
    ok = [p for p in preds.values() if p["cost"] > own["cost"]
          and s[0] <= p["candidate"][0] <= max_ssaa and p["candidate"][1] <= s[1] and p["candidate"][2] >= s[3]
          and p["predicted_psnr_db"] + shift >= target + RENDER_MARGIN_DB
          and (p["candidate"][0], p["candidate"][1], s[2], p["candidate"][2]) not in tried]
    if not ok:
        return None
    n, e, it = min(ok, key=lambda p: p["cost"])["candidate"]
    return (n, e, s[2], it)


#: a try measured at or above the target whose reference is not shown converged is measured
#: again against up to this many reference levels past the finest its measurement rendered
#: (measure's default: the setting's level + 6), which is where the certificate stands or
#: falls: classic at 256x256, ssaa 16 at 1/256: 40.53 dB uncertified at level 13 (the last
#: step 49.4 dB), 40.30 and 40.04 dB at levels 14 and 15 (steps 49.9, 50.9 dB; the figure still
#: moving 0.26 dB a level). Each level renders about 1.2 x the DE evaluations of the one below
#: (on the references' proxy of tiles past PROXY_SAMPLES)
EXTRA_LEVELS = 2
#: the rule's cost cap: at most this many tries of one budget are measured against
#: EXTRA_LEVELS more reference levels (the first ones at or above the target uncertified);
#: the others are judged by their own measurement. So the rule adds at most EXTRA_LEVELS
#: reference levels to a budget (classic at 96x96, --target-psnr 32.5, without the cap: six
#: tries each measured two levels further, up to level 15, ssaa 32 at 96x96: 1.2 G DE
#: evaluations of references for 0.43 G of renders; the references are shared by the tries of
#: a view, so that a level counts once). The levels it adds are counted in the budget's cost
#: (extra_de_evals: what the user pays past the tries' own measurements)
EXTENDED_TRIES_MAX = 1


def meets(m, target: float) -> bool:
    """Whether a measurement (a reference.Measurement, or a dict with its psnr_db and certified)
    meets target (dB): its figure is at least the target AND its reference is certified."""
    psnr, cert = (m["psnr_db"], m["certified"]) if isinstance(m, dict) else (m.psnr_db, m.certified)
    return bool(cert and psnr >= target)


def judged(m, target: float, remeasure):
    """The measurement a budget judges a try by: m itself when it is certified or under the
    target (a choice: a figure under the target is not extended, the ladder goes on; finer
    references as a rule lower a figure, though they can raise it a little: 40.68 to 40.98 dB
    over levels 8-11 in MAX_SSAA's comment), else remeasure(max_level) with max_level = m.reference_level + EXTRA_LEVELS (measure stops
    at the first certified level, so that the result does not depend on the target). Returns
    (the measurement, the reference levels added: 0 when m is kept)."""
    if m.certified or not m.psnr_db >= target:
        return m, 0
    m2 = remeasure(int(m.reference_level) + EXTRA_LEVELS)
    return m2, int(m2.reference_level) - int(m.reference_level)


def _try_row(s: tuple, m, extra: int, de_evals: int, target: float) -> dict:
    """One try's record: its setting, its figure with its bounds, its certificate (why_not,
    the last reference step and the figure's last change, which say why it is missing), the
    reference level it reached (extra_levels of them added by :func:`judged`) and met."""
    last = m.levels[-1] if m.levels else {}
    return {"ssaa": int(s[0]), "pixel_eps": float(s[1]), "step_scale": float(s[2]), "iterations": int(s[3]),
            "psnr_db": m.psnr_db, "psnr_low_db": m.psnr_low_db, "psnr_high_db": m.psnr_high_db,
            "certified": bool(m.certified), "why_not": m.why_not, "delta_db": m.delta_db,
            "delta_prev_db": float(getattr(m, "delta_prev_db", math.nan)), "step_psnr_db": last.get("step_psnr_db"), "reference_level": int(m.reference_level),
            "extra_levels": int(extra), "de_evals": int(de_evals), "met": meets(m, target)}


def meet_render(scene: Scene, target_psnr: float, *, model: dict | None = None, cache_dir=None,
                backend: str = "numba", progress=None, say=None, max_tries: int = 12, measured=None,
                max_ssaa: int = MAX_SSAA, render_progress=None):
    """Render the scene (camera distance resolved) so that its PSNR, MEASURED against a
    certified reference (:func:`qjulia.validate.reference.measure`), is at least target_psnr
    (dB). The probe's prediction (:func:`choose_render`) gives the first setting; each try is
    rendered, measured and judged (:func:`judged`: a figure at or above the target without a
    certificate is measured against up to EXTRA_LEVELS more reference levels, for at most
    EXTENDED_TRIES_MAX tries of the budget: the cost cap; the others are judged by their own
    measurement, and counted in tries_capped); every try is measured against the same
    references (one chain per scene, view and size: reference.reference_ssaa); it meets the
    target only when its figure is at least the target AND certified (:func:`meets`). While
    none does, the model's cheapest candidate that meets the target once its predictions are
    shifted by the latest measurement (:func:`_recalibrated`, while there is one), then the
    next finer settings of :func:`_escalation` are rendered and measured, until one meets the
    target, the ladder reaches the renderer's limit (max_ssaa, at most MAX_SSAA: the caller's
    memory budget; and MIN_PIXEL_EPS), the figure stalls (two tries under STALL_DB apart) or
    max_tries.

    Returns (result, info): the render that met the target, else the best measured one (the
    highest figure, certified or not: the finest image the ladder found), and info:
    target_psnr_db; met (a try met the target: certified, figure >= target); why_stopped
    ("met", "limit", "stalled", "tries"); the returned render's figures (psnr_db, its bounds,
    certified, why_not) and setting (ssaa, pixel_eps, step_scale, iterations); tries (each
    try's record: setting, figure, bounds, certified, why_not, step_psnr_db, delta_db, delta_prev_db,
    reference_level, extra_levels, extension_capped, de_evals, met); best_measured (the record of the try with
    the highest figure) and best_certified (of the certified try with the highest figure, None
    when no try was certified); max_ssaa; the prediction (predicted_psnr_db, met_prediction,
    predicted_first); de_evals_total (the tries' renders) and the probe's figures;
    extended_tries_max, extra_levels_max (the cap), tries_capped, extra_reference_levels (the
    levels only the rule's extension rendered: no try's own measurement reached them) and
    extra_de_evals (their DE evaluations); reference_levels (every level any try's measurement or
    extension rendered, each once: one chain per view) and reference_de_evals (their DE
    evaluations: with de_evals_total and the probe, what the budget costs; a try whose figure
    `measured` gave counts no level). progress(k) / say: as for
    measure; render_progress(i): the Reporter try i's render reports to (1, 2, ...), or None.
    measured: None, or a function of a setting (ssaa, pixel_eps, step_scale, iterations)
    giving the Measurement of that very render made before (the report's sweep, against the
    same references), or None to measure; a figure it gives at or above the target
    uncertified is measured again here (:func:`judged`)."""
    from ..rendering.pipeline import render as _render
    from .accuracy import per_pixel_hits
    from .reference import measure
    max_ssaa = max(1, min(int(max_ssaa), MAX_SSAA))
    plain_levels, extra_de, extended, capped = set(), {}, 0, 0
    rendered = {}   # every reference level any try's measurement rendered -> its DE evaluations
    chosen, info = choose_render(scene, target_psnr, model=model, max_ssaa=max_ssaa)
    first = (min(info["ssaa"], max_ssaa), info["pixel_eps"], info["iterations"])
    step = float(scene.render.step_scale)
    settings = [(first[0], first[1], step, first[2])]
    esc = _escalation(first, step, max_ssaa)
    preds = {p["candidate"]: p for p in info.pop("predictions")}
    tries, best, best_cert = [], None, None
    why = "tries"
    memo = {}   # the tries share their references
    while True:
        s = settings[-1]
        sc = _with(scene, s)
        res = None   # (the last try's buffers go, unless it is the best: two renders at most)
        res = _render(sc, backend=backend,
                      progress=None if render_progress is None else render_progress(len(tries) + 1))
        hit, t = per_pixel_hits(res.hits.hit, res.hits.t, sc.render.ssaa)
        ms = (s[0], s[1], float(res.stats["step_scale"]), s[3])

        def remeasure(max_level=None, res=res, hit=hit, t=t, ms=ms):
            return measure(res.image[..., :3], hit, t, res.scene, ms, max_level=max_level, cache_dir=cache_dir,
                           backend=backend, progress=progress, say=say, memo=memo)
        m = None if measured is None else measured(s)
        m = remeasure() if m is None else m
        plain_levels.update(range(int(m.setting_level) + 1, int(m.reference_level) + 1))
        rendered.update(_level_evals(m))
        wants = not m.certified and m.psnr_db >= target_psnr   # the rule would measure it further
        held = wants and extended >= EXTENDED_TRIES_MAX        # the cap: judged by its own measurement
        if held:
            extra, capped = 0, capped + 1
        else:
            m, extra = judged(m, target_psnr, remeasure)
            extended += bool(wants)
            extra_de.update({int(lv["level"]): int(lv["de_evals"]) for lv in m.levels
                             if "level" in lv and lv["level"] > m.reference_level - extra})
            rendered.update(_level_evals(m))
        del remeasure   # (its defaults hold this try's render: gone with res, unless it is the best)
        row = _try_row(s, m, extra, int(res.stats["de_evals"]), target_psnr)
        row["extension_capped"] = bool(held)
        tries.append(row)
        if best is None or m.psnr_db > best[1].psnr_db:
            best = (res, m, s)
        if m.certified and (best_cert is None or m.psnr_db > best_cert["psnr_db"]):
            best_cert = row
        if say is not None:
            say(f"budget try {len(tries)}: ssaa {s[0]}, pixel_eps {s[1]:g}, step {s[2]:.3g}, {s[3]} iterations: "
                f"measured {m.psnr_db:.2f} dB, " + ("certified" if m.certified else "not certified")
                + (f" ({extra} more reference level{'s' if extra != 1 else ''})" if extra else "")
                + (" (the cost cap: not measured further)" if held else ""))
        if row["met"]:
            why = "met"
            best = (res, m, s)
            break
        if len(tries) >= 3 and max(r["psnr_db"] for r in tries[-2:]) - tries[-3]["psnr_db"] < STALL_DB:
            why = "stalled"
            break
        if len(tries) >= max_tries:
            break
        # while the tries are the model's candidates, each miss shifts its predictions again
        nxt = _recalibrated(preds, s, m.psnr_db, target_psnr, settings, max_ssaa) if s[2] == step else None
        if nxt is None:
            nxt = next(esc, None)
            last = settings[-1]
            while nxt is not None and (nxt in settings or nxt[0] < last[0] or nxt[1] > last[1]
                                       or nxt[2] > last[2] or nxt[3] < last[3]):
                nxt = next(esc, None)   # at least as fine as the last try in every setting
        if nxt is None:
            why = "limit"
            break
        settings.append(nxt)
    res, m, s = best
    res.stats["measured_error"] = m.as_dict()
    best_measured = max(tries, key=lambda r: r["psnr_db"])
    out = {"target_psnr_db": float(target_psnr), "met": meets(m, target_psnr), "why_stopped": why,
           "psnr_db": m.psnr_db, "psnr_low_db": m.psnr_low_db, "psnr_high_db": m.psnr_high_db,
           "certified": bool(m.certified), "why_not": m.why_not, "ssaa": int(s[0]), "pixel_eps": float(s[1]),
           "step_scale": float(s[2]), "iterations": int(s[3]), "max_ssaa": max_ssaa,
           "best_measured": best_measured, "best_certified": best_cert,
           "predicted_psnr_db": info["predicted_psnr_db"], "met_prediction": info["met_prediction"],
           "predicted_first": list(first), "tries": tries,
           "de_evals_total": int(sum(r["de_evals"] for r in tries)),
           "extended_tries_max": EXTENDED_TRIES_MAX, "extra_levels_max": EXTRA_LEVELS, "tries_capped": capped,
           "extra_reference_levels": sorted(k for k in extra_de if k not in plain_levels),
           "extra_de_evals": int(sum(v for k, v in extra_de.items() if k not in plain_levels)),
           "reference_levels": sorted(rendered), "reference_de_evals": int(sum(rendered.values())),
           **{k: info[k] for k in ("probe_s", "probe_de_evals", "probe_eps_mse", "probe_grad_mse")}}
    return res, out


def _level_evals(m) -> dict:
    """A Measurement's reference levels as {level: DE evaluations} (each level once: the
    references are one chain per scene, view and size, so a level is the same render whichever
    try asked for it)."""
    return {int(lv["level"]): int(lv["de_evals"]) for lv in m.levels if "level" in lv and "de_evals" in lv}


def _setting_text(r: dict) -> str:
    return (f"ssaa {r['ssaa']}, pixel_eps {r['pixel_eps']:g}, step {r['step_scale']:.3g}, "
            f"{r['iterations']} iterations")


def _digits(x: float, ref: float, least: int = 2) -> int:
    """Decimals (least..8) with which x and ref, printed, keep their order (a figure 39.996
    against a target of 40 prints 39.996, never 40.00): a message's numbers never contradict
    the decision they explain."""
    for d in range(least, 9):
        a, b = round(x, d), round(ref, d)
        if (a < b) == (x < ref) and (a > b) == (x > ref):
            return d
    return 8


def _figure_text(r: dict, target: float | None = None) -> str:
    d = 2 if target is None or not math.isfinite(r["psnr_db"]) else _digits(r["psnr_db"], target)
    return f"{r['psnr_db']:.{d}f} dB (bounds {r['psnr_low_db']:.1f} to {r['psnr_high_db']:.1f})"


def why_uncertified(r: dict) -> str:
    """Why a try's figure (a try record of :func:`meet_render`) is not certified, with the
    numbers of the test that failed (qjulia.validate.reference.measure's certificate)."""
    from .reference import MARGIN_DB
    at = f"at reference level {r['reference_level']}"
    if r.get("why_not") == "figure":
        return f"{figure_moves_text(r.get('delta_prev_db'), r.get('delta_db'))}, {at}"
    sp = r.get("step_psnr_db")
    need = r["psnr_db"] + MARGIN_DB
    k = 1 if sp is None or not (math.isfinite(sp) and math.isfinite(need)) else _digits(sp, need, 1)
    last = "" if sp is None else f" ({sp:.{k}f} dB)"
    return (f"the last two references agree less{last} than the figure + {MARGIN_DB:g} dB "
            f"({need:.{k}f}), {at}")


def figure_moves_text(prev, last) -> str:
    """Why the figure test failed, from the figure's moves (dB) at the last two refinements
    (prev, last; None or NaN: not known): "the figure still moved A then B dB at the last two
    reference levels (over 0.25 at one of them)", each move printed with the decimals that keep
    its order against FIGURE_TOL_DB."""
    from .reference import FIGURE_STEPS, FIGURE_TOL_DB
    return f"the figure still moved {figure_moves(prev, last)} (over {FIGURE_TOL_DB:g} at one of the last {FIGURE_STEPS})"


def figure_moves(prev, last) -> str:
    """The figure's moves (dB) at the last two refinements as the messages print them (prev,
    last; None or NaN: not known, left out): "A then B dB at the last 2 reference levels", "B dB
    at the last reference level" or "at the last reference level", each move with the decimals
    that keep its order against FIGURE_TOL_DB (0.2499 is not printed 0.25)."""
    from .reference import FIGURE_TOL_DB
    ds = [abs(float(d)) for d in (prev, last) if d is not None and math.isfinite(float(d))]
    moved = " then ".join(f"{d:.{_digits(d, FIGURE_TOL_DB)}f}" for d in ds)
    where = "at the last reference level" if len(ds) < 2 else f"at the last {len(ds)} reference levels"
    return f"{moved + ' dB ' if ds else ''}{where}"


def budget_message(b: dict) -> str:
    """The line that reports a met or missed render budget (the info of :func:`meet_render`),
    built from its figures only: "met" exactly when a try's figure is at least the target
    and certified (b["met"]); otherwise NOT met, with the best measured figure (and, when it
    is not certified, why not, and the best certified one). The prediction is quoted only as
    a prediction of a met budget's first choice."""
    T = b["target_psnr_db"]
    n = len(b["tries"])
    tried = f"{n} setting{'s' if n != 1 else ''} rendered and measured"
    xl = b.get("extra_reference_levels") or []
    if xl:
        tried += (f", {len(xl)} more reference level{'s' if len(xl) != 1 else ''} for an uncertified figure "
                  f"({b.get('extra_de_evals', 0):,} DE evaluations)")
    if b["met"]:
        low = ("" if b["psnr_low_db"] >= T else f"; the lower bound {b['psnr_low_db']:.1f} dB is under the target")
        return (f"budget {T:g} dB met as measured against a certified reference: {_figure_text(b)} with "
                f"{_setting_text(b)} ({tried}; the probe predicted {b['predicted_psnr_db']:.1f} dB for its first "
                f"choice{low})")
    bm, bc = b["best_measured"], b["best_certified"]
    if bm["certified"]:   # then it is also the best certified, and under the target
        part = f"the best measured (the image written) is {_figure_text(bm, T)} with {_setting_text(bm)}, certified"
    else:
        reach = "reaches the target but is not certified" if bm["psnr_db"] >= T else "not certified"
        part = (f"the best measured (the image written) is {_figure_text(bm, T)} with {_setting_text(bm)}, {reach}: "
                f"{why_uncertified(bm)}; "
                + (f"the best certified is {_figure_text(bc, T)} with {_setting_text(bc)}" if bc is not None
                   else "no try's figure is certified"))
    lim = b.get("max_ssaa", MAX_SSAA)
    why = {"limit": f"the settings end at the renderer's limit (ssaa {lim}, pixel_eps 1/{round(1 / MIN_PIXEL_EPS)})",
           "stalled": "finer settings stopped improving it", "tries": "the tries ran out"}[b["why_stopped"]]
    cap = "" if lim >= MAX_SSAA else (f"; the memory budget held the tries to ssaa {lim} (--max-memory-gb; "
                                      f"ssaa {MAX_SSAA} would need more)")
    held = b.get("tries_capped", 0)
    if held:
        cap += (f"; the cost cap: {b.get('extended_tries_max', EXTENDED_TRIES_MAX)} try per budget measured against "
                f"up to {b.get('extra_levels_max', EXTRA_LEVELS)} more reference levels, {held} more at or above the "
                f"target uncertified judged by their own measurement")
    return f"budget {T:g} dB NOT met (met means at least {T:g} dB, certified): {part} ({tried}; {why}{cap})"
