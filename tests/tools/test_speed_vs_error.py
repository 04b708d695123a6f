"""The speed-vs-error tool on a small sweep: errors fall as the settings rise, the model is
fitted without the left-out scene, and the Pareto front is right."""
import argparse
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
    # one training view: the fit is exact, its measured / fitted ratio 1 within rounding (crane
    # at 48 px, ssaa 1: 0.9999999999999998)
    assert all(c["safety"] == pytest.approx(1.0, abs=1e-12) and min(c["coef"]) >= 0 for c in m["candidates"])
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


def _row(label, cand, ev, db, cert):
    """A swept row's figures as render_view keeps them (reference level 6)."""
    return {"label": label, "candidate": cand, "de_evals": ev, "psnr_db": db, "psnr_low_db": db - 1,
            "psnr_high_db": db + 1, "certified": cert, "why_not": None if cert else "step", "delta_db": -0.1,
            "step_psnr_db": 40.0, "reference_level": 6}


def test_the_exhaustive_search_meets_a_budget_by_the_budgets_rule(monkeypatch, tmp_path):
    """The cheapest swept setting that meets a budget is the cheapest whose figure, as
    budget.judged takes it (an uncertified figure at or above the target measured against
    EXTRA_LEVELS more reference levels, once), is at least the target AND certified: not a
    cheaper uncertified one with a higher figure."""
    from qjulia.validate import reference as R
    s = sve.view_scene(Scene.from_toml(EXAMPLES / "crane.toml"), 16, None)
    asked = []

    def fake_measure(image, hit, t, scene, setting, *, max_level=None, **kw):
        asked.append((tuple(setting), max_level))
        db, cert = {1: (30.5, False), 2: (30.2, True)}[setting[0]]
        return R.Measurement(db, db - 1, db + 1, -0.1, 0.5, None, 1.0, 0.0, cert, None if cert else "step",
                             levels=[{"step_psnr_db": 41.0}], reference_level=max_level, setting_level=0)
    monkeypatch.setattr(R, "measure", fake_measure)

    rows = [_row("D", [3, 0.125, 24], 40, 35.0, True), _row("A", [1, 0.5, 12], 10, 29.0, True),
            _row("B", [1, 0.25, 24], 20, 31.0, False), _row("C", [2, 0.25, 24], 30, 32.0, False)]
    assert sve.cheapest_meeting(rows, s, 30.0, tmp_path)["label"] == "C"      # B: 30.5 dB, still uncertified
    assert sve.cheapest_meeting(rows, s, 30.4, tmp_path)["label"] == "D"      # C: certified at 30.2 dB
    assert sve.cheapest_meeting(rows, s, 28.0, tmp_path)["label"] == "A"
    assert sve.cheapest_meeting(rows, s, 36.0, tmp_path) is None
    # each extension measured once, two levels past the row's, and kept with the row
    assert sorted(asked) == sorted({a for a in asked}) and {a[1] for a in asked} == {6 + sve.B.EXTRA_LEVELS}
    assert [r["label"] for r in rows if r.get("extended")] == ["B", "C"] and rows[3]["extended"]["certified"]


def test_a_budgets_cost_counts_the_reference_levels_the_rule_added(monkeypatch, tmp_path):
    """The report's cost is what the user pays: a budget's DE evaluations are the probe, its
    tries' renders AND the reference levels only the rule's extension rendered
    (meet_render's extra_de_evals); the cheapest swept setting pays the same way (a row met
    only after its extension pays that extension's levels), so a dearer render certified on
    its own can be the cheaper way to meet the budget."""
    from qjulia.validate import reference as R
    s = sve.view_scene(Scene.from_toml(EXAMPLES / "crane.toml"), 16, None)

    def fake_measure(image, hit, t, scene, setting, *, max_level=None, **kw):
        return R.Measurement(30.6, 29.6, 31.6, -0.1, 0.5, None, 1.0, 0.0, True, None,
                             levels=[{"level": k, "de_evals": 500, "step_psnr_db": 45.0} for k in range(1, max_level)],
                             reference_level=max_level - 1, setting_level=0)
    monkeypatch.setattr(R, "measure", fake_measure)

    rows = [_row("A", [1, 0.25, 24], 100, 31.0, False), _row("B", [2, 0.25, 24], 900, 30.8, True),
            _row("C", [3, 0.25, 24], 2000, 32.0, True)]
    # A is met after measuring it to level 7 (one level past its 6: 500 evaluations): 600 < B's 900
    assert sve.cheapest_meeting(rows, s, 30.0, tmp_path)["label"] == "A"
    assert rows[0]["meeting_de_evals"]["30"] == 600 and rows[0]["extended"]["extra_de_evals"] == 500
    rows[0]["de_evals"] = 450            # 950 with its extension: B's 900 on its own is cheaper
    assert sve.cheapest_meeting(rows, s, 30.0, tmp_path)["label"] == "B"
    assert rows[1]["meeting_de_evals"]["30"] == 900

    view = {"rows": rows, "steps": [{"from_level": 6, "psnr_db": 60.0}]}
    info = {"de_evals_total": 1000, "probe_de_evals": 50, "extra_de_evals": 4000, "extra_reference_levels": [7, 8],
            "reference_levels": [1, 7, 8], "reference_de_evals": 4100, "tries_capped": 1, "predicted_first": [1, 0.25, 24], "ssaa": 2, "pixel_eps": 0.25, "iterations": 24,
            "step_scale": 1.0, "tries": [{}, {}], "predicted_psnr_db": 31.0, "psnr_db": 30.9, "certified": True,
            "met": True, "best_certified": {"psnr_db": 30.9}, "probe_s": 0.0}
    monkeypatch.setattr(sve.B, "meet_render", lambda *a, **k: (None, info))
    monkeypatch.setattr(sve, "budget_targets", lambda rows, ceiling: [30.0])
    b, = sve.check_render_budgets("crane", view, s, {}, tmp_path)
    assert b["de_evals"] == 1000 + 50 + 4000 and b["cheapest_label"] == "B" and b["cheapest_de_evals"] == 900
    assert b["evals_ratio"] == pytest.approx(5050 / 900) and b["choice_evals_ratio"] == pytest.approx(5000 / 900)
    assert b["extra_de_evals"] == 4000 and b["tries_capped"] == 1
    assert b["reference_levels"] == [1, 7, 8] and b["reference_de_evals"] == 4100   # kept for the cost ratio


def test_a_budgets_cost_ratio_counts_every_reference_level_once_on_both_sides():
    """budget_cost_ratios, from the JSON alone: the budget pays the probe, its tries' renders
    and every reference level it rendered, each once (the tries' own measurements, rebuilt
    from the swept rows, and the extension's); the cheapest row pays its render and its
    certificate's levels, so a row that renders cheaper but needs finer references loses;
    the renders-only ratio beside it; an old record whose tries are not all known, or an
    uncertified row with no extension that could be cheaper, gives no cost ratio and says so."""
    from qjulia.validate.reference import level_of
    refs = [{"level": k, "de_evals": 10 ** k} for k in range(1, 8)]
    a = {**_row("A", (1, 0.5, 12), 100, 31.0, True), "reference_level": 3}     # levels 1-3
    b = {**_row("B", (1, 0.25, 12), 50, 31.0, True), "reference_level": 6}     # levels 2-6
    assert level_of(1, 0.5, 1.0, 12) == 0 and level_of(1, 0.25, 1.0, 12) == 1
    view = {"references": refs, "rows": [a, b]}
    bud = {"target_psnr_db": 30.0, "tries": 2, "first_choice": "B", "choice": "A step=1",
           "de_evals": 5 + 50 + 100 + 10 ** 7, "extra_de_evals": 10 ** 7}     # the extension rendered level 7
    got = sve.budget_cost_ratios(view, bud)
    spent = 5 + 150 + sum(10 ** k for k in range(1, 8))                        # levels 1-7, each once
    assert got["cost_ratio"] == pytest.approx(spent / (100 + 10 + 100 + 1000)) and got["cost_cheapest_label"] == "A"
    assert got["render_ratio"] == pytest.approx(155 / 50) and got["cost_missing"] is None
    # a new record names its levels' cost: taken as it is
    got = sve.budget_cost_ratios(view, {**bud, "reference_de_evals": 1234})
    assert got["cost_ratio"] == pytest.approx((155 + 1234) / 1210)
    # six tries, settings not in the record: no cost ratio, said; the renders-only ratio stays
    got = sve.budget_cost_ratios(view, {**bud, "tries": 6})
    assert got["cost_ratio"] is None and "6 tries" in got["cost_missing"] and got["render_ratio"] == pytest.approx(155 / 50)
    # an uncertified row over the target whose extension the JSON lacks, cheaper than A: undetermined
    c = {**_row("C", (1, 0.5, 12), 60, 31.0, False), "reference_level": 2}
    got = sve.budget_cost_ratios({**view, "rows": [a, b, c]}, bud)
    assert got["cost_ratio"] is None and "extension" in got["cost_missing"]
    # the same row with its extension certified over the target: it pays its levels and the extension's
    c["extended"] = {"psnr_db": 30.5, "certified": True, "extra_de_evals": 7}
    got = sve.budget_cost_ratios({**view, "rows": [a, b, c]}, bud)
    assert got["cost_ratio"] == pytest.approx(spent / (60 + 10 + 100 + 7)) and got["cost_cheapest_label"] == "C"
    assert got["render_ratio"] == pytest.approx(155 / 50)
    # no row meets it: no ratio
    got = sve.budget_cost_ratios(view, {**bud, "target_psnr_db": 40.0})
    assert got["cost_ratio"] is None and got["render_ratio"] is None


def test_a_cheapest_setting_whose_bar_reaches_under_the_target_is_flagged():
    """The cheapest row meets a budget by its figure (>= target, certified), as --target-psnr's
    rule; when its lower bound as judged (its own, or its extension's when that certified it)
    is under the target, cost_ratios lists the budget in bar_under (the report marks it ‡ and
    does not say it is shown to meet it), else in bar_clear with the cost over those; the met
    budgets whose met try's lower bound is under the target are counted (met_bar_under)."""
    refs = [{"level": k, "de_evals": 10 ** k} for k in range(1, 8)]
    a = {**_row("A", (1, 0.5, 12), 100, 31.0, True), "reference_level": 3, "psnr_low_db": 29.5}
    c = {**_row("C", (1, 0.5, 12), 60, 31.0, False), "reference_level": 2, "psnr_low_db": 30.2,
         "extended": {"psnr_db": 30.5, "psnr_low_db": 29.9, "certified": True, "extra_de_evals": 7}}
    tried = [{"psnr_db": 30.4, "psnr_low_db": 29.0}]
    b30 = {"target_psnr_db": 30.0, "tries": 1, "first_choice": "A", "choice": "A", "de_evals": 300,
           "reference_de_evals": 1110, "met": True, "tried": tried}
    b29 = {**b30, "target_psnr_db": 29.0}
    results = {"scenes": {"s": {"render_views": {"own": {"references": refs, "rows": [a, c], "budgets": [b30, b29]}}}}}
    cr = sve.cost_ratios(results)
    assert b30["cost_cheapest_label"] == "C" and b30["cost_cheapest_low_db"] == 29.9   # the extension's bound
    assert cr["bar_under"] == ["s@own 30 dB"] and cr["bar_clear"] == ["s@own 29 dB"]
    assert cr["clear_median"] == pytest.approx(b29["cost_ratio"]) == cr["clear_max"]
    assert sve.met_bar_under(results) == ["s@own 30 dB"]
    assert "‡" in sve._bar_flag(b30) and sve._bar_flag(b29) == ""


def test_every_extension_the_cost_with_references_needs_is_measured(monkeypatch, tmp_path):
    """The exhaustive search by render (cheapest_meeting) stops at the first row whose render
    costs more than a met one's render + extension: a dearer render whose own reference levels
    are cheaper (C: setting level 2, not paying level 2's 5000) was never extended, and the
    cost with references could only say "renders only" (cost_missing). judge_cost_candidates
    takes the rows by render + own levels and extends each that could be the cheapest: then
    the ratio is known, C is its cheapest (its render, levels 3-6 and its extension's level 7),
    and the search stops before a row whose lower bound is already dearer."""
    from qjulia.validate import reference as R
    s = sve.view_scene(Scene.from_toml(EXAMPLES / "crane.toml"), 16, None)
    asked = []

    def fake_measure(image, hit, t, scene, setting, *, max_level=None, **kw):
        asked.append(tuple(setting))
        return R.Measurement(30.6, 29.6, 31.6, -0.1, 0.5, None, 1.0, 0.0, True, None,
                             levels=[{"level": k, "de_evals": 500, "step_psnr_db": 45.0} for k in range(1, max_level)],
                             reference_level=max_level - 1, setting_level=2)
    monkeypatch.setattr(R, "measure", fake_measure)
    refs = [{"level": k, "de_evals": 5000 if k == 2 else 10} for k in range(1, 7)]
    rows = [_row("B", [2, 0.25, 24], 200, 30.8, True), _row("C", [3, 0.125, 24], 300, 31.0, False),
            _row("D", [4, 0.125, 24], 6000, 31.0, False)]
    view = {"references": refs, "rows": rows}
    bud = {"target_psnr_db": 30.0, "de_evals": 1000, "extra_de_evals": 0, "reference_de_evals": 2000}
    assert sve.cheapest_meeting(rows, s, 30.0, tmp_path)["label"] == "B" and not asked   # by render: B, no extension
    assert sve.budget_cost_ratios(view, bud)["cost_missing"]
    assert sve.judge_cost_candidates(view, s, 30.0, tmp_path) == 300 + 40 + 500
    assert [r["label"] for r in rows if r.get("extended")] == ["C"] and len(asked) == 1    # D's bound: 6040 > 840
    got = sve.budget_cost_ratios(view, bud)
    assert got["cost_missing"] is None and got["cost_cheapest_label"] == "C"
    assert got["cost_ratio"] == pytest.approx(3000 / 840)
    assert sve.judge_cost_candidates(view, s, 32.0, tmp_path) is None                   # no row meets it


def test_a_saved_sweep_of_another_chain_or_format_is_refused_in_one_line(tmp_path, capsys):
    """--report-only / --rebudget read OUT/speed_vs_error.json: one certified by another figure
    test (its certificate: one refinement, or none recorded, the sweeps before the two-refinement
    rule), measured on another reference chain (its recorded reference_chain, or a view's
    reference level at another ssaa) or of the old format (a row's extension without
    extra_de_evals, which the cost read as 0) is refused with one line and exit status 2, no
    traceback; the committed report is accepted."""
    import copy
    import json
    good = json.loads((ROOT / "docs" / "speed_vs_error.json").read_text())
    assert sve.saved_results_problem(good) is None
    view = next(iter(good["scenes"].values()))["render_views"]["own"]
    bad_chain = copy.deepcopy(good)
    bad_chain["reference_chain"] = [1, 2, 3, 4, 6, 8, 12, 16] + sve.reference_chain()[8:]
    old_level = copy.deepcopy(good)
    next(iter(old_level["scenes"].values()))["render_views"]["own"]["references"][1]["ssaa"] = 3   # level 2
    old_format = copy.deepcopy(good)
    rows = next(iter(old_format["scenes"].values()))["render_views"]["own"]["rows"]
    rows[0]["extended"] = {k: v for k, v in view["rows"][0].items() if k in ("psnr_db", "certified")}
    assert good["certificate"] == {"figure_tol_db": 0.25, "figure_steps": 2, "tail_min": 4.0, "bar_moves": 2}
    one_step = copy.deepcopy(good)
    one_step["certificate"]["figure_steps"] = 1
    no_rule = copy.deepcopy(good)
    del no_rule["certificate"]
    last_move_bar = copy.deepcopy(good)   # the sweeps of the two-refinement rule before the bar took both moves
    last_move_bar["certificate"] = {"figure_tol_db": 0.25, "figure_steps": 2}
    for results, words in ((bad_chain, "reference chain"), (old_level, "old chain"), (old_format, "old format"),
                           (one_step, "figure test"), (no_rule, "figure test of one refinement"),
                           (last_move_bar, "figure test")):
        (tmp_path / "speed_vs_error.json").write_text(json.dumps(results))
        with pytest.raises(SystemExit) as e:
            sve.main(["examples/classic.toml", "--out", str(tmp_path), "--report-only"])
        err = capsys.readouterr().err
        assert e.value.code == 2 and words in err and err.count("\n") == 1 and "Traceback" not in err, err
        assert not (tmp_path / "speed_vs_error.md").exists()


def test_a_subset_re_sweep_over_a_sweep_of_another_rule_is_refused(tmp_path, capsys, monkeypatch):
    """--renders-only over some of the scenes keeps the other scenes' views of the saved JSON and
    stamps the whole file with this code's rule: over a JSON of another rule (here the bar of the
    last move alone, before error_tail) that is refused with one line and exit status 2, nothing
    rendered or written; a JSON of this rule is not refused (the refusal is the stamp's)."""
    import copy
    import json
    good = json.loads((ROOT / "docs" / "speed_vs_error.json").read_text())
    old = copy.deepcopy(good)
    old["certificate"] = {"figure_tol_db": 0.25, "figure_steps": 2}
    text = json.dumps(old)
    (tmp_path / "speed_vs_error.json").write_text(text)
    calls = []

    def stop(*args, **kw):   # past the refusal: the sweep's first render
        calls.append(args)
        raise RuntimeError("rendered")
    import qjulia.march.tracer
    monkeypatch.setattr(qjulia.march.tracer, "warm_up", lambda: None)
    monkeypatch.setattr(sve, "render_view", stop)
    rc = sve.main(["examples/classic.toml", "--out", str(tmp_path), "--renders-only", "--render-size", "96"])
    err = capsys.readouterr().err
    assert rc == 2 and "keeps basilica, crane of" in err and "figure test" in err, err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert (tmp_path / "speed_vs_error.json").read_text() == text and not (tmp_path / "speed_vs_error.md").exists()
    assert not calls
    a = argparse.Namespace(out=str(tmp_path), scenes=["examples/classic.toml"], render_size=96)
    (tmp_path / "speed_vs_error.json").write_text(json.dumps(good))
    with pytest.raises(RuntimeError, match="rendered"):
        sve.rebudget(argparse.Namespace(**vars(a), repeats=1, cache=str(tmp_path), model=str(tmp_path / "m.json")),
                     sweep=True)
    assert calls
