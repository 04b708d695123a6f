"""Speed against error: how long for how good, measured against references shown to converge;
fits the error-budget cost model (qjulia/validate/budget_model.json) and checks the budgets.

    python tools/speed_vs_error.py examples/classic.toml examples/crane.toml examples/basilica.toml --out docs

Renders (two views per scene): a reference sequence (qjulia.validate.accuracy:
eps halving, iterations doubling, supersampling rising) with each step's difference, every
budget candidate (supersampling x pixel_eps x iterations) with its PSNR and SSIM on the 8-bit
image, silhouette IoU and depth error in pixel footprints against the finest reference, the
probe, and three PSNR budgets chosen by a model fitted without the scene.
Meshes: a reference sequence (resolution doubling at the scene's iterations), raw and
simplified meshes at several resolutions (each in its own process, so its peak RSS is its
own) with exact point-to-surface distances in mm at the 80 mm print (symmetric Hausdorff,
mean, p99) and the silhouette IoU against the march, and three tolerance budgets.
Times: medians of --repeats warm runs (compilation excluded); references are cached under
--cache by a hash of the scene and settings.
"""
from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from qjulia import Scene, render  # noqa: E402
from qjulia.march.framing import frame_scene  # noqa: E402
from qjulia.validate import accuracy as A  # noqa: E402
from qjulia.validate import budget as B  # noqa: E402


# ----------------------------------------------------------------------------
# helpers

def _key(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]


def with_render(scene: Scene, **kw) -> Scene:
    return dataclasses.replace(scene, render=dataclasses.replace(scene.render, **kw))


def with_julia(scene: Scene, **kw) -> Scene:
    return dataclasses.replace(scene, julia=dataclasses.replace(scene.julia, **kw))


def with_mesh(scene: Scene, **kw) -> Scene:
    return dataclasses.replace(scene, mesh=dataclasses.replace(scene.mesh, **kw))


def base_render_scene(scene: Scene, size: int) -> Scene:
    """The sweep's base: size x size, no supersampling or shadows, and the camera distance
    fixed once (auto framing would move the eye from one sweep point to the next)."""
    return frame_scene(with_render(scene, width=size, height=size, ssaa=1, shadows="none"))[0]


# ----------------------------------------------------------------------------
# render sweep: references shown to converge, every budget candidate, the probe

VIEWS = (None, (60.0, 20.0))   # the scene's own camera, and an orbit (azimuth, elevation) degrees


def view_scene(scene: Scene, size: int, view) -> Scene:
    from qjulia.march.camera import orbit_spec
    s = scene if view is None else dataclasses.replace(scene, camera=orbit_spec(scene.camera, *view))
    return base_render_scene(s, size)


def render_view(s: Scene, repeats: int, cache: Path) -> dict:
    """One view: every candidate's cost and its errors MEASURED against a certified reference
    (:func:`qjulia.validate.reference.measure`: the ladder run until two successive references
    agree to the figure + 10 dB; references cached under cache / "references" and shared by the
    candidates: one chain per view, :func:`qjulia.validate.reference.reference_ssaa`, each level
    sharing no sample with the level below and under a ninth of its samples with the ssaa 1-4
    candidates' grids, up to a ninth with ssaa 5-16: +0.05 to +0.08 dB measured at ssaa 6 and 8),
    the probe, and the levels rendered (one row per level and grid) with the step from the level below on the same chain."""
    from qjulia.validate.reference import measure
    memo, rows, levels = {}, [], {}
    B.render_probe(s)   # warm (compiles the lattice size's kernels once)
    probe = min((B.render_probe(s) for _ in range(repeats)), key=lambda p: p["seconds"])
    for cand in B.RENDER_CANDIDATES:
        sc = B.apply_render(s, cand)
        times, res = [], None
        for _ in range(repeats):
            t0 = time.perf_counter()
            res = render(sc)
            times.append(time.perf_counter() - t0)
        hit, t = A.per_pixel_hits(res.hits.hit, res.hits.t, cand[0])
        setting = (cand[0], cand[1], float(res.stats["step_scale"]), cand[2])
        m = measure(res.image[..., :3], hit, t, res.scene, setting, cache_dir=cache / "references", memo=memo)
        below = None   # a (level, ssaa) is reached from several chains: its step is from the level below
        for lv in m.levels:   # in rising level (measure's order)
            levels[(lv["level"], lv["ssaa"], below)] = {**{k: v for k, v in lv.items() if k != "measured_psnr_db"},
                                                        "from_ssaa": below}
            below = lv["ssaa"]
        mse = 255.0 ** 2 / 10 ** (m.psnr_db / 10)
        rows.append({"candidate": list(cand), "label": f"ssaa={cand[0]} eps={cand[1]:g}px it={cand[2]}",
                     "seconds": float(np.median(times)), "de_evals": int(res.stats["de_evals"]), "mse": mse,
                     "ssim": m.ssim, "iou": m.iou, "depth_mean_px": m.depth_mean_px, **_figures(m)})
    stepped = {k[:2] for k in levels if k[2] is not None}   # a chain's first row, where another chain has a step
    refs = [levels[k] for k in sorted(levels, key=lambda k: (k[0], k[1], -1 if k[2] is None else k[2]))
            if k[2] is not None or k[:2] not in stepped]
    steps = [{"from_level": b["level"] - 1, "from_ssaa": b["from_ssaa"], "ssaa": b["ssaa"], "psnr_db": b["step_psnr_db"]}
             for b in refs if b.get("step_psnr_db") is not None]
    return {"references": refs, "steps": steps, "probe": probe, "rows": rows}


def _figures(m) -> dict:
    """A Measurement's figures as a sweep row keeps them: the figure, its bounds, the
    certificate (why_not, the figure's last two changes, the last reference step) and the finest
    reference level."""
    return {"psnr_db": m.psnr_db, "psnr_low_db": m.psnr_low_db, "psnr_high_db": m.psnr_high_db,
            "certified": bool(m.certified), "why_not": m.why_not, "delta_db": m.delta_db,
            "delta_prev_db": m.delta_prev_db, "step_psnr_db": m.levels[-1].get("step_psnr_db") if m.levels else None,
            "reference_level": int(m.reference_level)}


def _as_measurement(f: dict, setting: tuple):
    """A row's figures (:func:`_figures`) as the Measurement meet_render and budget.judged take."""
    from qjulia.validate.reference import Measurement, level_of
    return Measurement(psnr_db=f["psnr_db"], psnr_low_db=f["psnr_low_db"], psnr_high_db=f["psnr_high_db"],
                       delta_db=f.get("delta_db", float("nan")), ratio=float("nan"), ssim=f.get("ssim"),
                       iou=f.get("iou", float("nan")), depth_mean_px=f.get("depth_mean_px", float("nan")),
                       certified=f["certified"], why_not=f.get("why_not"),
                       levels=[{"step_psnr_db": f.get("step_psnr_db")}], reference_level=f["reference_level"],
                       setting_level=level_of(*setting), delta_prev_db=f.get("delta_prev_db", float("nan")))


def judged_row(row: dict, s: Scene, target: float, cache: Path):
    """A swept row's measurement as a budget judges it (:func:`qjulia.validate.budget.judged`,
    the rule meet_render applies to its tries): the row's own figures, or, when they are at or
    above target uncertified, the same render (rendered again: deterministic) measured against
    budget.EXTRA_LEVELS more reference levels (the references cached under cache / "references",
    shared with meet_render's tries). The extension does not depend on the target: it is
    computed once and kept in row["extended"] (the JSON), with extra_de_evals, the DE
    evaluations of the levels it rendered past the row's own. Returns (the measurement, the
    DE evaluations the judging added: 0 when the row's own figures were kept)."""
    from qjulia.validate.reference import measure
    n, e, it = row["candidate"]
    step = float(s.render.step_scale)
    setting = (n, e, step, it)

    def remeasure(max_level):
        if row.get("extended") is None or row["extended"]["max_level"] != max_level:
            res = render(B.apply_render(s, (n, e, it)))
            hit, t = A.per_pixel_hits(res.hits.hit, res.hits.t, n)
            m = measure(res.image[..., :3], hit, t, res.scene, (n, e, float(res.stats["step_scale"]), it),
                        max_level=max_level, cache_dir=cache / "references")
            row["extended"] = {**_figures(m), "max_level": max_level,
                               "extra_de_evals": int(sum(lv["de_evals"] for lv in m.levels
                                                         if lv.get("level", -1) > row["reference_level"]))}
        return _as_measurement(row["extended"], setting)
    m, extra = B.judged(_as_measurement(row, setting), target, remeasure)
    return m, (int(row["extended"]["extra_de_evals"]) if extra else 0)   # (an old JSON: refused on reading)


def cheapest_meeting(rows: list, s: Scene, target: float, cache: Path):
    """The exhaustive search: the swept row that meets target by the budget's rule
    (:func:`judged_row`, then qjulia.validate.budget.meets: figure >= target AND certified) at
    the least cost, its render's DE evaluations plus those of the reference levels its judging
    added (a row met only by the extension pays for it, as a budget's try does), or None.
    Returns the row with that cost in row["meeting_de_evals"][str(target)]."""
    best, cost = None, None
    for r in sorted(rows, key=lambda r: r["de_evals"]):
        if cost is not None and r["de_evals"] >= cost:
            break
        m, extra = judged_row(r, s, target, cache)
        if B.meets(m, target) and (cost is None or r["de_evals"] + extra < cost):
            best, cost = r, r["de_evals"] + extra
    if best is not None:
        best.setdefault("meeting_de_evals", {})[f"{target:g}"] = int(cost)
    return best


def judge_cost_candidates(view: dict, s: Scene, target: float, cache: Path) -> int | None:
    """The exhaustive search by the cost with references (:func:`budget_cost_ratios`' cost_ratio
    denominator: a row's render, the reference levels its own measurement rendered and its
    extension's, if it needs one): every swept row that could be the cheapest that way is
    judged (:func:`judged_row`: an uncertified figure at or above target measured against
    budget.EXTRA_LEVELS more levels, kept in row["extended"]), so that the JSON holds every
    extension the ratio needs (none is "renders only"). Rows are taken by render + own levels, a
    lower bound of their cost, until that reaches the least cost of a row that meets target.
    Returns that least cost (DE evaluations), or None when no row meets target."""
    refs = {int(r["level"]): int(r["de_evals"]) for r in view.get("references", [])}

    def lower(r):
        return r["de_evals"] + sum(refs.get(k, 0) for k in _own_levels(r))
    best = None
    for r in sorted(view["rows"], key=lower):
        if best is not None and lower(r) >= best:
            break
        m, extra = judged_row(r, s, target, cache)
        if B.meets(m, target) and (best is None or lower(r) + extra < best):
            best = lower(r) + extra
    return best


def _own_levels(row: dict) -> range:
    """The reference levels a swept row's own measurement rendered (its setting's level + 1
    to its reference level: qjulia.validate.reference.measure)."""
    from qjulia.validate.reference import level_of
    n, e, it = row["candidate"]
    return range(level_of(n, e, 1.0, it) + 1, int(row["reference_level"]) + 1)


def _row_meeting(row: dict, target: float):
    """Whether a swept row meets target by the budget's rule from its JSON figures alone:
    (True, the extension's DE evaluations it pays: 0 when its own figures meet it), (False, 0),
    or (None, 0) when it needs an extension the JSON does not hold."""
    if row["psnr_db"] < target:
        return False, 0
    if row["certified"]:
        return True, 0
    x = row.get("extended")
    if x is None or "extra_de_evals" not in x:
        return None, 0
    return bool(x["certified"] and x["psnr_db"] >= target), int(x["extra_de_evals"])


def _judged_low(row: dict) -> float:
    """The lower bound (dB) of a swept row's figures as a budget judges it (:func:`_row_meeting`:
    its own when certified, else its extension's; None when the JSON has no bounds for it)."""
    f = row if row["certified"] or not row.get("extended") else row["extended"]
    return f.get("psnr_low_db")


def budget_cost_ratios(view: dict, b: dict) -> dict:
    """A budget's cost against the cheapest swept setting that meets it, two ways, from the
    JSON alone (no render):

    * cost_ratio (the headline: what the user pays): the probe, every try's render and every
      reference level the budget rendered, each level once per view (the union of the tries'
      own measurements and the rule's extension: b["reference_de_evals"], or for a report
      without it, rebuilt from the tries when each is a swept row at the scene's step), against
      the least of a swept row's render + the reference levels its certificate needed (its own
      measurement's, plus its extension's when it needed one);
    * render_ratio: the probe and the tries' renders against the least render of a swept row
      that meets the budget.

    Returns {"cost_ratio", "render_ratio", "cost_missing", "cost_cheapest_label" (the row of
    cost_ratio's denominator), "cost_cheapest_low_db" (that row's lower bound as judged: under the
    target, the row meets the budget by its figure while its own error bar reaches under it; the
    report flags it)} (a ratio None when no swept row meets the budget; cost_ratio None with
    cost_missing saying which figure the JSON lacks)."""
    refs = {int(r["level"]): int(r["de_evals"]) for r in view["references"]}
    rows = {r["label"]: r for r in view["rows"]}
    target = float(b["target_psnr_db"])
    missing = None

    def levels_evals(levels):
        nonlocal missing
        lv = [k for k in levels if k not in refs]
        if lv:
            missing = missing or f"the DE evaluations of reference level(s) {lv}"
        return sum(refs.get(k, 0) for k in levels)

    renders = b["de_evals"] - b.get("extra_de_evals", 0)   # the probe and the tries' renders
    cheap_render, cheap_all, label, unknown = None, None, None, []
    for r in view["rows"]:
        ok, ext = _row_meeting(r, target)
        own = levels_evals(_own_levels(r)) if ok is not False else 0
        if ok is None:
            unknown.append(r["de_evals"] + own)
        elif ok:
            cheap_render = r["de_evals"] if cheap_render is None else min(cheap_render, r["de_evals"])
            c = r["de_evals"] + own + ext
            if cheap_all is None or c < cheap_all:
                cheap_all, label = c, r["label"]
    if cheap_render is None:
        return {"cost_ratio": None, "render_ratio": None, "cost_missing": None, "cost_cheapest_label": None,
                "cost_cheapest_low_db": None}
    if any(u < cheap_all for u in unknown):
        missing = missing or "the extension of an uncertified swept row that could be cheaper"
    if "reference_de_evals" in b:
        spent = b["reference_de_evals"]
    else:   # rebuilt: each try a swept row (the first choice, the final setting when there are two tries)
        labels = [b["first_choice"]] + ([b["choice"].split(" step=")[0]] if b["tries"] == 2 else [])
        step_ok = b["tries"] == 1 or b["choice"].endswith(" step=1")   # the examples' step_scale: 1
        if b["tries"] > 2 or not step_ok or any(x not in rows for x in labels):
            missing = missing or f"the settings of the budget's {b['tries']} tries"
            spent = None
        else:
            own = sorted({k for x in labels for k in _own_levels(rows[x])})
            spent = levels_evals(own) + b.get("extra_de_evals", 0)
    return {"cost_ratio": None if missing else (renders + spent) / cheap_all,
            "render_ratio": renders / cheap_render, "cost_missing": missing, "cost_cheapest_label": label,
            "cost_cheapest_low_db": _judged_low(rows[label])}


#: the render model's safety factor: this quantile of the measured / fitted MSE ratios in
#: training (1.0 would be the largest: every training view predicted on the safe side). Since
#: --target-psnr measures its choice and goes finer on a miss, a calibrated (median)
#: prediction costs less than a safe one (docs/speed_vs_error.md, at 96²: median cost ratio
#: 1.55x against 1.93x with the largest, both without a margin)
SAFETY_QUANTILE = 0.5


def fit_render_model(views: dict, exclude: str | None = None) -> dict:
    """The render cost model from the views (name -> view), leaving out the views of scene
    `exclude`: per candidate, non-negative least-squares coefficients on the probe features
    (predicting the MSE against the finest reference), the safety factor (largest measured /
    predicted ratio) and the median cost relative to the first candidate (DE evaluations)."""
    from scipy.optimize import nnls
    use = [v for k, v in views.items() if k.split("@")[0] != exclude]
    X = np.array([B.features(v["probe"]) for v in use])
    cands = []
    for cand in B.RENDER_CANDIDATES:
        pick = [next(r for r in v["rows"] if tuple(r["candidate"]) == tuple(cand)) for v in use]
        y = np.array([r["mse"] for r in pick])
        # relative least squares: each view weighted by 1 / its MSE (errors in dB, not in units)
        w = 1.0 / np.maximum(y, 1e-9)
        coef, _ = nnls(X * w[:, None], y * w)
        pred = np.maximum(X @ coef, 1e-12)
        costs = [r["de_evals"] / v["rows"][0]["de_evals"] for r, v in zip(pick, use)]
        cands.append({"candidate": list(cand), "coef": [float(c) for c in coef],
                      "safety": float(np.quantile(y / pred, SAFETY_QUANTILE)), "cost": float(np.median(costs))})
    cands.sort(key=lambda c: c["cost"])
    return {"candidates": cands, "features": ["eps_mse", "grad_mse"],
            "trained_on": sorted(k for k in views if k.split("@")[0] != exclude)}


def budget_targets(rows, ceiling: float = float("inf")) -> list:
    """Three budgets per view, spread over the PSNR the candidates reach (0.5 dB steps), at
    most `ceiling` (the references' last step less 10 dB: what they can verify)."""
    p = sorted(r["psnr_db"] for r in rows)
    lo, hi = p[0], min(p[-1], ceiling)
    return [float(np.floor(2 * (lo + f * (hi - lo))) / 2) for f in (0.25, 0.55, 0.85)]


def _swept_measurements(view: dict, s: Scene):
    """A function of a setting (ssaa, pixel_eps, step_scale, iterations) giving the sweep's
    Measurement of that very render (a swept candidate at the view's own step: the same render
    against the same certified references), None for any other setting."""
    rows = {tuple(r["candidate"]): r for r in view["rows"]}
    step = float(s.render.step_scale)

    def get(setting):
        n, e, k, it = setting
        r = rows.get((int(n), float(e), int(it)))
        if r is None or float(k) != step:
            return None
        return _as_measurement(r, setting)
    return get


def check_render_budgets(name: str, view: dict, s: Scene, model: dict, cache: Path, reuse: bool = False) -> list:
    """For each budget: what `--target-psnr` does (:func:`qjulia.validate.budget.meet_render`,
    with a model that may not have seen this scene: the probe's choice, then finer settings
    until a try meets it: figure >= target AND certified), its measured figure and its whole
    cost (the probe and every setting rendered, in DE evaluations), against the cheapest swept
    candidate that meets the budget by the same rule (:func:`cheapest_meeting`: an exhaustive
    search over the sweep, an uncertified figure at or above the target measured against
    budget.EXTRA_LEVELS more reference levels as meet_render does). reuse: a try at a
    swept setting takes the sweep's measurement of that same render (:func:`_swept_measurements`;
    --rebudget), every other try is measured."""
    out = []
    swept = _swept_measurements(view, s) if reuse else None
    top = max(st["from_level"] for st in view["steps"])   # the finest steps (one per chain): the smallest
    for target in budget_targets(view["rows"], min(st["psnr_db"] for st in view["steps"] if st["from_level"] == top) - 10.0):
        t0 = time.perf_counter()
        _, info = B.meet_render(s, target, model={"render": model}, cache_dir=cache / "references", measured=swept)
        sec = time.perf_counter() - t0
        cheapest = cheapest_meeting(view["rows"], s, target, cache)
        judge_cost_candidates(view, s, target, cache)   # (every extension the cost with references needs)
        c = cheapest["meeting_de_evals"][f"{target:g}"] if cheapest else None
        ev = info["de_evals_total"] + info["probe_de_evals"] + info["extra_de_evals"]
        first = info["predicted_first"]
        out.append({"target_psnr_db": target, "choice_evals_ratio": ((info["de_evals_total"] + info["extra_de_evals"]) / c
                                                                      if cheapest else None),
                    "choice": f"ssaa={info['ssaa']} eps={info['pixel_eps']:g}px it={info['iterations']}"
                              + (f" step={info['step_scale']:.3g}" if len(info["tries"]) > 1 else ""),
                    "first_choice": f"ssaa={first[0]} eps={first[1]:g}px it={first[2]}",
                    "tries": len(info["tries"]), "predicted_psnr_db": info["predicted_psnr_db"],
                    "measured_psnr_db": info["psnr_db"], "certified": bool(info["certified"]),
                    "met": bool(info["met"]),
                    "best_certified_psnr_db": (info["best_certified"]["psnr_db"] if info["best_certified"]
                                               else None),
                    "seconds": sec, "probe_s": info["probe_s"], "de_evals": ev,
                    "extra_de_evals": info["extra_de_evals"], "extra_reference_levels": info["extra_reference_levels"],
                    "tries_capped": info["tries_capped"],
                    "reference_levels": info["reference_levels"], "reference_de_evals": info["reference_de_evals"],
                    "tried": info["tries"],
                    "cheapest_label": cheapest["label"] if cheapest else None, "cheapest_de_evals": c,
                    "evals_ratio": ev / c if cheapest else None, "time_ratio": None})
    return out


# ----------------------------------------------------------------------------
# mesh sweep (each point in its own process)

CHILD_FLAG = "--_mesh-child"


def mesh_child(args: list) -> int:
    """Run one mesh job; write the printed mesh (scene units) to an npz; print stats JSON."""
    import resource
    spec = json.loads(args[0])
    out = Path(args[1])
    from qjulia.meshing.pipeline import mesh
    from qjulia.march.tracer import warm_up
    warm_up()
    s = Scene.from_dict(spec["scene"])
    t0 = time.perf_counter()
    tol = spec.get("tolerance_mm")
    res = mesh(s, max_error_mm=tol or None, simplify=bool(tol))
    dt = time.perf_counter() - t0
    np.savez(out, v=res.to_scene(res.vertices), f=res.faces)
    st = {k: res.stats[k] for k in ("de_evals", "faces", "iterations", "voxel", "level", "scale_mm_per_unit")}
    st["seconds"] = dt
    st["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps(st))
    return 0


def run_mesh_point(scene: Scene, tolerance_mm: float, tmp: Path) -> tuple[dict, np.ndarray, np.ndarray]:
    """One mesh job in its own process (its peak RSS is its own): (stats, vertices (V, 3)
    scene units, faces (F, 3)); tolerance_mm 0 = the raw marching-cubes mesh."""
    spec = {"scene": scene.to_dict(), "tolerance_mm": tolerance_mm}
    out = tmp / f"m-{_key(spec)}.npz"
    p = subprocess.run([sys.executable, __file__, CHILD_FLAG, json.dumps(spec), str(out)],
                       capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(f"mesh child failed: {p.stderr.strip().splitlines()[-1] if p.stderr.strip() else p.returncode}")
    st = json.loads(p.stdout.strip().splitlines()[-1])
    z = np.load(out)
    return st, z["v"], z["f"]


#: mesh reference sequence: resolutions at the scene's own iterations (the surface the scene
#: asks for), the level half a voxel (auto); samples per direction for the exact distances
MESH_REFERENCES = (256, 512)
MESH_TOLERANCES_MM = (0.025, 0.1)   # the first is the default print tolerance
MESH_SAMPLES = 100_000


#: the mesh tolerance checks: tolerances (mm) at this print size, against the set's boundary
MESH_TOLERANCE_CHECKS_MM = (1.1, 0.5)
MESH_TOLERANCE_SIZE_MM = 60.0


def check_mesh_tolerance(scene: Scene) -> list:
    """What `mesh --tolerance T --size-mm MESH_TOLERANCE_SIZE_MM` does for each T of
    MESH_TOLERANCE_CHECKS_MM (:func:`qjulia.validate.budget.meet_mesh`: the probe, the split,
    the mesh, its distance to the set's boundary measured both ways, a finer grid on a miss)."""
    from qjulia.meshing.pipeline import mesh
    s = dataclasses.replace(scene, print=dataclasses.replace(scene.print, size_mm=MESH_TOLERANCE_SIZE_MM))
    out = []
    for tol in MESH_TOLERANCE_CHECKS_MM:
        t0 = time.perf_counter()
        res, b = B.meet_mesh(s, tol, lambda sc, simp: mesh(sc, max_error_mm=simp, simplify=simp is not None))
        m = b["measured"]
        out.append({"tolerance_mm": tol, "probe_resolution": b["probe"]["resolution"],
                    "probe_max_mm": b["probe"]["raw_max_mm"], "resolution": b["resolution"], "tries": len(b["tries"]),
                    "simplify_tolerance_mm": b["simplify_tolerance_mm"], "faces": int(len(res.faces)),
                    "surface_to_mesh_max_mm": m["surface_to_mesh_max_mm"],
                    "mesh_to_surface_max_mm": m["mesh_to_surface_max_mm"], "max_mm": m["max_mm"], "met": b["met"],
                    "seconds": time.perf_counter() - t0})
        print(f"mesh tolerance {tol:g} mm: resolution {b['resolution']}, measured {m['max_mm']:.3f} mm", flush=True)
    return out


def _mesh_ref(scene: Scene, n: int, cache: Path, tmp: Path):
    rs = with_mesh(scene, resolution=n)
    key = _key({"kind": "mesh-ref-v2", "scene": rs.to_dict()})
    f = cache / f"mesh-{key}.npz"
    if f.exists():
        z = np.load(f)
        return json.loads(str(z["stats"])), z["v"], z["f"]
    st, v, fc = run_mesh_point(rs, 0.0, tmp)
    cache.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(f, v=v, f=fc, stats=json.dumps(st))
    return st, v, fc


def march_iou(scene: Scene, v, f, st, size=160, views=4) -> float:
    """The smallest silhouette IoU of the mesh (scene units) against the march over views."""
    from qjulia.validate.report import validate_mesh
    rep, _ = validate_mesh(scene, v, f, level=st["level"], voxel=st["voxel"], iterations=st["iterations"],
                           views=views, size=(size, size))
    return rep.summary["min_iou"]


def sweep_mesh(scene: Scene, resolutions, cache: Path, tmp: Path) -> dict:
    """Reference sequence and its steps; every (resolution, tolerance) point's cost and
    exact errors in mm at the print size against the finest reference."""
    refs = [_mesh_ref(scene, n, cache, tmp) for n in MESH_REFERENCES]
    str_, vr, fr = refs[-1]
    mm = str_["scale_mm_per_unit"]   # one scale for every mesh: errors in mm at the print size
    from qjulia.meshing.distance import TriangleGrid
    ix = TriangleGrid(vr, fr)
    steps = [A.mesh_distances(refs[i][1], refs[i][2], refs[i + 1][1], refs[i + 1][2], mm_per_unit=mm,
                              max_samples=MESH_SAMPLES, index_b=ix if i + 1 == len(refs) - 1 else None)
             for i in range(len(refs) - 1)]
    rows = []
    for n in resolutions:
        for tol in MESH_TOLERANCES_MM:
            s = with_mesh(scene, resolution=n)
            st, v, fc = run_mesh_point(s, tol, tmp)
            d = A.mesh_distances(v, fc, vr, fr, mm_per_unit=mm, max_samples=MESH_SAMPLES, index_b=ix)
            rows.append({"label": f"res={n}" + (f" tol={tol:g}mm" if tol else " raw"), "resolution": n,
                         "tolerance_mm": tol, "seconds": st["seconds"], "de_evals": st["de_evals"],
                         "faces": st["faces"], "iterations": st["iterations"], "peak_rss_mb": st["peak_rss_mb"],
                         "voxel_mm": st["voxel"] * mm, "march_iou": march_iou(s, v, fc, st), **d})
    return {"references": [{"resolution": n, "iterations": r[0]["iterations"], "faces": r[0]["faces"],
                            "seconds": r[0]["seconds"]} for n, r in zip(MESH_REFERENCES, refs)],
            "steps": steps, "rows": rows, "index": ix}


def fit_mesh_model(scenes: dict, exclude: str | None = None) -> dict:
    """Mesh model: per swept resolution, the largest symmetric Hausdorff error (mm at an
    80 mm print) of the meshes simplified at the default tolerance, over the scenes
    (leaving out `exclude`)."""
    use = [v for k, v in scenes.items() if k != exclude]
    res = sorted({r["resolution"] for v in use for r in v["rows"]})
    worst = [max(r["hausdorff_mm"] for v in use for r in v["rows"]
                 if r["resolution"] == n and r["tolerance_mm"] == MESH_TOLERANCES_MM[0]) for n in res]
    return {"resolutions": res, "hausdorff_mm_at_80": [float(w) for w in worst], "simplify_share": 0.2,
            "trained_on": sorted(k for k in scenes if k != exclude)}


def mesh_budget_targets(rows) -> list:
    """Three tolerances (mm) spread geometrically over the raw meshes' Hausdorff errors."""
    h = sorted(r["hausdorff_mm"] for r in rows if r["tolerance_mm"] == MESH_TOLERANCES_MM[0])
    lo, hi = h[0], h[-1]
    return [float(f"{lo * (hi / lo) ** f:.2g}") for f in (0.3, 0.6, 0.9)]


def check_mesh_budgets(scene: Scene, sweep: dict, model: dict, cache: Path, tmp: Path) -> list:
    """For each tolerance: the model's choice run and measured against the finest reference,
    against the cheapest swept point that meets the tolerance."""
    st_r, vr, fr = _mesh_ref(scene, MESH_REFERENCES[-1], cache, tmp)
    mm = st_r["scale_mm_per_unit"]
    out = []
    for tol in mesh_budget_targets(sweep["rows"]):
        t0 = time.perf_counter()
        s, info = B.choose_mesh(scene, tol, model={"mesh": model})
        choose_s = time.perf_counter() - t0
        st, v, fc = run_mesh_point(s, info["simplify_tolerance_mm"], tmp)
        d = A.mesh_distances(v, fc, vr, fr, mm_per_unit=mm, max_samples=MESH_SAMPLES, index_b=sweep["index"])
        meets = [r for r in sweep["rows"] if r["hausdorff_mm"] <= tol]
        ch_s = min(meets, key=lambda r: r["seconds"]) if meets else None
        ch_e = min(meets, key=lambda r: r["de_evals"]) if meets else None
        sec = st["seconds"] + choose_s
        out.append({"tolerance_mm": tol, "choice": f"res={info['resolution']} tol={info['simplify_tolerance_mm']:.3g}mm",
                    "predicted_raw_mm": info["predicted_raw_mm"], "measured_hausdorff_mm": d["hausdorff_mm"],
                    "measured_mean_mm": d["mean_mm"], "faces": st["faces"], "met": d["hausdorff_mm"] <= tol,
                    "seconds": sec, "de_evals": st["de_evals"],
                    "cheapest_label": ch_s["label"] if ch_s else None,
                    "time_ratio": sec / ch_s["seconds"] if ch_s else None,
                    "evals_ratio": st["de_evals"] / ch_e["de_evals"] if ch_e else None})
    return out


# ----------------------------------------------------------------------------
# report

def pareto(rows, x: str, y: str, sign: float = 1.0) -> list:
    """Indices of the rows not dominated in (x, sign * y), both smaller-is-better."""
    idx = sorted(range(len(rows)), key=lambda i: (rows[i][x], sign * rows[i][y]))
    front, best = [], float("inf")
    for i in idx:
        if sign * rows[i][y] < best:
            front.append(i)
            best = sign * rows[i][y]
    return front


def plot(rows, x, y, path: Path, title: str, xlabel: str, ylabel: str, *, sign: float = 1.0, logy: bool = True,
         budgets=(), budget_key: str = "", choice_key: str = "") -> None:
    """Scatter of every point, the Pareto front in red, and each budget as a dashed line
    with its choice as a blue star (labels only on the front and the choices, offset so
    that they do not overlap)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=100)
    xs = np.array([r[x] for r in rows])
    ys = np.array([r[y] for r in rows], dtype=float)
    if logy:
        ys = np.maximum(ys, 1e-6)
    ax.scatter(xs, ys, c="0.6", s=14, zorder=2, label="swept settings")
    fr = pareto(rows, x, y, sign)
    ax.plot(xs[fr], ys[fr], "-o", color="tab:red", ms=4, lw=1.2, label="Pareto front", zorder=3)
    for k, i in enumerate(fr):
        ax.annotate(rows[i]["label"], (xs[i], ys[i]), fontsize=6, xytext=(4, -9 if k % 2 else 4),
                    textcoords="offset points")
    by_label = {r["label"]: (xx, yy) for r, xx, yy in zip(rows, xs, ys)}
    for j, b in enumerate(budgets):
        ax.axhline(b[budget_key], color="tab:blue", lw=0.6, ls="--", zorder=1)
        if b[choice_key] in by_label:
            xx, yy = by_label[b[choice_key]]
            ax.scatter([xx], [yy], marker="*", s=110, color="tab:blue", zorder=4,
                       label="budget's choice" if j == 0 else None)
    ax.set_xscale("log")
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _f(x, fmt):
    return "—" if x is None else format(x, fmt)


def probe_floor(results: dict) -> list:
    """Per render budget: (the cheapest setting that meets it + the probe) / the cheapest, in
    DE evaluations: the ratio a chooser that always picked the cheapest would reach."""
    out = []
    for r in results["scenes"].values():
        for v in r["render_views"].values():
            rows = {x["label"]: x for x in v["rows"]}
            for b in v["budgets"]:
                if b["cheapest_label"]:
                    c = b.get("cheapest_de_evals") or rows[b["cheapest_label"]]["de_evals"]
                    out.append((c + v["probe"]["de_evals"]) / c)
    return out


def cost_ratios(results: dict) -> dict:
    """Every render budget's two cost ratios (:func:`budget_cost_ratios`, kept in the budget's
    record: cost_ratio, render_ratio, cost_missing) and their medians and largest over the
    budgets a swept setting meets (a budget whose cost_ratio the JSON cannot give counts its
    render_ratio: listed in "missing"; cost_max_known: the largest cost_ratio the JSON gives;
    "bar_under": "scene@view T dB" for each budget whose cheapest setting's lower bound is under
    the target, "bar_clear": the others that a swept setting meets, with "clear_median" and
    "clear_max" their cost ratios')."""
    ca, ro, missing, under, clear = [], [], [], [], []
    for name, r in results["scenes"].items():
        for vname, v in r["render_views"].items():
            for b in v["budgets"]:
                b.update(budget_cost_ratios(v, b))
                if b["render_ratio"] is None:
                    continue
                ro.append(b["render_ratio"])
                ca.append(b["render_ratio"] if b["cost_ratio"] is None else b["cost_ratio"])
                if b["cost_missing"]:
                    missing.append(f"{name}@{vname} {b['target_psnr_db']:g} dB: {b['cost_missing']}")
                if b["cost_cheapest_low_db"] is not None:   # (a JSON without the row's bounds: neither)
                    (under if b["cost_cheapest_low_db"] < b["target_psnr_db"] else clear).append(
                        (f"{name}@{vname} {b['target_psnr_db']:g} dB", ca[-1]))
    known = [b["cost_ratio"] for r in results["scenes"].values() for v in r["render_views"].values()
             for b in v["budgets"] if b["cost_ratio"] is not None]
    return {"cost_median": float(np.median(ca)), "cost_max": max(ca), "cost_max_known": max(known, default=None),
            "render_median": float(np.median(ro)),
            "render_max": max(ro), "n": len(ca), "missing": missing, "bar_under": [u for u, _ in under],
            "bar_clear": [u for u, _ in clear], "clear_median": float(np.median([c for _, c in clear])) if clear else None,
            "clear_max": max((c for _, c in clear), default=None)}


def met_bar_under(results: dict) -> list:
    """The met render budgets whose meeting try (the last) has its lower bound under the target
    (met by the rule, figure >= target and certified, while its own error bar reaches under the
    target), as "scene@view T dB"."""
    return [f"{name}@{vname} {b['target_psnr_db']:g} dB" for name, r in results["scenes"].items()
            for vname, v in r["render_views"].items() for b in v["budgets"]
            if b["met"] and b["tried"][-1]["psnr_low_db"] < b["target_psnr_db"]]


def _bar_flag(b: dict) -> str:
    """The budget table's mark on a cheapest setting whose lower bound is under the target."""
    low = b.get("cost_cheapest_low_db")
    return "" if low is None or low >= b["target_psnr_db"] else f" ‡ (lower bound {low:.2f} dB: under the target)"


def write_report(results: dict, out: Path, args) -> str:
    L = ["# Speed against error", "",
         f"Regenerate: `python tools/speed_vs_error.py {' '.join(args.scenes)} --out {args.out}` (everything; "
         f"the mesh sweep took {results['elapsed_s'] / 60:.1f} min with the old renders on the 2-core machine), "
         f"`... --renders-only --render-size {results.get('render_size', args.render_size)} --repeats 1` (the render "
         f"sweep and its budgets: {_f(results.get('render_elapsed_s', float('nan')) / 60, '.1f')} min, loaded "
         f"machine, references cached under --cache), `... --mesh-tolerance` (the mesh tolerance checks). Renders "
         f"at {results.get('render_size', args.render_size)}², two views per scene; the mesh sweep at "
         f"{', '.join(map(str, args.resolutions))} cells, {MESH_TOLERANCES_MM} mm simplification, 80 mm prints.", "",
         "**Render error** is the PSNR (dB) of the displayed 8-bit image MEASURED against a certified reference "
         "(`qjulia.validate.reference.measure`, what `--measure-error` runs: the refinement ladder rendered until "
         "two successive references agree to the figure + 10 dB and the figure moved ≤ "
         f"{certificate_rule()['figure_tol_db']:g} dB at each of the last {certificate_rule()['figure_steps']} "
         "refinements, at least three levels beyond the setting), with its error bar, the silhouette IoU and the depth error in pixel footprints. "
         "**Render budgets** run what `--target-psnr` runs (`budget.meet_render`: the probe's choice from a cost "
         "model fitted with the scene left out, rendered and measured, then finer settings until one MEETS the "
         "budget: its measured figure is at least the target AND its reference is certified; a figure at or above "
         "the target without a certificate is first measured against "
         f"{B.EXTRA_LEVELS} more reference levels, for at most {B.EXTENDED_TRIES_MAX} try per budget (the cost cap; "
         "the others are judged by their own measurement), and is not met when that still certifies nothing); every "
         "try and every swept row of a view is measured against the same references (one chain per scene, view and "
         "size: `reference.reference_ssaa`); the cost is what the user pays: the probe, every setting rendered and "
         "every reference level the budget rendered (each level once per view: the tries' own measurements and the "
         "rule's extension), in DE evaluations, against the cheapest swept setting that meets the budget by the "
         "same rule (an exhaustive search over the sweep: a row's render and the reference levels its certificate "
         "needed, its own measurement's and, for an uncertified figure at or above the target, its extension's); "
         "beside it the renders-only ratio (the probe and the tries' renders against the least render of a swept "
         "setting that meets the budget)"
         + ("; the budgets were checked again with `--rebudget` after a change to the probe: a try at a swept "
            "setting takes the sweep's measurement of that same render (the same DE evaluations, the same "
            "references), any other try is measured. " if results.get("budgets_rechecked") else ". ") +
         "**Mesh error** (the sweep) is the exact point-to-surface distance in mm at the print size between the mesh "
         "and the finest reference mesh, both ways; **mesh tolerance budgets** (`mesh --tolerance`) are measured "
         "against the set's boundary (`qjulia.validate.surface`).", "",
         "## Headline", ""]
    rb = [b for r in results["scenes"].values() for v in r["render_views"].values() for b in v["budgets"]]
    mb = [b for r in results["scenes"].values() for b in r["mesh_budgets"]]
    cr = cost_ratios(results)
    L.append(f"* Render budgets (`--target-psnr`, at {results.get('render_size', args.render_size)}²): "
             f"{sum(b['met'] for b in rb)} of {len(rb)} met (measured figure ≥ target, certified; "
             f"{len(met_bar_under(results))} of them with the met setting's lower bound under the target); "
             f"{sum(b['cheapest_label'] is None for b in rb)} with no swept setting that meets it. Cost, what the "
             f"user pays (the probe, every setting tried and every reference level the budget rendered, each once "
             f"per view; {sum(b.get('tries_capped', 0) for b in rb)} tries held by the cap), against the cheapest "
             f"swept setting that meets the budget by the same rule (its render and the reference levels its "
             f"certificate needed): median {cr['cost_median']:.2f}×, at most {cr['cost_max']:.2f}× by DE "
             f"evaluations (target ≤ 1.5×: {'met' if cr['cost_median'] <= 1.5 else 'NOT met'}"
             + (f"; {len(cr['missing'])} budget(s) counted by the render-only ratio, the JSON lacking "
                + "; ".join(cr["missing"]) + f"; at most {_f(cr['cost_max_known'], '.2f')}× over the others"
                if cr["missing"] else "")
             + f"); {len(cr['bar_under'])} of those {cr['n']} cheapest settings meet the budget by their figure "
             f"while their own error bar reaches under the target (‡ in the tables: "
             f"{', '.join(cr['bar_under']) or 'none'}), so they are not shown to meet it; over the "
             f"{len(cr['bar_clear'])} whose bar clears it the cost is median {_f(cr['clear_median'], '.2f')}×, at "
             f"most {_f(cr['clear_max'], '.2f')}×"
             + f"; renders only (the probe and the tries' renders against the least render of a swept setting "
             f"that meets it): median {cr['render_median']:.2f}×, at most {cr['render_max']:.2f}× (all medians "
             f"over the {cr['n']} budgets that a swept setting meets); the probe alone "
             f"on the cheapest setting: median {np.median(probe_floor(results)):.2f}× (the floor at this size).")
    mt = [b for r in results["scenes"].values() for b in r.get("mesh_tolerance", [])]
    if mt:
        L.append(f"* Mesh tolerance (`mesh --tolerance T --size-mm {MESH_TOLERANCE_SIZE_MM:g}`, T in "
                 f"{sorted({b['tolerance_mm'] for b in mt}, reverse=True)} mm): {sum(b['met'] for b in mt)} of {len(mt)} "
                 f"met as measured against the set's boundary, both ways (largest measured max / T: "
                 f"{max(b['max_mm'] / b['tolerance_mm'] for b in mt):.2f}).")
    L.append(f"* Mesh sweep budgets (the cost-model table, against the finest reference mesh; `--tolerance` now "
             f"uses the probe): {sum(b['met'] for b in mb)} of {len(mb)} met.")
    L.append("")
    for name, r in results["scenes"].items():
        L += [f"## {name}", ""]
        for vname, v in r["render_views"].items():
            L += [f"### render, view {vname}", "", f"![render]({name}_{vname}_render.png)", "",
                  "Reference ladder levels rendered for this view (`qjulia.validate.reference.ladder_level`); the "
                  "step is the level against the one before on the same chain (its ssaa in the next column; "
                  "one chain per view: each level shares no sample with the level below and under a ninth of its "
                  "samples with the ssaa 1-4 candidates' grids; the finer grids a budget escalates to, ssaa 5-16, "
                  "may share up to a ninth, which read +0.05 to +0.08 dB high at ssaa 6 and 8, classic at 96²):", "",
                  "| level | pixel_eps | step | iterations | ssaa | from ssaa | s | step PSNR dB |",
                  "|---|---|---|---|---|---|---|---|"]
            for ref in v["references"]:
                sp = ref.get("step_psnr_db")
                fr = ref.get("from_ssaa")
                L.append(f"| {ref['level']} | {ref['pixel_eps']:g} | {ref['step_scale']:.3g} | {ref['iterations']} | "
                         f"{ref['ssaa']} | {'' if fr is None else fr} | {ref['seconds']:.2f} | {_f(sp, '.1f')} |")
            best = max((x["psnr_db"] for x in v["rows"] if x["certified"]), default=float("nan"))
            ext = [x for x in v["rows"] if x.get("extended")]
            L += ["", f"Certified: {sum(x['certified'] for x in v['rows'])} of {len(v['rows'])} figures (the rest say "
                  f"why not in the JSON; {len(ext)} of them, at or above a budget's target, measured against "
                  f"{B.EXTRA_LEVELS} more reference levels as a budget does: "
                  f"{sum(x['extended']['certified'] for x in ext)} certified then); best certified {best:.1f} dB.", "",
                  "| setting | s | DE evals | PSNR dB | bounds dB | ref level | SSIM | IoU | depth mean px |",
                  "|---|---|---|---|---|---|---|---|---|"]
            fr = set(pareto(v["rows"], "seconds", "psnr_db", -1.0))
            for i, x in enumerate(v["rows"]):
                xe = x.get("extended")
                more = ("" if not xe else f"; at level {xe['reference_level']}: {xe['psnr_db']:.2f} dB, "
                        + ("certified" if xe["certified"] else "uncertified"))
                L.append(f"| {x['label']}{' ★' if i in fr else ''}{'' if x['certified'] else f' (uncertified{more})'} | "
                         f"{x['seconds']:.3f} | {x['de_evals']:,} | {x['psnr_db']:.2f} | {x['psnr_low_db']:.1f}–"
                         f"{x['psnr_high_db']:.1f} | {x['reference_level']} | {_f(x['ssim'], '.4f')} | {x['iou']:.4f} | "
                         f"{x['depth_mean_px']:.3f} |")
            pr = v["probe"]
            where = (f"a lattice of the image's rays, {pr['stride']} pixels apart" if "stride" in pr else "5 crops")
            bar = f" ± {pr['eps_mse_half_width_95']:.1f} (95 %)" if "eps_mse_half_width_95" in pr else ""
            L += ["", f"Probe: {pr['pixels']} pixels ({where}), {pr['seconds']:.3f} s, "
                  f"{pr['de_evals']:,} DE evaluations; features eps_mse {pr['eps_mse']:.1f}{bar}, "
                  f"grad_mse {v['probe']['grad_mse']:.1f}.", "",
                  "| target PSNR | first choice | final setting | tries | predicted | measured | certified | met | s | "
                  "rule's extra reference DE evals (tries capped) | cheapest meeting it, with its references | "
                  "× DE evals, with references | × DE evals, renders only |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
            for b in v["budgets"]:
                L.append(f"| {b['target_psnr_db']:g} dB | {b['first_choice']} | {b['choice']} | {b['tries']} | "
                         f"{b['predicted_psnr_db']:.1f} | {b['measured_psnr_db']:.2f} | "
                         f"{'yes' if b.get('certified') else 'no'} | {'yes' if b['met'] else '**no**'} "
                         f"| {b['seconds']:.1f} | {b.get('extra_de_evals', 0):,} ({b.get('tries_capped', 0)}) "
                         f"| {b['cost_cheapest_label']}{_bar_flag(b)} | {_f(b['cost_ratio'], '.2f')}{' (not in the JSON)' if b['cost_missing'] else ''} "
                         f"| {_f(b['render_ratio'], '.2f')} |")
            L.append("")
        if r.get("mesh_tolerance"):
            L += [f"### mesh tolerance against the set's boundary ({MESH_TOLERANCE_SIZE_MM:g} mm print)", "",
                  "| T mm | probe (res: measured max mm) | resolution (tries) | simplified within mm | faces | "
                  "surface → mesh max mm | mesh → surface max mm (upper bound) | met | s |",
                  "|---|---|---|---|---|---|---|---|---|"]
            for b in r["mesh_tolerance"]:
                L.append(f"| {b['tolerance_mm']:g} | {b['probe_resolution']}: {b['probe_max_mm']:.3f} | "
                         f"{b['resolution']} ({b['tries']}) | {b['simplify_tolerance_mm']:.3f} | {b['faces']:,} | "
                         f"{b['surface_to_mesh_max_mm']:.3f} | {b['mesh_to_surface_max_mm']:.3f} | "
                         f"{'yes' if b['met'] else '**no**'} | {b['seconds']:.0f} |")
            L.append("")
        ms = r["mesh"]
        L += ["### mesh", "", f"![mesh]({name}_mesh.png)", "", "Reference sequence (resolution doubled at the scene's "
              "iterations, level half a voxel):", "", "| resolution | iterations | faces | s |", "|---|---|---|---|"]
        for ref in ms["references"]:
            L.append(f"| {ref['resolution']} | {ref['iterations']} | {ref['faces']:,} | {ref['seconds']:.1f} |")
        st = ms["steps"][-1]
        minh = min(x["hausdorff_mm"] for x in ms["rows"])
        minm = min(x["mean_mm"] for x in ms["rows"])
        L += ["", f"Last step: Hausdorff {st['hausdorff_mm']:.3f} mm (smallest quoted {minh:.3f} mm: ratio "
              f"{st['hausdorff_mm'] / minh:.2f}), mean {st['mean_mm']:.4f} mm (smallest quoted {minm:.4f} mm: ratio "
              f"{st['mean_mm'] / minm:.2f}).", "",
              "| setting | s | DE evals | faces | Hausdorff mm | mean mm | p99 mm | IoU vs march | peak RSS MB |",
              "|---|---|---|---|---|---|---|---|---|"]
        fr = set(pareto(ms["rows"], "seconds", "hausdorff_mm"))
        for i, x in enumerate(ms["rows"]):
            L.append(f"| {x['label']}{' ★' if i in fr else ''} | {x['seconds']:.2f} | {x['de_evals']:,} | {x['faces']:,} | "
                     f"{x['hausdorff_mm']:.3f} | {x['mean_mm']:.4f} | {x['p99_mm']:.3f} | {x['march_iou']:.4f} | "
                     f"{x['peak_rss_mb']:.0f} |")
        L += ["", "| tolerance | choice | predicted raw | measured Hausdorff | mean | faces | met | s | cheapest meeting it "
              "| × DE evals | × time |", "|---|---|---|---|---|---|---|---|---|---|---|"]
        for b in r["mesh_budgets"]:
            L.append(f"| {b['tolerance_mm']:g} mm | {b['choice']} | {b['predicted_raw_mm']:.3f} | "
                     f"{b['measured_hausdorff_mm']:.3f} | {b['measured_mean_mm']:.4f} | {b['faces']:,} | "
                     f"{'yes' if b['met'] else '**no**'} | {b['seconds']:.2f} | {b['cheapest_label']} | "
                     f"{_f(b['evals_ratio'], '.2f')} | {_f(b['time_ratio'], '.2f')} |")
        L += ["", "★ = on the Pareto front (no other setting is both faster and more accurate).", ""]
    text = "\n".join(L) + "\n"
    (out / "speed_vs_error.md").write_text(text)
    return text


#: the reference chain's levels recorded in the JSON (reference_chain) and checked on reading it
CHAIN_LEVELS = 24


def reference_chain() -> list:
    """The reference chain's supersampling at levels 0..CHAIN_LEVELS - 1 (one chain per view:
    qjulia.validate.reference.reference_ssaa), as the JSON records it."""
    from qjulia.validate.reference import reference_ssaa
    return [reference_ssaa(k) for k in range(CHAIN_LEVELS)]


def certificate_rule() -> dict:
    """The certificate's figure test and error bar as the JSON records them (certificate) and
    checks them on reading: the tolerance (dB) and the refinements it must hold at
    (qjulia.validate.reference.figure_settled), the bar's floor in moves and how many of the
    last moves it takes the largest of (reference.error_tail; a JSON without bar_moves has the
    bar of the last move alone, whose bounds one dip could shrink)."""
    from qjulia.validate.reference import FIGURE_STEPS, FIGURE_TOL_DB, TAIL_MIN
    return {"figure_tol_db": FIGURE_TOL_DB, "figure_steps": FIGURE_STEPS, "tail_min": TAIL_MIN,
            "bar_moves": FIGURE_STEPS}


def saved_results_problem(results: dict) -> str | None:
    """Why a saved sweep (OUT/speed_vs_error.json) cannot be reported or re-budgeted with this
    code, or None: certified by another figure test (its certificate, missing before the
    two-refinement rule: a row's and a budget's certified would be another rule's), measured on
    another reference chain (its reference_chain, or, for a JSON without one, a view's
    references at a level whose ssaa is not the chain's), or of the format before the rule's
    extension recorded its DE evaluations (a row's extended without extra_de_evals: its cost
    would be read as 0)."""
    rule = certificate_rule()
    if results.get("certificate") != rule:
        return (f"certified by the figure test {results.get('certificate', 'of one refinement')}, not this code's "
                f"{rule}: sweep the renders again (--renders-only)")
    chain = reference_chain()
    if "reference_chain" in results and list(results["reference_chain"]) != chain:
        return (f"measured on the reference chain {results['reference_chain'][:10]}..., not this code's "
                f"{chain[:10]}...: sweep the renders again (--renders-only)")
    for name, r in results["scenes"].items():
        for vname, v in r["render_views"].items():
            for ref in v["references"]:
                k = int(ref["level"])
                if k < len(chain) and int(ref["ssaa"]) != chain[k]:
                    return (f"{name}@{vname}: reference level {k} at ssaa {ref['ssaa']}, not the chain's "
                            f"{chain[k]} (an old chain): sweep the renders again (--renders-only)")
            for row in v["rows"]:
                if row.get("extended") is not None and "extra_de_evals" not in row["extended"]:
                    return (f"{name}@{vname}: row {row['label']}'s extension has no extra_de_evals (an old "
                            f"format): sweep the renders again (--renders-only)")
    return None


def _load_saved(path: Path, check: bool = True) -> dict:
    """The saved sweep; a one-line error and exit status 2 when it is missing, unreadable or
    (check) unusable (:func:`saved_results_problem`)."""
    try:
        results = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        print(f"speed_vs_error: {path}: {e}", file=sys.stderr)
        raise SystemExit(2)
    why = saved_results_problem(results) if check else None
    if why:
        print(f"speed_vs_error: {path}: {why}", file=sys.stderr)
        raise SystemExit(2)
    return results


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == CHILD_FLAG:
        return mesh_child(argv[1:])
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenes", nargs="+")
    ap.add_argument("--out", default="docs")
    ap.add_argument("--render-size", type=int, default=256)
    ap.add_argument("--resolutions", type=int, nargs="+", default=[48, 64, 96, 128, 192])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--cache", default=str(ROOT / ".qjulia-cache"))
    ap.add_argument("--model", default=str(B.MODEL_PATH), help="where to write the fitted cost model")
    ap.add_argument("--rebudget", action="store_true",
                    help="do not sweep again: refit the models from OUT/speed_vs_error.json, choose and check the "
                         "render budgets again (a try at a swept setting takes the sweep's measurement of that same "
                         "render; other tries are measured) and rewrite the report")
    ap.add_argument("--mesh-tolerance", action="store_true",
                    help="only run the mesh tolerance checks (MESH_TOLERANCE_CHECKS_MM) into OUT/speed_vs_error.json "
                         "and rewrite the report")
    ap.add_argument("--report-only", action="store_true", help="rewrite the report from OUT/speed_vs_error.json")
    ap.add_argument("--renders-only", action="store_true",
                    help="sweep the renders again (and check their budgets), keep the meshes of "
                         "OUT/speed_vs_error.json, rewrite the report")
    a = ap.parse_args(argv)
    if a.report_only or a.mesh_tolerance:
        out = Path(a.out)
        results = _load_saved(out / "speed_vs_error.json")
        if a.mesh_tolerance:
            for sp in a.scenes:
                results["scenes"][Path(sp).stem]["mesh_tolerance"] = check_mesh_tolerance(Scene.from_toml(sp))
            (out / "speed_vs_error.json").write_text(json.dumps(results, indent=1, default=float) + "\n")
        write_report(results, out, a)
        return 0
    if a.rebudget or a.renders_only:
        return rebudget(a, sweep=a.renders_only)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    cache = Path(a.cache)
    import tempfile
    from qjulia.march.tracer import warm_up
    warm_up()
    t0 = time.perf_counter()
    scenes, views, vscenes, meshes = {}, {}, {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for sp in a.scenes:
            scene = Scene.from_toml(sp)
            name = Path(sp).stem
            scenes[name] = scene
            for i, view in enumerate(VIEWS):
                key = f"{name}@{'own' if view is None else f'orbit{view[0]:g}'}"
                vscenes[key] = view_scene(scene, a.render_size, view)
                views[key] = render_view(vscenes[key], a.repeats, cache)
            meshes[name] = sweep_mesh(scene, a.resolutions, cache, Path(tmp))
            print(f"{name}: swept in {time.perf_counter() - t0:.0f}s so far", flush=True)
        results = {"scenes": {}}
        for name, scene in scenes.items():
            rmodel = fit_render_model(views, exclude=name)
            mmodel = fit_mesh_model(meshes, exclude=name)
            rv = {}
            for key in [k for k in views if k.split("@")[0] == name]:
                v = dict(views[key])
                v["budgets"] = check_render_budgets(name, v, vscenes[key], rmodel, cache)
                rv[key.split("@")[1]] = v
                plot(v["rows"], "seconds", "psnr_db", out / f"{name}_{key.split('@')[1]}_render.png",
                     f"{name} ({key.split('@')[1]}): render time vs PSNR", "seconds (median, warm)",
                     "PSNR against the converged reference, dB", sign=-1.0, logy=False, budgets=v["budgets"],
                     budget_key="target_psnr_db", choice_key="choice")
            mbud = check_mesh_budgets(scene, meshes[name], mmodel, cache, Path(tmp))
            plot(meshes[name]["rows"], "seconds", "hausdorff_mm", out / f"{name}_mesh.png",
                 f"{name}: mesh time vs error (80 mm print)", "seconds (warm, one process)",
                 "symmetric Hausdorff distance to the reference, mm", budgets=mbud, budget_key="tolerance_mm",
                 choice_key="choice")
            meshes[name].pop("index")
            results["scenes"][name] = {"render_views": rv, "mesh": meshes[name], "mesh_budgets": mbud}
            print(f"{name}: budgets checked, {time.perf_counter() - t0:.0f}s so far", flush=True)
    results["elapsed_s"] = time.perf_counter() - t0
    results["reference_chain"] = reference_chain()
    results["certificate"] = certificate_rule()
    model = {"render": fit_render_model(views), "mesh": fit_mesh_model(meshes),
             "generated_by": "tools/speed_vs_error.py", "render_size": a.render_size}
    Path(a.model).write_text(json.dumps(model, indent=1) + "\n")
    (out / "speed_vs_error.json").write_text(json.dumps(results, indent=1, default=float) + "\n")
    write_report(results, out, a)
    print(f"wrote {out / 'speed_vs_error.md'} and {a.model} in {results['elapsed_s'] / 60:.1f} min")
    return 0


def rebudget(a, sweep: bool = False) -> int:
    """The render budgets chosen and checked again from the saved sweep (after a change to the
    chooser), or with sweep the render sweep run again first; the mesh budgets and sweep are
    kept (and the elapsed time, unless the renders were swept again)."""
    out = Path(a.out)
    results = _load_saved(out / "speed_vs_error.json", check=not sweep)   # (a sweep replaces the render views)
    kept = sorted(set(results["scenes"]) - {Path(sp).stem for sp in a.scenes})
    why = saved_results_problem(results) if sweep and kept else None
    if why:   # the kept scenes' views would go under this code's stamp
        print(f"speed_vs_error: --renders-only over {', '.join(Path(sp).stem for sp in a.scenes)} keeps "
              f"{', '.join(kept)} of {out / 'speed_vs_error.json'}, {why.split(': sweep')[0]}: sweep every scene "
              f"of it", file=sys.stderr)
        return 2
    if not sweep and results.get("render_size", a.render_size) != a.render_size:
        raise SystemExit(f"--rebudget: the saved sweep is at {results['render_size']}², not --render-size "
                         f"{a.render_size}")
    views, vscenes = {}, {}
    from qjulia.march.tracer import warm_up
    warm_up()
    t0 = time.perf_counter()
    for sp in a.scenes:
        scene = Scene.from_toml(sp)
        name = Path(sp).stem
        for view in VIEWS:
            tag = "own" if view is None else f"orbit{view[0]:g}"
            vscenes[f"{name}@{tag}"] = view_scene(scene, a.render_size, view)
            views[f"{name}@{tag}"] = (render_view(vscenes[f"{name}@{tag}"], a.repeats, Path(a.cache)) if sweep
                                      else results["scenes"][name]["render_views"][tag])
            if not sweep:   # the probe again (cheap): its features follow a change to the probe
                views[f"{name}@{tag}"]["probe"] = B.render_probe(vscenes[f"{name}@{tag}"])
            if sweep:
                print(f"{name}@{tag}: swept in {time.perf_counter() - t0:.0f}s so far", flush=True)
    results["render_size"] = a.render_size
    results["budgets_rechecked"] = not sweep   # tries at swept settings took the sweep's measurements
    for key, v in views.items():
        name, tag = key.split("@")
        v["budgets"] = check_render_budgets(name, v, vscenes[key], fit_render_model(views, exclude=name),
                                           Path(a.cache), reuse=not sweep)
        plot(v["rows"], "seconds", "psnr_db", out / f"{name}_{tag}_render.png",
             f"{name} ({tag}): render time vs PSNR", "seconds (median, warm)",
             "PSNR against the converged reference, dB", sign=-1.0, logy=False, budgets=v["budgets"],
             budget_key="target_psnr_db", choice_key="choice")
        results["scenes"][name]["render_views"][tag] = v
    if sweep:
        results["render_elapsed_s"] = time.perf_counter() - t0
        results["reference_chain"] = reference_chain()
        results["certificate"] = certificate_rule()
    model = json.loads(Path(a.model).read_text()) if Path(a.model).exists() else {}
    model["render"] = fit_render_model(views)
    model["render_size"] = a.render_size
    Path(a.model).write_text(json.dumps(model, indent=1) + "\n")
    (out / "speed_vs_error.json").write_text(json.dumps(results, indent=1, default=float) + "\n")
    write_report(results, out, a)
    print(f"rewrote {out / 'speed_vs_error.md'} and {a.model}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
