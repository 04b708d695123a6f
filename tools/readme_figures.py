"""Render the README's figures from the committed report data, so no figure is typed by hand.

    python tools/readme_figures.py            # rewrite the figure blocks of README.md, print them
    python tools/readme_figures.py --check    # exit 1 (and show the difference) when README.md is stale

A figure block in README.md is the text between ``<!-- figures:NAME -->`` and
``<!-- /figures -->`` (inline or on lines of its own). Each NAME is rendered from:

* ``speed-vs-error``: docs/speed_vs_error.json (``python tools/speed_vs_error.py ... --out docs``)
* ``validation``: docs/validation_table.md (``python tools/validate_examples.py``, its printed table)
* ``performance``, ``growth``: docs/bench_render.json and docs/bench_mesh.json
  (``python tools/bench_render.py --out docs/bench_render.json``,
  ``python tools/bench_mesh.py --out docs/bench_mesh.json``)

After re-running a tool, run this one and commit README.md with the data;
``tests/tools/test_readme_figures.py`` fails while they disagree.
"""
from __future__ import annotations

import argparse
import difflib
import json

import numpy as np
import math
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
README = ROOT / "README.md"
BLOCK = re.compile(r"<!-- figures:([a-z0-9-]+) -->(.*?)<!-- /figures -->", re.S)


# ----------------------------------------------------------------------------
# number formatting: ranges over scenes, bounds rounded the safe way

def _floor(x: float, d: int) -> str:
    return f"{math.floor(x * 10 ** d + 1e-9) / 10 ** d:.{d}f}"


def _ceil(x: float, d: int) -> str:
    return f"{math.ceil(x * 10 ** d - 1e-9) / 10 ** d:.{d}f}"


def span(values, fmt: str = "{:.0f}", unit: str = "") -> str:
    lo, hi = fmt.format(min(values)), fmt.format(max(values))
    return (lo if lo == hi else f"{lo}–{hi}") + unit


def pct(values) -> str:
    return span([100 * v for v in values], unit=" %")


# ----------------------------------------------------------------------------
# blocks

def _probe_floor(data: dict) -> list:
    """(cheapest setting + probe) / cheapest per render budget (as tools/speed_vs_error.py)."""
    out = []
    for s in data["scenes"].values():
        for v in s["render_views"].values():
            rows = {x["label"]: x for x in v["rows"]}
            out += [1 + v["probe"]["de_evals"] / (b.get("cheapest_de_evals") or rows[b["cheapest_label"]]["de_evals"])
                    for b in v["budgets"] if b["cheapest_label"]]
    return out


def _sve():
    """tools/speed_vs_error.py as a module (one definition of the report's figures and checks)."""
    sys.path.insert(0, str(ROOT / "tools"))
    try:
        import speed_vs_error as sve
    finally:
        sys.path.pop(0)
    return sve


def _cost_ratios(data: dict) -> dict:
    """The budgets' two cost ratios, their medians and largest (tools/speed_vs_error.py's
    cost_ratios: one definition for the report and the README)."""
    return _sve().cost_ratios(data)


def saved_problem(path: Path = None) -> str | None:
    """Why docs/speed_vs_error.json (or path) cannot give the README's figures with this code
    (tools/speed_vs_error.py's saved_results_problem: another certificate or error bar, another
    reference chain, an old format), or None."""
    path = DOCS / "speed_vs_error.json" if path is None else path
    return _sve().saved_results_problem(json.loads(path.read_text()))


def speed_vs_error(data: dict) -> str:
    sc = data["scenes"]
    views = [v for s in sc.values() for v in s["render_views"].values()]
    rb = [b for v in views for b in v["budgets"]]
    plain = [next(r for r in v["rows"] if r["candidate"] == [1, 0.5, 12]) for v in views]
    best = [max((r for r in v["rows"] if r["certified"]), key=lambda r: r["psnr_db"]) for v in views]
    mt = [b for s in sc.values() for b in s.get("mesh_tolerance", [])]
    scenes = " ".join(f"examples/{n}.toml" for n in sc)
    cr = _cost_ratios(data)
    med = cr["cost_median"]
    size = data.get("render_size", 256)
    lines = [
        f"* **Render budgets** (`qjulia render --target-psnr DB`, at {size}²): {sum(b['met'] for b in rb)} of "
        f"{len(rb)} met (a measured figure of at least the target whose reference is certified; "
        f"{len(_sve().met_bar_under(data))} of them with a lower bound under the target), each run as the "
        f"CLI runs it (the probe's choice from a model fitted without its scene, then finer settings until one meets "
        f"it); cost, what the user pays (the probe, every setting tried and every reference level the budget "
        f"rendered, each once per view) against the cheapest swept setting that meets the budget by the same rule "
        f"(its render and the reference levels its certificate needed), found by exhaustive search: median "
        f"{med:.2f}×, at most {cr['cost_max']:.2f}× by DE evaluations (the 1.5× target is "
        f"{'met' if med <= 1.5 else 'not met'}"
        + (f"; {len(cr['missing'])} budget counted by its render-only ratio: the report lacks its tries' "
           f"reference levels" if cr["missing"] else "")
        + f"); {len(cr['bar_under'])} of those {cr['n']} cheapest settings meet it by their figure with their own "
        f"error bar reaching under the target (not shown to meet it: ‡ in docs/speed_vs_error.md)"
        + (f"; over the {len(cr['bar_clear'])} whose bar clears it, median {cr['clear_median']:.2f}×, at most "
           f"{cr['clear_max']:.2f}×" if cr["bar_clear"] else "")
        + f"; renders only (the probe and the tries' renders against the least render that meets it) median "
        f"{cr['render_median']:.2f}×, at most {cr['render_max']:.2f}×: "
        f"at {size}² the probe alone costs "
        f"{span([f - 1 for f in _probe_floor(data)], '{:.2f}')} of the cheapest setting).",
        f"* **Renders**: the plain default (1 sample per pixel, ε half a pixel, 12 iterations) "
        f"is {span([r['psnr_db'] for r in plain], '{:.1f}')} dB PSNR from the converged image "
        f"({sum(r['certified'] for r in plain)} of {len(plain)} views certified); the best swept setting "
        f"whose figure is certified "
        f"reaches {span([r['psnr_db'] for r in best], '{:.1f}')} dB at "
        f"{span([b['de_evals'] / p['de_evals'] for b, p in zip(best, plain)], '{:.0f}')}× the DE evaluations.",
    ]
    if mt:
        lines.append(
            f"* **Mesh budgets** (`qjulia mesh --tolerance MM --size-mm 60`, T = "
            f"{' and '.join(f'{t:g}' for t in sorted({b['tolerance_mm'] for b in mt}, reverse=True))} mm): "
            f"{sum(b['met'] for b in mt)} of {len(mt)} met as measured against the set's boundary, both ways; the "
            f"measured max is {span([b['max_mm'] / b['tolerance_mm'] for b in mt], '{:.2f}')} of the tolerance, at "
            f"resolution {span([b['resolution'] for b in mt])}.")
    lines.append(f"* Swept by `python tools/speed_vs_error.py {scenes} --out docs --renders-only --render-size {size} "
                 f"--repeats 1` and `--mesh-tolerance`"
                 + ("; the budgets checked again with `--rebudget` (a try at a swept setting takes the sweep's "
                    "measurement of that render)." if data.get("budgets_rechecked") else "."))
    return "\n".join(lines)


def _table(md: str) -> list[dict]:
    lines = [x for x in md.splitlines() if x.startswith("|")]
    head = [h.strip() for h in lines[0].strip("|").split("|")]
    out = []
    for ln in lines[2:]:
        cells = [c.strip() for c in ln.strip("|").split("|")]
        out.append(dict(zip(range(len(head)), cells)))
    return out


def validation(md: str) -> str:
    rows = _table(md)
    iou = [float(r[2]) for r in rows]
    med = [float(r[3]) for r in rows]
    p95 = [float(r[4]) for r in rows]
    iou_s = [float(r[7]) for r in rows]
    ok = all(r[9] == "yes" for r in rows)
    verdict = "passes" if ok else "does NOT all pass"
    return (f"Every example meshed at 256 and validated at 512² {verdict} with IoU ≥ {_floor(min(iou), 3)} in every "
            f"view, median depth error ≤ {_ceil(max(med), 2)} voxel and 95th percentile ≤ {_ceil(max(p95), 2)} "
            f"voxel; simplified to 10 % of the faces, IoU ≥ {_floor(min(iou_s), 3)}")


def _render_rates(bench: dict) -> list[float]:
    r = bench["numba_full"]
    return [r["julia_iterations"] / s for s in r["all_seconds"]]


def performance(bench: dict, mesh: dict) -> str:
    r = bench["numba_full"]
    rates = _render_rates(bench)
    rows = {row["n"]: row for row in mesh["rows"]}
    ns = sorted(rows)
    dense_n = max((n for n in ns if rows[n]["dense"]), default=None)
    big = rows[ns[-1]]["sparse"]
    lines = ["| benchmark | figure | command |", "|---|---|---|",
             f"| render, {r['size']}², c = (−0.2, 0.8, 0, 0), 128 it., bailout 4, ε = 0.001 | "
             f"{r['julia_iterations_per_s'] / 1e6:.0f} M Julia iterations/s, {r['de_evals_per_s'] / 1e6:.1f} M DE/s "
             f"(median of {len(rates)} repeats; {span([x / 1e6 for x in rates])} M it/s) | "
             "`python tools/bench_render.py` |",
             f"| numba / numpy twin at {bench['numba_ratio_run']['size']}² (same rays; the twin is vectorised over "
             f"rays) | {bench['speed_ratio_numba_over_numpy']:.1f}× (same hit mask: "
             f"{'yes' if bench['same_hit_mask'] else 'NO'}, max relative t difference {bench['max_rel_t_diff']:.0e}) | "
             "`python tools/bench_render.py` |",
             f"| mesh, sparse evaluations vs dense, {' / '.join(map(str, ns))} | "
             f"{' / '.join('%.1f %%' % (100 * rows[n]['eval_fraction']) for n in ns)} | `python tools/bench_mesh.py` |"]
    if dense_n:
        s, d = rows[dense_n]["sparse"], rows[dense_n]["dense"]
        same = "same" if rows[dense_n]["same_faces"] else "DIFFERENT"
        lines.append(f"| mesh wall time at {dense_n} ({same} {s['faces'] / 1e6:.2f} M faces): sparse / dense | "
                     f"{s['total_s']:.2f} s / {d['total_s']:.2f} s = {d['total_s'] / s['total_s']:.1f}× | "
                     "`python tools/bench_mesh.py` |")
    lines += [f"| mesh at {ns[-1]} ({big['faces'] / 1e6:.1f} M faces): wall time, peak RSS | {big['total_s']:.1f} s, "
              f"{big['peak_rss_mb'] / 1024:.1f} GB | `python tools/bench_mesh.py` |",
              f"| growth exponent of sparse evaluations with N | {mesh['growth_exponent']:.2f} | "
              "`python tools/bench_mesh.py` |",
              "",
              f"Figures of one run of each tool (docs/bench_render.json, docs/bench_mesh.json); the render "
              f"repeats of that run spread by {100 * (max(rates) / min(rates) - 1):.0f} % (fastest over slowest) on "
              "this shared machine, so compare speeds only as ratios measured in one run."]
    return "\n".join(lines)


def growth(mesh: dict) -> str:
    return f"{mesh['growth_exponent']:.1f}"


def distributed(d: dict) -> str:
    """The Dask figures of tools/bench_distributed.py (docs/bench_distributed.json)."""
    f, m, r, sim = d["frames"], d["mesh"], d["peak_rss_mb"], d["simulation"]
    rows = {row["workers"]: row for row in sim["table"]}
    w2 = ", ".join(f"{v:.0f}" for v in r["workers_2"].values())
    lines = [] if "control" not in d else [
        f"- Control: two plain Python processes against one on the machine at the time: **{d['control']:.2f}×** "
        "(this is the ceiling of the ratios below)."]
    lines += [
        f"- Frame set ({f['frames']} frames at {f['size']}²): 2 workers vs 1, **{f['ratio']:.2f}×** "
        f"(target 1.8×: {'met' if f['met_1_8x'] else 'not met'}); identical PNG bytes: {f['same_outputs']}.",
        f"- Bricked mesh (classic at {m['resolution']}, bricks of {m['brick']}, {m['brick_tasks']} brick tasks, "
        f"{m['faces_raw']} → {m['faces']} faces): 2 workers vs 1, **{m['ratio']:.2f}×** "
        f"(target 1.8×: {'met' if m['met_1_8x'] else 'not met'}); identical mesh: {m['same_outputs']}.",
        f"- Peak RSS: driver {r['driver']:.0f} MB, each of the 2 workers {w2} MB.",
        f"- Cluster simulation from the measured brick times ({sim['brick_seconds_total']:.1f} s of brick "
        f"work, longest brick {sim['brick_seconds_max']:.2f} s, driver serial part {sim['serial_s']:.2f} s): "
        + ", ".join(f"{w} workers {rows[w]['wall_s']:.1f} s" for w in (1, 4, 16, 64) if w in rows)
        + " — the longest brick and the driver's stitch and checks bound it.",
    ]
    if "big" in d:
        b = d["big"]
        lines.append(f"- classic at {b['resolution']} on 2 workers: {b['wall_s']:.0f} s, {b['faces_raw']} → "
                     f"{b['faces']} faces, peak RSS " + ", ".join(f"{k} {v:.0f} MB" for k, v in b["peak_rss_mb"].items())
                     + f", validation min IoU {b['min_iou']:.4f}.")
    return "\n".join(lines)


def render_all() -> dict[str, str]:
    """NAME -> the block's text (without the surrounding newlines of a block on its own lines)."""
    sve = json.loads((DOCS / "speed_vs_error.json").read_text())
    bench = json.loads((DOCS / "bench_render.json").read_text())
    mesh = json.loads((DOCS / "bench_mesh.json").read_text())
    return {"speed-vs-error": speed_vs_error(sve),
            "validation": validation((DOCS / "validation_table.md").read_text()),
            "performance": performance(bench, mesh),
            "growth": growth(mesh),
            "distributed": distributed(json.loads((DOCS / "bench_distributed.json").read_text()))}


def rewrite(text: str, blocks: dict[str, str]) -> str:
    def sub(m):
        name, old = m.group(1), m.group(2)
        if name not in blocks:
            raise KeyError(f"README.md has an unknown figure block {name!r}")
        new = blocks[name]
        if old.startswith("\n"):
            new = "\n" + new + "\n"
        return f"<!-- figures:{name} -->{new}<!-- /figures -->"
    return BLOCK.sub(sub, text)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="fail when README.md differs from the data")
    a = ap.parse_args(argv)
    why = saved_problem()
    if why:
        print(f"readme_figures: {DOCS / 'speed_vs_error.json'}: {why}", file=sys.stderr)
        return 2
    text = README.read_text()
    blocks = render_all()
    new = rewrite(text, blocks)
    if a.check:
        if new != text:
            sys.stdout.writelines(difflib.unified_diff(text.splitlines(True), new.splitlines(True),
                                                       "README.md", "README.md (from the data)"))
            return 1
        return 0
    for name, body in blocks.items():
        print(f"--- {name}\n{body}")
    if new != text:
        README.write_text(new)
        print("rewrote README.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
