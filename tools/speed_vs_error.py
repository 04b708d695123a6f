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


def _cached_reference(s: Scene, level: int, cache: Path):
    key = _key({"kind": "render-ref-v2", "level": level, "scene": s.to_dict()})
    f = cache / f"render-{key}.npz"
    if f.exists():
        z = np.load(f, allow_pickle=False)
        return A.RenderReference(z["image8"], z["hit"], z["t"], float(z["pixel_angle"]),
                                 json.loads(str(z["settings"])), float(z["seconds"]), int(z["de_evals"]))
    r = A.render_reference(s, level)
    cache.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(f, image8=r.image8, hit=r.hit, t=r.t, pixel_angle=r.pixel_angle,
                        settings=json.dumps(r.settings), seconds=r.seconds, de_evals=r.de_evals)
    return r


def render_view(s: Scene, repeats: int, cache: Path) -> dict:
    """One view: the reference sequence and its steps, the probe, every candidate's cost and
    errors against the finest reference."""
    refs = [_cached_reference(s, k, cache) for k in range(len(A.RENDER_REFERENCE_LEVELS))]
    steps = [A.reference_step(refs[i], refs[i + 1]) for i in range(len(refs) - 1)]
    ref = refs[-1]
    B.render_probe(s)   # warm (compiles the crop sizes' kernels once)
    probe = min((B.render_probe(s) for _ in range(repeats)), key=lambda p: p["seconds"])
    rows = []
    for cand in B.RENDER_CANDIDATES:
        sc = B.apply_render(s, cand)
        times, res = [], None
        for _ in range(repeats):
            t0 = time.perf_counter()
            res = render(sc)
            times.append(time.perf_counter() - t0)
        hit, t = A.per_pixel_hits(res.hits.hit, res.hits.t, cand[0])
        e = A.render_errors(res.image, hit, t, ref)
        mse = 255.0 ** 2 / 10 ** (e["psnr_db"] / 10) if np.isfinite(e["psnr_db"]) else 0.0
        rows.append({"candidate": list(cand), "label": f"ssaa={cand[0]} eps={cand[1]:g}px it={cand[2]}",
                     "seconds": float(np.median(times)), "de_evals": int(res.stats["de_evals"]), "mse": mse, **e})
    return {"references": [{**r.settings, "seconds": r.seconds, "de_evals": r.de_evals} for r in refs],
            "steps": steps, "probe": probe, "rows": rows}


def fit_render_model(views: dict, exclude: str | None = None) -> dict:
    """The render cost model from the views (name -> view), leaving out the views of scene
    `exclude`: per candidate, non-negative least-squares coefficients on the probe features
    (predicting the MSE against the finest reference), the safety factor (largest measured /
    predicted ratio) and the median cost relative to the first candidate (DE evaluations)."""
    from scipy.optimize import nnls
    use = [v for k, v in views.items() if k.split("@")[0] != exclude]
    X = np.array([B.features(v["probe"]) for v in use])
    cands = []
    for i, cand in enumerate(B.RENDER_CANDIDATES):
        y = np.array([v["rows"][i]["mse"] for v in use])
        # relative least squares: each view weighted by 1 / its MSE (errors in dB, not in units)
        w = 1.0 / np.maximum(y, 1e-9)
        coef, _ = nnls(X * w[:, None], y * w)
        pred = np.maximum(X @ coef, 1e-12)
        costs = [v["rows"][i]["de_evals"] / v["rows"][0]["de_evals"] for v in use]
        cands.append({"candidate": list(cand), "coef": [float(c) for c in coef],
                      "safety": float(max(1.0, (y / pred).max())), "cost": float(np.median(costs))})
    cands.sort(key=lambda c: c["cost"])
    return {"candidates": cands, "features": ["eps_mse", "grad_mse"],
            "trained_on": sorted(k for k in views if k.split("@")[0] != exclude)}


def budget_targets(rows, ceiling: float = float("inf")) -> list:
    """Three budgets per view, spread over the PSNR the candidates reach (0.5 dB steps), at
    most `ceiling` (the references' last step less 10 dB: what they can verify)."""
    p = sorted(r["psnr_db"] for r in rows)
    lo, hi = p[0], min(p[-1], ceiling)
    return [float(np.floor(2 * (lo + f * (hi - lo))) / 2) for f in (0.25, 0.55, 0.85)]


def check_render_budgets(name: str, view: dict, s: Scene, model: dict) -> list:
    """For each budget: the choice (by the model, which may not have seen this scene), its
    measured error and cost, against the cheapest swept candidate that meets the budget."""
    out = []
    rows = {tuple(r["candidate"]): r for r in view["rows"]}
    for target in budget_targets(view["rows"], view["steps"][-1]["psnr_db"] - 10.0):
        t0 = time.perf_counter()
        _, info = B.choose_render(s, target, model={"render": model})
        choose_s = time.perf_counter() - t0
        ch = rows[(info["ssaa"], info["pixel_eps"], info["iterations"])]
        meets = [r for r in view["rows"] if r["psnr_db"] >= target]
        cheapest_ev = min(meets, key=lambda r: r["de_evals"]) if meets else None
        cheapest_s = min(meets, key=lambda r: r["seconds"]) if meets else None
        ev = ch["de_evals"] + info["probe_de_evals"]
        sec = ch["seconds"] + choose_s
        out.append({"target_psnr_db": target, "choice": ch["label"], "predicted_psnr_db": info["predicted_psnr_db"],
                    "measured_psnr_db": ch["psnr_db"], "met": ch["psnr_db"] >= target,
                    "seconds": sec, "probe_s": choose_s, "de_evals": ev,
                    "cheapest_label": cheapest_ev["label"] if cheapest_ev else None,
                    "evals_ratio": ev / cheapest_ev["de_evals"] if cheapest_ev else None,
                    "time_ratio": sec / cheapest_s["seconds"] if cheapest_s else None})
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


def write_report(results: dict, out: Path, args) -> str:
    L = ["# Speed against error", "",
         f"Regenerate: `python tools/speed_vs_error.py {' '.join(args.scenes)} --out {args.out}` "
         f"({results['elapsed_s'] / 60:.1f} min on the 2-core machine). Renders at {args.render_size}², two views per "
         f"scene; meshes at {', '.join(map(str, args.resolutions))} cells, {MESH_TOLERANCES_MM} mm simplification, "
         f"80 mm prints. Times: medians of {args.repeats} warm runs (compilation excluded).", "",
         "**Render error** is measured on the displayed 8-bit image against the finest reference "
         "(PSNR in dB, SSIM), with the silhouette IoU and the depth error in pixel footprints at the reference "
         "surface. **Mesh error** is the exact point-to-surface distance in mm at the print size between the mesh "
         "and the finest reference mesh, both ways (symmetric Hausdorff, mean). **Budgets** are chosen by a cost model "
         "fitted with the scene left out (the scene's budgets come from a model that never saw it).", "",
         "## Headline", ""]
    rb = [b for r in results["scenes"].values() for v in r["render_views"].values() for b in v["budgets"]]
    mb = [b for r in results["scenes"].values() for b in r["mesh_budgets"]]
    def _summ(bs):
        met = sum(b["met"] for b in bs)
        er = [b["evals_ratio"] for b in bs if b["evals_ratio"] is not None]
        tr = [b["time_ratio"] for b in bs if b["time_ratio"] is not None]
        return met, len(bs), max(er) if er else float("nan"), max(tr) if tr else float("nan"), \
            float(np.median(tr)) if tr else float("nan")
    m, n, er, tr, tmed = _summ(rb)
    L.append(f"* Render budgets (`--target-psnr`): {m} of {n} met when measured; cost against the cheapest swept "
             f"setting that meets the budget, probe included: at most {er:.2f}× by DE evaluations, at most {tr:.2f}× "
             f"(median {tmed:.2f}×) by wall time.")
    m, n, er, tr, tmed = _summ(mb)
    L.append(f"* Mesh budgets (`--tolerance`): {m} of {n} met when measured; cost at most {er:.2f}× by DE "
             f"evaluations, at most {tr:.2f}× (median {tmed:.2f}×) by wall time against the cheapest swept point that "
             f"meets it.")
    L.append("* References converge: the last step of every reference sequence is printed below, with the ratio "
             "to the smallest error the report quotes.")
    L.append("")
    for name, r in results["scenes"].items():
        L += [f"## {name}", ""]
        for vname, v in r["render_views"].items():
            L += [f"### render, view {vname}", "", f"![render]({name}_{vname}_render.png)", "",
                  "Reference sequence (each level: ε halved, iterations doubled, more supersampling); the step is "
                  "the level against the next one:", "",
                  "| level | pixel_eps | iterations | ssaa | s | step PSNR dB | step SSIM | step IoU | step depth mean px |",
                  "|---|---|---|---|---|---|---|---|---|"]
            for i, ref in enumerate(v["references"]):
                st = v["steps"][i] if i < len(v["steps"]) else None
                L.append(f"| {i} | {ref['pixel_eps']:g} | {ref['iterations']} | {ref['ssaa']} | {ref['seconds']:.2f} | "
                         + (f"{st['psnr_db']:.1f} | {st['ssim']:.4f} | {st['iou']:.4f} | {st['depth_mean_px']:.3f} |"
                            if st else "(finest) | | | |"))
            best = max(x["psnr_db"] for x in v["rows"])
            last = v["steps"][-1]
            L += ["", f"Convergence: the last step is {last['psnr_db']:.1f} dB, {last['psnr_db'] - best:.1f} dB above the "
                  f"best quoted PSNR ({best:.1f} dB), i.e. its MSE is {10 ** (-(last['psnr_db'] - best) / 10):.3f} of the "
                  f"smallest quoted MSE; depth step {last['depth_mean_px']:.3f} px against the smallest quoted depth "
                  f"error {min(x['depth_mean_px'] for x in v['rows']):.3f} px.", "",
                  "| setting | s | DE evals | PSNR dB | SSIM | IoU | depth mean px | depth p95 px |",
                  "|---|---|---|---|---|---|---|---|"]
            fr = set(pareto(v["rows"], "seconds", "psnr_db", -1.0))
            resolved = last["psnr_db"] - 10.0
            for i, x in enumerate(v["rows"]):
                dag = " †" if x["psnr_db"] > resolved else ""
                L.append(f"| {x['label']}{' ★' if i in fr else ''} | {x['seconds']:.3f} | {x['de_evals']:,} | "
                         f"{x['psnr_db']:.2f}{dag} | {x['ssim']:.4f} | {x['iou']:.4f} | {x['depth_mean_px']:.3f} | "
                         f"{x['depth_p95_px']:.2f} |")
            nd = sum(x["psnr_db"] > resolved for x in v["rows"])
            L += ["", f"† ({nd} of {len(v['rows'])}): within 10 dB of the references' last step, so finer than the "
                  "references resolve (the error is at least the last step's, not known better); no budget is "
                  "set there."]
            L += ["", f"Probe: {v['probe']['pixels']} pixels in 5 crops, {v['probe']['seconds']:.3f} s, "
                  f"{v['probe']['de_evals']:,} DE evaluations; features eps_mse {v['probe']['eps_mse']:.1f}, "
                  f"grad_mse {v['probe']['grad_mse']:.1f}. Budgets stop 10 dB below the references' last step "
                  f"(what they can verify).", "",
                  "| target PSNR | choice | predicted | measured | met | s (probe incl.) | cheapest meeting it | "
                  "× DE evals | × time |", "|---|---|---|---|---|---|---|---|---|"]
            for b in v["budgets"]:
                L.append(f"| {b['target_psnr_db']:g} dB | {b['choice']} | {b['predicted_psnr_db']:.1f} | "
                         f"{b['measured_psnr_db']:.2f} | {'yes' if b['met'] else '**no**'} | {b['seconds']:.3f} | "
                         f"{b['cheapest_label']} | {_f(b['evals_ratio'], '.2f')} | {_f(b['time_ratio'], '.2f')} |")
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
                         "render budgets again (the probe only) and rewrite the report")
    a = ap.parse_args(argv)
    if a.rebudget:
        return rebudget(a)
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
                v["budgets"] = check_render_budgets(name, v, vscenes[key], rmodel)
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
    model = {"render": fit_render_model(views), "mesh": fit_mesh_model(meshes),
             "generated_by": "tools/speed_vs_error.py", "render_size": a.render_size}
    Path(a.model).write_text(json.dumps(model, indent=1) + "\n")
    (out / "speed_vs_error.json").write_text(json.dumps(results, indent=1, default=float) + "\n")
    write_report(results, out, a)
    print(f"wrote {out / 'speed_vs_error.md'} and {a.model} in {results['elapsed_s'] / 60:.1f} min")
    return 0


def rebudget(a) -> int:
    """The render budgets chosen and checked again from the saved sweep (after a change to the
    chooser); the mesh budgets, the sweep and the elapsed time are kept."""
    out = Path(a.out)
    results = json.loads((out / "speed_vs_error.json").read_text())
    views, vscenes = {}, {}
    for sp in a.scenes:
        scene = Scene.from_toml(sp)
        name = Path(sp).stem
        for view in VIEWS:
            tag = "own" if view is None else f"orbit{view[0]:g}"
            views[f"{name}@{tag}"] = results["scenes"][name]["render_views"][tag]
            vscenes[f"{name}@{tag}"] = view_scene(scene, a.render_size, view)
    from qjulia.march.tracer import warm_up
    warm_up()
    for key, v in views.items():
        name, tag = key.split("@")
        v["budgets"] = check_render_budgets(name, v, vscenes[key], fit_render_model(views, exclude=name))
        plot(v["rows"], "seconds", "psnr_db", out / f"{name}_{tag}_render.png",
             f"{name} ({tag}): render time vs PSNR", "seconds (median, warm)",
             "PSNR against the converged reference, dB", sign=-1.0, logy=False, budgets=v["budgets"],
             budget_key="target_psnr_db", choice_key="choice")
    model = json.loads(Path(a.model).read_text()) if Path(a.model).exists() else {}
    model["render"] = fit_render_model(views)
    Path(a.model).write_text(json.dumps(model, indent=1) + "\n")
    (out / "speed_vs_error.json").write_text(json.dumps(results, indent=1, default=float) + "\n")
    write_report(results, out, a)
    print(f"rewrote {out / 'speed_vs_error.md'} and {a.model}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
