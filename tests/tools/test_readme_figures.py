"""The README's figures come from the committed report data, rendered by tools/readme_figures.py:
no figure block may differ from what the data gives, and no measured figure (a number with a
unit: %, ×, s, GB, MB, M, mm, px, voxel) may appear outside a figure block."""
import copy
import importlib.util
import json
import re

from conftest import ROOT

spec = importlib.util.spec_from_file_location("readme_figures", ROOT / "tools" / "readme_figures.py")
rf = importlib.util.module_from_spec(spec)
spec.loader.exec_module(rf)

README = (ROOT / "README.md").read_text()
UNIT = re.compile(r"\d[\d.,]*\s?(%|×|x\b|s\b|GB|MB|M\b|mm\b|px\b|voxels?\b|min\b)")


def test_readme_figures_match_the_committed_data():
    blocks = rf.render_all()
    names = {m.group(1) for m in rf.BLOCK.finditer(README)}
    assert names == set(blocks), (names, set(blocks))
    assert rf.rewrite(README, blocks) == README, "README figures are stale: run python tools/readme_figures.py"


def test_no_measured_figure_outside_the_blocks():
    text = rf.BLOCK.sub("", README)
    text = re.sub(r"```.*?```", "", text, flags=re.S)      # code
    text = re.sub(r"`[^`]*`", "", text)                    # inline code
    text = re.sub(r"\]\([^)]*\)", "]", text)               # link targets
    found = [m.group(0) for m in UNIT.finditer(text)]
    assert not found, f"hand-written figures in README.md: {found}"


def test_a_changed_report_changes_the_readme():
    """Teeth: the same README does not match data with one figure changed."""
    mesh = json.loads((ROOT / "docs" / "bench_mesh.json").read_text())
    bench = json.loads((ROOT / "docs" / "bench_render.json").read_text())
    sve = json.loads((ROOT / "docs" / "speed_vs_error.json").read_text())
    m2 = copy.deepcopy(mesh)
    m2["rows"][0]["eval_fraction"] *= 1.5
    assert rf.performance(bench, m2) != rf.performance(bench, mesh)
    s2 = copy.deepcopy(sve)
    s2["scenes"]["crane"]["mesh_tolerance"][0]["met"] = not s2["scenes"]["crane"]["mesh_tolerance"][0]["met"]
    assert rf.speed_vs_error(s2) != rf.speed_vs_error(sve)
    s3 = copy.deepcopy(sve)
    for v in (v for sc in s3["scenes"].values() for v in sc["render_views"].values()):
        for r in v["rows"]:
            r["psnr_db"] += 3.0
    assert rf.speed_vs_error(s3) != rf.speed_vs_error(sve)


def test_the_readme_figures_of_a_sweep_of_another_rule_are_refused(tmp_path, monkeypatch, capsys):
    """readme_figures checks the report JSON's stamp (speed_vs_error's saved_results_problem): a
    sweep of another certificate or error bar (here the bar of the last move alone) is refused
    with one line and exit status 2, README.md untouched; the committed report passes."""
    assert rf.saved_problem() is None
    sve = json.loads((ROOT / "docs" / "speed_vs_error.json").read_text())
    sve["certificate"] = {"figure_tol_db": 0.25, "figure_steps": 2}
    (tmp_path / "speed_vs_error.json").write_text(json.dumps(sve))
    monkeypatch.setattr(rf, "DOCS", tmp_path)
    before = rf.README.read_text()
    assert rf.main([]) == 2
    err = capsys.readouterr().err
    assert "figure test" in err and err.count("\n") == 1 and "Traceback" not in err, err
    assert rf.README.read_text() == before
