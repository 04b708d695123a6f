"""The speed-vs-error tool on a small sweep: errors fall as the settings rise, the model is
fitted without the left-out scene, and the Pareto front is right."""
import importlib.util

import pytest

from qjulia import Scene
from conftest import EXAMPLES, ROOT

spec = importlib.util.spec_from_file_location("sve", ROOT / "tools" / "speed_vs_error.py")
sve = importlib.util.module_from_spec(spec)
spec.loader.exec_module(sve)


def test_render_view_errors_fall_with_the_settings(tmp_path, monkeypatch):
    cands = ((1, 0.5, 12), (2, 0.125, 24), (4, 0.0625, 24))
    monkeypatch.setattr(sve.B, "RENDER_CANDIDATES", cands)
    s = sve.view_scene(Scene.from_toml(EXAMPLES / "crane.toml"), 48, None)
    v = sve.render_view(s, 1, tmp_path)
    psnr = [r["psnr_db"] for r in v["rows"]]
    assert psnr[0] < psnr[1] < psnr[2], psnr
    # measured against certified references: the ladder's last step is 10 dB finer than the figure
    assert all(r["certified"] for r in v["rows"]), v["rows"]
    assert v["steps"][-1]["psnr_db"] >= psnr[-1] + 10.0
    # a level on each grid the candidates need (one file each), a row per chain that reaches it
    # from the level below (its step is from that level's grid)
    rows = [(r["level"], r["ssaa"], r["from_ssaa"]) for r in v["references"]]
    assert len(rows) == len(set(rows)) and all(r[2] is None or r[2] < r[1] for r in rows), rows
    grids = {(lv, n) for lv, n, _ in rows}
    assert len(list((tmp_path / "references").glob("ref-*.npz"))) == len(grids)
    for lv, n, fr in rows:
        assert fr is None or (lv - 1, fr) in grids, (lv, n, fr)
    again = sve.render_view(s, 1, tmp_path)               # cached references: the same numbers
    assert [r["psnr_db"] for r in again["rows"]] == psnr
    assert [x["psnr_db"] for x in again["steps"]] == pytest.approx([x["psnr_db"] for x in v["steps"]], abs=1e-6)
    views = {"crane@own": v, "other@own": {**v, "probe": {**v["probe"], "eps_mse": v["probe"]["eps_mse"] / 2}}}
    m = sve.fit_render_model(views, exclude="crane")
    assert m["trained_on"] == ["other@own"]
    assert all(c["safety"] >= 1.0 and min(c["coef"]) >= 0 for c in m["candidates"])
    t = sve.budget_targets(v["rows"])
    assert t[0] < t[1] < t[2]


def test_mesh_error_falls_with_resolution(tmp_path):
    s = Scene.from_toml(EXAMPLES / "basilica.toml")
    _, vr, fr = sve.run_mesh_point(sve.with_mesh(s, resolution=128), 0.0, tmp_path)
    errs = []
    for n in (32, 64):
        _, v, f = sve.run_mesh_point(sve.with_mesh(s, resolution=n), 0.0, tmp_path)
        errs.append(sve.A.mesh_distances(v, f, vr, fr)["mean_mm"])
    assert errs[0] > errs[1], errs


def test_pareto_front():
    rows = [{"seconds": 1, "e": 5}, {"seconds": 2, "e": 3}, {"seconds": 3, "e": 4}, {"seconds": 4, "e": 1}]
    assert sve.pareto(rows, "seconds", "e") == [0, 1, 3]
    # larger is better (PSNR)
    assert sve.pareto(rows, "seconds", "e", -1.0) == [0]
