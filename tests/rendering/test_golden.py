"""Golden renders: compare to the committed references by a metric, never by bytes.

References are regenerated only by ``python tools/make_references.py``, which also holds
the metric, the size and the threshold (its ``--noise`` mode prints the measurements
behind them). Measured at 96^2: the noise floor (numba vs numpy backend, 1 vs 2 threads,
c moved by 1e-9 or 1e-7) is at most 1 pixel changed by >= 1 count; the threshold is 4
pixels; the smallest perturbation below (shadows off on the rotated scene) changes 85.
On a failure the render and an amplified difference image are written to the test's
tmp_path for a person to look at.
"""
import importlib.util
import json

import numpy as np
import pytest

from qjulia import render
from qjulia.rendering.image import write_png
from conftest import EXAMPLES, ROOT, decode_png, example_scenes

spec = importlib.util.spec_from_file_location("make_references", ROOT / "tools" / "make_references.py")
mkref = importlib.util.module_from_spec(spec)
spec.loader.exec_module(mkref)

SCENES = example_scenes()


def reference_counts(stem):
    return decode_png((ROOT / "tests" / "references" / f"{stem}.png").read_bytes()).astype(np.int64)


@pytest.mark.parametrize("path", SCENES, ids=lambda p: p.stem)
def test_reference_was_made_with_the_current_settings(path):
    side = ROOT / "tests" / "references" / f"{path.stem}.json"
    assert side.exists(), f"{side.name} is missing; regenerate with: {mkref.REGENERATE}"
    stored = json.loads(side.read_text())["settings_sha256"]
    now = mkref.settings_hash(mkref.reference_settings(path))
    assert stored == now, (f"tests/references/{path.stem}.png is stale: it was made with other settings "
                           f"(hash {stored[:12]}, now {now[:12]}); regenerate with: {mkref.REGENERATE}")


@pytest.mark.parametrize("path", SCENES, ids=lambda p: p.stem)
def test_golden_render(path, tmp_path):
    ref = reference_counts(path.stem)
    img = render(mkref.reference_scene(path)).image
    m = mkref.compare(img, ref)
    if not mkref.passes(m):
        write_png(tmp_path / f"{path.stem}_render.png", img)
        write_png(tmp_path / f"{path.stem}_diff.png", np.clip(np.abs(mkref.counts(img) - ref) / 255 * 5, 0, 1))
    assert mkref.passes(m), (f"{100 * m['changed']:.2f}% of pixels changed (allowed "
                             f"{100 * mkref.MAX_CHANGED:.3f}%), max {m['max']} counts; images in {tmp_path}; if the "
                             f"change is intended, regenerate with: {mkref.REGENERATE}")


@pytest.mark.parametrize("path", [EXAMPLES / "classic.toml", EXAMPLES / "dust.toml"], ids=lambda p: p.stem)
def test_noise_floor_passes(path):
    """The numpy backend and a single thread pass the golden metric (the floor it is set above)."""
    import numba
    ref = reference_counts(path.stem)
    s = mkref.reference_scene(path)
    assert mkref.passes(mkref.compare(render(s, backend="numpy").image, ref))
    n = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        assert mkref.passes(mkref.compare(render(s).image, ref))
    finally:
        numba.set_num_threads(n)


# turning shadows off cannot change the ball: a convex solid casts no shadow on itself
CASES = [(p, k) for p in SCENES for k in mkref.perturbations(mkref.reference_scene(p))
         if not (p.stem == "ball" and k == "shadows=none")]


@pytest.mark.parametrize("path,change", CASES, ids=[f"{p.stem}-{k}" for p, k in CASES])
def test_golden_metric_detects_the_change(path, change):
    """Halving the specular term, turning shadows off and moving any component of c by
    +-0.01 each fail the comparison, with a margin of 5x the threshold."""
    s = mkref.perturbations(mkref.reference_scene(path))[change]
    m = mkref.compare(render(s).image, reference_counts(path.stem))
    assert m["changed"] > 5 * mkref.MAX_CHANGED, m
