"""References with a convergence certificate (qjulia.validate.reference).

The oracle: an independent reference two ladder levels finer than the one the measurement
stopped at, rendered with the numpy twins (backend "numpy", not the numba kernels) at
that level's settings directly (no proxy, no cache, no size trick), and the PSNR worked out
here by hand; on scenes none of the examples is (a random connected c, a slice w != 0, a
non-square image). The measured figure must agree with it within 1 dB.
"""
import dataclasses
import math
import re

import numpy as np
import pytest

from qjulia import Scene, render
from qjulia.scene import MAX_SSAA
from qjulia.fractal.classify import random_c
from qjulia.march.framing import frame_scene
from qjulia.validate import reference as R
from qjulia.validate.accuracy import display8, per_pixel_hits


def scene_of(c, slice_w, w, h):
    s = Scene()
    s = dataclasses.replace(s, julia=dataclasses.replace(s.julia, c=tuple(c), slice=slice_w),
                            render=dataclasses.replace(s.render, width=w, height=h, ssaa=1))
    return frame_scene(s)[0]


CASES = {"random-c": (random_c(7), 0.0, 20, 14), "slice": ((-0.2, 0.8, 0.0, 0.0), 0.3, 18, 18),
         "non-square": (random_c(11), -0.15, 24, 10)}


def oracle_psnr(image8, scene, k, backend="scalar"):
    """PSNR of image8 against an independent render of ladder level k (the scalar kernels,
    not the packet kernels the references use; in one piece, no cache). A level past
    RENDER_MAX_SSAA (8) is the image at m times the size with ssaa n / m (the same sample grid),
    shaded with the stats of the image at its own size at the same per-sample threshold
    (ssaa 8, pixel_eps * 8 / n), its linear colour averaged over each m x m block."""
    from qjulia.rendering.pipeline import image_stats
    L = R.ladder_level(k)
    n = L["ssaa"]
    m = 1
    while n % m or n // m > 8:
        m += 1
    rs = dataclasses.replace(scene.render, pixel_eps=L["pixel_eps"], step_scale=L["step_scale"], epsilon="pixel",
                             max_steps=40000)
    big = dataclasses.replace(scene, render=dataclasses.replace(rs, ssaa=n // m, width=rs.width * m,
                                                                height=rs.height * m))
    own = dataclasses.replace(scene, render=dataclasses.replace(rs, ssaa=min(n, 8), pixel_eps=L["pixel_eps"] * min(n, 8) / n))
    st = image_stats(own, iterations=L["iterations"], backend=backend)
    img = render(big, iterations=L["iterations"], backend=backend, window=(0, big.render.height, 0, big.render.width),
                 stats=st).image[..., :3]
    lin = (img ** rs.gamma).reshape(rs.height, m, rs.width, m, 3).mean(axis=(1, 3))
    ref8 = display8(lin ** (1 / rs.gamma)).astype(np.float64)
    mse = float(np.mean((image8.astype(np.float64) - ref8) ** 2))
    return 10 * math.log10(255.0 ** 2 / mse)


@pytest.mark.parametrize("name", sorted(CASES))
def test_measured_psnr_agrees_with_an_independent_reference_two_levels_finer(name):
    c, w0, w, h = CASES[name]
    s = scene_of(c, w0, w, h)
    r = render(s)                                     # the plain default: ssaa 1, pixel_eps 0.5, 12 iterations
    hit, t = per_pixel_hits(r.hits.hit, r.hits.t, 1)
    m = R.measure(r.image[..., :3], hit, t, s, (1, 0.5, 1.0, 12), max_level=7)
    assert m.certified or m.reference_level == 7, m.levels     # said so when the ladder ran out
    assert m.setting_level == 0 and m.reference_level >= 3        # three levels, the last two beyond
    lv = [x["level"] for x in m.levels]
    assert lv == list(range(1, m.reference_level + 1))
    assert all("step_psnr_db" in x for x in m.levels[1:])
    got = oracle_psnr(display8(r.image[..., :3]), s, m.reference_level + 2)
    assert abs(m.psnr_db - got) <= 1.0, (name, m.psnr_db, got, m.levels)
    assert m.psnr_low_db <= m.psnr_db <= m.psnr_high_db
    assert m.psnr_low_db - 0.5 <= got <= m.psnr_high_db + 0.5, (m.psnr_low_db, got, m.psnr_high_db)


def test_ladder_refines_every_setting_and_level_of_places_settings():
    Ls = [R.ladder_level(k) for k in range(12)]
    for a, b in zip(Ls, Ls[1:]):
        assert b["ssaa"] >= a["ssaa"] and b["pixel_eps"] / b["ssaa"] < a["pixel_eps"] / a["ssaa"]
        assert b["step_scale"] <= a["step_scale"] and b["iterations"] >= a["iterations"]
    from fractions import Fraction
    for a, b in zip(Ls, Ls[1:]):   # successive references share no sample: their step sees their sampling
        grid = [{Fraction(2 * i + 1, 2 * L["ssaa"]) for i in range(L["ssaa"])} for L in (a, b)]
        assert not grid[0] & grid[1], (a, b)
    assert R.level_of(1, 0.5, 1.0, 12) == 0
    for k in range(8):
        L = R.ladder_level(k)
        assert R.level_of(L["ssaa"], L["pixel_eps"], L["step_scale"], L["iterations"]) == k
    # the hit threshold is compared per sample: ssaa 4 at pixel_eps 0.5 is 1/8 of a pixel (level 2)
    assert R.level_of(4, 0.5, 1.0, 12) == 3 and R.level_of(1, 0.125 / 3, 1.0, 12) == 2


def test_a_level_past_ssaa_8_renders_the_same_samples_at_a_larger_size(monkeypatch):
    """An explicit ssaa-8 setting (the old chain's level 5: 1/64 px, step 0.25, 96 iterations;
    rendered directly at RENDER_MAX_SSAA 8) rendered as 2x the size at ssaa 4 equals the
    direct render (but for the image statistics, taken from the ssaa 4 grid's samples: far
    under an 8-bit step). The chain's levels are no test of this: past its level 4 they are
    ssaa 10, 15, ..., and it follows RENDER_MAX_SSAA."""
    s = scene_of(random_c(3), 0.1, 14, 10)
    setting = (8, 1 / 64, 0.25, 96)
    assert R._split_ssaa(8) == (1, 8)
    direct = R.render_setting(s, setting)
    monkeypatch.setattr(R, "RENDER_MAX_SSAA", 4)
    assert R._split_ssaa(8) == (2, 4)
    big = R.render_setting(s, setting)
    assert np.abs(big[0] - direct[0]).max() < 0.2 / 255, np.abs(big[0] - direct[0]).max() * 255
    assert (big[1] == direct[1]).all() and np.allclose(big[2][direct[1]], direct[2][direct[1]], rtol=1e-12)


def test_proxy_tiles_equal_the_whole_reference_there_and_nest(tmp_path):
    s = scene_of(random_c(5), 0.0, 100, 60)
    budget = 14 * 16 * 16 * 16
    tiles = R.choose_tiles(100, 60, 16, budget=budget, tile=16)
    finer = R.choose_tiles(100, 60, 36, budget=budget, tile=16)
    assert len(tiles) == 14 and len(finer) == R.PROXY_MIN_TILES and tiles[:len(finer)] == finer
    assert R.choose_tiles(100, 60, 16, budget=100 * 60 * 16) is None
    whole = R.reference_level(s, 3)
    part = R.reference_level(s, 3, tiles=tiles, cache_dir=tmp_path)
    assert part.mask.sum() == sum((r1 - r0) * (c1 - c0) for r0, r1, c0, c1 in tiles) < 100 * 60
    assert np.abs(part.image[part.mask] - whole.image[part.mask]).max() < 1e-12
    again = R.reference_level(s, 3, tiles=tiles, cache_dir=tmp_path)       # from the cache
    assert len(list(tmp_path.glob("ref-*.npz"))) == 1 and again.seconds == part.seconds
    assert np.abs(again.image[part.mask] - part.image[part.mask]).max() < 1e-6
    other = dataclasses.replace(s, julia=dataclasses.replace(s.julia, slice=0.05))
    R.reference_level(other, 3, tiles=tiles, cache_dir=tmp_path)
    assert len(list(tmp_path.glob("ref-*.npz"))) == 2


def test_cli_measure_error_agrees_with_the_oracle(tmp_path):
    """What `qjulia render --measure-error` prints and records, on a scene file none of the
    examples is (a random c on a slice, non-square), against the oracle two levels finer
    than the reference it stopped at."""
    import json
    import subprocess
    import sys
    from PIL import Image
    c, w0 = random_c(13), 0.2
    (tmp_path / "s.toml").write_text(f"[julia]\nc = [{', '.join(repr(x) for x in c)}]\nslice = {w0}\n"
                                     "[render]\nwidth = 22\nheight = 16\n")
    p = subprocess.run([sys.executable, "-m", "qjulia", "render", str(tmp_path / "s.toml"), "-o", str(tmp_path / "a.png"),
                        "--measure-error", "--json", str(tmp_path / "a.json"), "--reference-cache", "none", "-q"],
                       capture_output=True, text=True, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    m = json.loads((tmp_path / "a.json").read_text())["measured_error"]
    assert f"PSNR {m['psnr_db']:.2f} dB" in p.stdout
    assert ("NOT shown converged" in p.stdout) == (not m["certified"])
    from qjulia.validate.budget import figure_moves
    assert f"moved {figure_moves(m['delta_prev_db'], m['delta_db'])}" in p.stdout, p.stdout   # both moves
    got = [float(x) for x in re.search(r"moved ([0-9.]+) then ([0-9.]+) dB at the last 2 reference", p.stdout).groups()]
    assert got == pytest.approx([abs(m["delta_prev_db"]), abs(m["delta_db"])], abs=0.006)
    s = scene_of(c, w0, 22, 16)
    png = np.asarray(Image.open(tmp_path / "a.png"))[..., :3]
    assert np.array_equal(png, display8(render(s).image[..., :3]))      # the scene the oracle renders is the CLI's
    got = oracle_psnr(png, s, m["reference_level"] + 2)
    assert abs(m["psnr_db"] - got) <= 1.0, (m["psnr_db"], got, m["levels"])


def test_the_measured_line_names_both_moves_of_the_figure():
    """--measure-error's line (cli.render._say_measured) names the figure's moves at the last
    two levels, the one before first, certified or not, with the decimals that keep a move's
    order against FIGURE_TOL_DB (0.2499 is not printed 0.25); one known move is said as one."""
    from qjulia.cli.render import _say_measured
    lv = {"ssaa": 8, "pixel_eps": 1 / 64, "step_scale": 0.5, "iterations": 24, "step_psnr_db": 60.0}
    m = {"levels": [lv], "reference_level": 7, "proxy": None, "ssim": None, "psnr_db": 30.0, "psnr_low_db": 29.0,
         "psnr_high_db": 31.0, "iou": 1.0, "depth_mean_px": 0.1, "why_not": None, "delta_prev_db": -0.2499,
         "delta_db": 0.0312}
    line = _say_measured(m)
    assert "shown converged" in line and "figure moved 0.2499 then 0.03 dB at the last 2 reference levels" in line, line
    line = _say_measured({**m, "why_not": "figure", "delta_prev_db": 0.41, "delta_db": -0.0312})
    assert "NOT shown converged: the figure still moved 0.41 then 0.03 dB at the last 2 reference levels" in line, line
    line = _say_measured({**m, "delta_prev_db": math.nan})
    assert "figure moved 0.03 dB at the last reference level" in line and "then" not in line, line


def _grid(n):
    from fractions import Fraction
    return {Fraction(2 * i + 1, 2 * n) for i in range(n)}    # a pixel's sample offsets (k + 0.5) / n


def _shared(n, r):
    """The fraction of an n x n grid's sample positions that are an r x r grid's (by enumeration)."""
    return (len(_grid(n) & _grid(r)) / n) ** 2


def test_one_reference_chain_shares_little_with_the_candidates_and_nothing_with_the_level_below():
    """The view's one chain (every render is measured against it), up to level 40: at least
    the ladder's supersampling, rising level by level, no common sample position with the
    level below, under SHARE_MAX (a ninth) of its samples shared with every candidate grid
    (ssaa 1-4) that can be measured against it, renderable at ceil(n / 8) + 1 times the size.
    The plain ladder shares a ninth: 3 against 1 (level 2), 6 against 2 (4), 12 against 4 (6)."""
    assert _shared(3, 1) == _shared(6, 2) == _shared(12, 4) == pytest.approx(1 / 9)  # what the ladder alone gives
    for n in range(1, 41):
        for r in range(1, 17):
            assert R.shared_fraction(n, r) == pytest.approx(_shared(n, r), abs=1e-15), (n, r)
    prev = None
    for k in range(41):
        n = R.reference_ssaa(k)
        assert n >= R.ladder_level(k)["ssaa"], (k, n)
        m, per = R._split_ssaa(n)    # rendered at m times the size: at most ceil(n / 8) + 1
        assert m * per == n and m <= -(-n // R.RENDER_MAX_SSAA) + 1, (k, n, m)
        if prev is not None:
            assert n > prev and not _grid(n) & _grid(prev), (k, prev, n)
            for r in R.CANDIDATE_GRIDS:
                if r <= R.ladder_level(k - 1)["ssaa"]:
                    assert _shared(n, r) < 1 / 9, (k, n, r)
        prev = n
    assert [R.reference_ssaa(k) for k in range(14)] == [1, 2, 4, 5, 8, 10, 15, 16, 18, 20, 21, 24, 25, 28]


def test_the_chain_follows_its_rules_after_the_first_call(monkeypatch):
    """reference_ssaa's memo is keyed on the rules (CANDIDATE_GRIDS, SHARE_MAX, LADDER_SSAA,
    RENDER_MAX_SSAA): changed after a first call, the chain follows them; set back, it is the
    default chain again (a memo filled once froze the first values)."""
    default = [R.reference_ssaa(k) for k in range(14)]
    monkeypatch.setattr(R, "CANDIDATE_GRIDS", ())            # no candidate rule: only the level below
    free = [R.reference_ssaa(k) for k in range(14)]
    assert free != default and free[2] == 3                  # 3 shares no sample with 2
    monkeypatch.setattr(R, "CANDIDATE_GRIDS", (1, 2, 3, 4))
    monkeypatch.setattr(R, "LADDER_SSAA", (1, 2, 3, 4, 6, 8, 12, 16, 32))
    assert R.reference_ssaa(8) >= 32
    monkeypatch.setattr(R, "LADDER_SSAA", (1, 2, 3, 4, 6, 8, 12, 16))
    monkeypatch.setattr(R, "SHARE_MAX", 0.3)                 # a ninth allowed: 3 against 1 at level 2
    assert R.reference_ssaa(2) == 3
    monkeypatch.setattr(R, "SHARE_MAX", 1 / 9)
    monkeypatch.setattr(R, "RENDER_MAX_SSAA", 4)             # every level renderable under a cap of 4 (the
    assert all(R._split_ssaa(R.reference_ssaa(k))[0] <= -(-R.reference_ssaa(k) // 4) + 1 for k in range(14))  # default's 5 is not)
    monkeypatch.setattr(R, "RENDER_MAX_SSAA", 8)
    assert [R.reference_ssaa(k) for k in range(14)] == default


def test_a_wide_image_renders_every_reference_level_it_is_measured_against():
    """An image 2,600 pixels wide at ssaa 4 (and 1..16): every level measure() may ask for, up
    to level 12, has a level scene (its size times the split factor under MAX_IMAGE_SIDE).
    A chain that took the prime 13 at level 6 rendered it at 13 times the width with ssaa 1
    (33,800 pixels: SceneError) and failed every such measurement at its third level."""
    s = scene_of((-0.2, 0.8, 0.0, 0.0), 0.0, 2600, 1600)
    for k in range(1, 13):
        ls, m = R._level_scene(s, k)
        assert ls.render.width == 2600 * m and ls.render.ssaa * m == R.reference_ssaa(k), k


def test_every_render_is_measured_against_the_same_references(monkeypatch):
    """The references measure() renders are a property of the scene, view, size and level, not
    of the render's ssaa: the same image, given as rendered at ssaa 3 or at 4 (the same level,
    the same per-sample threshold), gets the same references, figures and certificate. With a
    chain per render ssaa (ssaa 3's level 6 at 12, ssaa 4's at 14), one certified where the
    other did not: classic at 96x96, ssaa 3 at 1/32 px certified, the finer ssaa 4 not. The
    references are faked: each level's image is the render's plus noise seeded by its ssaa,
    falling by level, so that the figure and its certificate follow the grids asked for."""
    asked = []

    def fake(scene, setting, *, tiles=None, backend="numba", progress=None):
        n = int(setting[0])
        asked.append(n)
        H, W = scene.render.height, scene.render.width
        k = next(k for k in range(40) if R.ladder_level(k)["pixel_eps"] == setting[1])
        noise = np.random.default_rng(n).normal(0.0, 1.0, (H, W, 3)) * 0.06 * 0.55 ** k
        return np.clip(base + noise, 0, 1), np.zeros((H, W), bool), np.full((H, W), np.inf), np.ones((H, W), bool), 0

    monkeypatch.setattr(R, "render_setting", fake)
    s = scene_of((-0.2, 0.8, 0.0, 0.0), 0.0, 8, 6)
    base = np.random.default_rng(9).uniform(0.2, 0.8, (6, 8, 3))
    img = np.clip(base + np.random.default_rng(1).normal(0.0, 0.02, (6, 8, 3)), 0, 1)
    got = {}
    for n in (3, 4, 1, 2, 16):
        asked.clear()
        setting = (n, 0.5 / 2 ** 5 * n / 4, 0.25, 48)   # one per-sample threshold
        m = R.measure(img, np.zeros((6, 8), bool), np.full((6, 8), np.inf), s, setting)
        assert [row["ssaa"] for row in m.levels] == asked == [R.reference_ssaa(row["level"]) for row in m.levels]
        got[n] = m
    a, b = got[3], got[4]
    assert a.setting_level == b.setting_level
    assert (a.psnr_db, a.certified, a.reference_level) == (b.psnr_db, b.certified, b.reference_level)
    assert [row["ssaa"] for row in a.levels] == [row["ssaa"] for row in b.levels]


def test_figure_settled_wants_every_one_of_the_last_two_moves_within_the_tolerance():
    """The figure test (reference.figure_settled): each of the last FIGURE_STEPS (2) moves at
    most FIGURE_TOL_DB; classic@own at 96x96, ssaa 3 at 1/32 px (levels 5-8: 34.72, 34.31,
    33.97, 33.74 dB, the last move a dip to 0.23) is not settled, nor the level after (0.27);
    a move exactly at the tolerance passes; NaN and too few figures do not."""
    tol = R.FIGURE_TOL_DB
    assert R.FIGURE_STEPS == 2
    assert not R.figure_settled([34.72, 34.31, 33.97, 33.74])        # 0.34 then a dip to 0.23
    assert not R.figure_settled([34.31, 33.97, 33.74, 33.47])        # 0.23 then 0.27
    assert R.figure_settled([34.72, 34.31, 34.10, 33.95])            # 0.21 then 0.15
    assert R.figure_settled([30.0, 30.0 + tol, 30.0])                # at the tolerance, both ways
    assert not R.figure_settled([30.0, 30.0 + tol + 1e-6, 30.0])
    assert not R.figure_settled([30.0, 30.1]) and not R.figure_settled([])   # one move: not enough
    assert not R.figure_settled([30.0, math.nan, 30.0]) and not R.figure_settled([30.0, 30.1, math.nan])
    assert R.figure_settled([99.0, 30.0, 30.1, 30.2])                # only the last two moves count


DIP = {"dip": [34.0, 33.7, 33.4, 33.2, 32.9, 32.6],     # moves 0.3, 0.3, 0.2 (the dip), 0.3, 0.3
       "steady": [34.0, 33.8, 33.65, 33.6, 33.58, 33.57],   # 0.2, 0.15: settled at level 3
       "two small": [34.0, 33.7, 33.5, 33.3, 33.2, 33.15]}   # 0.3, 0.2, 0.2: settled at level 4


@pytest.mark.parametrize("case, certified_at, main_certified_at", [("dip", None, 4), ("steady", 3, 3),
                                                                   ("two small", 4, 3)])
def test_a_single_dip_of_the_figure_does_not_certify_it(monkeypatch, case, certified_at, main_certified_at):
    """measure() with faked references whose figure against a render follows a prescribed
    sequence over levels 1-6 (the render at level 0), their own steps tiny (so that only the
    figure test decides): a figure that falls 0.3 dB a level with one move of 0.2 between is
    not certified (the one-refinement rule of main 7830a3e certified it at level 4, at the
    dip); a steady one is certified where that rule certified it; two small moves in a row
    certify, one level after the first (the references: :func:`_faked_figures`)."""
    seq = DIP[case]
    measure = _faked_figures(monkeypatch, seq)
    m = measure()
    got = [row["measured_psnr_db"] for row in m.levels]
    assert m.certified == (certified_at is not None)
    assert m.reference_level == (6 if certified_at is None else certified_at)
    assert m.why_not == (None if certified_at else "figure")
    assert m.delta_db == pytest.approx(got[-1] - got[-2]) and m.delta_prev_db == pytest.approx(got[-2] - got[-3])
    # the rule of one refinement (main's) stops at the first level >= 3 whose last move is within the tolerance
    one = next(k for k in range(3, 7) if abs(seq[k - 1] - seq[k - 2]) <= R.FIGURE_TOL_DB)
    assert one == main_certified_at
    monkeypatch.setattr(R, "FIGURE_STEPS", 1)
    m1 = measure()
    assert m1.certified and m1.reference_level == main_certified_at


def test_a_last_move_that_dips_does_not_shrink_the_error_bar(monkeypatch):
    """The faked references of the single-dip test, the figure moving 0.3, 0.2 then 0.02 dB:
    certified at level 4 (0.2 and 0.02 within the tolerance), and its error bar is at least
    TAIL_MIN x 0.2 dB each side (the larger of the moves the certificate checked), not TAIL_MIN
    x 0.02 (the bar of the last move alone, 0.08 dB: crane@orbit60 ssaa 1 at 1/4 px read 22.157,
    bounds 22.064-22.250, and 21.830 six levels finer). A steady fall's bar is the same as from
    the last move alone where that is the larger; error_tail's edges."""
    seq = [34.0, 33.7, 33.5, 33.48, 33.47, 33.46]
    m = _faked_figures(monkeypatch, seq)()
    assert m.certified and m.reference_level == 4
    assert m.delta_db == pytest.approx(-0.02, abs=0.005) and m.delta_prev_db == pytest.approx(-0.2, abs=0.005)
    big = abs(m.delta_prev_db)
    assert m.psnr_db - m.psnr_low_db >= R.TAIL_MIN * big - 1e-9
    assert m.psnr_high_db - m.psnr_db >= R.TAIL_MIN * big - 1e-9
    assert m.psnr_db - m.psnr_low_db == pytest.approx(R.TAIL_MIN * big, rel=1e-6)   # no sampling: the tail alone
    tail, q = R.error_tail([33.7, 33.5, 33.48])
    assert tail == pytest.approx(R.TAIL_MIN * 0.2) and q == pytest.approx(0.1)
    tail, q = R.error_tail([33.8, 33.6, 33.42])          # 0.2 then 0.18: q 0.9 (the cap), the geometric tail
    assert q == pytest.approx(0.9) and tail == pytest.approx(0.2 * 9.0)
    assert R.error_tail([30.0, 31.0, 30.9, 30.88])[0] == pytest.approx(R.TAIL_MIN * 0.1)   # the last two moves only
    assert math.isnan(R.error_tail([30.0, math.nan, 30.0])[0])


def _faked_figures(monkeypatch, seq, D=6, H=40, W=40):
    """A function measuring a flat render (at level 0) against faked references (reference.
    render_setting replaced) whose figure against it follows seq over levels 1, 2, ..., their
    own steps tiny (so that only the figure test decides). Each reference: every pixel D or
    D - 1 units off the render (8-bit), unrounded 0.01 units either side of the rounding point,
    so that the share of D pixels sets the figure and successive references are 0.02 units
    apart. The measurement's figures are checked to be seq's."""
    def fake(scene, setting, *, tiles=None, backend="numba", progress=None):
        k = round(math.log2(0.5 / setting[1]))
        mse = 255.0 ** 2 / 10 ** (seq[k - 1] / 10)
        far = round(H * W * (mse - (D - 1) ** 2) / (D ** 2 - (D - 1) ** 2))
        assert 0 <= far <= H * W
        v = np.full(H * W, 128 + D - 0.5 - 0.01)
        v[:far] = 128 + D - 0.5 + 0.01
        img = np.repeat((v / 255.0).reshape(H, W, 1), 3, axis=2)
        return img, np.zeros((H, W), bool), np.full((H, W), np.inf), np.ones((H, W), bool), 0

    monkeypatch.setattr(R, "render_setting", fake)
    s = scene_of((-0.2, 0.8, 0.0, 0.0), 0.0, W, H)
    img = np.full((H, W, 3), 128, np.uint8)

    def run():
        m = R.measure(img, np.zeros((H, W), bool), np.full((H, W), np.inf), s, (1, 0.5, 1.0, 12))
        got = [row["measured_psnr_db"] for row in m.levels]
        assert m.setting_level == 0 and np.allclose(got, seq[:len(got)], atol=0.005)   # the figures asked for
        assert all(row["step_psnr_db"] > 70 for row in m.levels[1:])                   # the steps pass
        return m
    return run
