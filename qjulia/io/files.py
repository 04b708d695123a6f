"""The single file-writing funnel: output sets committed as transactions, output-path checks,
and the size-and-hash records that tie a sidecar to its data file.

Every file qjulia creates goes through :class:`OutputSet`; :func:`write_atomic` and
:func:`write_json` are one-file sets. ``OutputSet.commit()``:

1. checks every part (:func:`check_output_path`: known extension, existing writable directory,
   not a directory, not a device or pipe; no two parts the same file), following symlinks: a
   symlinked output is written through to the link's final target (the target is replaced
   atomically, the link is kept);
2. writes every part to a temporary file next to its target (``.NAME.XXXXXXXX.part``) and
   fsyncs it (a streamed part is also flushed to disk on a thread as it is written, every
   SYNC_EVERY_BYTES, so that fsync waits for the last piece only); a new file gets the mode the umask allows, a replaced file keeps its mode (and,
   as root, its owner). Any error or interrupt here removes the temporary files: every target is
   as it was;
3. takes an exclusive ``fcntl.flock`` on a lock file next to each target (``.NAME.lock``, in
   sorted order), so two writers of one path commit one after the other, never interleaved;
4. holds SIGINT, SIGTERM and SIGHUP, and stops (KeyboardInterrupt, nothing renamed) if a
   SIGINT came meanwhile or was recorded by :mod:`qjulia.io.interrupt` at any time before
   (its KeyboardInterrupt may have been lost on the way: see that module);
5. renames the parts into place in the order they were added (add a sidecar last: a new
   sidecar then never sits beside an old data file). If a rename fails, the parts already
   renamed are put back from hard-link backups;
6. fsyncs the directories and removes its temporary files, lock files and backups, signals
   still held (a second Ctrl-C cannot leave a temporary file). Held signals are delivered
   after that: SIGINT as :class:`InterruptedAfterCommit` (a KeyboardInterrupt that says the
   set was written), the others to their previous handlers.

OSErrors (a full disk, an I/O error) become :class:`OutputError` with a one-line message.
What it cannot promise: a power cut or SIGKILL between two renames of step 5 can leave some
parts new and some old. A sidecar records its data file's size and SHA-256
(:func:`file_record`), so a reader detects such a pair with :func:`check_file_record`. A lock
file left by a killed writer is empty and harmless; the next writer of that path removes it.
"""
from __future__ import annotations

import errno
import fcntl
import hashlib
import json
import os
import secrets
import shutil
import signal
import stat
import tempfile
import threading
from pathlib import Path
from typing import Callable

import numpy as np

from . import interrupt

__all__ = ["OutputError", "InputError", "InterruptedAfterCommit", "OutputSet", "Stream", "check_output_path",
           "check_outputs", "write_atomic", "write_json", "json_bytes", "file_record", "check_file_record",
           "read_json"]

#: signals held over the renames of a commit
HELD_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class OutputError(ValueError):
    """An output cannot be written (one-line message); what the user had is unchanged."""


class InputError(ValueError):
    """An input file cannot be used as it is (one-line message naming the file)."""


class InterruptedAfterCommit(KeyboardInterrupt):
    """SIGINT arrived while an output set was being renamed into place; the set was written
    completely first. ``written``: the paths, as given."""

    def __init__(self, written):
        super().__init__(f"interrupted after writing {', '.join(str(p) for p in written)}")
        self.written = list(written)


# ----------------------------------------------------------------------------
# checks

def _target(p: Path) -> Path:
    """The file a write to p replaces: p with every symlink followed (p itself if none)."""
    return Path(os.path.realpath(p))


def check_output_path(path: str | Path, allowed: tuple[str, ...] | None = None) -> Path:
    """Validate an output path before any work; returns it as a Path. OutputError when the
    extension is not one of allowed, the directory of the file it names (after symlinks) is
    missing or not writable, or it names a directory, a device, pipe or socket."""
    p = Path(path)
    if not str(path):
        raise OutputError("empty output path")
    try:
        t = _target(p)
        via = f" (a link to {t})" if p.is_symlink() else ""
        if t.is_symlink():
            raise OutputError(f"{path}: symlink loop")
        if t.is_dir():   # before the extension: "-o out/" names a directory, not a file type
            raise OutputError(f"{path}{via}: is a directory; name a file in it"
                              + (f", e.g. {p / ('out' + allowed[0])}" if allowed else ""))
        if allowed is not None and p.suffix.lower() not in allowed:
            raise OutputError(f"{path}: unknown output extension '{p.suffix}'; use one of {', '.join(allowed)}")
        d = t.parent
        if not d.is_dir():
            raise OutputError(f"{path}{via}: output directory '{d if via else p.parent}' does not exist")
        if t.exists() and not t.is_file():
            raise OutputError(f"{path}{via}: is not a regular file (a device, pipe or socket)")
        _probe_directory(d, f"{path}{via}: output directory '{d if via else p.parent}'")
    except (OSError, ValueError) as e:  # ENAMETOOLONG, ELOOP, embedded NUL, ...
        if isinstance(e, OutputError):
            raise
        raise OutputError(f"{path}: not a usable output path ({getattr(e, 'strerror', None) or e})") from None
    return p


def _probe_directory(d: Path, what: str) -> None:
    """OutputError unless a file can be created in directory d: the permission bits alone do
    not say (root passes os.access everywhere, /proc and /sys refuse new files, a read-only
    mount refuses them all), so create and remove an empty file there, as the commit will."""
    if not os.access(d, os.W_OK):
        raise OutputError(f"{what} is not writable")
    try:
        fd, probe = tempfile.mkstemp(dir=d, prefix=".qjulia-probe-")
    except OSError as e:
        raise OutputError(f"{what} does not take new files ({e.strerror})") from None
    os.close(fd)
    os.unlink(probe)


def check_outputs(*parts: tuple[str | Path, tuple[str, ...] | None]) -> list[Path]:
    """Check several outputs of one command ((path, allowed extensions) each; None paths are
    skipped): each as :func:`check_output_path`, and no two the same file."""
    out, seen = [], {}
    for path, allowed in parts:
        if path is None:
            continue
        p = check_output_path(path, allowed)
        t = _target(p)
        if t in seen:
            raise OutputError(f"{path}: named twice as an output (also as {seen[t]})")
        seen[t] = path
        out.append(p)
    return out


# ----------------------------------------------------------------------------
# records that tie a sidecar to its data file

def file_record(data: bytes) -> dict:
    """{"size": bytes, "sha256": hex digest} of a file's contents."""
    return {"size": len(data), "sha256": hashlib.sha256(data).hexdigest()}


def _file_record_of(path: str | Path) -> dict:
    """:func:`file_record` of the file at path, read in pieces."""
    h, size = hashlib.sha256(), 0
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
            size += len(block)
    return {"size": size, "sha256": h.hexdigest()}


def check_file_record(path: str | Path, record, sidecar: str | Path) -> None:
    """InputError unless the file at path has the size and SHA-256 that record
    (:func:`file_record`, read from sidecar) says."""
    try:
        size, digest = int(record["size"]), str(record["sha256"])
    except (TypeError, KeyError, ValueError):
        raise InputError(f"{sidecar}: the record of {Path(path).name} has no size and sha256") from None
    try:
        st = os.stat(path)
        rec = _file_record_of(path) if st.st_size == size else None
    except OSError as e:
        raise InputError(f"{path}: cannot read ({e.strerror})") from None
    if rec is None or rec["sha256"] != digest:
        what = (f"{st.st_size} bytes, the sidecar says {size}" if st.st_size != size
                else "same size, different SHA-256")
        raise InputError(f"{path} does not match its sidecar {sidecar} ({what}): they come from different "
                         "runs; mesh again")


def read_json(path: str | Path, what: str = "JSON file"):
    """Parse a JSON file; InputError (one line) when it cannot be read or parsed."""
    try:
        return json.loads(Path(path).read_bytes())
    except OSError as e:
        raise InputError(f"{path}: cannot read {what} ({e.strerror})") from None
    except (ValueError, RecursionError) as e:   # JSONDecodeError, UnicodeDecodeError, nesting
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise InputError(f"{path}: not a valid {what} ({msg[:120]})") from None


# ----------------------------------------------------------------------------
# the transaction

class _Part:
    __slots__ = ("path", "allowed", "data", "target", "tmp", "backup", "existed")

    def __init__(self, path: Path, allowed, data):
        self.path, self.allowed, self.data = path, allowed, data
        self.target = self.tmp = self.backup = None
        self.existed = False


class OutputSet:
    """Files written together: all of them or none (see the module docs for the steps).

    ``add(path, data)``: data is bytes (or a bytearray, not copied: it must not change
    before commit), a :class:`Stream` (written piece by piece into the temporary file), or a
    function returning bytes that is called when the part is written, after the parts added
    before it (so a sidecar can record their :meth:`record`). ``commit()`` writes the set and
    returns the paths as given.
    """

    def __init__(self):
        self._parts: list[_Part] = []
        self._bytes: dict[Path, bytes] = {}
        self._records: dict[Path, dict] = {}

    def add(self, path: str | Path, data: bytes | Stream | Callable[[], bytes], *,
            allowed: tuple[str, ...] | None = None) -> Path:
        p = check_output_path(path, allowed)
        t = _target(p)
        for q in self._parts:
            if _target(q.path) == t:
                raise OutputError(f"{path}: named twice as an output (also as {q.path})")
        self._parts.append(_Part(p, allowed, data))
        return p

    def add_json(self, path: str | Path, obj, *, allowed: tuple[str, ...] | None = (".json",)) -> Path:
        """Add obj as indented JSON (numpy values converted); obj may be a function returning it."""
        return self.add(path, (lambda: json_bytes(obj())) if callable(obj) else json_bytes(obj), allowed=allowed)

    def record(self, path: str | Path) -> dict:
        """:func:`file_record` of a part already written (during commit); a :class:`Stream`'s
        is read back from its temporary file."""
        p = Path(path)
        if p in self._records:
            return self._records[p]
        return file_record(self._bytes[p])

    def commit(self) -> list[Path]:
        interrupt.check()   # a SIGINT already came (qjulia.io.interrupt): nothing to write
        parts = self._parts
        for q in parts:   # again: the file system may have changed since add()
            check_output_path(q.path, q.allowed)
            q.target = _target(q.path)
        if len({q.target for q in parts}) != len(parts):
            raise OutputError(f"{parts[0].path}: two outputs name the same file")
        locks: list[tuple[int, Path]] = []
        held = _HeldSignals()
        current = parts[0].path if parts else None
        try:
            try:
                for q in parts:
                    current = q.path
                    if isinstance(q.data, Stream):
                        q.tmp, rec = _write_temp(q.target, q.data)
                        self._records[q.path] = rec if rec is not None else _file_record_of(q.tmp)
                        continue
                    data = q.data() if callable(q.data) else q.data
                    # a bytearray (the mesh encoders' output buffer) is written as it is: bytes()
                    # would copy it (410 MB for an 8 M-face STL)
                    self._bytes[q.path] = data if isinstance(data, (bytes, bytearray)) else bytes(data)
                    q.tmp, _ = _write_temp(q.target, self._bytes[q.path])
                for t in sorted({q.target for q in parts}, key=str):
                    current = t
                    locks.append(_lock(t))
                held.hold()
                # the last moment to stop: a SIGINT recorded before now (its KeyboardInterrupt
                # may have been lost on the way) or held since hold() stops the set unwritten
                held.stop_if_interrupted()
                for q in parts:
                    current = q.path
                    q.existed = q.target.exists()
                    if q.existed:
                        q.backup = _backup(q.target)
                done = []
                try:
                    for q in parts:
                        current = q.path
                        os.replace(q.tmp, q.target)
                        q.tmp = None
                        done.append(q)
                except BaseException:
                    _roll_back(done)
                    raise
                _sync_dirs({q.target.parent for q in parts})
            except OSError as e:
                kept = ("the previous files are kept" if any(q.target.exists() for q in parts if q.target)
                        else "nothing was written")
                raise OutputError(f"{current}: cannot write ({e.strerror or e}); {kept}") from None
            finally:
                try:
                    held.hold()   # a second Ctrl-C must not stop the clean-up half-way
                finally:
                    for q in parts:
                        for name in (q.tmp, q.backup):
                            if name is not None:
                                _unlink(name)
                        q.tmp = q.backup = None
                    for fd, lp in reversed(locks):
                        _unlock(fd, lp)
        except BaseException:
            held.release()
            held.deliver_others()
            raise
        held.release()
        written = [q.path for q in parts]
        interrupt.note_written(written)
        held.deliver(written)
        return written


class Stream:
    """A part written piece by piece: ``write(f)`` writes the file's bytes to the binary file
    f (in pieces, with any number of ``f.write`` calls; f may be seeked and told, as a
    zipfile needs), so the whole file never sits in memory. The part's record
    (:meth:`OutputSet.record`) is read back from the file written."""

    def __init__(self, write: Callable):
        self.write = write


#: a :class:`Stream` part has what it wrote so far flushed to disk on a thread (fdatasync)
#: whenever this much more was written and no such flush is running: the disk works while the
#: stream is made, and the fsync before the rename (as before) waits for the rest only
SYNC_EVERY_BYTES = 8 << 20
#: the flush of a file's data (fdatasync; fsync where the platform has no fdatasync: macOS)
_datasync = getattr(os, "fdatasync", os.fsync)


class _Hashed:
    """The binary file f as a :class:`Stream` writes it, hashing what goes through (SHA-256 and
    size, :func:`file_record`'s) as it is written, so the record needs no read-back; a seek (a
    writer that patches what it wrote: zipfile) leaves the record unknown (record() None).
    Every SYNC_EVERY_BYTES written, the file's data so far is flushed to disk on a thread
    (fdatasync; :meth:`finish` waits for it and raises its error, before the caller's own
    fsync and close)."""

    def __init__(self, f):
        self.f, self.h, self.size, self.sequential = f, hashlib.sha256(), 0, True
        self._unsynced = 0
        self._synced: threading.Event | None = None   # set when the flush running beside has ended
        self._sync_error: list = []

    def write(self, data) -> int:
        nbytes = memoryview(data).nbytes
        n = self.f.write(data)
        self.h.update(data)   # (releases the GIL on large pieces, as the write does)
        self.size += nbytes
        self._unsynced += nbytes
        if self._unsynced >= SYNC_EVERY_BYTES and (self._synced is None or self._synced.is_set()):
            self._start_sync()
        return n

    def _start_sync(self) -> None:
        self._join_sync()
        self.f.flush()   # (the writing thread's buffer to the file; the flush to disk runs beside)
        self._unsynced = 0

        def sync(fd, synced):
            try:
                _datasync(fd)
            except OSError as e:   # raised by finish(), in the writing thread
                self._sync_error.append(e)
            finally:
                synced.set()
        self._synced = threading.Event()
        threading.Thread(target=sync, args=(self.f.fileno(), self._synced), name="qjulia-sync", daemon=True).start()

    def _join_sync(self) -> None:
        """Wait until the flush running beside has ended, whatever comes meanwhile: an exception
        of a signal handler (Ctrl-C's KeyboardInterrupt) is raised after it, so the caller never
        closes the descriptor under a running flush. (An Event, not Thread.join: Python 3.11's
        join, interrupted, marks a thread still running as stopped.)"""
        synced, interrupted = self._synced, None
        while synced is not None and not synced.is_set():
            try:
                synced.wait()
            except BaseException as e:   # a signal handler's; the first one is raised below
                interrupted = interrupted or e
        self._synced = None
        if interrupted is not None:
            raise interrupted

    def finish(self, *, raising: bool = True) -> None:
        """Wait for the flush to disk running beside (before the file is fsynced or closed) and
        raise its error, if it had one (and raising)."""
        self._join_sync()
        if raising and self._sync_error:
            raise self._sync_error[0]

    def writelines(self, lines) -> None:
        for x in lines:
            self.write(x)

    def seek(self, *args):
        self.sequential = False
        return self.f.seek(*args)

    def truncate(self, *args):
        self.sequential = False
        return self.f.truncate(*args)

    def __getattr__(self, name):   # tell, flush, seekable, ...: the file's (what writes or moves is above)
        return getattr(self.f, name)

    def record(self) -> dict | None:
        return {"size": self.size, "sha256": self.h.hexdigest()} if self.sequential else None


def _write_temp(target: Path, data: bytes | Stream) -> tuple[str, dict | None]:
    """data (bytes, or a :class:`Stream` writing them) in a new file next to target, flushed to
    disk; returns its name and, for a Stream that only appended, its :func:`file_record` (hashed
    as written; None otherwise). A new file gets the umask's mode (the kernel applies it), a
    replaced one the old file's mode and owner."""
    try:
        st = target.stat()
    except FileNotFoundError:
        st = None
    while True:
        tmp = str(target.parent / f".{target.name}.{secrets.token_hex(4)}.part")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o666)
            break
        except FileExistsError:
            continue
    try:
        if st is not None:
            os.fchmod(fd, stat.S_IMODE(st.st_mode))
            if os.geteuid() == 0 and (st.st_uid, st.st_gid) != (0, 0):
                os.fchown(fd, st.st_uid, st.st_gid)
        rec = None
        with os.fdopen(fd, "wb") as f:
            fd = None
            if isinstance(data, Stream):
                hf = _Hashed(f)
                try:
                    data.write(hf)
                except BaseException:
                    hf.finish(raising=False)   # (no flush to disk left running on the descriptor)
                    raise
                hf.finish()
                rec = hf.record()
            else:
                f.write(data)
            f.flush()
            os.fsync(f.fileno())
    except BaseException:
        if fd is not None:
            os.close(fd)
        _unlink(tmp)
        raise
    return tmp, rec


def _backup(target: Path) -> str:
    """A second name for the file at target (a hard link; a copy where links are not
    supported), so a failed commit can put it back."""
    while True:
        name = str(target.parent / f".{target.name}.{secrets.token_hex(4)}.old")
        try:
            os.link(target, name)
            return name
        except FileExistsError:
            continue
        except OSError as e:
            if e.errno not in (errno.EPERM, errno.EXDEV, errno.EMLINK, errno.ENOTSUP, errno.EOPNOTSUPP):
                raise
            shutil.copy2(target, name)
            return name


def _roll_back(done: list[_Part]) -> None:
    for q in reversed(done):
        try:
            if q.backup is not None:
                os.replace(q.backup, q.target)
                q.backup = None
            else:
                os.unlink(q.target)
        except OSError:
            pass


def _sync_dirs(dirs) -> None:
    """fsync directories so the renames survive a crash (best effort: some file systems
    refuse to fsync a directory)."""
    for d in dirs:
        try:
            fd = os.open(d, os.O_RDONLY | os.O_DIRECTORY)
        except OSError:
            continue
        try:
            os.fsync(fd)
        except OSError:
            pass
        finally:
            os.close(fd)


def _lock(target: Path) -> tuple[int, Path]:
    """Exclusive flock on .NAME.lock next to target. The lock file is unlinked on release, so a
    waiter re-checks after locking that the name still refers to the file it locked."""
    lp = target.parent / f".{target.name}.lock"
    while True:
        fd = os.open(lp, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            st = os.fstat(fd)
            try:
                cur = os.stat(lp, follow_symlinks=False)
            except FileNotFoundError:
                cur = None
        except BaseException:
            os.close(fd)
            raise
        if cur is not None and (cur.st_ino, cur.st_dev) == (st.st_ino, st.st_dev):
            return fd, lp
        os.close(fd)   # released and removed by its holder meanwhile: take the new one


def _unlock(fd: int, lp: Path) -> None:
    _unlink(lp)
    os.close(fd)


def _unlink(name) -> None:
    try:
        os.unlink(name)
    except OSError:
        pass


class _HeldSignals:
    """HELD_SIGNALS deferred from :meth:`hold` to :meth:`release` (main thread only: Python runs
    signal handlers there; an ignored signal stays ignored)."""

    def __init__(self):
        self.pending: list[int] = []
        self.old: dict = {}
        self.prev: dict = {}

    def hold(self) -> None:
        if self.old or threading.current_thread() is not threading.main_thread():
            return
        for s in HELD_SIGNALS:
            old = signal.getsignal(s)
            if old is not None and old is not signal.SIG_IGN:   # None: a handler installed outside Python
                self.old[s] = signal.signal(s, self._defer)
        self.prev = dict(self.old)

    def _defer(self, signum, frame):
        self.pending.append(signum)
        if signum == signal.SIGINT:
            interrupt.record()

    def release(self) -> None:
        for s, h in self.old.items():
            signal.signal(s, h)
        self.old = {}

    def _raises(self, s) -> bool:
        """Whether signal s, held, would have raised KeyboardInterrupt."""
        h = self.prev.get(s)
        return s == signal.SIGINT and (h is signal.default_int_handler or interrupt.is_sigint_handler(h))

    def stop_if_interrupted(self) -> None:
        """KeyboardInterrupt when a SIGINT was recorded (:func:`qjulia.io.interrupt.check`) or
        came since :meth:`hold` and would have raised one."""
        if any(self._raises(s) for s in self.pending):
            self.pending = [s for s in self.pending if s != signal.SIGINT]
            raise KeyboardInterrupt
        interrupt.check()

    def deliver(self, written) -> None:
        """After a complete commit: a held SIGINT as :class:`InterruptedAfterCommit`, the
        other signals to their handlers."""
        for s in dict.fromkeys(self.pending):
            if self._raises(s):
                raise InterruptedAfterCommit(written)
            signal.raise_signal(s)

    def deliver_others(self) -> None:
        """After a failed commit (its exception on the way out): the held signals other than a
        SIGINT that would only raise KeyboardInterrupt again, to their handlers."""
        for s in dict.fromkeys(self.pending):
            if not self._raises(s):
                signal.raise_signal(s)


# ----------------------------------------------------------------------------
# one-file sets

def write_atomic(path: str | Path, data: bytes) -> None:
    """Write bytes to path as a one-file :class:`OutputSet`."""
    tx = OutputSet()
    tx.add(path, data)
    tx.commit()


def json_bytes(obj) -> bytes:
    """obj as indented JSON text (numpy scalars and arrays, Paths converted), UTF-8."""
    return (json.dumps(obj, indent=2, default=_jsonable) + "\n").encode()


def write_json(path: str | Path, obj) -> None:
    """Atomically write obj as indented JSON (numpy scalars converted)."""
    write_atomic(path, json_bytes(obj))


def _jsonable(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")
