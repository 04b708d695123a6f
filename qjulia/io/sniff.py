"""What a mesh file given as input really holds, from its bytes, before a library parses it.

:func:`check_mesh_file` raises :class:`~qjulia.io.files.InputError` with a one-line message
about the file (truncated, empty, another format under this name) instead of whatever a
parser makes of it.
"""
from __future__ import annotations

import struct
import zipfile
from pathlib import Path

from .files import InputError

__all__ = ["sniff", "check_mesh_file"]

_NAMES = {".stl": "STL", ".glb": "GLB (binary glTF)", ".3mf": "3MF", ".ply": "PLY", ".obj": "OBJ"}


def sniff(head: bytes, size: int) -> str | None:
    """The mesh format ('.stl', '.glb', '.3mf', '.ply', '.obj') that a file starting with head
    (its first 84 bytes or more) and of size bytes is, by its signature; None if none fits.
    Binary STL is recognised by its length (84 + 50 x the triangle count in its header)."""
    if head[:4] == b"glTF":
        return ".glb"
    if head[:4] == b"PK\x03\x04":
        return ".3mf"
    if head[:4] in (b"ply\n", b"ply\r"):
        return ".ply"
    if size >= 84 and 84 + 50 * struct.unpack_from("<I", head, 80)[0] == size:
        return ".stl"
    if head.lstrip()[:5].lower() == b"solid" and b"\x00" not in head:   # ASCII STL
        return ".stl"
    text = head.lstrip()[:2]
    if text[:1] in (b"v", b"f", b"#", b"o", b"g", b"m", b"u", b"s") and b"\x00" not in head:
        return ".obj"
    return None


def check_mesh_file(path: str | Path) -> None:
    """InputError unless path is a regular, readable, non-empty file whose bytes fit the
    format its extension names (binary STL: complete; GLB: the length in its header; 3MF: a
    ZIP with a 3D model part)."""
    p = Path(path)
    ext = p.suffix.lower()
    want = _NAMES.get(ext)
    if want is None:
        raise InputError(f"{path}: unknown mesh extension '{p.suffix}'; use one of {', '.join(_NAMES)}")
    try:
        size = p.stat().st_size
        with open(p, "rb") as f:
            head = f.read(256)
    except OSError as e:
        raise InputError(f"{path}: cannot read ({e.strerror})") from None
    if size == 0:
        raise InputError(f"{path}: empty file")
    got = sniff(head, size)
    if got is not None and got != ext:
        raise InputError(f"{path}: holds a {_NAMES[got]} file, not {want}; name it {p.with_suffix(got).name}")
    if ext == ".stl" and got is None:
        if size >= 84:
            n = struct.unpack_from("<I", head, 80)[0]
            raise InputError(f"{path}: truncated or damaged binary STL: its header counts {n} triangles "
                             f"({84 + 50 * n} bytes), the file has {size} bytes")
        raise InputError(f"{path}: too short for an STL ({size} bytes)")
    if ext == ".glb":
        if size < 12 or struct.unpack_from("<I", head, 8)[0] != size:
            raise InputError(f"{path}: truncated or damaged GLB: its header gives another length than "
                             f"the file's {size} bytes")
    if ext == ".3mf":
        try:
            with zipfile.ZipFile(p) as z:
                if not any(n.lower().endswith(".model") for n in z.namelist()):
                    raise InputError(f"{path}: a ZIP archive without a 3D model part, not a 3MF file")
        except zipfile.BadZipFile:
            raise InputError(f"{path}: truncated or damaged 3MF (not a readable ZIP archive)") from None
    if ext in (".ply", ".obj") and got != ext:
        raise InputError(f"{path}: does not look like {want} (unexpected first bytes)")
