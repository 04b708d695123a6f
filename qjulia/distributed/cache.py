"""The job cache: finished tasks (bricks, frames, tiles) on disk, so an interrupted job resumes.

A job's cache lives in ``ROOT/JOB-DIGEST/``, DIGEST the SHA-256 of the job's key (the
scene, the settings that change a task's result) and of the code version
(:func:`code_version`: the package's source and the versions of the libraries that compute
results). Every task result is one file named by the task (and its inputs where they vary,
e.g. a brick's seeds), written atomically through :func:`qjulia.io.files.write_atomic`, so
a file there is always complete; a file that cannot be read back counts as missing. Tasks
are deterministic, so a cached result is the result a rerun would compute, and a job that
runs again computes only what is missing and gives the same output.

The driver caches (it writes each result as it arrives, whatever engine ran the task), so
the cache folder needs to exist only where the job is started.
"""
from __future__ import annotations

import hashlib
import io
import json
import zipfile
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..io.files import OutputError, json_bytes, write_atomic

__all__ = ["TaskCache", "code_version", "pack_arrays", "unpack_arrays", "digest"]

#: libraries whose versions are part of the code version (they compute task results)
LIBRARIES = ("numpy", "numba", "scikit-image", "scipy", "pymeshlab", "Pillow", "pypng")


@lru_cache(maxsize=1)
def code_version() -> str:
    """SHA-256 (hex) of every qjulia source file (path and bytes, in sorted order) and of
    the installed versions of LIBRARIES: any change to the code that computes a task
    invalidates the cached results."""
    from importlib.metadata import PackageNotFoundError, version
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        h.update(str(p.relative_to(root)).encode() + b"\0" + p.read_bytes() + b"\0")
    for name in LIBRARIES:
        try:
            h.update(f"{name}={version(name)}\0".encode())
        except PackageNotFoundError:
            h.update(f"{name}=?\0".encode())
    return h.hexdigest()


def digest(obj) -> str:
    """SHA-256 (hex) of obj's JSON form (numpy arrays and scalars included, keys sorted);
    bytes and arrays are hashed by content."""
    h = hashlib.sha256()

    def feed(x):
        if isinstance(x, np.ndarray):
            a = np.ascontiguousarray(x)
            h.update(f"nd{a.dtype.str}{a.shape}".encode())
            h.update(a.tobytes())
        elif isinstance(x, (bytes, bytearray)):
            h.update(b"b" + bytes(x))
        elif isinstance(x, dict):
            h.update(b"{")
            for k in sorted(x, key=str):
                h.update(json.dumps(str(k)).encode())
                feed(x[k])
            h.update(b"}")
        elif isinstance(x, (list, tuple)):
            h.update(b"[")
            for y in x:
                feed(y)
            h.update(b"]")
        else:
            h.update(json_bytes(x))
    feed(obj)
    return h.hexdigest()


def pack_arrays(d: dict) -> bytes:
    """A dict of arrays and scalars as .npz bytes (:func:`unpack_arrays` reads it back)."""
    bio = io.BytesIO()
    np.savez(bio, **{k: np.asarray(v) for k, v in d.items()})
    return bio.getvalue()


def unpack_arrays(data: bytes) -> dict:
    """The dict :func:`pack_arrays` packed (0-d arrays come back as numpy scalars)."""
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        return {k: (z[k][()] if z[k].ndim == 0 else z[k]) for k in z.files}


class TaskCache:
    """Finished task results of one job under root (see the module docs); root None: a cache
    that keeps nothing. key: what the results depend on besides the code (JSON data).

    ``load(name)`` returns the bytes stored under name or None; ``store(name, data)`` writes
    them atomically. hits / stored count the loads answered and the results written."""

    def __init__(self, root: str | Path | None, job: str, key):
        self.root = None if root is None else Path(root)
        self.hits = 0
        self.stored = 0
        self.dir = None
        if self.root is None:
            return
        self.digest = digest({"key": key, "code": code_version()})
        self.dir = self.root / f"{job}-{self.digest[:24]}"
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise OutputError(f"{self.root}: cannot use as a cache folder ({e.strerror or e})") from None
        manifest = self.dir / "job.json"
        if not manifest.exists():
            write_atomic(manifest, json_bytes({"job": job, "key": key, "code_version": code_version()}))

    @property
    def enabled(self) -> bool:
        return self.dir is not None

    def load(self, name: str) -> bytes | None:
        if self.dir is None:
            return None
        try:
            data = (self.dir / name).read_bytes()
        except OSError:
            return None
        self.hits += 1
        return data

    def load_arrays(self, name: str) -> dict | None:
        """:meth:`load` and :func:`unpack_arrays`; None when missing or unreadable."""
        data = self.load(name)
        if data is None:
            return None
        try:
            return unpack_arrays(data)
        except (ValueError, OSError, EOFError, KeyError, zipfile.BadZipFile):
            self.hits -= 1
            return None

    def store(self, name: str, data: bytes) -> None:
        if self.dir is None:
            return
        write_atomic(self.dir / name, data)
        self.stored += 1
