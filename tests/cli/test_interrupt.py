"""Ctrl-C during ``qjulia mesh`` over an existing mesh and sidecar (issue 24, item 1): exit 130,
the user's files byte for byte as they were, no temporary file left, whenever the SIGINT comes
before the outputs are committed.

The race the issue found: a SIGINT that arrives while a numba kernel runs is handled when the
kernel boxes its results, inside numba's callback ``numba.core.serialize._numba_unpickle``;
Python's handler raises KeyboardInterrupt there, numba ignores the failed call, and the
exception is erased by the next callback (on a kernel's first call in a process its lookup
misses, raises KeyError and catches it) or becomes a SystemError or a NULL in the result
tuple (a segfault). The run then goes on and replaces the files (exit 0).

``test_sigint_inside_a_kernel_at_every_stage`` makes that moment exact: a stage of the real job
first calls a kernel that raises SIGINT from compiled code (libc ``raise``) and returns a
tuple of arrays on its first call. Before the fix every one of these runs lost the signal;
``test_real_sigints_at_the_race_moment_and_at_random_times`` sends real SIGINTs from outside,
when the sample phase's line appears and at random moments of a small job.

Like the other signal tests, the child restores SIGINT to the default (a CI started in the
background ignores it) and imports qjulia from ``QJ_UNDER_TEST`` when it is set.
"""
import hashlib
import os
import random
import signal
import subprocess
import sys
import textwrap
import threading
import time

import pytest

from conftest import ROOT

SCENE = "[julia]\nc = [-0.2, 0.8, 0.0, 0.0]\niterations = 8\n"
JOB = ("--resolution", "48")          # sparse sampling, simplification, every phase of the job

CHILD = textwrap.dedent('''
    import ctypes, importlib, os, signal, sys, time
    sys.path.insert(0, sys.argv[1])
    where, argv = sys.argv[2], sys.argv[3:]
    if where != "none":
        import numba
        import numpy as np
        c_raise = getattr(ctypes.CDLL(None), "raise")
        c_raise.argtypes, c_raise.restype = [ctypes.c_int], ctypes.c_int

        @numba.njit(cache=False)
        def sigint_in_kernel(n):
            a = np.arange(n * 1.0)
            c_raise(2)                           # SIGINT while compiled code runs ...
            return a, a.astype(np.int64), a > 0  # ... then numba boxes three arrays

        mode, target = where.split(":")
        mod_name, name = target.rsplit(".", 1)
        mod = importlib.import_module(mod_name)
        real = getattr(mod, name)

        def tick():
            """A Python call: the SIGINT raised just before is handled at its start."""

        def hooked(*a, **k):
            if not hooked.fired:
                hooked.fired = True
                if mode != "llvm":
                    os.write(1, b"firing\\n")
                if mode == "llvm":               # in LLVM's object-cache callback, as a kernel loads
                    from numba.core.registry import cpu_target
                    ee = cpu_target.target_context.codegen()._engine._ee
                    get = ee._object_cache_getbuffer

                    def getbuffer(module):       # the cached kernel's machine code, to LLVM
                        buf = get(module)
                        if buf is not None and not getbuffer.fired:
                            getbuffer.fired = True
                            os.write(1, b"firing\\n")
                            c_raise(2)
                            tick()
                        return buf
                    getbuffer.fired = False
                    ee._object_cache_getbuffer = getbuffer
                elif mode == "kernel":           # its first call: numba's lookups miss
                    x, i, b = sigint_in_kernel(4)
                    assert i.tolist() == [0, 1, 2, 3] and b.tolist() == [False, True, True, True]
                else:                            # a library that swallows KeyboardInterrupt
                    try:
                        os.kill(os.getpid(), signal.SIGINT)
                        time.sleep(1.0)
                    except KeyboardInterrupt:
                        pass
            return real(*a, **k)
        hooked.fired = False
        setattr(mod, name, hooked)
    from qjulia.cli import main
    import qjulia.io.files
    os.write(1, b"ready\\n")                  # imported: main's first lines install its handler
    sys.exit(main(argv))
''')

#: where the SIGINT meets the job: "kernel:F" calls, first thing in F, a kernel that receives it
#: in compiled code (stages of the job in its order, from sampling to the commit's lock);
#: "swallow:F" sends it in F and swallows the KeyboardInterrupt (the commit must still stop);
#: "llvm:F" raises it inside LLVM's object-cache callback (a ctypes callback, which drops an
#: exception) the first time F's cached kernels hand LLVM their machine code (a KeyboardInterrupt
#: raised there lost the code: LLVM compiled an empty module and numba segfaulted)
STAGES = ["kernel:qjulia.meshing.stages.sample.sample_sparse", "kernel:qjulia.meshing.repair.clean",
          "kernel:qjulia.meshing.repair.simplify_to_error", "kernel:qjulia.meshing.stages.report.print_reports",
          "kernel:qjulia.meshing.export.stl_records", "kernel:qjulia.io.files._lock",
          "swallow:qjulia.meshing.stages.extract.march_blocks", "swallow:qjulia.io.files._lock",
          "llvm:qjulia.meshing.repair.simplify_to_error"]


def start(where, out, scene):
    return subprocess.Popen([sys.executable, "-c", CHILD, os.environ.get("QJ_UNDER_TEST", str(ROOT)), where,
                             "mesh", str(scene), "-o", str(out), *JOB],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=str(ROOT),
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def snapshot(d):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(d.iterdir())}


def run_job(scene, out):
    """Run the job (no hook) to the end; the seconds from the child's start to the line that
    opens its write phase."""
    p = start("none", out, scene)
    assert p.stdout.readline().strip() == b"ready"
    t0, to_write = time.perf_counter(), None
    for line in p.stderr:
        if line.startswith(b"qjulia: mesh: report:"):   # logged when the write phase starts
            to_write = time.perf_counter() - t0
    p.wait(timeout=300)
    assert p.returncode == 0 and to_write is not None
    return to_write


@pytest.fixture
def old_pair(tmp_path):
    """A mesh and its sidecar from an earlier run (the user's files) beside the scene."""
    scene = tmp_path / "s.toml"
    scene.write_text(SCENE)
    out = tmp_path / "m.stl"
    run_job(scene, out)
    return scene, out, snapshot(tmp_path)


def verdict(p, before, d, timeout=120, err=None):
    """(ok, stdout, what happened): exit 130, the directory byte for byte as before (no
    temporary file either), no traceback. err: the child's stderr when it was read already."""
    try:
        out, e = p.communicate(timeout=timeout)
    finally:
        if p.poll() is None:
            p.kill()
    err = (e if err is None else err).decode(errors="replace")
    now = snapshot(d)
    ok = p.returncode == 130 and now == before and "Traceback" not in err
    what = (f"exit {p.returncode}, files {'unchanged' if now == before else 'CHANGED: ' + str(sorted(now))}, "
            f"stderr tail {err[-300:]!r}")
    return ok, out, what


def copy_of(pair, d):
    """The user's scene, mesh and sidecar copied into the new folder d (one child per folder)."""
    scene, out = pair[0], pair[1]
    d.mkdir()
    for f in (scene, out, out.parent / (out.name + ".json")):
        (d / f.name).write_bytes(f.read_bytes())
    return d / scene.name, d / out.name, snapshot(d)


def test_sigint_inside_a_kernel_at_every_stage(old_pair, tmp_path):
    """The race moment, made exact, at every stage of the job up to the commit's lock: a SIGINT
    that compiled code receives (numba's boxing callback would have swallowed it; the kernel's
    results must come back intact), and a KeyboardInterrupt that something swallows."""
    failures = []
    for i in range(0, len(STAGES), 2):                  # two children at a time, each in its folder
        procs = []
        for j, w in enumerate(STAGES[i:i + 2], start=i):
            scene, out, before = copy_of(old_pair, tmp_path / f"{j}-{w.split(':')[0]}-{w.rsplit('.', 1)[1]}")
            procs.append((w, start(w, out, scene), before, out.parent))
        for w, p, before, d in procs:
            ok, stdout, what = verdict(p, before, d)
            assert b"firing" in stdout, f"{w}: the stage was not reached ({what})"
            if not ok:
                failures.append(f"{w}: {what}")
    assert not failures, "\n".join(failures)


def test_real_sigints_at_the_race_moment_and_at_random_times(old_pair, tmp_path):
    """Real SIGINTs from outside: the moment the sample phase's line appears (where the issue
    sent them), and random moments of the job once qjulia is imported (the interpreter's own
    start-up and imports, before qjulia's main runs, are not the job: a SIGINT there ends
    Python with its own traceback, before anything is written). A trial counts when the signal
    went out before the job's write phase began (its line had not appeared): then nothing may
    change."""
    rng = random.Random(24)
    to_write = run_job(old_pair[0], old_pair[1])   # timed again: the first run may have compiled
    failures, counted = [], 0
    for k in range(16):              # up to 16 trials: a loaded host can push a random moment past
        if counted >= 8:             # the write phase (then it is not a trial); 8 counted suffice
            break
        scene, out, before = copy_of(old_pair, tmp_path / f"trial{k}")
        p = start("none", out, scene)
        assert p.stdout.readline().strip() == b"ready"
        lines = []                                 # (time, line) of the child's stderr
        reader = threading.Thread(target=lambda: lines.extend((time.perf_counter(), x) for x in p.stderr))
        if k < 4:                                  # the race moment: the line, then at once
            for line in p.stderr:
                lines.append((time.perf_counter(), line))
                if line.startswith(b"qjulia: mesh: sample:"):
                    break
            time.sleep(0.001 * k)
            reader.start()
        else:
            reader.start()
            time.sleep(rng.uniform(0.05, 0.9 * to_write))
        sent = time.perf_counter()
        p.send_signal(signal.SIGINT)
        try:
            p.wait(timeout=120)
        finally:
            if p.poll() is None:
                p.kill()
        reader.join()
        p.stderr.close()
        p.stderr = None                            # read by the reader
        ok, _, what = verdict(p, before, out.parent, err=b"".join(x for _, x in lines))
        if any(t < sent and x.startswith(b"qjulia: mesh: report:") for t, x in lines):
            continue                               # the write phase had begun: not a trial
        counted += 1
        if not ok:
            failures.append(f"trial {k}: {what}")
    assert not failures, "\n".join(failures)
    assert counted >= 6, f"only {counted} of {k + 1} signals came before the write phase"
