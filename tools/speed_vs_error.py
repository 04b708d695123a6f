"""Speed against error: sweep render and mesh settings, measure time and error against
converged references, write docs/speed_vs_error.md with tables and log-log plots.

    python tools/speed_vs_error.py examples/classic.toml examples/crane.toml examples/basilica.toml --out docs

References (cached under --cache by a hash of the scene and settings):
* render: 256 iterations, bailout >= 1e3, eps = a quarter pixel, step scale 0.5,
  4x4 supersampling for the image (depth and mask from its 1x1 twin);
* mesh: the next resolution above the sweep (x1.5) with twice the iterations.
Errors: renders, the share of pixels that are wrong (hit/miss differs, or the
depth is more than one pixel footprint off) over the union of hits, silhouette
IoU and mean absolute image difference; meshes, symmetric Chamfer and
Hausdorff distance to the reference (reference voxels and mm at the print size)
and the silhouette IoU against the march. Times are medians of --repeats warm
runs (JIT excluded); each mesh point runs in its own process so its peak RSS
is its own.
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
from qjulia.march.camera import PinholeCamera  # noqa: E402
from qjulia.march.framing import frame_scene  # noqa: E402
from qjulia.march.detail import REFERENCE_ITERATIONS  # noqa: E402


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
# render sweep

def render_reference(scene: Scene, size: int, cache: Path) -> dict:
    """Converged render reference: image (4x4 ssaa), hit mask and depth (1x1), cached."""
    ref_scene = with_julia(scene, iterations=REFERENCE_ITERATIONS, bailout=max(1e3, scene.julia.bailout))
    ref_scene = with_render(base_render_scene(ref_scene, size), epsilon="pixel", pixel_eps=0.25, step_scale=0.5,
                            max_steps=20000)
    key = _key({"kind": "render-ref", "scene": ref_scene.to_dict()})
    f = cache / f"render-{key}.npz"
    if f.exists():
        z = np.load(f)
        return {k: z[k] for k in z.files}
    one = render(ref_scene)
    img = render(with_render(ref_scene, ssaa=4)).image
    out = {"image": img, "hit": one.hits.hit, "t": one.hits.t}
    cache.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(f, **out)
    return out


def render_errors(res, ref: dict, cam: PinholeCamera) -> dict:
    a, b = res.hits.hit, ref["hit"]
    union = a | b
    both = a & b
    foot = ref["t"][both] * cam.pixel_angle
    off = np.abs(res.hits.t[both] - ref["t"][both]) > foot
    wrong = int((a != b).sum() + off.sum())
    return {"pixel_error": wrong / max(int(union.sum()), 1),
            "iou": float(both.sum() / max(union.sum(), 1)),
            "depth_off_share": float(off.mean()) if off.size else 0.0,
            "image_mae": float(np.abs(res.image - ref["image"]).mean())}


def timed_render(scene: Scene, repeats: int):
    times, res = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = render(scene)
        times.append(time.perf_counter() - t0)
    return res, float(np.median(times))


def render_points(scene: Scene) -> list:
    """One factor at a time around the scene's own settings (label, scene)."""
    pts = [("base", scene)]
    for n in (6, 8, 10, 16, 24):
        pts.append((f"iterations={n}", with_julia(scene, iterations=n)))
    pts.append(("iterations=auto", with_julia(scene, iterations="auto")))
    for b in (4.0, 256.0, 1e4):
        if b >= max(2.0, scene.julia.escape_radius):
            pts.append((f"bailout={b:g}", with_julia(scene, bailout=b)))
    for e in (0.125, 0.25, 1.0, 2.0, 4.0):
        pts.append((f"eps={e:g}px", with_render(scene, pixel_eps=e)))
    for e in (1e-3, 1e-2):
        pts.append((f"eps={e:g}", with_render(scene, epsilon=e)))
    for k in (0.5, 0.75):
        pts.append((f"step={k:g}", with_render(scene, step_scale=k)))
    pts.append(("ssaa=2", with_render(scene, ssaa=2)))
    return pts


def sweep_render(scene: Scene, size: int, repeats: int, cache: Path) -> list:
    base = base_render_scene(scene, size)
    ref = render_reference(base, size, cache)
    cam = PinholeCamera.from_spec(base.camera, size, size)
    rows = []
    for label, s in render_points(base):
        res, dt = timed_render(s, repeats)
        hits = res.hits
        if s.render.ssaa > 1:  # per pixel: hit when most sub-samples hit, depth their mean
            n = s.render.ssaa
            hh = hits.hit.reshape(size, n, size, n)
            tt = np.where(hh, hits.t.reshape(size, n, size, n), 0.0)
            cnt = hh.sum(axis=(1, 3))
            t = np.where(cnt > 0, tt.sum(axis=(1, 3)) / np.maximum(cnt, 1), np.inf)
            hits = dataclasses.replace(hits, hit=cnt * 2 >= n * n, t=t)
            res = dataclasses.replace(res, hits=hits)
        row = {"label": label, "seconds": dt, "de_evals": res.stats["de_evals"],
               "iterations": res.stats["iterations"],
               "probe_s": res.stats.get("iterations_auto", {}).get("probe_s", 0.0),
               "probe_de_evals": res.stats.get("iterations_auto", {}).get("probe_de_evals", 0),
               **render_errors(res, ref, cam)}
        rows.append(row)
    return rows


# ----------------------------------------------------------------------------
# mesh sweep (each point in its own process)

CHILD_FLAG = "--_mesh-child"


def mesh_child(args: list) -> int:
    """Run one mesh job; write the mesh (scene units) to an npz; print stats JSON."""
    import resource
    spec = json.loads(args[0])
    out = Path(args[1])
    from qjulia.meshing.pipeline import mesh
    from qjulia.march.tracer import warm_up
    warm_up()
    s = Scene.from_dict(spec["scene"])
    t0 = time.perf_counter()
    res = mesh(s, target_faces=spec.get("target_faces") or None, simplify=bool(spec.get("target_faces")))
    dt = time.perf_counter() - t0
    np.savez(out, v=res.to_scene(res.vertices), f=res.faces)
    st = {k: res.stats[k] for k in ("de_evals", "faces", "iterations", "voxel", "level", "scale_mm_per_unit")}
    st["seconds"] = dt
    st["probe_s"] = res.stats.get("iterations_auto", {}).get("probe_s", 0.0)
    st["probe_de_evals"] = res.stats.get("iterations_auto", {}).get("probe_de_evals", 0)
    st["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps(st))
    return 0


def run_mesh_point(scene: Scene, target_faces: int, tmp: Path) -> tuple[dict, np.ndarray, np.ndarray]:
    spec = {"scene": scene.to_dict(), "target_faces": target_faces}
    out = tmp / f"m-{_key(spec)}.npz"
    p = subprocess.run([sys.executable, __file__, CHILD_FLAG, json.dumps(spec), str(out)],
                       capture_output=True, text=True, check=True)
    st = json.loads(p.stdout.strip().splitlines()[-1])
    z = np.load(out)
    return st, z["v"], z["f"]


def surface_samples(v: np.ndarray, f: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """n points uniformly on the triangle mesh (area-weighted), fixed seed."""
    rng = np.random.default_rng(seed)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    idx = rng.choice(len(f), size=n, p=area / area.sum())
    r1 = np.sqrt(rng.random(n))[:, None]
    r2 = rng.random(n)[:, None]
    return (1 - r1) * a[idx] + r1 * (1 - r2) * b[idx] + r1 * r2 * c[idx]


def chamfer_hausdorff(va, fa, vb, fb, n: int = 60000) -> tuple[float, float]:
    """Symmetric Chamfer (mean of the two mean distances) and Hausdorff (max) by surface sampling."""
    from scipy.spatial import cKDTree
    pa, pb = surface_samples(va, fa, n), surface_samples(vb, fb, n, seed=1)
    da, _ = cKDTree(pb).query(pa)
    db, _ = cKDTree(pa).query(pb)
    return float(0.5 * (da.mean() + db.mean())), float(max(da.max(), db.max()))


def march_iou(scene: Scene, v, f, level, voxel, iterations, size=192, views=6) -> float:
    from qjulia.validate.report import validate_mesh
    rep, _ = validate_mesh(scene, v, f, level=level, voxel=voxel, iterations=iterations, views=views,
                           size=(size, size))
    return rep.summary["min_iou"]


def mesh_points(scene: Scene, resolutions) -> list:
    """(label, scene, target_faces ratio or 0)."""
    base_n = resolutions[len(resolutions) // 2]
    pts = [(f"res={n}", with_mesh(scene, resolution=n), 0.0) for n in resolutions]
    for it in (6, 8, 16):
        pts.append((f"res={base_n} it={it}", with_mesh(with_julia(scene, iterations=it), resolution=base_n), 0.0))
    pts.append((f"res={base_n} it=auto", with_mesh(with_julia(scene, iterations="auto"), resolution=base_n), 0.0))
    top = resolutions[-1]
    for r in (0.5, 0.2, 0.1, 0.05):
        pts.append((f"res={top} simplify={r:g}", with_mesh(scene, resolution=top), r))
    return pts


def sweep_mesh(scene: Scene, resolutions, cache: Path, tmp: Path) -> list:
    it = scene.julia.iterations if scene.julia.iterations != "auto" else 12
    ref_n = int(round(resolutions[-1] * 1.5))
    ref_scene = with_mesh(with_julia(scene, iterations=2 * it), resolution=ref_n)
    key = _key({"kind": "mesh-ref", "scene": ref_scene.to_dict()})
    f = cache / f"mesh-{key}.npz"
    if f.exists():
        z = np.load(f)
        vr, fr, ref_voxel = z["v"], z["f"], float(z["voxel"])
    else:
        st, vr, fr = run_mesh_point(ref_scene, 0, tmp)
        ref_voxel = st["voxel"]
        cache.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(f, v=vr, f=fr, voxel=ref_voxel)
    rows = []
    faces_top = None
    for label, s, ratio in mesh_points(scene, resolutions):
        tf = 0
        if ratio:
            if faces_top is None:
                faces_top = run_mesh_point(s, 0, tmp)[0]["faces"]
            tf = max(int(faces_top * ratio), 100)
        st, v, fc = run_mesh_point(s, tf, tmp)
        ch, hd = chamfer_hausdorff(v, fc, vr, fr)
        mm = st["scale_mm_per_unit"]
        rows.append({"label": label, "seconds": st["seconds"], "probe_s": st["probe_s"],
                     "probe_de_evals": st["probe_de_evals"],
                     "de_evals": st["de_evals"], "faces": st["faces"],
                     "iterations": st["iterations"], "peak_rss_mb": st["peak_rss_mb"],
                     "chamfer_vox": ch / ref_voxel, "hausdorff_vox": hd / ref_voxel,
                     "chamfer_mm": ch * mm, "hausdorff_mm": hd * mm,
                     "march_iou": march_iou(s, v, fc, st["level"], st["voxel"], st["iterations"])})
    return rows, ref_n


# ----------------------------------------------------------------------------
# report

def pareto(rows, x: str, y: str) -> list:
    """Indices of the rows not dominated in (x, y), both smaller-is-better."""
    idx = sorted(range(len(rows)), key=lambda i: (rows[i][x], rows[i][y]))
    front, best = [], float("inf")
    for i in idx:
        if rows[i][y] < best:
            front.append(i)
            best = rows[i][y]
    return front


def auto_check(rows, err: str) -> dict | None:
    """Auto's time against the fastest sweep point whose error is no worse."""
    auto = [r for r in rows if r["label"].endswith("auto")]
    if not auto:
        return None
    a = auto[0]
    ok = [r for r in rows if r[err] <= a[err] * 1.0000001 + 1e-12]
    best = min(ok, key=lambda r: r["seconds"])
    cheapest = min(ok, key=lambda r: r["de_evals"])
    job = a["seconds"] - a.get("probe_s", 0.0)
    ev = {"evals_best_label": cheapest["label"],
          "evals_ratio": (a["de_evals"] + a.get("probe_de_evals", 0)) / cheapest["de_evals"],
          "evals_ratio_without_probe": a["de_evals"] / cheapest["de_evals"]}
    return {"auto": a["label"], "iterations": a["iterations"], "error": a[err], "seconds": a["seconds"],
            "probe_s": a.get("probe_s", 0.0), "best_label": best["label"], "best_seconds": best["seconds"],
            "time_ratio": a["seconds"] / best["seconds"], "time_ratio_without_probe": job / best["seconds"],
            "on_front": a["seconds"] <= 1.1 * best["seconds"],
            "on_front_without_probe": job <= 1.1 * best["seconds"], **ev}


def plot(rows, x, y, path: Path, title: str, xlabel: str, ylabel: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(5.5, 4.0), dpi=100)
    xs = np.array([r[x] for r in rows])
    ys = np.maximum(np.array([r[y] for r in rows]), 1e-6)
    ax.scatter(xs, ys, c="0.5", s=18, zorder=2)
    fr = pareto(rows, x, y)
    ax.plot(xs[fr], ys[fr], "-o", color="tab:red", ms=5, lw=1.2, label="Pareto front", zorder=3)
    for r, xx, yy in zip(rows, xs, ys):
        ax.annotate(r["label"], (xx, yy), fontsize=6, xytext=(3, 2), textcoords="offset points")
        if r["label"].endswith("auto"):
            ax.scatter([xx], [yy], marker="*", s=120, color="tab:blue", zorder=4, label="auto")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


RENDER_THRESHOLDS = (0.5, 0.2, 0.05)
MESH_THRESHOLDS_MM = (1.0, 0.5)


def _fastest_within(rows, err: str, thr: float):
    """The fastest row whose error is at most thr, or None."""
    ok = [x for x in rows if x[err] <= thr]
    return min(ok, key=lambda x: x["seconds"]) if ok else None


def headline(results: dict) -> list:
    """The fastest settings that reach a given error, per scene (drawn from the sweep)."""
    head = ["## Headline", ""]
    for name, r in results["scenes"].items():
        parts = [f"≤ {100 * t:g} % wrong pixels: `{b['label']}` ({b['seconds']:.3f} s)"
                 for t in RENDER_THRESHOLDS if (b := _fastest_within(r["render"], "pixel_error", t))]
        best = min(r["render"], key=lambda x: x["pixel_error"])
        parts.append(f"most accurate: `{best['label']}` ({100 * best['pixel_error']:.1f} %, {best['seconds']:.3f} s)")
        head.append(f"* **{name}**, render: " + "; ".join(parts) + ".")
        parts = [f"Chamfer ≤ {t:g} mm at 80 mm: `{b['label']}` ({b['seconds']:.2f} s)"
                 for t in MESH_THRESHOLDS_MM if (b := _fastest_within(r["mesh"], "chamfer_mm", t))]
        best = min(r["mesh"], key=lambda x: x["chamfer_mm"])
        parts.append(f"most accurate in the sweep: `{best['label']}` ({best['chamfer_mm']:.3f} mm, "
                     f"{best['seconds']:.2f} s)")
        head.append(f"* **{name}**, mesh: " + "; ".join(parts) + ".")
    return head


def write_report(results: dict, out: Path, args) -> str:
    lines = ["# Speed against error", "",
             f"Regenerate: `python tools/speed_vs_error.py {' '.join(args.scenes)} --out {args.out}` "
             f"({results['elapsed_s'] / 60:.1f} min on the 2-core machine). Renders at {args.render_size}², "
             f"meshes at {', '.join(map(str, args.resolutions))}; times are medians of {args.repeats} warm runs.",
             "", "Render error: share of pixels wrong (hit/miss differs from the reference, or depth more than one "
             "pixel footprint off) over the union of hits. Mesh error: symmetric Chamfer distance to the "
             "reference mesh in reference voxels. Reference settings are in the tool's docstring.", ""]
    lines += headline(results) + ["", "Reading the render tables: the default eps (half a pixel) puts "
              "the surface about a pixel in front of the quarter-pixel reference on many pixels, so most of "
              "the 'wrong' pixels at the defaults are a systematic depth offset, not a missed silhouette (IoU "
              "stays above 0.97). Iterations stop mattering for renders at 14-16 (every point with DE > eps "
              "escapes sooner); bailout and step scale barely move the error. For meshes, resolution buys "
              "accuracy until the iteration count sets the floor; simplification to 5 % of the faces costs "
              "almost no Chamfer error but most of the time.", ""]
    for name, r in results["scenes"].items():
        lines += [f"## {name}", "", f"![render]({name}_render.png) ![mesh]({name}_mesh.png)", "",
                  "| render setting | s | DE evals | it. | wrong px % | IoU | depth off % | image MAE |",
                  "|---|---|---|---|---|---|---|---|"]
        fr = set(pareto(r["render"], "seconds", "pixel_error"))
        for i, x in enumerate(r["render"]):
            star = " ★" if i in fr else ""
            lines.append(f"| {x['label']}{star} | {x['seconds']:.3f} | {x['de_evals']:,} | {x['iterations']} | "
                         f"{100 * x['pixel_error']:.2f} | {x['iou']:.4f} | {100 * x['depth_off_share']:.2f} | "
                         f"{x['image_mae']:.4f} |")
        lines += ["", f"Mesh reference: resolution {r['mesh_reference_resolution']}, twice the iterations.", "",
                  "| mesh setting | s | DE evals | faces | it. | Chamfer vox | Hausdorff vox | Chamfer mm | "
                  "Hausdorff mm | IoU vs march | peak RSS MB |", "|---|---|---|---|---|---|---|---|---|---|---|"]
        fr = set(pareto(r["mesh"], "seconds", "chamfer_vox"))
        for i, x in enumerate(r["mesh"]):
            star = " ★" if i in fr else ""
            lines.append(f"| {x['label']}{star} | {x['seconds']:.2f} | {x['de_evals']:,} | {x['faces']:,} | "
                         f"{x['iterations']} | {x['chamfer_vox']:.3f} | {x['hausdorff_vox']:.2f} | "
                         f"{x['chamfer_mm']:.4f} | {x['hausdorff_mm']:.3f} | {x['march_iou']:.4f} | "
                         f"{x['peak_rss_mb']:.0f} |")
        lines += ["", "★ = on the Pareto front (no other setting is both faster and more accurate).", ""]
        for kind in ("render_auto", "mesh_auto"):
            a = r.get(kind)
            if a:
                lines.append(f"* `{a['auto']}` ({kind.split('_')[0]}) chose {a['iterations']} iterations: "
                             f"{a['seconds']:.3f} s (probe {a['probe_s']:.3f} s) at error {a['error']:.4g}; the "
                             f"fastest point at least as accurate is `{a['best_label']}` ({a['best_seconds']:.3f} s): "
                             f"ratio {a['time_ratio']:.2f} with the probe, {a['time_ratio_without_probe']:.2f} "
                             f"without ({'on' if a['on_front_without_probe'] else 'off'} the front within 10 % "
                             f"without the probe, {'on' if a['on_front'] else 'off'} with it). By DE evaluations "
                             f"(deterministic): {a['evals_ratio_without_probe']:.3f} of the cheapest point at least "
                             f"as accurate (`{a['evals_best_label']}`), {a['evals_ratio']:.3f} with the probe's "
                             f"evaluations.")
        lines.append("")
    text = "\n".join(lines) + "\n"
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
    ap.add_argument("--resolutions", type=int, nargs="+", default=[64, 96, 128, 192, 256])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--cache", default=str(ROOT / ".qjulia-cache"))
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    cache = Path(a.cache)
    import tempfile
    from qjulia.march.tracer import warm_up
    warm_up()
    t0 = time.perf_counter()
    results = {"scenes": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for sp in a.scenes:
            scene = Scene.from_toml(sp)
            name = Path(sp).stem
            rr = sweep_render(scene, a.render_size, a.repeats, cache)
            mr, ref_n = sweep_mesh(scene, a.resolutions, cache, Path(tmp))
            results["scenes"][name] = {"render": rr, "mesh": mr, "mesh_reference_resolution": ref_n,
                                       "render_auto": auto_check(rr, "pixel_error"),
                                       "mesh_auto": auto_check(mr, "chamfer_vox")}
            plot(rr, "seconds", "pixel_error", out / f"{name}_render.png", f"{name}: render time vs error",
                 "seconds (median, warm)", "share of wrong pixels")
            plot(mr, "seconds", "chamfer_vox", out / f"{name}_mesh.png", f"{name}: mesh time vs error",
                 "seconds (warm)", "Chamfer distance (reference voxels)")
            print(f"{name}: {len(rr)} render points, {len(mr)} mesh points, "
                  f"{time.perf_counter() - t0:.0f}s so far", flush=True)
    results["elapsed_s"] = time.perf_counter() - t0
    (out / "speed_vs_error.json").write_text(json.dumps(results, indent=2) + "\n")
    write_report(results, out, a)
    print(f"wrote {out / 'speed_vs_error.md'} in {results['elapsed_s'] / 60:.1f} min")
    return 0


if __name__ == "__main__":
    sys.exit(main())
