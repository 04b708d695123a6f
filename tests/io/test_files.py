"""The atomic writer under crashes and interrupts injected inside it.

Faults are injected in the middle of :func:`qjulia.io.files.write_atomic` (during the
write, during fsync, between fsync and rename), in-process by patching the ``os``
functions it calls and once with a real SIGINT in a subprocess. Every time: the file
the user had is intact and no temporary file is left; an OSError reaches the caller as
a one-line OutputError. A spy at fsync time checks that the bytes go to a different file
in the same directory, and the destination still holds the old bytes until the rename
(after which the directory is fsynced).
"""
import os
import signal
import stat
import subprocess
import sys
import textwrap
import threading
import time

import pytest

import qjulia.io.files as files
from qjulia.io.files import OutputError, write_atomic, write_json
from conftest import ROOT

OLD = b"precious old bytes"
NEW = b"new bytes " * 1000


@pytest.fixture
def target(tmp_path):
    p = tmp_path / "out.bin"
    p.write_bytes(OLD)
    os.chmod(p, 0o640)
    return p


def listing(d):
    return sorted(x.name for x in d.iterdir())


def test_success_replaces_and_keeps_the_mode(target):
    write_atomic(target, NEW)
    assert target.read_bytes() == NEW
    assert stat.S_IMODE(target.stat().st_mode) == 0o640
    assert listing(target.parent) == ["out.bin"]


def test_new_file_gets_the_umask_mode(tmp_path):
    old = os.umask(0o027)
    try:
        write_atomic(tmp_path / "n.bin", NEW)
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "n.bin").stat().st_mode) == 0o640
    assert listing(tmp_path) == ["n.bin"]


def test_bytes_go_to_a_temporary_file_and_are_synced_before_the_rename(target, monkeypatch):
    """At fsync time the destination still holds the old bytes, the synced descriptor is
    another file in the same directory holding the new bytes; the rename comes after."""
    real_fsync, real_replace = os.fsync, os.replace
    events = []

    def spy_fsync(fd):
        path = os.readlink(f"/proc/self/fd/{fd}")
        if stat.S_ISDIR(os.fstat(fd).st_mode):   # the directory, after the rename
            events.append(("fsync-dir", path))
            real_fsync(fd)
            return
        events.append(("fsync", path))
        assert target.read_bytes() == OLD, "the destination changed before the rename"
        assert os.path.dirname(path) == str(target.parent) and path != str(target)
        assert os.fstat(fd).st_ino != target.stat().st_ino
        with open(path, "rb") as f:
            assert f.read() == NEW, "the data was not flushed to the temporary file before fsync"
        real_fsync(fd)

    def spy_replace(src, dst):
        events.append(("replace", str(src), str(dst)))
        real_replace(src, dst)

    monkeypatch.setattr(files.os, "fsync", spy_fsync)
    monkeypatch.setattr(files.os, "replace", spy_replace)
    write_atomic(target, NEW)
    assert [e[0] for e in events] == ["fsync", "replace", "fsync-dir"]
    assert events[1][1] == events[0][1] and events[1][2] == str(target)
    assert events[2][1] == str(target.parent)
    assert target.read_bytes() == NEW
    assert listing(target.parent) == ["out.bin"]


def _fail(exc):
    def f(*a, **k):
        raise exc
    return f


@pytest.mark.parametrize("where,exc", [
    ("fsync", KeyboardInterrupt()),
    ("fsync", OSError(5, "Input/output error")),
    ("replace", KeyboardInterrupt()),
    ("replace", OSError(28, "No space left on device")),
], ids=["interrupt-in-fsync", "crash-in-fsync", "interrupt-before-rename", "crash-before-rename"])
def test_fault_inside_the_writer_keeps_the_old_file(target, monkeypatch, where, exc):
    monkeypatch.setattr(files.os, where, _fail(exc))
    with pytest.raises(KeyboardInterrupt if isinstance(exc, KeyboardInterrupt) else OutputError) as e:
        write_atomic(target, NEW)
    if isinstance(exc, OSError):
        assert exc.strerror in str(e.value) and "previous files are kept" in str(e.value)
    assert target.read_bytes() == OLD
    assert stat.S_IMODE(target.stat().st_mode) == 0o640
    assert listing(target.parent) == ["out.bin"]


def test_crash_in_the_middle_of_the_write(target, monkeypatch):
    """The disk fills half-way through the data: old file intact, the partial temp file removed."""
    real_fdopen = os.fdopen

    class HalfWriter:
        def __init__(self, f):
            self.f = f

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.f.close()

        def write(self, data):
            self.f.write(data[: len(data) // 2])
            self.f.flush()
            raise OSError(28, "No space left on device")

        def __getattr__(self, name):
            return getattr(self.f, name)

    monkeypatch.setattr(files.os, "fdopen", lambda fd, mode: HalfWriter(real_fdopen(fd, mode)))
    with pytest.raises(OutputError, match="No space"):
        write_atomic(target, NEW)
    assert target.read_bytes() == OLD
    assert listing(target.parent) == ["out.bin"]


def test_fault_with_no_previous_file_leaves_nothing(tmp_path, monkeypatch):
    monkeypatch.setattr(files.os, "replace", _fail(KeyboardInterrupt()))
    with pytest.raises(KeyboardInterrupt):
        write_json(tmp_path / "s.json", {"a": 1})
    assert listing(tmp_path) == []


CHILD = textwrap.dedent('''
    import os, sys, time
    sys.path.insert(0, sys.argv[1])
    import qjulia.io.files as files
    real = os.fsync
    def slow_fsync(fd):
        print("in fsync", flush=True)
        time.sleep(60)
        real(fd)
    files.os.fsync = slow_fsync
    files.write_atomic(sys.argv[2], b"new" * 100000)
''')


def test_real_sigint_during_fsync(target):
    """A real SIGINT while the writer is inside fsync: the process stops, the old file is
    intact and the temporary file is gone."""
    # SIGINT back to the default in the child: a parent started in the background ignores it
    p = subprocess.Popen([sys.executable, "-c", CHILD, str(ROOT), str(target)], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        assert p.stdout.readline().strip() == "in fsync"
        assert len(listing(target.parent)) == 2          # the temporary file exists now
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode != 0 and "KeyboardInterrupt" in err
    assert target.read_bytes() == OLD
    assert listing(target.parent) == ["out.bin"]


def _pieces(n, size):
    """n pieces of size bytes, each different (a wrong order or a lost piece changes the file)."""
    return [bytes([k % 251]) * (size - 4) + k.to_bytes(4, "little") for k in range(n)]


def test_a_long_stream_is_flushed_to_disk_beside_the_write_then_synced(tmp_path, monkeypatch):
    """A Stream over SYNC_EVERY_BYTES: its data goes to disk on a thread while it is written
    (fdatasync of the temporary file, never of the target, each one finished before the next
    starts and before the final fsync), then fsynced before the rename as always; the file and
    its record are the bytes' own, whatever the flushes."""
    monkeypatch.setattr(files, "SYNC_EVERY_BYTES", 1 << 16)
    real_sync, real_fsync = files._datasync, os.fsync
    events, running, overlaps = [], [], []   # (asserted here: an assert in the flush's thread only warns)

    def spy_sync(fd):
        if running:
            overlaps.append(("two flushes of one file at once", list(running)))
        running.append(fd)
        path = os.readlink(f"/proc/self/fd/{fd}")
        events.append(("datasync", path, os.fstat(fd).st_size))
        real_sync(fd)
        running.pop()

    def spy_fsync(fd):
        if not stat.S_ISDIR(os.fstat(fd).st_mode):
            if running:
                overlaps.append(("the final fsync while a flush still runs", list(running)))
            events.append(("fsync", os.readlink(f"/proc/self/fd/{fd}"), os.fstat(fd).st_size))
        real_fsync(fd)

    monkeypatch.setattr(files, "_datasync", spy_sync)
    monkeypatch.setattr(files.os, "fsync", spy_fsync)
    data = _pieces(40, 1 << 14)   # 640 KiB: about 10 flushes' worth
    target = tmp_path / "big.bin"
    tx = files.OutputSet()

    def write(f):   # each piece after the flush before it (as the mesh writers' next chunk takes a while)
        for x in data:
            f.write(x)
            for _ in range(5000):
                if not any(t.name == "qjulia-sync" and t.is_alive() for t in threading.enumerate()):
                    break
                time.sleep(0.001)
    tx.add(target, files.Stream(write))
    tx.add_json(tmp_path / "big.bin.json", lambda: tx.record(target))
    tx.commit()
    whole = b"".join(data)
    assert overlaps == []
    assert target.read_bytes() == whole
    assert files.read_json(tmp_path / "big.bin.json") == files.file_record(whole)
    syncs = [e for e in events if e[0] == "datasync"]
    assert len(syncs) == 10, events   # one per SYNC_EVERY_BYTES (the stream waits for each)
    assert all(os.path.basename(p).startswith(".big.bin.") and p.endswith(".part") for _, p, _ in syncs)
    assert [s for _, _, s in syncs] == sorted(s for _, _, s in syncs) and syncs[0][2] >= 1 << 16
    fs = [e for e in events if e[0] == "fsync"]
    assert fs[0][1] == syncs[0][1] and fs[0][2] == len(whole)
    assert events.index(fs[0]) > events.index(syncs[-1])
    assert listing(tmp_path) == ["big.bin", "big.bin.json"]


@pytest.mark.parametrize("where", ["flush", "write"])
def test_a_failed_flush_beside_the_stream_keeps_the_old_file(target, monkeypatch, where):
    """An I/O error of the background flush (where="flush"), or of the stream itself while a
    flush runs (where="write"), is the commit's one-line OutputError: the old file intact, no
    temporary file left, no flush left running on the closed descriptor."""
    monkeypatch.setattr(files, "SYNC_EVERY_BYTES", 1 << 12)
    running = []

    def sync(fd):
        running.append(fd)
        try:
            os.fstat(fd)   # the descriptor is still open
            if where == "flush":
                raise OSError(5, "Input/output error")
        finally:
            running.remove(fd)

    monkeypatch.setattr(files, "_datasync", sync)

    def write(f):
        for k, x in enumerate(_pieces(8, 1 << 12)):
            f.write(x)
            if where == "write" and k == 5:
                raise OSError(28, "No space left on device")
    with pytest.raises(OutputError, match="Input/output error" if where == "flush" else "No space") as e:
        files.write_atomic(target, files.Stream(write))
    assert "previous files are kept" in str(e.value)
    assert not running
    assert target.read_bytes() == OLD
    assert listing(target.parent) == ["out.bin"]


@pytest.mark.parametrize("where", ["finish", "error"])
def test_ctrl_c_while_waiting_for_the_flush_closes_nothing_under_it(target, monkeypatch, where):
    """A SIGINT while the stream waits for its background flush (where="finish": the last one,
    before the fsync; where="error": the one still running when the stream failed): the
    KeyboardInterrupt comes once the flush has ended, so the descriptor is never closed (or
    reused) under it; the old file intact, no temporary file left."""
    monkeypatch.setattr(files, "SYNC_EVERY_BYTES", 1 << 12)
    seen, started = [], threading.Event()

    def sync(fd):   # a slow flush: is its descriptor still the temporary file's at the end?
        path = os.readlink(f"/proc/self/fd/{fd}")
        started.set()
        time.sleep(0.4)
        try:
            os.fstat(fd)
            seen.append(os.readlink(f"/proc/self/fd/{fd}") == path)
        except OSError as e:
            seen.append(e)

    monkeypatch.setattr(files, "_datasync", sync)
    main = threading.main_thread().ident

    def write(f):
        f.write(b"x" * (1 << 12))   # the flush starts
        assert started.wait(5)
        threading.Timer(0.1, signal.pthread_kill, (main, signal.SIGINT)).start()   # while it runs
        if where == "error":
            raise OSError(28, "No space left on device")
    with pytest.raises(KeyboardInterrupt):
        files.write_atomic(target, files.Stream(write))
    for _ in range(500):   # (before the fix the flush still ran here; and Python 3.11's Thread.join,
        if seen:           # interrupted, marks the thread stopped: it cannot be joined)
            break
        time.sleep(0.01)
    assert seen == [True]
    assert target.read_bytes() == OLD
    assert listing(target.parent) == ["out.bin"]
