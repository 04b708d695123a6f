"""A render's DE evaluation count is every DE evaluation it ran (issue #23): the camera rays, the
shadow rays, the ao "de" samples and the image-statistics pass, each against an independent
count: spies on the kernels' entry points, the shadow rays re-marched by the numpy twin with
its orbit function counting the points it is given."""
import dataclasses

import numpy as np
import pytest

from qjulia import Scene
from qjulia.fractal import packets
from qjulia.fractal import reference as ref
from qjulia.march import detail, framing, tracer
from qjulia.rendering import pipeline
from qjulia.validate import reference as R

from conftest import EXAMPLES


def scene(size=24, **kw):
    s = Scene.from_toml(EXAMPLES / "classic.toml")
    rs = dataclasses.replace(s.render, width=size, height=size, **kw)
    return dataclasses.replace(s, camera=dataclasses.replace(s.camera, distance=4.2), render=rs)


class Spy:
    """Counts the DE evaluations of the kernels a render calls: the traces' steps (the trace
    kernel's own per-ray count), the ao samples' points and the shadow rays' evaluations
    as the numpy twin counts them when it marches the same rays again (its orbit function's
    points, not any step counter)."""

    def __init__(self, monkeypatch):
        self.trace = self.ao = self.shadow = 0
        real_dirs, real_vis, real_sv = tracer.trace_dirs, pipeline.hit_shadow_visibility, packets.surface_values
        real_pv, real_orbit = pipeline.point_values, ref.orbit

        def trace_dirs(*a, **k):
            out = real_dirs(*a, **k)
            self.trace += int(out[2].sum())
            return out

        def orbit(pts, *a, **k):
            self.shadow += int(np.asarray(pts).reshape(-1, 3).shape[0])
            return real_orbit(pts, *a, **k)

        def hit_shadow_visibility(points, normals, at, lights, P, R, **k):
            got = real_vis(points, normals, at, lights, P, R, **k)
            monkeypatch.setattr(ref, "orbit", orbit)
            try:
                twin = real_vis(points, normals, at, lights, P, R,
                                **{**{x: v for x, v in k.items() if x != "with_steps"}, "backend": "numpy"})
            finally:
                monkeypatch.setattr(ref, "orbit", real_orbit)
            assert np.allclose(got[0] if isinstance(got, tuple) else got, twin, rtol=1e-9, atol=0)
            return got

        def surface_values(points, *a):
            self.ao += points.shape[0]
            return real_sv(points, *a)

        def point_values(points, *a, **k):
            self.ao += np.asarray(points).reshape(-1, 3).shape[0]
            return real_pv(points, *a, **k)

        for mod in (tracer, framing, detail):
            monkeypatch.setattr(mod, "trace_dirs", trace_dirs)
        monkeypatch.setattr(pipeline, "hit_shadow_visibility", hit_shadow_visibility)
        monkeypatch.setattr(packets, "surface_values", surface_values)
        monkeypatch.setattr(pipeline, "point_values", point_values)


@pytest.mark.parametrize("kw", [dict(shadows="soft", ao="de", ssaa=2), dict(shadows="hard", ao="none"),
                                dict(shadows="soft", ao="de", normals="central")],
                         ids=["soft-aode-ssaa2", "hard", "soft-aode-central"])
def test_render_counts_every_de_evaluation(kw, monkeypatch):
    s = scene(**kw)
    spy = Spy(monkeypatch)
    st = pipeline.render(s, iterations=12).stats
    assert spy.shadow > 0 and st["de_evals"] == spy.trace + spy.shadow + spy.ao
    assert st["de_evals_shadow"] == spy.shadow
    assert st["de_evals_ao"] == (spy.ao if kw["ao"] == "de" else 0)
    assert st["de_evals_primary"] + st["de_evals_stats"] - (spy.ao - st["de_evals_ao"]) == spy.trace
    assert st["de_evals"] == sum(st[k] for k in ("de_evals_primary", "de_evals_shadow", "de_evals_ao",
                                                  "de_evals_stats"))


def test_stats_pass_counted_where_the_render_takes_it(monkeypatch):
    """A stats pass on a subsample (stride > 1; central normals trace it twice) and the ao
    samples of the stats of the image's own hits are the render's evaluations too."""
    real = pipeline.stats_stride
    monkeypatch.setattr(pipeline, "stats_stride", lambda w, h, n, limit=None: real(w, h, n, limit=100))
    for kw in (dict(shadows="hard", ao="de"), dict(shadows="none", ao="de", normals="central")):
        spy = Spy(monkeypatch)
        st = pipeline.render(scene(**kw), iterations=12).stats
        assert st["de_evals_stats"] > 0
        assert st["de_evals"] == spy.trace + spy.shadow + spy.ao


def test_reference_setting_counts_its_stats_pass(monkeypatch):
    """render_setting's whole-image stats pass (windows past the renderer's ssaa, or tiles)
    is counted with the windows' renders."""
    s = scene(size=16, shadows="soft", ao="de")
    spy = Spy(monkeypatch)
    *_, ev = R.render_setting(s, (12, 0.25, 0.5, 12))        # m = 2: two-times size, ssaa 6, in bands
    assert ev == spy.trace + spy.shadow + spy.ao and spy.shadow > 0
    spy = Spy(monkeypatch)
    *_, ev = R.render_setting(s, (2, 0.25, 0.5, 12), tiles=[(0, 8, 0, 8), (8, 16, 8, 16)])
    assert ev == spy.trace + spy.shadow + spy.ao


def test_tiled_render_counts_its_tiles_and_the_stats_pass_once(tmp_path):
    """Tiles shade with the whole image's stats: their camera rays, shadow rays and ao samples
    are the whole render's; the stats pass (a trace of the stats samples, their ao samples)
    is counted once."""
    from qjulia.distributed.tiles import render_tiled
    s = scene(shadows="hard", ao="de")
    whole = pipeline.render(s, iterations=12).stats
    st = render_tiled(s, tmp_path / "t.png", tile=10, iterations=12)
    for k in ("de_evals_primary", "de_evals_shadow", "de_evals_ao"):
        assert st[k] == whole[k] > 0, k
    assert st["de_evals_stats"] == whole["de_evals_primary"] + whole["de_evals_ao"]   # stride 1: every sample
    assert st["de_evals"] == sum(st[k] for k in ("de_evals_primary", "de_evals_shadow", "de_evals_ao",
                                                  "de_evals_stats"))


def test_framing_and_detail_probes_count_their_own(monkeypatch):
    """A scene with camera.distance and iterations "auto": the probes' evaluations are in
    their records, the render's are in de_evals, and together they are every one that ran."""
    s = scene(shadows="hard", ao="de")
    s = dataclasses.replace(s, camera=dataclasses.replace(s.camera, distance="auto"),
                            julia=dataclasses.replace(s.julia, iterations="auto"))
    spy = Spy(monkeypatch)
    st = pipeline.render(s).stats
    fr, it = st["framing"]["probe_de_evals"], st["iterations_auto"]["probe_de_evals"]
    assert fr > 0 and it > 0
    assert fr + it + st["de_evals"] == spy.trace + spy.shadow + spy.ao


@pytest.mark.parametrize("normals", ["analytic", "central"])
def test_surface_orbits_are_the_surface_pass_orbits(normals, monkeypatch):
    """stats["surface_orbits"] (not march steps, not in de_evals) against the surface pass the
    numpy backend runs, counted at its entry points: one DE orbit per hit (point_values), and
    one Jacobian orbit (analytic) or 6 potentials (central) per normal."""
    s = scene(size=16, shadows="none", ao="none", normals=normals)
    st = pipeline.image_stats(s, iterations=12, backend="numpy")   # its own traces are not counted here
    seen = {"pv": 0, "n": 0}
    real_pv, real_sn = tracer.point_values, tracer.surface_normals

    def point_values(points, *a, **k):
        seen["pv"] += np.asarray(points).reshape(-1, 3).shape[0]
        return real_pv(points, *a, **k)

    def surface_normals(points, *a, method="analytic", **k):
        seen["n"] += np.asarray(points).reshape(-1, 3).shape[0] * (6 if method == "central" else 1)
        return real_sn(points, *a, method=method, **k)

    monkeypatch.setattr(tracer, "point_values", point_values)
    monkeypatch.setattr(tracer, "surface_normals", surface_normals)
    r = pipeline.render(s, iterations=12, backend="numpy", stats=st)
    hits = int(r.hits.hit.sum())
    assert hits > 0 and seen["pv"] == hits and r.stats["surface_orbits"] == seen["pv"] + seen["n"]


def test_elapsed_covers_the_stats_pass_it_counts(monkeypatch):
    """The evaluations in de_evals ran inside elapsed_s (the command's "M DE/s" divides one by
    the other): with central normals the stats pass runs before the image's trace, and its
    time (here made 0.3 s longer) is in elapsed_s as its evaluations are in de_evals."""
    import time
    real = pipeline.image_stats

    def slow(*a, **k):
        time.sleep(0.3)
        return real(*a, **k)

    monkeypatch.setattr(pipeline, "image_stats", slow)
    monkeypatch.setattr(pipeline, "stats_stride", lambda w, h, n, limit=None: 2)
    st = pipeline.render(scene(shadows="none", ao="none", normals="central"), iterations=12).stats
    assert st["de_evals_stats"] > 0 and st["elapsed_s"] >= 0.3
