"""Regenerate the golden reference renders in tests/references/ (explicit, never by tests).

    python tools/make_references.py            # write every reference and its settings file
    python tools/make_references.py --noise    # print the noise floor and the perturbation margins

Each example scene is rendered at SIZE x SIZE, ssaa 1, and written as an 8-bit PNG with a
JSON file beside it holding the effective settings (the scene after the step policy, the
size) and their hash; the golden test fails a reference whose hash no longer matches.

The comparison (:func:`compare`): both images in 8-bit counts, a pixel "changed" when any
channel differs by one count or more; a render passes when at most MAX_CHANGED of the
pixels changed. ``--noise`` measures the noise floor (numba vs numpy backend, 1 vs 2
threads, c moved by 1e-9 and 1e-7) and what the perturbations the test must catch do
(specular halved, shadows off, each component of c +- 0.01).
"""
from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from qjulia import Scene, render  # noqa: E402
from qjulia.march.tracer import step_policy  # noqa: E402
from qjulia.rendering.image import write_png  # noqa: E402
from qjulia.io.files import write_json  # noqa: E402

#: render size: at 64 turning shadows off changed 3 pixels of the rotated scene (the noise
#: floor is 1); at 96 it changes 85
SIZE = 96
#: share of pixels allowed to change by >= 1 count: 4x the measured noise floor (1 pixel of 9216)
MAX_CHANGED = 4 / (SIZE * SIZE)
REFERENCES = ROOT / "tests" / "references"
REGENERATE = "python tools/make_references.py"


def reference_scene(path: Path) -> Scene:
    s = Scene.from_toml(path)
    return dataclasses.replace(s, render=dataclasses.replace(s.render, width=SIZE, height=SIZE, ssaa=1))


def reference_settings(path: Path) -> dict:
    """The settings a reference depends on: the parts of the scene a render reads (fractal,
    camera, lights, render settings after the dust step policy); mesh and print keys are not
    part of it, so a new mesh option does not make the references stale."""
    s = reference_scene(path)
    rs, _ = step_policy(s.julia, s.render)
    scene = dataclasses.replace(s, render=rs).to_dict()
    scene = {k: scene[k] for k in ("julia", "camera", "light", "render")}
    return {"scene": scene, "size": SIZE, "ssaa": 1, "bit_depth": 8}


def settings_hash(settings: dict) -> str:
    return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()


def counts(img: np.ndarray) -> np.ndarray:
    """Display values (H, W, 3) in [0, 1] -> int 8-bit counts, rounded as the PNG writer does."""
    return np.rint(np.clip(np.nan_to_num(np.asarray(img, float)), 0.0, 1.0) * 255).astype(np.int64)


def compare(img: np.ndarray, ref_counts: np.ndarray) -> dict:
    """changed: share of pixels where a channel differs by >= 1 count; mean and max of the
    per-pixel largest channel difference, in counts."""
    d = np.abs(counts(img) - ref_counts).max(axis=-1)
    return {"changed": float((d >= 1).mean()), "mean": float(d.mean()), "max": int(d.max())}


def passes(m: dict) -> bool:
    return m["changed"] <= MAX_CHANGED


def perturbations(s: Scene) -> dict:
    """The changes the golden test must detect: name -> scene."""
    out = {"specular/2": dataclasses.replace(s, render=dataclasses.replace(s.render, specular=s.render.look().specular / 2)),
           "shadows=none": dataclasses.replace(s, render=dataclasses.replace(s.render, shadows="none"))}
    for k in range(4):
        for dc in (0.01, -0.01):
            c = list(s.julia.c)
            c[k] += dc
            r = 0.5 + (0.25 + float(np.linalg.norm(c))) ** 0.5
            out[f"c[{k}]{dc:+g}"] = dataclasses.replace(s, julia=dataclasses.replace(
                s.julia, c=tuple(c), bailout=max(s.julia.bailout, r + 1e-6)))
    return out


def write_reference(path: Path) -> Path:
    res = render(reference_scene(path))
    out = REFERENCES / f"{path.stem}.png"
    write_png(out, res.image)
    st = reference_settings(path)
    write_json(REFERENCES / f"{path.stem}.json", {"settings_sha256": settings_hash(st), "settings": st,
                                                  "regenerate": REGENERATE})
    return out


def noise(paths) -> int:
    import numba
    worst = 0.0
    print(f"size {SIZE}^2, threshold: changed <= {MAX_CHANGED:.5f} ({MAX_CHANGED * SIZE * SIZE:.0f} px)")
    for p in paths:
        s = reference_scene(p)
        ref = counts(render(s).image)
        numba.set_num_threads(1)
        floor = [compare(render(s).image, ref)["changed"]]
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        floor.append(compare(render(s, backend="numpy").image, ref)["changed"])
        for dc in (1e-9, -1e-9, 1e-7):
            c = list(s.julia.c)
            c[1] += dc
            floor.append(compare(render(dataclasses.replace(s, julia=dataclasses.replace(s.julia, c=tuple(c)))).image,
                                 ref)["changed"])
        worst = max(worst, max(floor))
        pert = {k: compare(render(v).image, ref)["changed"] for k, v in perturbations(s).items()}
        low = min(pert, key=pert.get)
        print(f"{p.stem:9s} noise floor {max(floor) * SIZE * SIZE:3.0f} px; smallest perturbation {low} "
              f"{pert[low] * SIZE * SIZE:5.0f} px; " + " ".join(f"{k} {v * SIZE * SIZE:.0f}" for k, v in pert.items()))
    print(f"worst noise floor: {worst * SIZE * SIZE:.0f} px of {SIZE * SIZE}")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--noise", action="store_true", help="measure the noise floor and perturbation margins")
    a = ap.parse_args(argv)
    paths = sorted((ROOT / "examples").glob("*.toml"))
    if a.noise:
        return noise(paths)
    REFERENCES.mkdir(exist_ok=True)
    for p in paths:
        print(f"wrote {write_reference(p)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
