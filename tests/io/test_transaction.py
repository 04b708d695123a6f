"""Output sets as transactions (qjulia.io.files.OutputSet): commit order, roll-back, signals
held over the renames (real SIGINT / SIGTERM in a subprocess), the writers' lock (two real
processes), symlinks written through, special targets refused before anything is written, a
real full disk (a 64 KiB tmpfs, as root), and the size-and-hash record of a sidecar."""
import errno
import os
import signal
import stat
import subprocess
import sys
import textwrap

import pytest

import qjulia.io.files as files
from qjulia.io.files import (InputError, InterruptedAfterCommit, OutputError, OutputSet, check_file_record,
                             file_record)
from conftest import ROOT

OLD_A, OLD_B = b"old mesh bytes", b'{"old": "sidecar"}'


@pytest.fixture
def pair(tmp_path):
    a, b = tmp_path / "m.stl", tmp_path / "m.stl.json"
    a.write_bytes(OLD_A)
    b.write_bytes(OLD_B)
    return a, b


def listing(d):
    return sorted(x.name for x in d.iterdir())


def commit_pair(a, b, data_a=b"new mesh", data_b=b"new sidecar"):
    tx = OutputSet()
    tx.add(a, data_a)
    tx.add(b, data_b)
    return tx.commit()


def test_parts_renamed_in_the_order_added_sidecar_last(pair, monkeypatch):
    a, b = pair
    real, order = os.replace, []

    def spy(src, dst):
        order.append(os.path.basename(dst))
        real(src, dst)
    monkeypatch.setattr(files.os, "replace", spy)
    commit_pair(a, b)
    assert order == ["m.stl", "m.stl.json"]
    assert a.read_bytes() == b"new mesh" and b.read_bytes() == b"new sidecar"
    assert listing(a.parent) == ["m.stl", "m.stl.json"]   # no temp, backup or lock file left


def test_a_failed_rename_puts_the_earlier_parts_back(pair, monkeypatch):
    """The second rename fails (ENOSPC): the first target gets its old file back (the same
    inode, from the hard-link backup), and nothing else is left in the directory."""
    a, b = pair
    ino = a.stat().st_ino
    real, calls = os.replace, []

    def second_fails(src, dst):
        calls.append(dst)
        if len(calls) == 2:
            raise OSError(errno.ENOSPC, "No space left on device")
        real(src, dst)
    monkeypatch.setattr(files.os, "replace", second_fails)
    with pytest.raises(OutputError, match="No space left on device.*kept"):
        commit_pair(a, b)
    assert a.read_bytes() == OLD_A and a.stat().st_ino == ino
    assert b.read_bytes() == OLD_B
    assert listing(a.parent) == ["m.stl", "m.stl.json"]


def test_a_failed_set_with_no_previous_files_leaves_nothing(tmp_path, monkeypatch):
    real, calls = os.replace, []

    def second_fails(src, dst):
        calls.append(dst)
        if len(calls) == 2:
            raise KeyboardInterrupt
        real(src, dst)
    monkeypatch.setattr(files.os, "replace", second_fails)
    with pytest.raises(KeyboardInterrupt):
        commit_pair(tmp_path / "n.stl", tmp_path / "n.stl.json")
    assert listing(tmp_path) == []


CHILD = textwrap.dedent('''
    import os, sys, time
    sys.path.insert(0, sys.argv[1])
    import qjulia.io.files as files
    real = os.replace
    def slow(src, dst):
        real(src, dst)
        if str(dst).endswith(".stl"):
            print("renamed", flush=True)
            time.sleep(float(sys.argv[4]))
    files.os.replace = slow
    tx = files.OutputSet()
    tx.add(sys.argv[2], b"new mesh " + sys.argv[5].encode())
    tx.add(sys.argv[3], b"new sidecar " + sys.argv[5].encode())
    try:
        tx.commit()
    except files.InterruptedAfterCommit as e:
        print("after commit:", e, flush=True)
        sys.exit(130)
    print("done", flush=True)
''')


def start(a, b, sleep=1.5, tag="A"):
    # signals back to the default in the child: a parent started in the background ignores SIGINT
    return subprocess.Popen([sys.executable, "-c", CHILD, str(ROOT), str(a), str(b), str(sleep), tag],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_between_the_renames_waits_for_the_set(pair, sig):
    """A real signal right after the first rename: the second still happens, then the signal
    acts (SIGINT: InterruptedAfterCommit; SIGTERM: the process dies of it)."""
    a, b = pair
    p = start(a, b)
    try:
        assert p.stdout.readline().strip() == "renamed"
        p.send_signal(sig)
        out, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    assert a.read_bytes() == b"new mesh A" and b.read_bytes() == b"new sidecar A"
    if sig == signal.SIGINT:
        assert p.returncode == 130 and "after commit: interrupted after writing" in out, err
    else:
        assert p.returncode == -signal.SIGTERM and "done" not in out
    assert listing(a.parent) == ["m.stl", "m.stl.json"]


def test_the_lock_serialises_two_writers_of_one_path(pair):
    """Writer A sleeps between its two renames while holding the lock; writer B, started
    then, must not rename anything until A is done: the pair ends as B's, never mixed."""
    a, b = pair
    pa = start(a, b, sleep=1.5, tag="A")
    try:
        assert pa.stdout.readline().strip() == "renamed"
        pb = start(a, b, sleep=0.0, tag="B")
        out_b, err_b = pb.communicate(timeout=60)
        out_a, err_a = pa.communicate(timeout=60)
    finally:
        for p in (pa,):
            if p.poll() is None:
                p.kill()
    assert pa.returncode == 0 and pb.returncode == 0, (err_a, err_b)
    assert a.read_bytes() == b"new mesh B" and b.read_bytes() == b"new sidecar B"
    assert listing(a.parent) == ["m.stl", "m.stl.json"]   # lock files removed


def test_a_stale_lock_file_is_harmless_and_removed(pair):
    """A writer killed while holding the lock leaves an empty .NAME.lock: the next one takes it."""
    a, b = pair
    (a.parent / ".m.stl.lock").write_bytes(b"")
    commit_pair(a, b)
    assert listing(a.parent) == ["m.stl", "m.stl.json"]


def test_symlinks_are_written_through(tmp_path):
    """A link to an existing file: the target is replaced (its mode kept), the link stays a link
    to it; a dangling link: its target is created with the umask's mode."""
    store = tmp_path / "store"
    store.mkdir()
    t = store / "real.stl"
    t.write_bytes(OLD_A)
    os.chmod(t, 0o604)
    link = tmp_path / "m.stl"
    link.symlink_to(t)
    dangling = tmp_path / "m.stl.json"
    dangling.symlink_to(store / "new.json")
    old = os.umask(0o077)
    try:
        commit_pair(link, dangling)
    finally:
        os.umask(old)
    assert link.is_symlink() and os.readlink(link) == str(t)
    assert dangling.is_symlink() and os.readlink(dangling) == str(store / "new.json")
    assert t.read_bytes() == b"new mesh" and stat.S_IMODE(t.stat().st_mode) == 0o604
    assert (store / "new.json").read_bytes() == b"new sidecar"
    assert stat.S_IMODE((store / "new.json").stat().st_mode) == 0o600
    assert listing(store) == ["new.json", "real.stl"] and listing(tmp_path) == ["m.stl", "m.stl.json", "store"]


@pytest.mark.parametrize("kind", ["directory", "fifo", "same-file"])
def test_bad_targets_are_refused_before_anything_is_written(pair, kind):
    a, b = pair
    if kind == "directory":
        b.unlink()
        b.mkdir()
        msg = "is a directory"
    elif kind == "fifo":
        b.unlink()
        os.mkfifo(b)
        msg = "not a regular file"
    else:
        b.unlink()
        b.symlink_to(a)
        msg = "named twice"
    before = {p.name: (p.is_dir() or p.is_fifo() or p.read_bytes()) for p in a.parent.iterdir()}
    with pytest.raises(OutputError, match=msg):
        commit_pair(a, b)
    assert a.read_bytes() == OLD_A
    assert {p.name: (p.is_dir() or p.is_fifo() or p.read_bytes()) for p in a.parent.iterdir()} == before


@pytest.mark.skipif(os.geteuid() != 0, reason="mounting a tmpfs needs root (CI runs as root)")
def test_a_real_full_disk_keeps_the_old_files(tmp_path):
    """A 64 KiB tmpfs: a 200 KB part cannot be written (ENOSPC, from the kernel); the old pair
    is intact, no temporary file is left, the message is one line naming the file."""
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)], check=True)
    try:
        a, b = mnt / "m.stl", mnt / "m.stl.json"
        a.write_bytes(OLD_A)
        b.write_bytes(OLD_B)
        with pytest.raises(OutputError) as e:
            commit_pair(a, b, data_a=os.urandom(200_000))
        assert "No space left on device" in str(e.value) and "\n" not in str(e.value)
        assert str(a) in str(e.value)
        assert a.read_bytes() == OLD_A and b.read_bytes() == OLD_B
        assert listing(mnt) == ["m.stl", "m.stl.json"]
    finally:
        subprocess.run(["umount", str(mnt)], check=True)


def test_file_record_is_checked_by_size_and_hash(tmp_path):
    f = tmp_path / "m.stl"
    f.write_bytes(b"abcdef")
    rec = file_record(b"abcdef")
    check_file_record(f, rec, "m.stl.json")            # the same bytes: fine
    f.write_bytes(b"abcdeg")                           # same size, other bytes
    with pytest.raises(InputError, match="does not match its sidecar.*different SHA-256"):
        check_file_record(f, rec, "m.stl.json")
    f.write_bytes(b"abc")
    with pytest.raises(InputError, match="3 bytes, the sidecar says 6"):
        check_file_record(f, rec, "m.stl.json")
    with pytest.raises(InputError, match="no size and sha256"):
        check_file_record(f, {"size": 3}, "m.stl.json")


def test_a_sidecar_records_the_bytes_committed_before_it(tmp_path):
    tx = OutputSet()
    tx.add(tmp_path / "m.stl", b"mesh bytes")
    tx.add_json(tmp_path / "m.stl.json", lambda: {"file": tx.record(tmp_path / "m.stl")})
    tx.commit()
    import json
    rec = json.loads((tmp_path / "m.stl.json").read_text())["file"]
    check_file_record(tmp_path / "m.stl", rec, tmp_path / "m.stl.json")
    assert rec["size"] == 10


def test_interrupted_after_commit_is_a_keyboard_interrupt():
    e = InterruptedAfterCommit(["a.png", "a.json"])
    assert isinstance(e, KeyboardInterrupt) and "a.png, a.json" in str(e)
