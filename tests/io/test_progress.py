"""Phase-by-phase progress (qjulia.io.progress): the reporter's bookkeeping, numba's compilations
(counted from its events, said once, kept out of the phase times), the heartbeat of a long
phase, and the stage pipelines reporting their real phases over real units (every unit counted
once, phases back to back, covering the job's time)."""
import logging
import time

import numba
import numpy as np
import pytest

from qjulia import Scene, mesh, render
from qjulia.io.progress import LogReporter, Prefixed, Reporter, reporter, watch_compiles
from qjulia.scene import Julia, MeshSettings, RenderSettings


class Recording(Reporter):
    """Every start, update and end, with the phase's state then."""

    def __init__(self):
        super().__init__()
        self.events = []

    def on_start(self, ph):
        self.events.append(("start", ph.name, ph.depth, ph.done, ph.total, time.perf_counter()))

    def on_update(self, ph):
        self.events.append(("update", ph.name, ph.depth, ph.done, ph.total, time.perf_counter()))

    def on_end(self, ph):
        self.events.append(("end", ph.name, ph.depth, ph.done, ph.total, time.perf_counter()))

    def ended(self, depth=0):
        return [e for e in self.events if e[0] == "end" and e[2] == depth]


def test_starting_a_phase_ends_the_one_before():
    rep = Recording()
    a = rep.phase("a", total=3, unit="block")
    a(1)
    a.advance(2)
    rep.phase("b", unit=None)
    rep.end()
    assert [(e[0], e[1], e[3], e[4]) for e in rep.events] == [
        ("start", "a", 0, 3), ("update", "a", 1, 3), ("update", "a", 3, 3), ("end", "a", 3, 3),
        ("start", "b", 0, None), ("end", "b", 0, 0)]
    assert set(rep.times) == {"a", "b"} and all(t >= 0 for t in rep.times.values())
    assert rep.current is None


def test_a_growing_total_and_an_abandoned_phase():
    rep = Recording()
    ph = rep.phase("sample", unit="sub-block")
    ph(10, 40)
    ph(30, 90)           # the flood fill found more work
    rep.abandon()        # the job failed: no end event, nothing running
    assert [e[0] for e in rep.events] == ["start", "update", "update"] and rep.events[-1][3:5] == (30, 90)
    assert rep.current is None and rep.times == {}


def test_reporter_of_none_is_silent_and_other_types_are_refused():
    assert type(reporter(None)) is Reporter
    rep = Recording()
    assert reporter(rep) is rep
    with pytest.raises(TypeError):
        reporter(lambda done, total: None)


def test_log_reporter_writes_one_line_per_finished_phase(caplog):
    rep = LogReporter("mesh")
    with caplog.at_level(logging.INFO, logger="qjulia.progress"):
        rep.phase("sample", total=4, unit="sub-block")(4)
        rep.phase("clean", total=1, unit="face")
        rep.phase("detail", unit=None)
        rep.phase("colors", total=3, unit="vertex")
        rep.end()
    msgs = [r.getMessage() for r in caplog.records]
    assert len(msgs) == 4
    assert msgs[0].startswith("mesh: sample: 4 sub-blocks in ") and msgs[0].endswith(" s")
    assert msgs[1].startswith("mesh: clean: 1 face in ")
    assert msgs[2].startswith("mesh: detail: ") and " in " not in msgs[2]
    assert msgs[3].startswith("mesh: colors: 3 vertices in ")


def fake_compile(seconds: float, name: str = "slow_kernel") -> None:
    """A compilation as numba announces it (its "numba:compile" events, through numba's own
    event API), taking `seconds`: a slow compile step without compiling anything."""
    from numba.core import event
    with event.trigger_event("numba:compile", data={"dispatcher": None, "args": (), "return_type": None}):
        time.sleep(seconds)


def test_a_numba_compilation_is_counted_and_kept_out_of_the_phase_time():
    """A kernel that numba really compiles is counted (once, with a kernel it calls compiled
    inside it), opens no phase of its own, and its seconds go to times["compile"], not to the
    phase that called it; calling it again compiles nothing."""
    @numba.njit(cache=False)
    def inner(x):
        return x * 2.0

    @numba.njit(cache=False)
    def fresh(x):
        return inner(x) + 1.0

    rep = Recording()
    with watch_compiles(rep):
        t0 = time.perf_counter()
        ph = rep.phase("sample", total=2, unit="sub-block")
        assert fresh(1.5) == 4.0
        ph(1)
        assert fresh(2.5) == 6.0
        ph(2)
        rep.end()
        wall = time.perf_counter() - t0
    assert [e[1] for e in rep.events if e[0] == "start"] == ["sample"]      # no compile phase
    assert rep.compiled == 1 and rep.times["compile"] > 0
    assert rep.times["sample"] <= wall - rep.times["compile"] + 1e-6


def test_a_slow_compile_is_not_phase_time_and_is_said_once(caplog):
    """Three compilations, 0.3 s each, in two phases: the phases' times leave them out, the
    log says once that numba compiles (when the first starts) and once, at close, all three
    with their seconds; nothing says "compile" before."""
    rep = LogReporter("mesh")
    with caplog.at_level(logging.INFO, logger="qjulia.progress"), watch_compiles(rep):
        rep.phase("sample", total=1, unit="sub-block")
        fake_compile(0.3)
        fake_compile(0.3)
        rep.phase("clean", total=1, unit="face")
        fake_compile(0.3)
        rep.end()
        before_close = [r.getMessage() for r in caplog.records]
        rep.close()
        rep.close()                                   # once, however often it is closed
    msgs = [r.getMessage() for r in caplog.records]
    assert [m for m in before_close if "compile" in m] == [
        "mesh: compile: compiling the numba kernels (first run; they are cached for later runs) ..."]
    done = [m for m in msgs if m.startswith("mesh: compile: 3 kernels in ")]
    assert len(done) == 1 and len([m for m in msgs if "compile" in m]) == 2, msgs
    assert float(done[0].split(" in ")[1].split(" s")[0]) >= 0.9
    assert rep.times["sample"] < 0.3 and rep.times["clean"] < 0.3 and rep.times["compile"] >= 0.9
    line = next(m for m in msgs if m.startswith("mesh: sample: "))
    assert float(line.split(" in ")[1].split(" s")[0]) < 0.3


def test_the_phase_clock_leaves_compilation_out():
    """phase_clock (a job's phase_s): a lap with a 0.3 s compilation in it counts the rest;
    the compilation is phase["compile"]."""
    from qjulia.io.progress import phase_clock
    phase, lap = phase_clock(time.perf_counter())
    fake_compile(0.3)
    lap("sample")
    time.sleep(0.05)
    lap("clean")
    assert phase["sample"] < 0.1 and 0.05 <= phase["clean"] < 0.3 and phase["compile"] >= 0.3


def test_no_compile_no_compile_line(caplog):
    """A job in which numba compiles nothing (its cache was warm) says nothing of compiling."""
    rep = LogReporter("render")
    with caplog.at_level(logging.INFO, logger="qjulia.progress"), watch_compiles(rep):
        rep.phase("trace", total=1, unit="ray")(1)
        rep.close()
    msgs = [r.getMessage() for r in caplog.records]
    assert len(msgs) == 1 and not any("compile" in m or "first run" in m for m in msgs)


def test_a_long_phase_gets_a_heartbeat_line(caplog, monkeypatch):
    """A phase that runs longer than heartbeat_s without a line gets one saying how far it is
    (from a helper thread: the phase need not report anything); a short job gets none."""
    monkeypatch.setattr(LogReporter, "heartbeat_s", 0.1)
    rep = LogReporter("mesh")
    with caplog.at_level(logging.INFO, logger="qjulia.progress"):
        ph = rep.phase("brick", total=8, unit="brick")
        ph(3)
        time.sleep(0.5)
        rep.phase("stitch", total=1, unit="brick")
        rep.close()
    msgs = [r.getMessage() for r in caplog.records]
    beats = [m for m in msgs if m.startswith("mesh: brick: 3/8 bricks (38%) so far, ")]
    assert beats and msgs.index(beats[0]) < msgs.index(next(m for m in msgs if m.startswith("mesh: brick: 8 bricks")))


def test_a_prefixed_reporter_names_the_sub_jobs_phases():
    rep = Recording()
    sub = Prefixed(rep, "reference")
    assert reporter(sub) is sub
    sub.phase("trace", total=2, unit="ray")(2)
    sub.phase("shade", total=2, unit="sample")
    sub.end()
    assert [e[1] for e in rep.ended()] == ["reference trace", "reference shade"]


SCENE = Scene(julia=Julia(c=(-0.2, 0.8, 0, 0), iterations=8), mesh=MeshSettings(resolution=64),
              render=RenderSettings(width=48, height=32, ssaa=2))


def test_mesh_reports_each_real_phase_over_its_units():
    mesh(SCENE, target_faces=2000)                   # warm: compile times are not at issue here
    rep = Recording()
    t0 = time.perf_counter()
    res = mesh(SCENE, target_faces=2000, progress=rep)
    wall = time.perf_counter() - t0
    ends = {e[1]: e for e in rep.ended()}
    assert [e[1] for e in rep.ended()] == ["sample", "extract", "clean", "simplify", "check", "report"]
    st = res.stats
    # the units are the real ones: the sampler's sub-blocks (its last report has them all),
    # every block meshed, the faces cleaned, simplified and checked
    sample_updates = [e for e in rep.events if e[1] == "sample" and e[0] == "update"]
    assert sample_updates and sample_updates[-1][3] == sample_updates[-1][4] == ends["sample"][4]
    assert ends["extract"][4] == st["active_blocks"]
    assert ends["check"][4] == st["faces"]
    assert ends["report"][4] == st["vertices"]
    assert ends["simplify"][4] == st["faces_raw"]
    # phases are back to back and cover the job: no long stretch after the last bar is full
    starts = [e for e in rep.events if e[0] == "start" and e[2] == 0]
    for prev_end, nxt in zip(rep.ended(), starts[1:]):
        assert prev_end[5] <= nxt[5]
    assert sum(rep.times.values()) >= 0.6 * wall


def test_render_reports_trace_over_every_ray_then_shade():
    render(SCENE)
    rep = Recording()
    res = render(SCENE, progress=rep)
    names = [e[1] for e in rep.ended()]
    assert names == ["frame", "trace", "shade"]      # distance "auto": the framing probe first
    trace = [e for e in rep.events if e[1] == "trace"]
    assert trace[0][4] == res.stats["rays"] == 48 * 32 * 4
    assert [e[3] for e in trace if e[0] == "update"][-1] == res.stats["rays"]
    shade = next(e for e in rep.ended() if e[1] == "shade")
    assert shade[4] == res.stats["rays"]


def test_save_reports_a_write_phase_over_the_files(tmp_path):
    res = mesh(Scene(julia=Julia(c=(-0.2, 0.8, 0, 0), iterations=8), mesh=MeshSettings(resolution=24)),
               simplify=False)
    rep = Recording()
    res.save(tmp_path / "m.stl", json=tmp_path / "s.json", progress=rep)
    assert [(e[1], e[3], e[4]) for e in rep.ended()] == [("write", 3, 3)]
    assert np.isfinite(rep.times["write"])


def test_log_reporter_announces_a_compile_before_it_runs(caplog):
    """A first-run compile takes tens of seconds: the log says so when it starts, not only
    when it ends."""
    rep = LogReporter("render")
    with caplog.at_level(logging.INFO, logger="qjulia.progress"):
        rep.compile_started("trace_rays")
        started = [r.getMessage() for r in caplog.records]
        rep.compile_finished(0.5)
        rep.close()
    assert started and "compiling the numba kernels" in started[0]
    assert caplog.records[-1].getMessage().startswith("render: compile: 1 kernel in 0.50 s (first run")
