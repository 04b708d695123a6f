"""The only image file I/O: PNG encoding (8/16-bit) and the raw-buffer .npz.

Encoders are pure (array -> bytes, deterministic); writing goes through
:func:`qjulia.export.write_atomic`.
"""
from __future__ import annotations

import io
import struct
import zlib
from pathlib import Path

import numpy as np

from .export import write_atomic

__all__ = ["encode_png", "decode_png", "write_png", "write_buffers"]


def _chunk(tag: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)


def encode_png(img: np.ndarray, bit_depth: int = 8) -> bytes:
    """Encode display values (H, W, 3) or (H, W) float in [0, 1] as PNG bytes.

    Values are clamped to [0, 1] and rounded to 8 or 16 bits; no gamma is
    applied here (see shade.to_display).
    """
    a = np.asarray(img, dtype=np.float64)
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or a.shape[2] not in (1, 3):
        raise ValueError(f"image must be (H, W) or (H, W, 3), got {a.shape}")
    h, w, c = a.shape
    if bit_depth not in (8, 16):
        raise ValueError("bit_depth must be 8 or 16")
    top = 255 if bit_depth == 8 else 65535
    q = np.rint(np.clip(np.nan_to_num(a), 0.0, 1.0) * top)
    q = q.astype(">u2" if bit_depth == 16 else np.uint8)
    raw = np.concatenate([np.zeros((h, 1), np.uint8), q.reshape(h, -1).view(np.uint8)], axis=1)
    color_type = 2 if c == 3 else 0
    ihdr = struct.pack(">IIBBBBB", w, h, bit_depth, color_type, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr)
            + _chunk(b"IDAT", zlib.compress(raw.tobytes(), 6)) + _chunk(b"IEND", b""))


def decode_png(data: bytes) -> np.ndarray:
    """Decode a PNG written by :func:`encode_png` (filter 0 only) to uint8/uint16 (H, W, C)."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, idat, hdr = 8, b"", None
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos:pos + 4])
        tag, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + n]
        if tag == b"IHDR":
            hdr = struct.unpack(">IIBBBBB", body)
        elif tag == b"IDAT":
            idat += body
        pos += 12 + n
    w, h, depth, ctype = hdr[0], hdr[1], hdr[2], hdr[3]
    c = 3 if ctype == 2 else 1
    raw = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(h, -1)[:, 1:]
    dt = np.dtype(">u2") if depth == 16 else np.uint8
    return raw.copy().view(dt).reshape(h, w, c).astype(np.uint16 if depth == 16 else np.uint8)


def write_png(path: str | Path, img: np.ndarray, bit_depth: int = 8) -> None:
    """Atomically write display values (H, W[, 3]) in [0, 1] as a PNG file."""
    write_atomic(path, encode_png(img, bit_depth))


def write_buffers(path: str | Path, **arrays: np.ndarray) -> None:
    """Atomically write raw buffers (mask, depth, normals, ...) as a compressed .npz."""
    bio = io.BytesIO()
    np.savez_compressed(bio, **arrays)
    write_atomic(path, bio.getvalue())
