"""Golden renders: compare to the committed references by a metric, never by bytes.

References are regenerated only by ``python tools/make_references.py``. On a
failure the render and an amplified difference image are written next to the
test's tmp_path for a person to look at.
"""
import importlib.util

import numpy as np
import pytest

from qjulia import render
from qjulia.rendering.image import write_png
from conftest import EXAMPLES, ROOT, decode_png, example_scenes

spec = importlib.util.spec_from_file_location("make_references", ROOT / "tools" / "make_references.py")
mkref = importlib.util.module_from_spec(spec)
spec.loader.exec_module(mkref)


@pytest.mark.parametrize("path", example_scenes(), ids=lambda p: p.stem)
def test_golden_render(path, tmp_path):
    ref = decode_png((ROOT / "tests" / "references" / f"{path.stem}.png").read_bytes()) / 255.0
    img = render(mkref.reference_scene(path)).image
    diff = np.abs(img - ref)
    mean = float(diff.mean())
    bad = float((diff.max(axis=-1) > 0.1).mean())
    if mean > 0.01 or bad > 0.02:
        write_png(tmp_path / f"{path.stem}_render.png", img)
        write_png(tmp_path / f"{path.stem}_diff.png", np.clip(diff * 5, 0, 1))
    assert mean <= 0.01, f"mean abs diff {mean:.4f}; images in {tmp_path}"
    assert bad <= 0.02, f"{100 * bad:.1f}% of pixels differ by > 0.1; images in {tmp_path}"


def test_golden_metric_detects_a_change(tmp_path):
    import dataclasses
    s = mkref.reference_scene(EXAMPLES / "classic.toml")
    s = dataclasses.replace(s, julia=dataclasses.replace(s.julia, c=(-0.25, 0.75, 0.05, 0.0)))
    ref = decode_png((ROOT / "tests" / "references" / "classic.png").read_bytes()) / 255.0
    diff = np.abs(render(s).image - ref)
    assert diff.mean() > 0.01 or (diff.max(axis=-1) > 0.1).mean() > 0.02
